//! The `zlik` command line.
mod config;
mod data;
mod doctor;
mod drive;
mod embed;
pub mod logger;
pub mod predict;
pub mod reproduce;
mod train;
pub use train::{parse_budget, Budget};

#[cfg(test)]
mod surface_tests;

use crate::device::DeviceKind;
use crate::sim::generate::Preset;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "zlik",
    version,
    about = "ZLIK kinodynamics training on wgpu (WGSL) and a native CPU backend"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// List every wgpu adapter, its limits, and which device `auto` picks and why.
    Doctor {
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Simulate the datasets of a preset into MCAP shards (docs/data.md).
    Generate {
        /// Dataset size.
        #[arg(long, value_enum, default_value_t = Preset::Quick)]
        preset: Preset,
        /// The dataset folder to write (one subfolder of shards per set, a manifest).
        #[arg(long, value_name = "DIR")]
        out: std::path::PathBuf,
        /// Seed of the simulator (vehicles, terrain, commands).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Replace the shards and manifest an earlier `zlik generate` wrote into --out.
        #[arg(long)]
        force: bool,
    },
    /// A run folder from PyTorch weights: STATE (a state_dict saved with
    /// safetensors.torch.save_file, keys as `zlik.torch_ref` names them) loaded strictly by
    /// name; config, normaliser, window and damage rows come from the run --from.
    ImportTorch {
        /// The PyTorch state dict (.safetensors).
        state: std::path::PathBuf,
        /// The run whose model kind, config and statistics the weights belong to.
        #[arg(long, alias = "from", value_name = "DIR")]
        run: std::path::PathBuf,
        /// The new run folder (its best.safetensors is written).
        #[arg(long, value_name = "DIR")]
        out: std::path::PathBuf,
    },
    /// Embed sentences (a file, or every description of datasets) into a table (docs/text.md).
    Embed {
        /// A sentence-transformers BERT folder (`bash scripts/fetch_minilm.sh` prints one).
        #[arg(long, alias = "model", env = "ZLIK_ENCODER", value_name = "DIR")]
        encoder: Option<std::path::PathBuf>,
        /// `.txt` (one per line) or `.json` (an array of strings).
        #[arg(long)]
        sentences: Option<std::path::PathBuf>,
        /// Dataset folders whose unique descriptions are embedded (repeatable).
        #[arg(long, alias = "dataset", num_args = 1.., value_name = "DIR")]
        data: Vec<std::path::PathBuf>,
        /// With --data: also K paraphrases of each trial's health, for a config whose
        /// `paraphrases` is K (paraphrase augmentation, docs/experiments.md).
        #[arg(long, default_value_t = 0, value_name = "K")]
        paraphrases: usize,
        /// Precomputed vectors instead of running a model: a table (.safetensors) or .npy.
        #[arg(long)]
        import: Option<std::path::PathBuf>,
        /// The sentence list (.json/.txt) of a .npy import, in row order.
        #[arg(long)]
        import_sentences: Option<std::path::PathBuf>,
        /// The table to write (.safetensors).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Sentences per encoder call.
        #[arg(long, default_value_t = 64)]
        batch: usize,
        /// Backend of the encoder.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
    },
    /// VICReg pre-training of the damage representation (docs/method.md).
    Pretrain {
        #[command(flatten)]
        common: train::Common,
        /// The sentence-embedding table of the dataset's descriptions (`zlik embed`).
        #[arg(long)]
        table: std::path::PathBuf,
    },
    /// Run the frozen text head over a sentence table: the z_x table models train on.
    EmbedDamage {
        /// The pre-training run folder (`zlik pretrain`, e.g. runs/pretrain).
        #[arg(long, alias = "pretrain", value_name = "DIR")]
        run: std::path::PathBuf,
        /// The sentence-embedding table (`zlik embed`).
        #[arg(long)]
        table: std::path::PathBuf,
        /// The z_x table to write (.safetensors).
        #[arg(long)]
        out: std::path::PathBuf,
        /// The dataset pre-trained on: also print the z_x class separation over the
        /// pre-training's validation trials and save it as <run>/val_separation.json
        /// (how a pre-training change is screened; docs/experiments.md).
        #[arg(long, value_name = "DIR")]
        data: Option<std::path::PathBuf>,
        /// Backend of the text head.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
    },
    /// Train a kinodynamics model.
    Train {
        /// The model kind.
        #[arg(long, value_enum)]
        model: crate::models::ModelKind,
        #[command(flatten)]
        common: train::Common,
        /// The z_x table (`zlik embed-damage`), for damage-conditioned models.
        #[arg(long)]
        damage: Option<std::path::PathBuf>,
        /// Print the trainable parameter count and exit.
        #[arg(long)]
        print_params: bool,
    },
    /// Fine-tune a trained model on a budget of damaged test-vehicle driving.
    Finetune {
        /// The trained run to start from (a run folder, or a checkpoint file in one).
        #[arg(long, alias = "from", value_name = "DIR")]
        run: std::path::PathBuf,
        /// Driving time of damaged test-vehicle data, as a duration: 20s, 5m, 10min, 1m30s.
        #[arg(long, value_parser = parse_budget)]
        budget: Budget,
        #[command(flatten)]
        common: train::Common,
        /// The z_x table (`zlik embed-damage`), for damage-conditioned models.
        #[arg(long)]
        damage: Option<std::path::PathBuf>,
    },
    /// Score trained runs on the test sets: RQ1–RQ4, report.md, figures, results.json.
    Eval {
        /// The dataset folder whose test sets are scored.
        #[arg(long, default_value = "datasets/quick", value_name = "DIR")]
        data: std::path::PathBuf,
        /// The folder holding the run folders.
        #[arg(long, default_value = "runs", value_name = "DIR")]
        runs: std::path::PathBuf,
        /// Run folders are <runs>/<prefix><model>.
        #[arg(long, default_value = "")]
        prefix: String,
        /// The z_x table (`zlik embed-damage`).
        #[arg(long)]
        damage: std::path::PathBuf,
        /// The folder for report.md, results.json and the figures.
        #[arg(long, value_name = "DIR")]
        out: std::path::PathBuf,
        /// Score every n-th window of each test trial.
        #[arg(long, default_value_t = 2)]
        stride: usize,
        /// Backend of the models.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
        /// Also print results.json on stdout.
        #[arg(long)]
        json: bool,
        /// Pool this many training seeds (<runs>, <runs>/seed1, …); default: every seed
        /// folder found.
        #[arg(long)]
        seeds: Option<usize>,
    },
    /// The whole study: generate, embed, pretrain, embed-damage, train all models,
    /// fine-tune AnyCar, eval, then drive (damaged from the start, and struck mid-course;
    /// --no-drive skips both). Re-run to resume; finished stages are skipped.
    Reproduce(reproduce::ReproduceArgs),
    /// Predict raw deltas (and world poses) from a JSON file with a checkpoint alone.
    Predict {
        /// The trained run (a run folder, or a checkpoint file in one).
        #[arg(long, alias = "model", value_name = "DIR")]
        run: std::path::PathBuf,
        /// {"history": [B][H][8], "future_cmds": [B][P][2], "description": "..." | [...], "pose": [B][6]}
        #[arg(long)]
        input: std::path::PathBuf,
        /// The predictions to write (.json).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Sentence-encoder folder for descriptions outside the model's table.
        #[arg(long = "encoder", alias = "minilm", env = "ZLIK_ENCODER", value_name = "DIR")]
        minilm: Option<std::path::PathBuf>,
        /// Backend of the model.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
    },
    /// Score one trained run on any dataset folder (a test set, an imported robot
    /// recording) with the checkpoint alone: per trial, per class and overall.
    Score(predict::ScoreArgs),
    /// Closed-loop MPPI on damaged cars in the simulator, with each trained model of a
    /// study as the planner's dynamics: drive.md, drive.json and figures.
    Drive(drive::DriveArgs),
    /// Model tools.
    Model {
        #[command(subcommand)]
        what: ModelWhat,
    },
    /// The configs built into this binary (run configs, vehicles, dataset presets).
    Config {
        #[command(subcommand)]
        what: config::ConfigWhat,
    },
    /// Dataset tools.
    Data {
        #[command(subcommand)]
        what: data::DataWhat,
    },
    /// Benchmarks (a baseline is measured in the same run).
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
    /// Print a shell completion script: `zlik completions bash > /etc/bash_completion.d/zlik`.
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
}

#[derive(Subcommand)]
pub enum ModelWhat {
    /// Trainable parameters of the ZLIK model for a config, by part.
    Params {
        /// A built-in config (paper, quick, tiny; `zlik config list`) or a path.
        #[arg(long, default_value = "paper")]
        config: String,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
pub enum BenchWhat {
    /// One VICReg pre-training step at the paper's sizes (docs/method.md step 2).
    Vicreg {
        /// Backend.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
        /// Sentences per step.
        #[arg(long, default_value_t = 64)]
        batch: usize,
        /// Timed steps.
        #[arg(long, default_value_t = 3)]
        reps: usize,
    },
    /// ZLIK training-step time and prediction latency (benches/README.md).
    Model {
        /// A built-in config (paper, quick, tiny; `zlik config list`) or a path.
        #[arg(long, default_value = "quick")]
        config: String,
        /// Backend.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
        /// Training batch.
        #[arg(long, default_value_t = 64)]
        batch: usize,
        /// Prediction batch (1024 = an MPPI planner's batch).
        #[arg(long, default_value_t = 1024)]
        predict_batch: usize,
        /// Timed steps.
        #[arg(long, default_value_t = 5)]
        reps: usize,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// One planning call's rollouts (K sequences from one state, horizon T) with an
    /// untrained ZLIK of a config's sizes: median ms per (K, T).
    Plan {
        /// A built-in config (paper, quick, tiny; `zlik config list`) or a path.
        #[arg(long, default_value = "quick")]
        config: String,
        /// Backend.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
        /// Sample counts K, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "128,256,1024")]
        samples: Vec<usize>,
        /// Horizons T (steps at 20 Hz), comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "10,20")]
        horizons: Vec<usize>,
        /// Timed calls per (K, T), after one untimed.
        #[arg(long, default_value_t = 3)]
        reps: usize,
        /// Print JSON Lines (one object per measurement) instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// One benchmark figure timed in this process, as one JSON line (the Rust side of
    /// scripts/bench_vs_torch.sh; python/zlik/torch_ref.py is the PyTorch side).
    Figure {
        /// Which figure.
        #[arg(value_enum)]
        figure: crate::bench::model::Figure,
        /// Backend: cpu, gpu, lavapipe, or auto (a hardware GPU if present, else cpu).
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
        /// Timed calls (after the warm-up).
        #[arg(long, default_value_t = 10)]
        reps: usize,
        /// Untimed calls first (pipeline compilation, allocator warm-up).
        #[arg(long, default_value_t = 2)]
        warmup: usize,
    },
    /// The same training steps (same init, data and dropout seeds) on a device and on the
    /// CPU backend: both loss curves, their largest relative gap and the step times, as
    /// one JSON line (the GPU check, scripts/gpu_check.sh).
    Curve {
        /// A built-in config (paper, quick, tiny; `zlik config list`) or a path.
        #[arg(long, default_value = "paper")]
        config: String,
        /// Backend held against the CPU: gpu, lavapipe, or auto.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
        /// Training steps (AdamW lr 5e-4, clip 1.0, one fixed batch).
        #[arg(long, default_value_t = 200)]
        steps: usize,
        /// Training batch.
        #[arg(long, default_value_t = 64)]
        batch: usize,
    },
    /// Sentences/s of the native sentence encoder, batch 1 and batch 64, on a device and
    /// (as the baseline) on the CPU backend.
    Embed {
        /// A sentence-transformers BERT folder.
        #[arg(long, alias = "model", env = "ZLIK_ENCODER", value_name = "DIR")]
        encoder: std::path::PathBuf,
        /// Backend measured beside the CPU backend (auto: a hardware GPU if present).
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
    },
    /// Windows/s of the batch scheduler over a dataset.
    Data {
        #[command(flatten)]
        data: DataArg,
        /// Sample rate of the shards' messages.
        #[arg(long, default_value_t = crate::data::RATE_HZ)]
        rate_hz: f64,
    },
    /// Matmul GFLOP/s, fused attention, LayerNorm GB/s and dispatch/submit overhead,
    /// per backend, with numpy/OpenBLAS as the CPU baseline.
    Kernels {
        /// Print JSON Lines (one object per measurement) instead of a table.
        #[arg(long)]
        json: bool,
        /// Backend measured beside the CPU backend and numpy (auto: a hardware GPU if present).
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
        /// Fewer sizes and repetitions (CI smoke run).
        #[arg(long)]
        quick: bool,
        /// Only sections starting with this: matmul, attention, layernorm, overhead.
        #[arg(long)]
        only: Option<String>,
        /// Also matmul at 4096³ (for a GPU's fraction of peak).
        #[arg(long)]
        large: bool,
        /// Measure nothing: write every WGSL module the backend builds, exactly as it is
        /// compiled (one file each, named by its cache key), and manifest.json with each
        /// entry point's bindings, to --out (for Dawn: `node scripts/dawn_check.mjs DIR`).
        #[arg(long, requires = "out")]
        dump_wgsl: bool,
        /// The folder --dump-wgsl writes.
        #[arg(long, value_name = "DIR")]
        out: Option<std::path::PathBuf>,
    },
}

/// A dataset folder, `--data DIR` (the older positional `DIR` still works, hidden).
#[derive(clap::Args, Clone)]
pub struct DataArg {
    /// The dataset folder (or one set of it).
    #[arg(long = "data", value_name = "DIR", required_unless_present = "dir")]
    flag: Option<std::path::PathBuf>,
    #[arg(hide = true, conflicts_with = "flag")]
    dir: Option<std::path::PathBuf>,
}

impl DataArg {
    fn path(&self) -> &std::path::Path {
        // clap requires one of the two.
        self.flag.as_deref().or(self.dir.as_deref()).unwrap_or(std::path::Path::new("."))
    }
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub(crate) fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let style = indicatif::ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} {elapsed} (eta {eta})")
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    indicatif::ProgressBar::new(len).with_style(style).with_message(what.to_string())
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    if matches!(
        cli.command,
        Command::Reproduce(_) | Command::Pretrain { .. } | Command::Train { .. } | Command::Finetune { .. }
    ) {
        // Training commands turn Ctrl-C into "checkpoint, then stop" (train::guard).
        crate::train::guard::catch_interrupts();
    }
    match cli.command {
        Command::Reproduce(args) => reproduce::run(&args),
        Command::Drive(args) => drive::drive(&args),
        Command::Score(args) => predict::score(&args),
        Command::Predict { run, input, out, minilm, device } => {
            predict::run(&run, &input, &out, minilm.as_deref(), device)
        }
        Command::Eval { data, runs, prefix, damage, out, stride, device, json, seeds } => {
            let device = crate::device::Device::open(device)?;
            let a = crate::eval::EvalArgs {
                data: &data,
                runs: &runs,
                prefix: &prefix,
                damage: &damage,
                out: &out,
                stride,
                device: &device,
                progress: Some(progress),
                seeds,
            };
            crate::eval::evaluate(&a)?;
            if json {
                let path = out.join("results.json");
                let text = std::fs::read_to_string(&path).map_err(|e| {
                    anyhow::anyhow!("{}: cannot read the results just written: {e}", path.display())
                })?;
                println!("{}", text.trim_end());
            } else {
                println!("{}: report.md, results.json and figures", out.display());
            }
            Ok(())
        }
        Command::Pretrain { common, table } => train::pretrain(&common, &table),
        Command::EmbedDamage { run, table, out, data, device } => {
            train::embed_damage(&run, &table, &out, data.as_deref(), device)
        }
        Command::Train { model, common, damage, print_params } => {
            train::train(&common, model, damage.as_deref(), print_params)
        }
        Command::Finetune { run, budget, common, damage } => {
            train::finetune(&common, &run, &budget, damage.as_deref())
        }
        Command::Embed {
            encoder,
            sentences,
            data,
            paraphrases,
            import,
            import_sentences,
            out,
            batch,
            device,
        } => embed::run(&embed::EmbedArgs {
            model: encoder,
            sentences,
            dataset: data,
            paraphrases,
            import,
            import_sentences,
            out,
            batch,
            device,
        }),
        Command::Doctor { json } => doctor::run(json),
        Command::ImportTorch { state, run, out } => {
            crate::train::torch_import::import(&state, &run, &out)?;
            println!("{}: weights of {} with the setup of {}", out.display(), state.display(), run.display());
            Ok(())
        }
        Command::Generate { preset, out, seed, force } => {
            let t = std::time::Instant::now();
            let sets = crate::study::dataset::generate(preset.name(), &out, seed, force, Some(progress))?;
            let trials: usize = sets.iter().map(|s| s.trials).sum();
            println!("generated {trials} trials in {:.1} s -> {}", t.elapsed().as_secs_f64(), out.display());
            Ok(())
        }
        Command::Data { what } => data::run(what),
        Command::Completions { shell } => {
            use clap::CommandFactory;
            clap_complete::generate(shell, &mut Cli::command(), "zlik", &mut std::io::stdout());
            Ok(())
        }
        Command::Config { what } => config::run(what),
        Command::Model { what: ModelWhat::Params { config, json } } => {
            let cfg = crate::models::config::load_named(&config).map(|c| c.zlik)?;
            let m = crate::models::zlik::Zlik::new(&cfg, 0, &crate::device::Device::cpu())?;
            let crate::models::zlik::ParamBreakdown { total, encoder: enc, decoder: dec } =
                m.param_breakdown();
            if json {
                let j = serde_json::json!({
                    "config": config, "total": total, "encoder": enc, "decoder": dec,
                    "embeddings": total - enc - dec,
                });
                println!("{j}");
            } else {
                println!(
                    "zlik {config}: {total} trainable parameters (encoder {enc}, decoder {dec}, embeddings {})",
                    total - enc - dec
                );
            }
            Ok(())
        }
        Command::Bench { what: BenchWhat::Embed { encoder, device } } => {
            crate::bench::embed(&encoder, device)
        }
        Command::Bench { what: BenchWhat::Data { data, rate_hz } } => data::bench(data.path(), rate_hz),
        Command::Bench { what: BenchWhat::Vicreg { device, batch, reps } } => {
            let dev = crate::device::Device::open(device)?;
            let t = crate::bench::model::time_vicreg(&dev, batch, reps)?;
            println!("vicreg step (batch {batch}, H 200, d 128) on {}: {t:.3} s", dev.name());
            Ok(())
        }
        Command::Bench { what: BenchWhat::Model { config, device, batch, predict_batch, reps, json } } => {
            let cfg = crate::models::config::load_named(&config).map(|c| c.zlik)?;
            let dev = crate::device::Device::open(device)?;
            let t = crate::bench::model::time_model(&cfg, &dev, batch, predict_batch, reps)?;
            if json {
                let kernels: Vec<_> = t
                    .kernels_per_step
                    .iter()
                    .map(|(k, n, s)| serde_json::json!({"kernel": k, "dispatches": n, "seconds": s}))
                    .collect();
                let j = serde_json::json!({
                    "config": config, "device": dev.name(), "params": t.params, "batch": batch,
                    "train_step_s": t.train_step_s, "train_step_cpu_s": t.train_step_cpu_s, "dispatches_per_step": t.dispatches_per_step,
                    "submits_per_step": t.submits_per_step, "predict_batch": predict_batch,
                    "predict_s": t.predict_s, "kernels_per_step": kernels,
                });
                println!("{j}");
                return Ok(());
            }
            println!(
                "zlik {config} ({} params) on {}: train step (batch {batch}) {:.3} s{}, {} dispatches and {} \
                 submits per step; predict (batch {predict_batch}) {:.1} ms",
                t.params,
                dev.name(),
                t.train_step_s,
                t.train_step_cpu_s.map(|c| format!(" ({c:.3} CPU s)")).unwrap_or_default(),
                t.dispatches_per_step,
                t.submits_per_step,
                t.predict_s * 1e3
            );
            if !t.kernels_per_step.is_empty() {
                let profiled = t.kernels_per_step.iter().any(|e| e.2 > 0.0);
                let parts: Vec<String> =
                    t.kernels_per_step
                        .iter()
                        .map(|(k, n, s)| {
                            if profiled {
                                format!("{k} {n} ({:.1} ms)", s * 1e3)
                            } else {
                                format!("{k} {n}")
                            }
                        })
                        .collect();
                println!("dispatches per step by kernel: {}", parts.join(", "));
            }
            Ok(())
        }
        Command::Bench { what: BenchWhat::Plan { config, device, samples, horizons, reps, json } } => {
            let cfg = crate::models::config::load_named(&config)?;
            let dev = crate::device::Device::open(device)?;
            let times = crate::bench::plan::time_plans(&cfg, &dev, &samples, &horizons, reps)?;
            crate::bench::plan::print(&config, &dev, &times, json);
            Ok(())
        }
        Command::Bench { what: BenchWhat::Curve { config, device, steps, batch } } => {
            let cfg = crate::models::config::load_named(&config).map(|c| c.zlik)?;
            let dev = crate::device::Device::open(device)?;
            let c = crate::bench::model::compare_curves(&cfg, &dev, batch, steps)?;
            println!("{}", serde_json::to_string(&c).map_err(|e| crate::Error::Invalid(e.to_string()))?);
            Ok(())
        }
        Command::Bench { what: BenchWhat::Figure { figure, device, reps, warmup } } => {
            let dev = crate::device::Device::open(device)?;
            let t = crate::bench::model::time_figure(figure, &dev, reps, warmup)?;
            println!("{}", serde_json::to_string(&t).map_err(|e| crate::Error::Invalid(e.to_string()))?);
            Ok(())
        }
        Command::Bench { what: BenchWhat::Kernels { dump_wgsl: true, out: Some(dir), .. } } => {
            let modules = crate::gpu::catalog::dump(&dir)?;
            let entries: usize = modules.iter().map(|m| m.entries.len()).sum();
            println!(
                "{} WGSL modules ({entries} entry points) and manifest.json -> {}",
                modules.len(),
                dir.display()
            );
            Ok(())
        }
        Command::Bench { what: BenchWhat::Kernels { json, device, quick, only, large, .. } } => {
            crate::bench::kernels(device, &crate::bench::BenchOptions { json, quick, only, large })
        }
    }
}
