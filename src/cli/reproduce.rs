//! `zlik reproduce --preset quick|paper|tiny`: generate → embed → pretrain →
//! embed-damage → train every model → fine-tune AnyCar → eval. A stage whose output is
//! already there and valid is skipped; an interrupted training stage resumes from its
//! checkpoint. The wall time of every stage is printed at the end.
use crate::device::{Device, DeviceKind};
use crate::models::config::load_named;
use crate::models::ModelKind;
use crate::sim::generate::Preset;
use crate::text::{dataset_descriptions, embed_table, EmbeddingTable, SentenceEncoder};
use crate::train::checkpoint::Checkpoint;
use crate::train::fit::{TrainState, CHECKPOINT};
use crate::train::run::{self, Stage};
use crate::train::FitOptions;
use anyhow::Context;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Clone)]
pub struct ReproduceArgs {
    /// Dataset size and config.
    #[arg(long, value_enum, default_value_t = Preset::Quick)]
    pub preset: Preset,
    /// Config name or path (default: the preset's; tiny uses quick).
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
    #[arg(long, env = "ZLIK_DEVICE", default_value = "auto")]
    pub device: DeviceKind,
    /// Seed of the simulated datasets (training seeds come from the config).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Cap optimiser steps of every training stage (smoke runs).
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Score every n-th window of each test trial.
    #[arg(long, default_value_t = 2)]
    pub eval_stride: usize,
}

/// Whether a run folder holds a finished run.
fn finished(dir: &Path) -> bool {
    let p = dir.join(CHECKPOINT);
    Checkpoint::load(&p)
        .ok()
        .and_then(|c| c.meta.get("state").and_then(|s| serde_json::from_str::<TrainState>(s).ok()))
        .is_some_and(|s| s.finished)
}

fn minilm(a: &ReproduceArgs) -> anyhow::Result<PathBuf> {
    let env = std::env::var_os("ZLIK_ENCODER").or_else(|| std::env::var_os("ZLIK_MINILM"));
    if let Some(p) = a.minilm.clone().or_else(|| env.map(PathBuf::from)) {
        return Ok(p);
    }
    // A checkout's fetch script, when run from the checkout (scripts/main.sh does).
    let script = Path::new("scripts/fetch_minilm.sh");
    if !script.exists() {
        anyhow::bail!(
            "no sentence encoder: pass --encoder DIR (a sentence-transformers folder) or set ZLIK_ENCODER, \
             or run from a zlik-rs checkout, whose scripts/fetch_minilm.sh fetches all-MiniLM-L6-v2"
        );
    }
    let out = std::process::Command::new("bash")
        .arg(script)
        .output()
        .with_context(|| format!("running {}", script.display()))?;
    if !out.status.success() {
        anyhow::bail!("{} failed: {}", script.display(), String::from_utf8_lossy(&out.stderr));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    Ok(PathBuf::from(text.lines().last().unwrap_or("").trim()))
}

pub fn run(a: &ReproduceArgs) -> anyhow::Result<()> {
    let t_all = Instant::now();
    let mut times: Vec<(String, f64, &str)> = vec![];
    let data = a.datasets.join(a.preset.name());
    let study = a.runs.join(a.preset.name());
    let config_name = a.config.clone().unwrap_or_else(|| {
        if a.preset == Preset::Tiny {
            "quick".into()
        } else {
            a.preset.name().into()
        }
    });
    let mut cfg = load_named(&config_name)?;
    if let Some(m) = a.max_steps {
        for t in [&mut cfg.train, &mut cfg.pretrain, &mut cfg.finetune] {
            t.max_steps = m;
        }
    }
    let dev = Device::open(a.device)?;
    let mut stage_time = |name: &str, skipped: bool, t: Instant| {
        let secs = t.elapsed().as_secs_f64();
        eprintln!("== {name}: {} ({secs:.1} s)", if skipped { "up to date, skipped" } else { "done" });
        times.push((name.to_string(), secs, if skipped { "skipped" } else { "ran" }));
    };

    let t = Instant::now();
    let done = super::generate::matches(a.preset.name(), &data, a.seed)?;
    if !done {
        // No manifest: an interrupted generation of ours (or an empty folder); redo it whole.
        super::generate::run(a.preset.name(), &data, a.seed, true)?;
    }
    stage_time("generate", done, t);

    let t = Instant::now();
    let table_path = data.join("sentences.safetensors");
    let descriptions = dataset_descriptions(&[&data])?;
    let valid =
        EmbeddingTable::load(&table_path).is_ok_and(|tb| tb.lookup(&descriptions, &table_path).is_ok());
    if !valid {
        let model = minilm(a)?;
        let enc = SentenceEncoder::load(&model, &dev)?;
        let bar = super::progress(descriptions.len() as u64, "embedding");
        let tb = embed_table(&enc, &model, &descriptions, 64, &|n| bar.inc(n as u64))?;
        bar.finish_and_clear();
        tb.save(&table_path)?;
    }
    stage_time("embed", valid, t);

    let stage = |name: &str| Stage {
        cfg: cfg.clone(),
        data: data.clone(),
        device: dev.clone(),
        fit: FitOptions {
            run_dir: study.join(name),
            resume: true,
            stop_after: None,
            progress: Some(super::progress),
        },
    };
    let t = Instant::now();
    let skip = finished(&study.join("pretrain"));
    if !skip {
        run::pretrain(&stage("pretrain"), &table_path)?;
    }
    stage_time("pretrain", skip, t);

    let t = Instant::now();
    let z_path = study.join("z.safetensors");
    let skip = skip && EmbeddingTable::load(&z_path).is_ok_and(|z| z.lookup(&descriptions, &z_path).is_ok());
    if !skip {
        run::embed_damage(&study.join("pretrain"), &table_path, &z_path, &dev)?;
    }
    stage_time("embed-damage", skip, t);

    for kind in ModelKind::ALL {
        let t = Instant::now();
        let skip = finished(&study.join(kind.name()));
        if !skip {
            run::train(&stage(kind.name()), kind, Some(&z_path))?;
        }
        stage_time(&format!("train {kind}"), skip, t);
    }
    for (budget, secs) in [("20s", 20.0), ("5m", 300.0), ("10m", 600.0)] {
        let t = Instant::now();
        let name = format!("anycar-ft-{budget}");
        let skip = finished(&study.join(&name));
        if !skip {
            run::finetune(&stage(&name), &study.join("anycar"), secs, None)?;
        }
        stage_time(&format!("finetune anycar {budget}"), skip, t);
    }

    let t = Instant::now();
    let eval = crate::eval::EvalArgs {
        data: &data,
        runs: &study,
        prefix: "",
        damage: &z_path,
        out: &study,
        stride: a.eval_stride,
        device: &dev,
        progress: Some(super::progress),
    };
    let r = crate::eval::evaluate(&eval)?;
    stage_time("eval", false, t);

    println!("\nstage                      wall s   status");
    for (n, s, st) in &times {
        println!("{n:<26} {s:>7.1}   {st}");
    }
    println!("{:<26} {:>7.1}", "total", t_all.elapsed().as_secs_f64());
    if let Some(t) = r.rq1.values().next() {
        if let Some(o) = t.get("overall") {
            let line: Vec<String> = o.iter().map(|(m, s)| format!("{m} {:.3}", s.mse)).collect();
            println!("RQ1 overall MSE: {}", line.join(", "));
        }
    }
    let dom = r.rq3_diagonal_dominant.values().filter(|v| **v).count();
    println!("RQ3 diagonal-dominant columns: {dom} of {}", r.rq3_diagonal_dominant.len());
    println!("report: {}", study.join("report.md").display());
    Ok(())
}
