//! `zlik pretrain`, `zlik embed-damage`, `zlik train`, `zlik finetune`.
use super::choice;
use crate::device::{Device, DeviceKind};
use crate::models::config::{load_named, RunConfig};
use crate::models::{Model, ModelKind};
use crate::nn::Module;
use crate::train::run::{self, Stage};
use crate::train::{FitOptions, TrainState};
use std::path::{Path, PathBuf};

/// Options every training command shares.
#[derive(clap::Args, Clone)]
pub struct Common {
    /// A built-in config (paper, quick, tiny; `zlik config list`) or a path to a TOML file.
    #[arg(long, default_value = "quick")]
    pub config: String,
    /// A generated dataset (`zlik generate --out DIR`).
    #[arg(long, default_value = "datasets/quick", value_name = "DIR")]
    pub data: PathBuf,
    /// The run folder is <runs>/<name> (default: the model or stage name).
    #[arg(long)]
    pub name: Option<String>,
    /// The folder holding run folders.
    #[arg(long, default_value = "runs", value_name = "DIR")]
    pub runs: PathBuf,
    /// Continue the run in <runs>/<name> from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Backend: a hardware GPU when there is one, else the CPU backend (auto).
    #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
    pub device: DeviceKind,
    /// Cap on optimiser steps (overrides the config; smoke runs).
    #[arg(long, value_parser = super::count())]
    pub max_steps: Option<usize>,
    /// Override the number of epochs.
    #[arg(long, value_parser = super::count())]
    pub epochs: Option<usize>,
}

impl Common {
    fn config(&self) -> anyhow::Result<RunConfig> {
        let mut c = load_named(&self.config)?;
        for t in [&mut c.train, &mut c.pretrain, &mut c.finetune] {
            if let Some(m) = self.max_steps {
                t.max_steps = m;
            }
            if let Some(e) = self.epochs {
                t.epochs = e;
            }
        }
        Ok(c)
    }

    fn stage(&self, default_name: &str) -> anyhow::Result<Stage> {
        let name = self.name.clone().unwrap_or_else(|| default_name.to_string());
        let run_dir = crate::util::run_folder(&self.runs, &name)?;
        Ok(Stage {
            cfg: self.config()?,
            data: self.data.clone(),
            device: Device::open(self.device)?,
            fit: FitOptions {
                run_dir,
                resume: self.resume,
                stop_after: None,
                progress: Some(super::progress),
            },
        })
    }
}

fn report(what: &str, s: &Stage, st: &TrainState, t0: std::time::Instant) {
    let last = st.epochs.last();
    println!(
        "{what}: {} steps, {} epochs in {:.1} s on {}; final train loss {}, best validation loss {} -> {}",
        st.step,
        st.epochs.len(),
        t0.elapsed().as_secs_f64(),
        s.device.name(),
        last.map_or("-".into(), |e| format!("{:.4}", e.train_loss)),
        st.best_val.map_or("-".into(), |v| format!("{v:.4}")),
        s.fit.run_dir.display()
    );
}

pub fn pretrain(c: &Common, table: &Path) -> anyhow::Result<()> {
    let s = c.stage("pretrain")?;
    let t0 = std::time::Instant::now();
    let st = run::pretrain(&s, table)?;
    report("pretrain", &s, &st, t0);
    Ok(())
}

pub fn embed_damage(
    pretrain: &Path,
    table: &Path,
    out: &Path,
    data: Option<&Path>,
    device: DeviceKind,
) -> anyhow::Result<()> {
    crate::util::refuse_overwriting(
        &[("--out", out)],
        &[
            ("--table", table),
            ("--run", pretrain),
            ("--run checkpoint", &crate::persist::model_file(pretrain)),
        ],
    )?;
    let dev = Device::open(device)?;
    let z = run::embed_damage(pretrain, table, out, &dev)?;
    println!("{}: z_x for {} sentences ({}-d) from {}", out.display(), z.len(), z.dim, pretrain.display());
    if let Some(data) = data {
        let sep = crate::eval::separation::validation_separation(pretrain, &z, out, data)?;
        println!("z_x class separation over the pre-training's validation trials (diagonal: spread):");
        let names: Vec<&String> = sep.keys().collect();
        println!("{:>22} {}", "", names.iter().map(|n| format!("{:>8.8}", n)).collect::<Vec<_>>().join(" "));
        for a in &names {
            let row = names.iter().map(|b| format!("{:>8.2}", sep[*a][*b])).collect::<Vec<_>>().join(" ");
            println!("{a:>22} {row}");
        }
        let path = pretrain.join("val_separation.json");
        crate::util::write_atomic(&path, serde_json::to_string_pretty(&sep)?.as_bytes())?;
        println!("{}", path.display());
    }
    Ok(())
}

pub fn params(kind: ModelKind, cfg: &RunConfig) -> anyhow::Result<usize> {
    Ok(Model::build(kind, cfg, 0, &Device::cpu())?.num_params())
}

pub fn train(c: &Common, kind: ModelKind, damage: Option<&Path>, print_params: bool) -> anyhow::Result<()> {
    if print_params {
        let cfg = c.config()?;
        println!("{kind} ({}): {} trainable parameters", c.config, params(kind, &cfg)?);
        return Ok(());
    }
    let s = c.stage(kind.name())?;
    let t0 = std::time::Instant::now();
    let st = run::train(&s, kind, damage)?;
    report(kind.name(), &s, &st, t0);
    Ok(())
}

pub fn finetune(c: &Common, from: &Path, budget: &Budget, damage: Option<&Path>) -> anyhow::Result<()> {
    let base = from.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let s = c.stage(&format!("{base}-ft-{}", budget.text))?;
    let t0 = std::time::Instant::now();
    let st = run::finetune(&s, from, budget.secs, damage)?;
    report("finetune", &s, &st, t0);
    Ok(())
}

/// A fine-tuning budget: the duration as written (it names the run) and in seconds.
#[derive(Clone, Debug)]
pub struct Budget {
    pub text: String,
    pub secs: f64,
}

/// `--budget`: a human duration (`humantime`: 20s, 5m, 10min, 1m30s) or plain seconds.
pub fn parse_budget(s: &str) -> Result<Budget, String> {
    let t = s.trim();
    let secs = match t.parse::<f64>() {
        Ok(v) => v,
        Err(_) => humantime::parse_duration(t)
            .map_err(|e| format!("{e}: write it as 20s, 5m or 10min"))?
            .as_secs_f64(),
    };
    if !(secs > 0.0 && secs.is_finite()) {
        return Err(format!("budget {t:?}: it must be a positive duration, e.g. 20s, 5m or 10min"));
    }
    Ok(Budget { text: t.to_string(), secs })
}
