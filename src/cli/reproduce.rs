//! `zlik reproduce --preset quick|paper|tiny`: the study pipeline (`crate::study`) with
//! the CLI's progress bars, its encoder lookup and a table of stage times at the end.
use super::choice;
use crate::choice::Choice;
use crate::device::{Device, DeviceKind};
use crate::error::{Error, Result};
use crate::models::config::load_named;
use crate::sim::generate::Preset;
use crate::study::{StudyOutcome, StudyPlan};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Clone)]
pub struct ReproduceArgs {
    /// Dataset size and config.
    #[arg(long, default_value = "quick", value_parser = choice::<Preset>())]
    pub preset: Preset,
    /// Config name or path (default: the built-in config named like the preset).
    #[arg(long)]
    pub config: Option<String>,
    /// The folder holding dataset folders: the study's data is <datasets>/<preset>.
    #[arg(long, default_value = "datasets", value_name = "DIR")]
    pub datasets: PathBuf,
    /// The folder holding run folders: the study's runs are <runs>/<preset>/<model>.
    #[arg(long, default_value = "runs", value_name = "DIR")]
    pub runs: PathBuf,
    /// The sentence-encoder (MiniLM) folder (default: $ZLIK_ENCODER or $ZLIK_MINILM, else
    /// scripts/fetch_minilm.sh).
    #[arg(long = "encoder", alias = "minilm", value_name = "DIR")]
    pub minilm: Option<PathBuf>,
    /// Backend for every stage.
    #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
    pub device: DeviceKind,
    /// Seed of the simulated datasets (training seeds come from the config).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Repeat every training stage with N seeds (the config's seeds + 0 … N−1: model
    /// init, data order, validation split) on the same data; the report pools them.
    #[arg(long, default_value_t = 1, value_parser = super::count())]
    pub seeds: usize,
    /// Cap optimiser steps of every training stage (smoke runs).
    #[arg(long, value_parser = super::count())]
    pub max_steps: Option<usize>,
    /// Score every n-th window of each test trial.
    #[arg(long, default_value_t = 2, value_parser = super::count())]
    pub eval_stride: usize,
    /// Leave out the closed-loop drive stages (`zlik drive`: damaged from the start, and
    /// with the damage striking mid-course).
    #[arg(long)]
    pub no_drive: bool,
}

/// `--encoder`, else `$ZLIK_ENCODER`/`$ZLIK_MINILM`, else the checkout's fetch script
/// (when run from a checkout, as `scripts/main.sh` does).
fn find_encoder(given: Option<&Path>) -> Result<PathBuf> {
    let env = std::env::var_os("ZLIK_ENCODER").or_else(|| std::env::var_os("ZLIK_MINILM"));
    if let Some(p) = given.map(Path::to_path_buf).or_else(|| env.map(PathBuf::from)) {
        return Ok(p);
    }
    let script = Path::new("scripts/fetch_minilm.sh");
    if !script.exists() {
        return Err(Error::NotFound(
            "no sentence encoder: pass --encoder DIR (a sentence-transformers folder) or set ZLIK_ENCODER, \
             or run from a zlik-rs checkout, whose scripts/fetch_minilm.sh fetches all-MiniLM-L6-v2"
                .into(),
        ));
    }
    let out = std::process::Command::new("bash")
        .arg(script)
        .output()
        .map_err(Error::io(script, "cannot run the encoder fetch script"))?;
    if !out.status.success() {
        return Err(Error::Invalid(format!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    Ok(PathBuf::from(text.lines().last().unwrap_or("").trim()))
}

fn plan_drive_ran(stages: &[crate::study::StageTime]) -> bool {
    stages.iter().any(|s| s.name == "drive")
}

pub fn run(a: &ReproduceArgs) -> anyhow::Result<()> {
    let t_all = Instant::now();
    if a.seeds == 0 {
        anyhow::bail!("--seeds 0: give at least one training seed");
    }
    // Each preset trains with the built-in config of its name.
    let mut config = load_named(a.config.as_deref().unwrap_or(a.preset.name()))?;
    if let Some(m) = a.max_steps {
        for t in [&mut config.train, &mut config.pretrain, &mut config.finetune] {
            t.max_steps = m;
        }
    }
    let device = Device::open(a.device)?;
    let plan = StudyPlan {
        preset: a.preset,
        config,
        datasets: &a.datasets,
        runs: &a.runs,
        device: &device,
        seed: a.seed,
        seeds: a.seeds,
        eval_stride: a.eval_stride,
        encoder: &|| find_encoder(a.minilm.as_deref()),
        progress: Some(super::progress),
        // Tiny drives its smoke-test matrices; quick and paper the full ones; each preset
        // also drives with the damage striking mid-course (docs/experiments.md).
        drives: if a.no_drive {
            vec![]
        } else {
            let (plain, onset) = match a.preset {
                Preset::Tiny => ("drive-tiny", "drive-onset-tiny"),
                Preset::Quick => ("drive", "drive-onset-quick"),
                Preset::Paper => ("drive-paper", "drive-onset"),
            };
            vec![(plain.to_string(), "drive".to_string()), (onset.to_string(), "drive-onset".to_string())]
        },
    };
    let StudyOutcome { stages, results, study } = crate::study::run(&plan)?;

    println!("\nstage                      wall s   status");
    for s in &stages {
        println!("{:<26} {:>7.1}   {}", s.name, s.seconds, if s.skipped { "skipped" } else { "ran" });
    }
    println!("{:<26} {:>7.1}", "total", t_all.elapsed().as_secs_f64());
    if let Some(o) = results
        .tables
        .get("rq1")
        .and_then(|e| e.get(crate::eval::experiments::FWD_SET))
        .and_then(|t| t.get("overall"))
    {
        let line: Vec<String> = o.iter().map(|(m, s)| format!("{m} {:.3}", s.mse)).collect();
        println!("RQ1 overall MSE: {}", line.join(", "));
    }
    let dom = results.rq3_diagonal_dominant.values().filter(|v| **v).count();
    println!("RQ3 diagonal-dominant columns: {dom} of {}", results.rq3_diagonal_dominant.len());
    println!("report: {}", study.join("report.md").display());
    if plan_drive_ran(&stages) {
        println!("closed loop: {}", study.join("drive/drive.md").display());
        println!("closed loop with onset: {}", study.join("drive-onset/drive.md").display());
    }
    Ok(())
}
