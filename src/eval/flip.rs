//! Grounding at the moment (docs/experiments.md, "What the description buys"): on the
//! onset set's *announced* windows of one-corner damage (the sentence spoken, the history
//! still healthy), ZLIK told the true sentence against the same sentence with left and
//! right swapped. If the prediction follows the stated corner, the true side's predicted
//! yaw drift lies closer to what the car did. Reported: the fraction of windows where it
//! does (95 % CI over trials), and the paired MSE test of true vs flipped (Holm over
//! the classes).
use super::onset::{bucket, windows};
use super::score::{score, Windows};
use super::set::predict_windows;
use super::stats::{compare, holm, Comparison};
use crate::data::schema::DamageClass;
use crate::data::window::{Normalizer, TrialSeries};
use crate::deploy::Predictor;
use crate::error::Result;
use crate::rng::SplitMix64;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The classes whose damage sits on one corner.
pub const ONE_CORNER: [DamageClass; 3] =
    [DamageClass::TirePuncture, DamageClass::TireSuspension, DamageClass::BrokenAxle];

/// `s` with every "left" and "right" swapped (case kept); `None` if it names no side.
pub fn flip_sides(s: &str) -> Option<String> {
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    let mut flipped = false;
    while !rest.is_empty() {
        let swap = [("left", "right"), ("right", "left"), ("Left", "Right"), ("Right", "Left")]
            .into_iter()
            .find(|(from, _)| rest.starts_with(from));
        match swap {
            Some((from, to)) => {
                out.push_str(to);
                rest = &rest[from.len()..];
                flipped = true;
            }
            None => {
                let c = rest.chars().next().unwrap_or(' ');
                out.push(c);
                rest = &rest[c.len_utf8()..];
            }
        }
    }
    flipped.then_some(out)
}

/// The flip test on one onset set.
#[derive(Clone, Debug, Serialize, Default)]
pub struct Flip {
    pub windows: usize,
    pub trials: usize,
    /// Share of windows whose true-sentence yaw drift (sum of predicted Δyaw over the
    /// horizon) is closer to the car's than the flipped sentence's; 95 % CI over trials.
    pub closer: f64,
    pub closer_ci: (f64, f64),
    /// Per class and overall: the same share.
    pub closer_by_class: BTreeMap<String, f64>,
    /// Mean |true − flipped| yaw drift (rad over the horizon): how far the side moves it.
    pub mean_drift_change_rad: f64,
    /// True − flipped on the windows' MSE, per class and overall (family "Flip").
    pub comparisons: Vec<Comparison>,
}

/// Every *announced* window of a one-corner trial whose sentence names a side.
fn announced(trials: &[TrialSeries], h: usize, p: usize, dir: &Path) -> Result<Vec<(u32, u32)>> {
    let (picks, tau) = windows(trials, h, p, dir)?;
    Ok(picks
        .into_iter()
        .zip(tau)
        .filter(|&((i, t), tau)| {
            let tr = &trials[i as usize];
            bucket(tau, h) == "announced"
                && ONE_CORNER.contains(&tr.class)
                && flip_sides(tr.description_at(t as usize)).is_some()
        })
        .map(|(w, _)| w)
        .collect())
}

/// ZLIK (`pred`, with a sentence encoder for the flipped sentences) on `set` of `data`.
pub fn flip_test(pred: &Predictor, data: &Path, set: &str, reference: &Normalizer) -> Result<Flip> {
    let trials = crate::data::sets::load_set(data, set)?;
    let (h, p) = (pred.history(), pred.horizon());
    let picks = announced(&trials, h, p, &data.join(set))?;
    if picks.is_empty() {
        return Ok(Flip::default());
    }
    let truth: Vec<String> =
        picks.iter().map(|&(i, t)| trials[i as usize].description_at(t as usize).to_string()).collect();
    let flipped: Vec<String> = truth.iter().map(|s| flip_sides(s).unwrap_or_else(|| s.clone())).collect();
    let yt = predict_windows(pred, &trials, &picks, &truth)?;
    let yf = predict_windows(pred, &trials, &picks, &flipped)?;
    let sc = |y: &[f64], d: &[String]| {
        score(y, &Windows { trials: &trials, picks: &picks, descriptions: d }, p, reference)
    };
    let (st, sf) = (sc(&yt, &truth), sc(&yf, &flipped));
    // Yaw drift over the horizon: predicted (true, flipped) and driven.
    let drift = |y: &[f64], w: usize| (0..p).map(|k| y[(w * p + k) * 6 + 5]).sum::<f64>();
    let actual = |w: usize| {
        let (i, t) = picks[w];
        (0..p).map(|k| trials[i as usize].rows[t as usize + k][5] as f64).sum::<f64>()
    };
    let closer: Vec<bool> = (0..picks.len())
        .map(|w| (drift(&yt, w) - actual(w)).abs() < (drift(&yf, w) - actual(w)).abs())
        .collect();
    let share = |keep: &dyn Fn(usize) -> bool| {
        let v: Vec<bool> = (0..picks.len()).filter(|&w| keep(w)).map(|w| closer[w]).collect();
        v.iter().filter(|c| **c).count() as f64 / v.len().max(1) as f64
    };
    let mut by_class = BTreeMap::new();
    for c in ONE_CORNER {
        if st.iter().any(|s| s.class == c) {
            by_class.insert(c.name().to_string(), share(&|w| st[w].class == c));
        }
    }
    by_class.insert("overall".into(), share(&|_| true));
    // The share's CI: trials resampled (a trial's windows share its draw).
    let mut per_trial: BTreeMap<u32, (usize, usize)> = BTreeMap::new();
    for (w, &(i, _)) in picks.iter().enumerate() {
        let e = per_trial.entry(i).or_default();
        *e = (e.0 + usize::from(closer[w]), e.1 + 1);
    }
    let units: Vec<(usize, usize)> = per_trial.into_values().collect();
    let mut rng = SplitMix64(0xF11B);
    let mut boots: Vec<f64> = (0..super::stats::RESAMPLES)
        .map(|_| {
            let (mut a, mut n) = (0, 0);
            for _ in 0..units.len() {
                let u = units[(rng.next_u64() % units.len().max(1) as u64) as usize];
                a += u.0;
                n += u.1;
            }
            a as f64 / n.max(1) as f64
        })
        .collect();
    boots.sort_by(f64::total_cmp);
    let at = |q: f64| {
        boots.get((q * (boots.len().max(1) - 1) as f64).round() as usize).copied().unwrap_or(f64::NAN)
    };
    let mut comparisons: Vec<Comparison> = by_class
        .keys()
        .map(|class| {
            compare(
                "Flip",
                set,
                class,
                Some("announced"),
                &|_| true,
                ("true side", &st),
                ("flipped side", &sf),
            )
        })
        .collect();
    let ps = holm(&comparisons.iter().map(|c| c.p_raw).collect::<Vec<_>>());
    for (c, p) in comparisons.iter_mut().zip(ps) {
        c.p_value = p;
    }
    let n = picks.len().max(1) as f64;
    Ok(Flip {
        windows: picks.len(),
        trials: units.len(),
        closer: by_class["overall"],
        closer_ci: (at(0.025), at(0.975)),
        closer_by_class: by_class,
        mean_drift_change_rad: (0..picks.len()).map(|w| (drift(&yt, w) - drift(&yf, w)).abs()).sum::<f64>()
            / n,
        comparisons,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flipping_swaps_every_side_and_nothing_else() {
        assert_eq!(
            flip_sides("The front left tyre is flat; the right rear is fine.").as_deref(),
            Some("The front right tyre is flat; the left rear is fine.")
        );
        assert_eq!(
            flip_sides("Left-hand front wishbone bent").as_deref(),
            Some("Right-hand front wishbone bent")
        );
        assert_eq!(flip_sides("Nothing is wrong with the car."), None);
        assert_eq!(
            flip_sides("rear-left wheel").and_then(|s| flip_sides(&s)).as_deref(),
            Some("rear-left wheel")
        );
    }
}
