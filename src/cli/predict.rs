//! `zlik predict`: one prediction from a JSON file, with the checkpoint alone (the same
//! path as the Python package, so each can check the other).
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
