//! Scoring a model on windows (docs/experiments.md): (a) the paper's metric, MSE of normalised deltas
//! over P steps × 6 channels, and per-channel MSE; (b) physical errors after integrating
//! the predicted deltas from the current pose s_t: position error (m) and yaw error
//! (rad), averaged over the horizon and at its end (P = 10 steps = 0.5 s).
//!
//! Every model predicts in its own normalisation; scores use one reference normaliser
//! for all models so their numbers are comparable.
use crate::autograd::{no_grad, Tensor};
use crate::data::pose::{rollout, wrap_angle};
use crate::data::schema::DamageClass;
use crate::data::window::{assemble, Batch, Normalizer, TrialSeries, WindowSpec};
use crate::device::Device;
use crate::error::Result;
use crate::models::health::{told_health, HEALTH_DIM};
use crate::models::{Conditioning, Ctx};
use crate::persist::Loaded;
use crate::text::EmbeddingTable;
use serde::Serialize;
use std::path::Path;

#[derive(Clone, Debug)]
pub struct WindowScore {
    pub class: DamageClass,
    pub trial: u32,
    pub t: u32,
    pub mse: f64,
    pub channel_mse: [f64; 6],
    pub pos_mean: f64,
    pub pos_end: f64,
    pub yaw_mean: f64,
    pub yaw_end: f64,
}

/// Mean ± std over windows of every metric.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub windows: usize,
    pub mse: f64,
    pub mse_std: f64,
    /// Per channel [dx, dy, dz, droll, dpitch, dyaw].
    pub channel_mse: [f64; 6],
    pub pos_err_m: f64,
    pub pos_err_end_m: f64,
    pub yaw_err_rad: f64,
    pub yaw_err_end_rad: f64,
}

pub fn summarize<'a>(scores: impl IntoIterator<Item = &'a WindowScore>) -> Summary {
    let v: Vec<&WindowScore> = scores.into_iter().collect();
    let n = v.len().max(1) as f64;
    let mean = |f: &dyn Fn(&WindowScore) -> f64| v.iter().map(|s| f(s)).sum::<f64>() / n;
    let mse = mean(&|s| s.mse);
    let var = v.iter().map(|s| (s.mse - mse).powi(2)).sum::<f64>() / n;
    Summary {
        windows: v.len(),
        mse,
        mse_std: var.sqrt(),
        channel_mse: std::array::from_fn(|c| mean(&|s| s.channel_mse[c])),
        pos_err_m: mean(&|s| s.pos_mean),
        pos_err_end_m: mean(&|s| s.pos_end),
        yaw_err_rad: mean(&|s| s.yaw_mean),
        yaw_err_end_rad: mean(&|s| s.yaw_end),
    }
}

/// What a model is scored on: windows of trials, and the sentence each window's model
/// is told (normally its own trial's description).
pub struct Windows<'a> {
    pub trials: &'a [TrialSeries],
    pub picks: &'a [(u32, u32)],
    pub descriptions: &'a [String],
}

/// Predicted physical deltas `[n, P, 6]` (f64) of `w` windows, and the true ones.
pub fn predict(
    m: &Loaded,
    w: &Windows,
    z: Option<(&EmbeddingTable, &Path)>,
    dev: &Device,
) -> Result<Vec<f64>> {
    let spec = WindowSpec { history: m.cfg.zlik.history, horizon: m.cfg.zlik.horizon, stride: 1 };
    let (h, p) = (spec.history, spec.horizon);
    let mut out = Vec::with_capacity(w.picks.len() * p * 6);
    let mut b = Batch::default();
    for (picks, descs) in w.picks.chunks(1024).zip(w.descriptions.chunks(1024)) {
        assemble(w.trials, picks, &spec, &m.norm, &mut b);
        let n = b.size;
        let pred = no_grad(|| -> Result<Vec<f32>> {
            let hist = Tensor::from_vec(b.history.clone(), &[n, h, 8], dev)?;
            let fut = Tensor::from_vec(b.future_cmds.clone(), &[n, p, 2], dev)?;
            let zt = match (m.kind.conditioning(), z) {
                (Conditioning::Text, Some((t, path))) => {
                    let dim = t.dim;
                    Some(Tensor::from_vec(t.lookup(descs, path)?, &[n, dim], dev)?)
                }
                (Conditioning::Text, None) => {
                    return Err(crate::Error::Invalid(format!("{}: needs the z_x table (--damage)", m.kind)))
                }
                (Conditioning::Health, _) => {
                    let rows = told_healths(w.trials, picks, descs)?;
                    Some(Tensor::from_vec(rows, &[n, HEALTH_DIM], dev)?)
                }
                (Conditioning::Healthy | Conditioning::Blind, _) => None,
            };
            m.model.forward(&hist, &fut, zt.as_ref(), &Ctx::eval())?.to_vec()
        })?;
        for (i, v) in pred.iter().enumerate() {
            let c = i % 6;
            out.push(*v as f64 * m.norm.std[c] + m.norm.mean[c]);
        }
    }
    Ok(out)
}

/// `zlik-health`'s input for each window `(trial, t)`: the health the sentence it is
/// told stands for on its trial (`models::health::told_health`), `[n, HEALTH_DIM]`.
pub fn told_healths(trials: &[TrialSeries], picks: &[(u32, u32)], told: &[String]) -> Result<Vec<f32>> {
    let mut out = Vec::with_capacity(picks.len() * HEALTH_DIM);
    for (&(ti, _), sentence) in picks.iter().zip(told) {
        out.extend(told_health(&trials[ti as usize], sentence)?);
    }
    Ok(out)
}

/// Scores of predictions `pred` (from `predict`) against the truth.
pub fn score(pred: &[f64], w: &Windows, horizon: usize, reference: &Normalizer) -> Vec<WindowScore> {
    w.picks
        .iter()
        .enumerate()
        .map(|(i, &(ti, t))| {
            let tr = &w.trials[ti as usize];
            let t0 = t as usize;
            let pd = &pred[i * horizon * 6..(i + 1) * horizon * 6];
            let mut ch = [0f64; 6];
            let mut deltas = Vec::with_capacity(horizon);
            for k in 0..horizon {
                let row = &tr.rows[t0 + k];
                let d: [f64; 6] = std::array::from_fn(|c| pd[k * 6 + c]);
                for c in 0..6 {
                    ch[c] += ((d[c] - row[c] as f64) / reference.std[c]).powi(2) / horizon as f64;
                }
                deltas.push(d);
            }
            let (mut pos, mut yaw) = (vec![], vec![]);
            if tr.poses.len() > t0 + horizon {
                let path = rollout(&tr.poses[t0], &deltas);
                for (a, b) in path[1..].iter().zip(&tr.poses[t0 + 1..=t0 + horizon]) {
                    pos.push(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt());
                    yaw.push(wrap_angle(a[5] - b[5]).abs());
                }
            }
            let avg = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
            WindowScore {
                class: tr.class,
                trial: ti,
                t,
                mse: ch.iter().sum::<f64>() / 6.0,
                channel_mse: ch,
                pos_mean: avg(&pos),
                pos_end: pos.last().copied().unwrap_or(0.0),
                yaw_mean: avg(&yaw),
                yaw_end: yaw.last().copied().unwrap_or(0.0),
            }
        })
        .collect()
}
