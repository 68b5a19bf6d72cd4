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
    /// List the study's stages (id, the stages it waits for, device or cpu) instead of
    /// running them; with --json, as JSON with each stage's full command (what
    /// `python -m zlik.study` submits to Ray).
    #[arg(long, conflicts_with = "stage")]
    pub stages: bool,
    /// With --stages: JSON on stdout.
    #[arg(long, requires = "stages")]
    pub json: bool,
    /// Run only this stage (an id from --stages); the stages it waits for must be done.
    #[arg(long, value_name = "ID")]
    pub stage: Option<String>,
}

impl ReproduceArgs {
    /// The flags that make this study, every path absolute and the encoder found, so the
    /// command means the same from any working directory on any machine that sees the
    /// same folders.
    fn study_argv(&self) -> Result<Vec<String>> {
        let abs = |p: &Path| -> Result<String> {
            let p = std::path::absolute(p).map_err(Error::io(p, "cannot make the path absolute"))?;
            Ok(p.display().to_string())
        };
        let mut v = vec!["reproduce".to_string(), "--preset".into(), self.preset.name().into()];
        if let Some(c) = &self.config {
            // A built-in name stays a name; a file becomes an absolute path.
            let path = Path::new(c);
            v.extend(["--config".into(), if path.exists() { abs(path)? } else { c.clone() }]);
        }
        v.extend(["--datasets".into(), abs(&self.datasets)?, "--runs".into(), abs(&self.runs)?]);
        v.extend(["--encoder".into(), abs(&find_encoder(self.minilm.as_deref())?)?]);
        v.extend(["--device".into(), self.device.name().into(), "--seed".into(), self.seed.to_string()]);
        v.extend([
            "--seeds".into(),
            self.seeds.to_string(),
            "--eval-stride".into(),
            self.eval_stride.to_string(),
        ]);
        if let Some(m) = self.max_steps {
            v.extend(["--max-steps".into(), m.to_string()]);
        }
        if self.no_drive {
            v.push("--no-drive".into());
        }
        Ok(v)
    }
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

/// The study `a` describes, on `device`.
fn plan<'a>(
    a: &'a ReproduceArgs,
    device: &'a Device,
    encoder: &'a dyn Fn() -> Result<PathBuf>,
) -> Result<StudyPlan<'a>> {
    // Each preset trains with the built-in config of its name.
    let mut config = load_named(a.config.as_deref().unwrap_or(a.preset.name()))?;
    if let Some(m) = a.max_steps {
        for t in [&mut config.train, &mut config.pretrain, &mut config.finetune] {
            t.max_steps = m;
        }
    }
    Ok(StudyPlan {
        preset: a.preset,
        config,
        datasets: &a.datasets,
        runs: &a.runs,
        device,
        seed: a.seed,
        seeds: a.seeds,
        eval_stride: a.eval_stride,
        encoder,
        progress: Some(super::progress),
        // Tiny drives its smoke-test matrices; quick and paper the full ones; each preset
        // also drives with the damage striking mid-course (docs/experiments.md).
        drives: if a.no_drive {
            vec![]
        } else {
            let (plain, onset, latent) = match a.preset {
                Preset::Tiny => ("drive-tiny", "drive-onset-tiny", "drive-latent-tiny"),
                Preset::Quick => ("drive", "drive-onset-quick", "drive-latent-quick"),
                Preset::Paper => ("drive-paper", "drive-onset", "drive-latent-paper"),
            };
            [(plain, "drive"), (onset, "drive-onset"), (latent, "drive-latent")]
                .map(|(config, folder)| (config.to_string(), folder.to_string()))
                .to_vec()
        },
    })
}

/// `--stages [--json]`: the graph, each node with the command that runs it alone.
fn list_stages(a: &ReproduceArgs, plan: &StudyPlan) -> anyhow::Result<()> {
    let graph = crate::study::graph(plan);
    if !a.json {
        println!("{:<28} {:<7} after", "stage", "needs");
        for n in &graph {
            let needs = serde_json::to_value(n.needs)?;
            println!("{:<28} {:<7} {}", n.id, needs.as_str().unwrap_or(""), n.after.join(", "));
        }
        return Ok(());
    }
    let argv = a.study_argv()?;
    let nodes: Vec<serde_json::Value> = graph
        .iter()
        .map(|n| {
            let mut cmd = argv.clone();
            cmd.extend(["--stage".into(), n.id.clone()]);
            let mut v = serde_json::to_value(n)?;
            v["argv"] = serde_json::to_value(cmd)?;
            Ok(v)
        })
        .collect::<serde_json::Result<_>>()?;
    let out = serde_json::json!({
        "study": plan.study_dir(),
        "report": plan.study_dir().join("report.md"),
        "stages": nodes,
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

/// `--stage ID`: one node, once the nodes it waits for are done.
fn run_stage(plan: &StudyPlan, id: &str) -> anyhow::Result<()> {
    let graph = crate::study::graph(plan);
    let node = crate::study::stages::find(&graph, id)?;
    for before in &node.after {
        let b = crate::study::stages::find(&graph, before)?;
        if !plan.is_done(b)? {
            anyhow::bail!("stage {id} waits for {before}, which is not done: run `zlik reproduce … --stage {before}` first");
        }
    }
    let (t, _) = plan.run_node(node)?;
    println!("{} {:.1} s {}", t.name, t.seconds, if t.skipped { "skipped" } else { "ran" });
    Ok(())
}

pub fn run(a: &ReproduceArgs) -> anyhow::Result<()> {
    let t_all = Instant::now();
    if a.seeds == 0 {
        anyhow::bail!("--seeds 0: give at least one training seed");
    }
    let encoder = || find_encoder(a.minilm.as_deref());
    if a.stages {
        // Listing opens no device.
        return list_stages(a, &plan(a, &Device::cpu(), &encoder)?);
    }
    let device = Device::open(a.device)?;
    let plan = plan(a, &device, &encoder)?;
    if let Some(id) = &a.stage {
        return run_stage(&plan, id);
    }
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
