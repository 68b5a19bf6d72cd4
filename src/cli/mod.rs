//! The `zlik` command line.
mod bench;
mod config;
mod data;
mod doctor;
mod drive;
mod embed;
pub mod predict;
pub mod reproduce;
mod train;
pub use train::{parse_budget, Budget};

#[cfg(test)]
mod surface_tests;

use crate::choice::Choice;
use crate::device::DeviceKind;
use crate::sim::generate::Preset;
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use clap::{Parser, Subcommand};

/// A count that 0 would make meaningless (batch sizes, strides, repetitions, steps,
/// seeds, caps): refused at parse time, naming the flag. Flags where 0 means something
/// (`--seed`, `--paraphrases`, `--warmup`) take plain integers.
pub(crate) fn count() -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new().range(1..)
}

/// A finite number > 0 (rates, durations): NaN, infinities, 0 and negatives refused.
pub(crate) fn positive(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite() && *x > 0.0)
        .ok_or_else(|| format!("{s:?} is not a finite number greater than 0"))
}

/// A finite number ≥ 0.
pub(crate) fn non_negative(s: &str) -> Result<f64, String> {
    s.parse::<f64>()
        .ok()
        .filter(|x| x.is_finite() && *x >= 0.0)
        .ok_or_else(|| format!("{s:?} is not a finite number of at least 0"))
}

/// The parser of a library enumeration (`--device`, `--model`, `--preset`…): its names,
/// aliases and help lines come from the type's `Choice` list, so the library needs no
/// clap and the help cannot drift from what the library accepts.
pub(crate) fn choice<T: Choice>() -> impl TypedValueParser<Value = T> {
    let values = T::ALL
        .iter()
        .map(|v| PossibleValue::new(v.name()).help(v.help()).aliases(v.aliases().iter().copied()));
    PossibleValuesParser::new(values)
        .try_map(|s| T::from_name(&s).ok_or_else(|| format!("unknown value {s:?}; use {}", T::names())))
}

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
        #[arg(long, default_value = "quick", value_parser = choice::<Preset>())]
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
        #[arg(long, default_value_t = 64, value_parser = count())]
        batch: usize,
        /// Backend of the encoder.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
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
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
        device: DeviceKind,
    },
    /// Train a kinodynamics model.
    Train {
        /// The model kind.
        #[arg(long, value_parser = choice::<crate::models::ModelKind>())]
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
        #[arg(long, default_value_t = 2, value_parser = count())]
        stride: usize,
        /// Backend of the models.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
        device: DeviceKind,
        /// Also print results.json on stdout.
        #[arg(long)]
        json: bool,
        /// Pool this many training seeds (<runs>, <runs>/seed1, …); default: every seed
        /// folder found.
        #[arg(long, value_parser = count())]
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
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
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
        what: bench::BenchWhat,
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
        Command::Bench { what } => bench::run(what),
    }
}
