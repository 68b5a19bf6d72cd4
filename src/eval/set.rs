//! `zlik score`: one trained model on any dataset folder — a simulated set, or a real
//! robot's recording from `zlik data import-ros2` — with the checkpoint alone, like
//! `zlik predict`. Each trial's model is told its own description; sentences outside
//! the run's table are embedded with the sentence encoder (`--encoder`).
//!
//! The metrics are the study's (docs/experiments.md, `score`), with the model's own normaliser
//! standing in for the study's reference (a lone model has no study), plus the raw delta
//! RMSE per channel, which needs no normaliser at all. Trials labelled `unknown` count
//! in `overall` and in their own trial row, never in a per-class row.
use super::score::{score, summarize, Summary, WindowScore, Windows};
use crate::data::schema::DamageClass;
use crate::data::window::{TrialSeries, WindowSpec, CHANNELS};
use crate::deploy::Predictor;
use crate::error::{Error, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Serialize)]
pub struct TrialScore {
    pub trial_id: String,
    pub damage_class: &'static str,
    pub description: String,
    #[serde(flatten)]
    pub summary: Summary,
}

#[derive(Serialize)]
pub struct SetScore {
    pub model: String,
    pub data: String,
    pub stride: usize,
    /// Trials too short for one window (H + P + 1 poses), left out.
    pub too_short: Vec<String>,
    pub overall: Summary,
    /// RMSE of the raw predicted deltas per channel [dx, dy, dz, droll, dpitch, dyaw]
    /// (m, rad per step), over every window and step.
    pub delta_rmse: [f64; 6],
    /// Labelled classes only (never `unknown`).
    pub by_class: BTreeMap<String, Summary>,
    pub trials: Vec<TrialScore>,
}

/// `pred`'s raw deltas `[windows, P, 6]` for windows `(trial, t)`, each told its
/// description (each distinct sentence embedded once).
pub fn predict_windows(
    pred: &Predictor,
    trials: &[TrialSeries],
    picks: &[(u32, u32)],
    descriptions: &[String],
) -> Result<Vec<f64>> {
    let (h, p) = (pred.history(), pred.horizon());
    let mut row_of = BTreeMap::new();
    for d in descriptions {
        let n = row_of.len();
        row_of.entry(d.as_str()).or_insert(n);
    }
    let z = match pred.uses_damage() {
        true => {
            let mut sentences = vec![String::new(); row_of.len()];
            for (d, &i) in &row_of {
                sentences[i] = d.to_string();
            }
            Some(pred.embed(&sentences)?)
        }
        false => None,
    };
    // zlik-health: each window's true health, by its trial and the sentence it is told.
    let health = match pred.model.kind.reads_health() {
        true => Some(super::score::told_healths(trials, picks, descriptions)?),
        false => None,
    };
    let dim = pred.damage_dim();
    let mut deltas = Vec::with_capacity(picks.len() * p * 6);
    for (c, (chunk, told)) in picks.chunks(1024).zip(descriptions.chunks(1024)).enumerate() {
        let (mut hist, mut fut, mut zb) = (vec![], vec![], vec![]);
        if let Some(rows) = &health {
            zb.extend_from_slice(&rows[c * 1024 * dim..(c * 1024 + chunk.len()) * dim]);
        }
        for (&(ti, t), d) in chunk.iter().zip(told) {
            let rows = &trials[ti as usize].rows;
            let t = t as usize;
            hist.extend(rows[t - h..t].iter().flat_map(|r| r.iter().copied()));
            fut.extend(rows[t..t + p].iter().flat_map(|r| [r[CHANNELS - 2], r[CHANNELS - 1]]));
            if let Some(z) = &z {
                let i = row_of[d.as_str()];
                zb.extend_from_slice(&z[i * dim..(i + 1) * dim]);
            }
        }
        let told_z = z.is_some() || health.is_some();
        let y = pred.predict(chunk.len(), &hist, &fut, told_z.then_some(zb.as_slice()))?;
        deltas.extend(y.iter().map(|&v| v as f64));
    }
    Ok(deltas)
}

/// Scores `pred` on every `stride`-th window of every trial in `data` (shards, flat).
pub fn score_set(pred: &Predictor, data: &Path, stride: usize) -> Result<SetScore> {
    let all = crate::data::sets::load_set(data, ".")?;
    let (h, p) = (pred.history(), pred.horizon());
    let spec = WindowSpec { history: h, horizon: p, stride: stride.max(1) };
    let (trials, short): (Vec<TrialSeries>, Vec<TrialSeries>) =
        all.into_iter().partition(|t| spec.starts(t.rows.len()).next().is_some());
    if trials.is_empty() {
        return Err(Error::data(
            data,
            format!("no trial is long enough for one window of this model ({h} + {p} steps)"),
        ));
    }
    let picks = crate::data::batch::all_windows(&trials, &spec);
    let descriptions: Vec<String> =
        picks.iter().map(|&(t, _)| trials[t as usize].description.clone()).collect();
    let deltas = predict_windows(pred, &trials, &picks, &descriptions)?;
    let w = Windows { trials: &trials, picks: &picks, descriptions: &descriptions };
    let scores = score(&deltas, &w, p, &pred.model.norm);
    let mut sq = [0f64; 6];
    for (i, &(ti, t)) in picks.iter().enumerate() {
        for k in 0..p {
            let row = &trials[ti as usize].rows[t as usize + k];
            for c in 0..6 {
                sq[c] += (deltas[(i * p + k) * 6 + c] - row[c] as f64).powi(2);
            }
        }
    }
    let n = (picks.len() * p) as f64;
    let of = |f: &dyn Fn(&WindowScore) -> bool| summarize(scores.iter().filter(|s| f(s)));
    let by_class = DamageClass::ALL
        .iter()
        .filter(|&&c| scores.iter().any(|s| s.class == c))
        .map(|&c| (c.name().to_string(), of(&|s| s.class == c)))
        .collect();
    let trial_rows = trials
        .iter()
        .enumerate()
        .map(|(i, t)| TrialScore {
            trial_id: t.trial_id.clone(),
            damage_class: t.class.name(),
            description: t.description.clone(),
            summary: of(&|s| s.trial as usize == i),
        })
        .collect();
    Ok(SetScore {
        model: pred.model.kind.name().to_string(),
        data: data.display().to_string(),
        stride: spec.stride,
        too_short: short.into_iter().map(|t| t.trial_id).collect(),
        overall: summarize(&scores),
        delta_rmse: sq.map(|s| (s / n).sqrt()),
        by_class,
        trials: trial_rows,
    })
}
