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
    let inp: Input = serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: expected {{\"history\": [B][H][8], \"future_cmds\": [B][P][2], \"description\": ...}}",
            input.display()
        )
    })?;
    let b = inp.history.len();
    if inp.future_cmds.len() != b {
        bail!("{}: {} histories but {} future command sequences", input.display(), b, inp.future_cmds.len());
    }
    let pred = Predictor::load(model, &Device::open(device)?, minilm)?;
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
    let y = pred.predict(b, &hist, &fut, z.as_deref())?;
    let p = pred.horizon();
    let mut o = serde_json::json!({"model": pred.model.kind.name(), "deltas": nest(&y, p)});
    if let Some(pose) = inp.pose {
        if pose.len() != b {
            bail!("{}: \"pose\" has {} rows for {b} histories; give one [x, y, z, roll, pitch, yaw] per history", input.display(), pose.len());
        }
        let flat: Vec<f64> = pose.iter().flatten().copied().collect();
        let poses = rollout_batch(&flat, &y, p)?;
        o["poses"] = serde_json::json!(nest(&poses, p));
    }
    crate::util::write_atomic(out, serde_json::to_string(&o)?.as_bytes())?;
    println!("{}: {b} predictions of {p} steps by {}", out.display(), pred.model.kind);
    Ok(())
}

/// Flat `[B, P, 6]` values as nested JSON-ready rows.
fn nest<T: Copy>(v: &[T], p: usize) -> Vec<Vec<Vec<T>>> {
    v.chunks(p * 6).map(|s| s.chunks(6).map(<[T]>::to_vec).collect()).collect()
}
