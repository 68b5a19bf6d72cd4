//! The onset experiment (docs/experiments.md, "Damage onset"): the moment ZLIK exists for.
//! Damage strikes mid-drive at t₀ and the health monitor says so; a window's description
//! is what the monitor says at its first future step t, and τ = t − t₀ sorts windows
//! into buckets: *before* (τ < 0, the healthy sentence), *announced* (0 ≤ τ < 0.25 s:
//! the damaged sentence, at most 4 of the history's steps damaged), *straddling*
//! (0.25 s ≤ τ < the history's length) and *settled* (the history wholly after t₀).
//! Every window from 1 s before t₀ to 1 s into *settled* is scored (stride 1); ZLIK is
//! also told "no damage" (the trial's own healthy sentence) on every window.
use super::experiments::{family, Experiment};
use super::score::{summarize, WindowScore};
use super::stats::{compare, Comparison};
use super::study::Table;
use crate::data::schema::DamageClass;
use crate::data::window::{Normalizer, TrialSeries};
use crate::error::{Error, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// ZLIK told the healthy sentence on every window, as a model label of the tables.
pub const NO_DAMAGE: &str = "zlik-no-damage";
/// The buckets of time since onset, in report order.
pub const BUCKETS: [&str; 4] = ["before", "announced", "straddling", "settled"];
/// Steps of *announced*: 0.25 s at 20 Hz.
const ANNOUNCED_STEPS: i64 = 5;
/// Steps scored before t₀ and after the history has filled with damaged steps (1 s).
const MARGIN_STEPS: i64 = 20;

/// The bucket of a window whose first future step is `tau` steps after the onset, for a
/// history of `history` steps.
pub fn bucket(tau: i64, history: usize) -> &'static str {
    match tau {
        t if t < 0 => BUCKETS[0],
        t if t < ANNOUNCED_STEPS => BUCKETS[1],
        t if t < history as i64 => BUCKETS[2],
        _ => BUCKETS[3],
    }
}

/// Windows `(trial, t)` and each one's τ (steps from t₀ to its first future step).
pub type OnsetWindows = (Vec<(u32, u32)>, Vec<i64>);

/// The windows `(trial, t)` scored on an onset set and each one's τ in steps: every
/// window of a trial with an onset whose τ lies in [−1 s, history + 1 s).
pub fn windows(
    trials: &[TrialSeries],
    history: usize,
    horizon: usize,
    set_dir: &Path,
) -> Result<OnsetWindows> {
    if trials.iter().all(|t| t.onset.is_none()) {
        return Err(Error::data(
            set_dir,
            "no trial carries an onset record (a `zlik.Trial` version-2 `onset`): this is not an \
             onset set; regenerate it with `zlik generate` (or `zlik reproduce`, which adds it to an \
             older dataset)",
        ));
    }
    let (mut picks, mut taus) = (vec![], vec![]);
    for (i, tr) in trials.iter().enumerate() {
        let Some(o) = &tr.onset else { continue };
        let k0 = o.row as i64;
        let (lo, hi) = (k0 - MARGIN_STEPS, k0 + history as i64 + MARGIN_STEPS);
        for t in lo.max(history as i64)..hi {
            if t as usize + horizon > tr.rows.len() {
                break;
            }
            picks.push((i as u32, t as u32));
            taus.push(t - k0);
        }
    }
    Ok((picks, taus))
}

/// The monitor's sentence at each window's first future step, and "no damage" throughout.
pub fn descriptions(trials: &[TrialSeries], picks: &[(u32, u32)]) -> (Vec<String>, Vec<String>) {
    let at = |&(i, t): &(u32, u32)| trials[i as usize].description_at(t as usize).to_string();
    let healthy = |&(i, _): &(u32, u32)| {
        let tr = &trials[i as usize];
        tr.onset.as_ref().map_or(tr.description.clone(), |o| o.description_before.clone())
    };
    (picks.iter().map(at).collect(), picks.iter().map(healthy).collect())
}

/// One onset set's scores: model → window scores (`NO_DAMAGE` among them) and each
/// window's τ in steps.
#[derive(Clone, Debug, Default)]
pub struct OnsetScores {
    pub models: BTreeMap<String, Vec<WindowScore>>,
    pub tau: Vec<i64>,
    pub history: usize,
    /// Per window: how far the sentence moves the reference model's prediction (`shift`).
    pub shift: Vec<f64>,
}

/// Per window, the mean over the horizon's steps and channels of the squared difference
/// between two predictions, in the MSE's normalised units: how far telling the truth
/// instead of "no damage" moves ZLIK's prediction (docs/experiments.md, "Damage onset").
pub fn shift(a: &[f64], b: &[f64], horizon: usize, reference: &Normalizer) -> Vec<f64> {
    a.chunks(horizon * 6)
        .zip(b.chunks(horizon * 6))
        .map(|(x, y)| {
            let sq = x.iter().zip(y).enumerate().map(|(i, (p, q))| ((p - q) / reference.std[i % 6]).powi(2));
            sq.sum::<f64>() / (horizon * 6) as f64
        })
        .collect()
}

/// The sentence's effect on the reference model's prediction over one group of windows.
#[derive(Clone, Debug, Serialize)]
pub struct Shift {
    pub windows: usize,
    /// Mean `shift` (normalised squared units, like the MSE).
    pub shift: f64,
    /// MSE told the truth and told "no damage".
    pub truth_mse: f64,
    pub no_damage_mse: f64,
}

/// bucket → class|overall → the sentence's effect.
pub type ShiftTables = BTreeMap<String, BTreeMap<String, Shift>>;

pub fn shift_tables(sc: &OnsetScores, reference: &str) -> ShiftTables {
    let mut out = ShiftTables::new();
    let (Some(truth), Some(none)) = (sc.models.get(reference), sc.models.get(NO_DAMAGE)) else { return out };
    if sc.shift.len() != truth.len() {
        return out;
    }
    for b in BUCKETS {
        let idx: Vec<usize> = (0..truth.len()).filter(|&i| bucket(sc.tau[i], sc.history) == b).collect();
        let row = |of: &[usize]| {
            let n = of.len().max(1) as f64;
            let mean = |f: &dyn Fn(usize) -> f64| of.iter().map(|&i| f(i)).sum::<f64>() / n;
            Shift {
                windows: of.len(),
                shift: mean(&|i| sc.shift[i]),
                truth_mse: mean(&|i| truth[i].mse),
                no_damage_mse: mean(&|i| none[i].mse),
            }
        };
        if idx.is_empty() {
            continue;
        }
        let t = out.entry(b.to_string()).or_default();
        for c in DamageClass::ALL {
            let of: Vec<usize> = idx.iter().copied().filter(|&i| truth[i].class == c).collect();
            if !of.is_empty() {
                t.insert(c.name().to_string(), row(&of));
            }
        }
        t.insert("overall".into(), row(&idx));
    }
    out
}

/// bucket → class|overall → model → metrics.
pub type BucketTables = BTreeMap<String, Table>;

/// The tables of one onset set, per bucket (damaged classes only: a healthy trial has
/// no onset).
pub fn tabulate(sc: &OnsetScores) -> BucketTables {
    let mut out = BucketTables::new();
    for b in BUCKETS {
        let t = out.entry(b.to_string()).or_default();
        for (label, v) in &sc.models {
            let in_bucket: Vec<&WindowScore> = v
                .iter()
                .zip(&sc.tau)
                .filter(|(_, &tau)| bucket(tau, sc.history) == b)
                .map(|(w, _)| w)
                .collect();
            if in_bucket.is_empty() {
                continue;
            }
            for c in DamageClass::ALL {
                let of: Vec<&WindowScore> = in_bucket.iter().copied().filter(|w| w.class == c).collect();
                if !of.is_empty() {
                    t.entry(c.name().to_string()).or_default().insert(label.clone(), summarize(of));
                }
            }
            t.entry("overall".into()).or_default().insert(label.clone(), summarize(in_bucket));
        }
    }
    out
}

/// The damage classes that `scores` hold, in report order, then `overall`.
pub fn classes_and_overall(scores: &[WindowScore]) -> Vec<&'static str> {
    DamageClass::ALL
        .iter()
        .filter(|c| scores.iter().any(|w| w.class == **c))
        .map(|c| c.name())
        .chain(["overall"])
        .collect()
}

/// The models of the k-curve, in plot order: ZLIK told the truth and "no damage", and
/// the two controls (`zlik-blind` reads no text; `zlik-health` the true health).
pub const K_CURVE_MODELS: [&str; 4] = ["zlik", NO_DAMAGE, "zlik-blind", "zlik-health"];

/// One point of the k-curve: the damaged windows with `k` damaged history rows.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct KPoint {
    pub k: usize,
    pub windows: usize,
    pub mse: f64,
}

/// model → MSE against k, the number of damaged rows in the history (k = τ for
/// 0 ≤ τ ≤ H): where the history catches up with the sentence
/// (docs/experiments.md, "What the description buys").
pub type KCurve = BTreeMap<String, Vec<KPoint>>;

pub fn k_curve(sc: &OnsetScores) -> KCurve {
    let mut out = KCurve::new();
    for m in K_CURVE_MODELS {
        let Some(v) = sc.models.get(m) else { continue };
        let mut sum = vec![(0.0f64, 0usize); sc.history + 1];
        for (w, &tau) in v.iter().zip(&sc.tau) {
            if (0..=sc.history as i64).contains(&tau) && w.class != DamageClass::None {
                let s = &mut sum[tau as usize];
                *s = (s.0 + w.mse, s.1 + 1);
            }
        }
        let points = sum
            .into_iter()
            .enumerate()
            .filter(|(_, (_, n))| *n > 0)
            .map(|(k, (s, n))| KPoint { k, windows: n, mse: s / n as f64 })
            .collect();
        out.insert(m.to_string(), points);
    }
    out
}

/// Two families: *Onset* — ZLIK told the truth against ZLIK told "no damage", per class
/// and bucket (the paper's promise); *Onset models* — ZLIK told the truth against each
/// other model, per bucket over every class.
pub fn comparisons(e: &Experiment, set: &str, sc: &OnsetScores) -> Vec<Comparison> {
    let mut out = vec![];
    let Some(truth) = sc.models.get(e.reference()) else { return out };
    let classes = classes_and_overall(truth);
    let fam = family(e, set);
    let in_bucket = |b: &'static str| {
        let tau = &sc.tau;
        let history = sc.history;
        move |i: usize| bucket(tau[i], history) == b
    };
    if let Some(none) = sc.models.get(NO_DAMAGE) {
        for b in BUCKETS {
            for class in &classes {
                let keep = in_bucket(b);
                out.push(compare(
                    &fam,
                    set,
                    class,
                    Some(b),
                    &keep,
                    (e.reference(), truth),
                    (NO_DAMAGE, none.as_slice()),
                ));
            }
        }
    }
    // At k = 0 (τ = 0: the sentence spoken, no damaged row in the history yet), set
    // before the run (docs/experiments.md, "What the description buys"): the primary
    // test is ZLIK against zlik-blind over every class, alone in its family; its class
    // rows are a Holm family of their own, and so are the health control's.
    let at_k0 = |i: usize| sc.tau[i] == 0;
    for (a, b, name) in [
        ("zlik", "zlik-blind", "primary"),
        ("zlik-health", "zlik-blind", "health"),
        ("zlik", "zlik-health", "health"),
    ] {
        let (Some(x), Some(y)) = (sc.models.get(a), sc.models.get(b)) else { continue };
        for class in &classes {
            let part = match (name, *class) {
                ("primary", "overall") => "primary",
                ("primary", _) => "by class",
                _ => "health",
            };
            let family = format!("{fam} at k = 0, {part}");
            out.push(compare(&family, set, class, Some("k = 0"), &at_k0, (a, x), (b, y)));
        }
    }
    let fam_models = format!("{fam} models");
    for b in BUCKETS {
        for rival in e.models[1..].iter().filter_map(|m| sc.models.get_key_value(*m)) {
            let keep = in_bucket(b);
            let (a, r) = ((e.reference(), truth.as_slice()), (rival.0.as_str(), rival.1.as_slice()));
            out.push(compare(&fam_models, set, "overall", Some(b), &keep, a, r));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::window::TrialOnset;

    fn trial(rows: usize, onset_row: Option<usize>) -> TrialSeries {
        TrialSeries {
            trial_id: "t".into(),
            class: DamageClass::TirePuncture,
            description: "The front left tyre is flat.".into(),
            health: serde_json::Value::Null,
            rows: vec![[0.0; 8]; rows],
            poses: vec![],
            onset: onset_row.map(|row| TrialOnset {
                row,
                description_before: "All fine.".into(),
                health_before: serde_json::json!({}),
            }),
        }
    }

    /// A window of `class` whose every error is `mse`.
    fn window(class: DamageClass, mse: f64) -> WindowScore {
        WindowScore {
            class,
            trial: 0,
            t: 0,
            mse,
            channel_mse: [mse; 6],
            pos_mean: 0.0,
            pos_end: 0.0,
            yaw_mean: 0.0,
            yaw_end: 0.0,
        }
    }

    /// The shift is in the MSE's units: one reference std on every value is 1; the
    /// tables split it by bucket and class beside both sides' MSE.
    #[test]
    fn the_shift_is_normalised_like_the_mse_and_tabulated_per_bucket() {
        let norm = Normalizer { mean: [0.0; 8], std: [2.0, 1.0, 1.0, 1.0, 1.0, 0.5, 1.0, 1.0] };
        let a = vec![0.0; 2 * 3 * 6];
        let b: Vec<f64> = (0..2 * 3 * 6).map(|i| if i < 18 { norm.std[i % 6] } else { 0.0 }).collect();
        assert_eq!(shift(&a, &b, 3, &norm), vec![1.0, 0.0]);
        let w = |mse: f64| window(DamageClass::TirePuncture, mse);
        let sc = OnsetScores {
            models: BTreeMap::from([
                ("zlik".into(), vec![w(1.0), w(0.5)]),
                (NO_DAMAGE.into(), vec![w(1.0), w(1.0)]),
            ]),
            tau: vec![-3, 2],
            history: 40,
            shift: vec![0.0, 0.25],
        };
        let t = shift_tables(&sc, "zlik");
        let announced = &t["announced"]["tire_puncture"];
        assert_eq!(
            (announced.windows, announced.shift, announced.truth_mse, announced.no_damage_mse),
            (1, 0.25, 0.5, 1.0)
        );
        assert_eq!(t["before"]["overall"].shift, 0.0);
        assert!(!t.contains_key("settled"));
    }

    /// k counts damaged history rows (k = τ for 0 ≤ τ ≤ H); windows before the onset,
    /// past the history and of healthy trials stay out.
    #[test]
    fn the_k_curve_averages_damaged_windows_by_damaged_history_rows() {
        let w = window;
        let p = DamageClass::TirePuncture;
        let sc = OnsetScores {
            models: BTreeMap::from([(
                "zlik-blind".into(),
                vec![w(p, 9.0), w(p, 2.0), w(p, 4.0), w(DamageClass::None, 100.0), w(p, 1.0), w(p, 7.0)],
            )]),
            tau: vec![-1, 0, 0, 0, 3, 4],
            history: 3,
            shift: vec![],
        };
        let c = k_curve(&sc);
        assert_eq!(c.len(), 1, "only the models the scores hold");
        let got: Vec<(usize, usize, f64)> = c["zlik-blind"].iter().map(|p| (p.k, p.windows, p.mse)).collect();
        assert_eq!(got, [(0, 2, 3.0), (3, 1, 1.0)]);
    }

    #[test]
    fn buckets_follow_time_since_onset() {
        let h = 40;
        let got: Vec<&str> = [-1, 0, 4, 5, 39, 40, 100].iter().map(|&t| bucket(t, h)).collect();
        assert_eq!(
            got,
            ["before", "announced", "announced", "straddling", "straddling", "settled", "settled"]
        );
    }

    #[test]
    fn windows_surround_each_onset_and_are_told_what_the_monitor_says() {
        let trials = [trial(400, Some(100)), trial(400, None), trial(130, Some(90))];
        let (picks, tau) = windows(&trials, 40, 10, Path::new("set")).unwrap();
        // Trial 0: t from 80 to 159 (1 s before, 1 s into settled); trial 2 ends at row 120.
        let of = |i: u32| picks.iter().filter(|p| p.0 == i).count();
        assert_eq!((of(0), of(1), of(2)), (80, 0, 120 - 70 + 1));
        assert_eq!((tau[0], tau[79]), (-20, 59));
        let (told, healthy) = descriptions(&trials, &picks);
        assert_eq!((told[19].as_str(), told[20].as_str()), ("All fine.", "The front left tyre is flat."));
        assert!(healthy.iter().all(|d| d == "All fine."));
        let e = windows(&[trial(400, None)], 40, 10, Path::new("test_fwd_onset")).unwrap_err().to_string();
        assert!(
            e.contains("test_fwd_onset") && e.contains("not an onset set") && e.contains("zlik generate"),
            "{e}"
        );
    }
}
