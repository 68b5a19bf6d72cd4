//! `zlik predict`: one prediction from a JSON file, with the checkpoint alone (the same
//! path as the Python package, so each can check the other).
use super::choice;
use crate::deploy::{rollout_batch, Predictor};
use crate::device::{Device, DeviceKind};
use anyhow::{bail, Context};
use serde::Deserialize;
use std::path::Path;

#[derive(Deserialize)]
#[serde(untagged)]
enum Texts {
    One(String),
    Many(Vec<String>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Input {
    /// `[B, H, 8]` raw pose deltas + commands.
    history: Vec<Vec<[f32; 8]>>,
    /// `[B, P, 2]` raw commands.
    future_cmds: Vec<Vec<[f32; 2]>>,
    description: Option<Texts>,
    /// `[B, 6]` current world poses: also return the rolled-out poses.
    pose: Option<Vec<[f64; 6]>>,
}

pub fn run(
    model: &Path,
    input: &Path,
    out: &Path,
    minilm: Option<&Path>,
    device: DeviceKind,
) -> anyhow::Result<()> {
    crate::util::refuse_overwriting(
        &[("--out", out)],
        &[("--input", input), ("--run", model), ("--run checkpoint", &crate::persist::model_file(model))],
    )?;
    let text = crate::util::read_text(
        input,
        "prediction input",
        "write the JSON described by `zlik predict --help`",
    )?;
    let pred = Predictor::load(model, &Device::open(device)?, minilm)?;
    let o = predict_json(&pred, &text, input)?;
    crate::util::write_atomic(out, serde_json::to_string(&o)?.as_bytes())?;
    let b = o["deltas"].as_array().map_or(0, Vec::len);
    println!("{}: {b} predictions of {} steps by {}", out.display(), pred.horizon(), pred.model.kind);
    Ok(())
}

/// The whole request → response path of `zlik predict` on text already read (`input`
/// names it in errors): every row's length is checked against the model's H and P, an
/// empty batch or a non-finite prediction is an error.
pub fn predict_json(pred: &Predictor, text: &str, input: &Path) -> anyhow::Result<serde_json::Value> {
    let inp: Input = serde_json::from_str(text).with_context(|| {
        format!(
            "{}: expected {{\"history\": [B][H][8], \"future_cmds\": [B][P][2], \"description\": ...}}",
            input.display()
        )
    })?;
    let b = inp.history.len();
    if b == 0 {
        bail!("{}: \"history\" is empty; give at least one [H][8] history", input.display());
    }
    if inp.future_cmds.len() != b {
        bail!("{}: {} histories but {} future command sequences", input.display(), b, inp.future_cmds.len());
    }
    let (h, p) = (pred.history(), pred.horizon());
    for (name, lens, want) in [
        ("history", inp.history.iter().map(Vec::len).collect::<Vec<_>>(), h),
        ("future_cmds", inp.future_cmds.iter().map(Vec::len).collect(), p),
    ] {
        if let Some((i, n)) = lens.iter().enumerate().find(|(_, &n)| n != want) {
            bail!("{}: \"{name}\" row {i} has {n} steps; this model takes {want}", input.display());
        }
    }
    let texts = match inp.description {
        Some(Texts::One(s)) => Some(vec![s; b]),
        Some(Texts::Many(v)) if v.len() == b => Some(v),
        Some(Texts::Many(v)) => bail!("{}: {} descriptions for a batch of {b}", input.display(), v.len()),
        None => None,
    };
    let z = match (&texts, pred.uses_damage()) {
        (Some(t), true) => Some(pred.embed(t)?),
        (None, true) => bail!("{}: {} needs \"description\"", input.display(), pred.model.kind),
        _ if pred.model.kind.reads_health() => bail!(
            "{}: {} is a study control told the simulator's health state, not a sentence; score it on a \
             simulated set with `zlik score --run RUN --data SET`",
            input.display(),
            pred.model.kind
        ),
        _ => None,
    };
    let hist: Vec<f32> = inp.history.iter().flatten().flatten().copied().collect();
    let fut: Vec<f32> = inp.future_cmds.iter().flatten().flatten().copied().collect();
    let y = pred.predict(b, &hist, &fut, z.as_deref()).with_context(|| input.display().to_string())?;
    let mut o = serde_json::json!({"model": pred.model.kind.name(), "deltas": nest(&y, p)});
    if let Some(pose) = inp.pose {
        if pose.len() != b {
            bail!("{}: \"pose\" has {} rows for {b} histories; give one [x, y, z, roll, pitch, yaw] per history", input.display(), pose.len());
        }
        let flat: Vec<f64> = pose.iter().flatten().copied().collect();
        if let Some(i) = flat.iter().position(|x| !x.is_finite()) {
            bail!("{}: \"pose\" row {} holds a non-finite value", input.display(), i / 6);
        }
        let poses = rollout_batch(&flat, &y, p)?;
        if let Some(i) = poses.iter().position(|x| !x.is_finite()) {
            bail!(
                "{}: the rolled-out pose of row {} is not finite (extreme inputs?)",
                input.display(),
                i / (p * 6)
            );
        }
        o["poses"] = serde_json::json!(nest(&poses, p));
    }
    Ok(o)
}

/// Flat `[B, P, 6]` values as nested JSON-ready rows.
fn nest<T: Copy>(v: &[T], p: usize) -> Vec<Vec<Vec<T>>> {
    v.chunks(p * 6).map(|s| s.chunks(6).map(<[T]>::to_vec).collect()).collect()
}

/// `zlik score`.
#[derive(clap::Args)]
pub struct ScoreArgs {
    /// The trained run (a run folder, or a checkpoint file in one). On an onset set,
    /// repeat it to compare runs: the first against each other, paired.
    #[arg(long, value_name = "DIR", required = true)]
    pub run: Vec<std::path::PathBuf>,
    /// A folder of shards: a test set, or `zlik data import-ros2 --out`. On an onset set
    /// (test_fwd_onset, train_4wd_onset) windows are scored by time since onset
    /// (docs/experiments.md, "Damage onset").
    #[arg(long, value_name = "DIR")]
    pub data: std::path::PathBuf,
    /// Onset sets: only the trials the first run held out for validation (an onset copy
    /// of its training set; docs/experiments.md, "Training for the onset").
    #[arg(long)]
    pub validation: bool,
    /// The scores to write (.json): overall, per class, per trial.
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Score every n-th window of each trial.
    #[arg(long, default_value_t = 1, value_parser = super::count())]
    pub stride: usize,
    /// Sentence-encoder folder for descriptions outside the model's table.
    #[arg(long = "encoder", env = "ZLIK_ENCODER", value_name = "DIR")]
    pub minilm: Option<std::path::PathBuf>,
    /// Backend of the model.
    #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
    pub device: DeviceKind,
}

pub fn score(a: &ScoreArgs) -> anyhow::Result<()> {
    if a.stride == 0 {
        bail!("--stride 0: give a positive window stride");
    }
    let device = Device::open(a.device)?;
    let onset = crate::data::sets::load_set(&a.data, ".")?.iter().any(|t| t.onset.is_some());
    if onset {
        return score_onset(a, &device);
    }
    if a.run.len() > 1 || a.validation {
        bail!(
            "{} holds no onset set: several --run and --validation compare runs by time since onset \
             on an onset set (a `zlik.Trial` version-2 set such as test_fwd_onset)",
            a.data.display()
        );
    }
    let pred = Predictor::load(&a.run[0], &device, a.minilm.as_deref())?;
    let s = crate::eval::set::score_set(&pred, &a.data, a.stride)?;
    crate::util::write_atomic(&a.out, serde_json::to_string_pretty(&s)?.as_bytes())?;
    let line = |name: &str, m: &crate::eval::score::Summary| {
        println!(
            "  {name:<24} {:>7} {:>9.4} {:>9.4} {:>9.4} {:>9.4}",
            m.windows, m.mse, m.pos_err_m, m.pos_err_end_m, m.yaw_err_rad
        )
    };
    println!("{} on {} (every {} window):", s.model, a.data.display(), s.stride);
    println!("  {:<24} {:>7} {:>9} {:>9} {:>9} {:>9}", "", "windows", "MSE", "pos m", "end m", "yaw rad");
    line("overall", &s.overall);
    for (c, m) in &s.by_class {
        line(c, m);
    }
    for t in s.trials.iter().take(20) {
        line(&t.trial_id, &t.summary);
    }
    if s.trials.len() > 20 {
        println!("  … {} more trials in {}", s.trials.len() - 20, a.out.display());
    }
    if !s.too_short.is_empty() {
        println!("  left out (shorter than one window): {}", s.too_short.join(", "));
    }
    let rmse: Vec<String> = s.delta_rmse.iter().map(|v| format!("{v:.3e}")).collect();
    println!("  delta RMSE per channel [dx, dy, dz, droll, dpitch, dyaw]: {}", rmse.join(", "));
    Ok(())
}

/// A run's label in the tables: its folder's name, or the path when two share a name.
fn run_labels(runs: &[std::path::PathBuf]) -> Vec<String> {
    let name = |p: &std::path::Path| {
        let dir = if p.is_dir() { p } else { p.parent().unwrap_or(p) };
        dir.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned())
    };
    let names: Vec<String> = runs.iter().map(|p| name(p)).collect();
    let unique = names.iter().collect::<std::collections::BTreeSet<_>>().len() == names.len();
    if unique {
        names
    } else {
        runs.iter().map(|p| p.display().to_string()).collect()
    }
}

/// `zlik score` on an onset set: per bucket of time since onset, paired.
fn score_onset(a: &ScoreArgs, device: &Device) -> anyhow::Result<()> {
    if a.stride != 1 {
        bail!("--stride {}: an onset set is scored at stride 1 (every window near each onset)", a.stride);
    }
    let mut runs = vec![];
    for (label, path) in run_labels(&a.run).into_iter().zip(&a.run) {
        runs.push((label, Predictor::load(path, device, a.minilm.as_deref())?));
    }
    let s = crate::eval::onset_set::score_onset_set(&runs, &a.data, a.validation)?;
    crate::util::write_atomic(&a.out, serde_json::to_string_pretty(&s)?.as_bytes())?;
    let only = if a.validation { ", validation trials only" } else { "" };
    println!("{} trials of {}{only}, by time since onset (MSE, windows):", s.trials, a.data.display());
    for b in crate::eval::onset::BUCKETS {
        for (class, models) in s.buckets.get(b).into_iter().flatten() {
            let cells: Vec<String> =
                models.iter().map(|(m, v)| format!("{m} {:.4} ({})", v.mse, v.windows)).collect();
            println!("  {b:<10} {class:<22} {}", cells.join("  "));
        }
    }
    println!("paired, per trial (a − b; Holm within each family):");
    for c in s.comparisons.iter().filter(|c| c.class == "overall" || c.significant()) {
        println!(
            "  {:<16} {:<10} {:<22} {} − {}: {:+.4} [{:+.4}, {:+.4}] p = {}",
            c.family,
            c.bucket.as_deref().unwrap_or(""),
            c.class,
            c.a,
            c.b,
            c.effect,
            c.ci_low,
            c.ci_high,
            crate::eval::stats::p_text(c.p_value)
        );
    }
    println!("all comparisons: {}", a.out.display());
    Ok(())
}
