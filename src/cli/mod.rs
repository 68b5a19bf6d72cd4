//! The `zlik` command line.
mod data;
mod doctor;
mod embed;
mod generate;
pub mod predict;
pub mod reproduce;
mod train;

use crate::device::DeviceKind;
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
    Doctor,
    /// Simulate the datasets of a preset into MCAP shards (SPEC §2.3).
    Generate {
        /// quick (a 2-core laptop), paper (the paper's sizes) or tiny (smoke tests).
        #[arg(long, default_value = "quick")]
        preset: String,
        #[arg(long)]
        out: std::path::PathBuf,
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
        #[arg(long)]
        from: std::path::PathBuf,
        /// The new run folder (its best.safetensors is written).
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Embed sentences (a file, or every description of datasets) into a table (SPEC §2.4).
    Embed {
        /// A sentence-transformers BERT folder (`bash scripts/fetch_minilm.sh` prints one).
        #[arg(long)]
        model: Option<std::path::PathBuf>,
        /// `.txt` (one per line) or `.json` (an array of strings).
        #[arg(long)]
        sentences: Option<std::path::PathBuf>,
        /// Dataset folders whose unique descriptions are embedded (repeatable).
        #[arg(long, num_args = 1..)]
        dataset: Vec<std::path::PathBuf>,
        /// Precomputed vectors instead of running a model: a table (.safetensors) or .npy.
        #[arg(long)]
        import: Option<std::path::PathBuf>,
        /// The sentence list (.json/.txt) of a .npy import, in row order.
        #[arg(long)]
        import_sentences: Option<std::path::PathBuf>,
        #[arg(long)]
        out: std::path::PathBuf,
        #[arg(long, default_value_t = 64)]
        batch: usize,
        #[arg(long, env = "ZLIK_DEVICE", default_value = "cpu")]
        device: DeviceKind,
    },
    /// VICReg pre-training of the damage representation (SPEC §1.2).
    Pretrain {
        #[command(flatten)]
        common: train::Common,
        /// The sentence-embedding table of the dataset's descriptions (`zlik embed`).
        #[arg(long)]
        table: std::path::PathBuf,
    },
    /// Run the frozen text head over a sentence table: the z_x table models train on.
    EmbedDamage {
        /// The pre-training run folder (runs/pretrain).
        #[arg(long)]
        pretrain: std::path::PathBuf,
        #[arg(long)]
        table: std::path::PathBuf,
        #[arg(long)]
        out: std::path::PathBuf,
        #[arg(long, env = "ZLIK_DEVICE", default_value = "cpu")]
        device: DeviceKind,
    },
    /// Train a kinodynamics model: zlik, clean, monolithic, monolithic-large, anycar.
    Train {
        #[arg(long)]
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
        /// A run folder (its best.safetensors) or a checkpoint file.
        #[arg(long)]
        from: std::path::PathBuf,
        /// Driving time: 20s, 5m, 10m.
        #[arg(long)]
        budget: String,
        #[command(flatten)]
        common: train::Common,
        #[arg(long)]
        damage: Option<std::path::PathBuf>,
    },
    /// Score trained runs on the test sets: RQ1–RQ4, report.md, figures, results.json.
    Eval {
        #[arg(long, default_value = "datasets/quick")]
        data: std::path::PathBuf,
        #[arg(long, default_value = "runs")]
        runs: std::path::PathBuf,
        /// Run folders are <runs>/<prefix><model>.
        #[arg(long, default_value = "")]
        prefix: String,
        /// The z_x table (`zlik embed-damage`).
        #[arg(long)]
        damage: std::path::PathBuf,
        #[arg(long)]
        out: std::path::PathBuf,
        /// Score every n-th window of each test trial.
        #[arg(long, default_value_t = 2)]
        stride: usize,
        #[arg(long, env = "ZLIK_DEVICE", default_value = "cpu")]
        device: DeviceKind,
    },
    /// The whole study: generate, embed, pretrain, embed-damage, train all models,
    /// fine-tune AnyCar, eval. Re-run to resume; finished stages are skipped.
    Reproduce(reproduce::ReproduceArgs),
    /// Predict raw deltas (and world poses) from a JSON file with a checkpoint alone.
    Predict {
        /// A run folder or checkpoint file.
        #[arg(long)]
        model: std::path::PathBuf,
        /// {"history": [B][H][8], "future_cmds": [B][P][2], "description": "..." | [...], "pose": [B][6]}
        #[arg(long)]
        input: std::path::PathBuf,
        #[arg(long)]
        out: std::path::PathBuf,
        /// Sentence-encoder folder for descriptions outside the model's table
        /// (`--minilm` and $ZLIK_MINILM are the older names).
        #[arg(long = "encoder", visible_alias = "minilm", env = "ZLIK_ENCODER", value_name = "DIR")]
        minilm: Option<std::path::PathBuf>,
        #[arg(long, env = "ZLIK_DEVICE", default_value = "cpu")]
        device: DeviceKind,
    },
    /// Model tools.
    Model {
        #[command(subcommand)]
        what: ModelWhat,
    },
    /// Dataset tools.
    Data {
        #[command(subcommand)]
        what: DataWhat,
    },
    /// Benchmarks (a baseline is measured in the same run).
    Bench {
        #[command(subcommand)]
        what: BenchWhat,
    },
}

#[derive(Subcommand)]
pub enum ModelWhat {
    /// Trainable parameters of the ZLIK model for a config, by part.
    Params {
        /// Config name under configs/ (paper, quick) or a path.
        #[arg(long, default_value = "paper")]
        config: String,
    },
}

#[derive(Subcommand)]
pub enum DataWhat {
    /// Per-class trial counts and damage signatures of a dataset (or each of its sets).
    Inspect {
        dir: std::path::PathBuf,
        #[arg(long, default_value_t = 20.0)]
        rate_hz: f64,
    },
}

#[derive(Subcommand)]
pub enum BenchWhat {
    /// One VICReg pre-training step at SPEC §1.2 sizes (SPEC §5 figure).
    Vicreg {
        #[arg(long, env = "ZLIK_DEVICE", default_value = "cpu")]
        device: DeviceKind,
        #[arg(long, default_value_t = 64)]
        batch: usize,
        #[arg(long, default_value_t = 3)]
        reps: usize,
    },
    /// ZLIK training-step time and prediction latency (SPEC §5).
    Model {
        /// Config name under configs/ (paper, quick) or a path.
        #[arg(long, default_value = "quick")]
        config: String,
        #[arg(long, env = "ZLIK_DEVICE", default_value = "cpu")]
        device: DeviceKind,
        #[arg(long, default_value_t = 64)]
        batch: usize,
        /// Prediction batch (1024 = an MPPI planner's batch).
        #[arg(long, default_value_t = 1024)]
        predict_batch: usize,
        #[arg(long, default_value_t = 5)]
        reps: usize,
    },
    /// One issue-#12 figure timed in this process, as one JSON line (the Rust side of
    /// scripts/bench_vs_torch.sh; python/zlik/torch_ref.py is the PyTorch side).
    Figure {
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
    /// one JSON line (the GPU check of issue #13).
    Curve {
        /// Config name under configs/ (paper, quick) or a path.
        #[arg(long, default_value = "paper")]
        config: String,
        /// Backend held against the CPU: gpu, lavapipe, or auto.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
        /// Training steps (AdamW lr 5e-4, clip 1.0, one fixed batch).
        #[arg(long, default_value_t = 200)]
        steps: usize,
        #[arg(long, default_value_t = 64)]
        batch: usize,
    },
    /// Sentences/s of the native sentence encoder, batch 1 and batch 64, per backend.
    Embed {
        #[arg(long)]
        model: std::path::PathBuf,
        /// Backends: cpu, gpu, lavapipe, or auto (cpu + the best wgpu adapter).
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
        device: DeviceKind,
    },
    /// Windows/s of the batch scheduler over a dataset.
    Data {
        dir: std::path::PathBuf,
        #[arg(long, default_value_t = 20.0)]
        rate_hz: f64,
    },
    /// Matmul GFLOP/s, fused attention, LayerNorm GB/s and dispatch/submit overhead,
    /// per backend, with numpy/OpenBLAS as the CPU baseline.
    Kernels {
        /// Print JSON Lines (one object per measurement) instead of a table.
        #[arg(long)]
        json: bool,
        /// Backends to measure: cpu, gpu, lavapipe, or auto (cpu + the best wgpu adapter).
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
    },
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
        Command::Predict { model, input, out, minilm, device } => {
            predict::run(&model, &input, &out, minilm.as_deref(), device)
        }
        Command::Eval { data, runs, prefix, damage, out, stride, device } => {
            let device = crate::device::Device::open(device)?;
            let a = crate::eval::EvalArgs {
                data: &data,
                runs: &runs,
                prefix: &prefix,
                damage: &damage,
                out: &out,
                stride,
                device: &device,
            };
            crate::eval::evaluate(&a)?;
            println!("{}: report.md, results.json and figures", out.display());
            Ok(())
        }
        Command::Pretrain { common, table } => train::pretrain(&common, &table),
        Command::EmbedDamage { pretrain, table, out, device } => {
            train::embed_damage(&pretrain, &table, &out, device)
        }
        Command::Train { model, common, damage, print_params } => {
            train::train(&common, model, damage.as_deref(), print_params)
        }
        Command::Finetune { from, budget, common, damage } => {
            train::finetune(&common, &from, &budget, damage.as_deref())
        }
        Command::Embed { model, sentences, dataset, import, import_sentences, out, batch, device } => {
            embed::run(&embed::EmbedArgs {
                model,
                sentences,
                dataset,
                import,
                import_sentences,
                out,
                batch,
                device,
            })
        }
        Command::Doctor => doctor::run(),
        Command::ImportTorch { state, from, out } => {
            crate::train::torch_import::import(&state, &from, &out)?;
            println!(
                "{}: weights of {} with the setup of {}",
                out.display(),
                state.display(),
                from.display()
            );
            Ok(())
        }
        Command::Generate { preset, out, seed, force } => generate::run(&preset, &out, seed, force),
        Command::Data { what: DataWhat::Inspect { dir, rate_hz } } => data::inspect(&dir, rate_hz),
        Command::Model { what: ModelWhat::Params { config } } => {
            let cfg = crate::models::config::load_named(&config).map(|c| c.zlik)?;
            let m = crate::models::zlik::Zlik::new(&cfg, 0, &crate::device::Device::cpu())?;
            use crate::nn::Module;
            // The breakdown follows the tensor names: `encoder.*`, `decoder.*`, the rest.
            let part = |p: &str| -> usize {
                m.named_params().iter().filter(|(n, _)| n.starts_with(p)).map(|(_, t)| t.numel()).sum()
            };
            let (enc, dec) = (part("encoder."), part("decoder."));
            let total = m.num_params();
            println!(
                "zlik {config}: {total} trainable parameters (encoder {enc}, decoder {dec}, embeddings {})",
                total - enc - dec
            );
            Ok(())
        }
        Command::Bench { what: BenchWhat::Embed { model, device } } => crate::bench::embed(&model, device),
        Command::Bench { what: BenchWhat::Data { dir, rate_hz } } => data::bench(&dir, rate_hz),
        Command::Bench { what: BenchWhat::Vicreg { device, batch, reps } } => {
            let dev = crate::device::Device::open(device)?;
            let t = crate::bench::model::time_vicreg(&dev, batch, reps)?;
            println!("vicreg step (batch {batch}, H 200, d 128) on {}: {t:.3} s", dev.name());
            Ok(())
        }
        Command::Bench { what: BenchWhat::Model { config, device, batch, predict_batch, reps } } => {
            let cfg = crate::models::config::load_named(&config).map(|c| c.zlik)?;
            let dev = crate::device::Device::open(device)?;
            let t = crate::bench::model::time_model(&cfg, &dev, batch, predict_batch, reps)?;
            println!(
                "zlik {config} ({} params) on {}: train step (batch {batch}) {:.3} s, {} dispatches and {} submits \
                 per step; predict (batch {predict_batch}) {:.1} ms",
                t.params, dev.name(), t.train_step_s, t.dispatches_per_step, t.submits_per_step, t.predict_s * 1e3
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
        Command::Bench { what: BenchWhat::Kernels { json, device, quick, only, large } } => {
            crate::bench::kernels(device, &crate::bench::BenchOptions { json, quick, only, large })
        }
    }
}
