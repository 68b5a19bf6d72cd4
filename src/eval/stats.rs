//! Claims with confidence (docs/experiments.md): the paired comparisons the report states in words,
//! each as an effect with a 95 % CI and a Holm-corrected p-value, and every headline
//! number's spread over training seeds.
//!
//! Paired bootstrap over test trials: the windows of one trial are not independent (they
//! overlap and share the trial's damage draw), so the unit is the trial. Per trial, the
//! difference of the two sides' mean window MSE, averaged over seeds (the seeds score the
//! same trials); the effect is the mean over trials. Resampling trials with replacement
//! gives the percentile CI; the p-value is the share of resampled means at least as far
//! from the effect as the effect is from 0 (the bootstrap distribution shifted to the null).
use super::experiments::{experiment, family, Scoring, EXPERIMENTS, FWD_SET, HELDOUT_SET};
use super::score::{summarize, WindowScore};
use super::study::{Scores, RQ3_CLASSES};
use crate::data::schema::DamageClass;
use crate::rng::SplitMix64;
use serde::Serialize;
use std::collections::BTreeMap;

/// Resamples per comparison: the smallest p-value it can give is 1 / (B + 1) ≈ 1e-4.
pub const RESAMPLES: usize = 9999;

/// Fewer trials than this and the bootstrap cannot test (one trial resamples to itself
/// every time): the comparison gets p = 1 and says so.
pub const MIN_TRIALS: usize = 5;

/// One paired comparison: side `a` against side `b` on the windows of `class`.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Comparison {
    /// RQ1 … RQ4 (`… held-out wording` on that set) or Wording: the family the Holm
    /// correction runs over.
    pub family: String,
    pub set: String,
    /// A damage class, or `overall`.
    pub class: String,
    /// The onset experiment's time-since-onset bucket of the windows compared.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bucket: Option<String>,
    pub a: String,
    pub b: String,
    pub a_mse: f64,
    pub b_mse: f64,
    /// Mean over trials of (a − b) MSE: negative = `a` predicts better.
    pub effect: f64,
    pub ci_low: f64,
    pub ci_high: f64,
    /// Holm-corrected over the family.
    pub p_value: f64,
    pub p_raw: f64,
    pub trials: usize,
}

impl Comparison {
    pub fn significant(&self) -> bool {
        self.p_value < 0.05
    }

    /// "zlik < clean: significant, p ≤ 0.004", the words the report uses.
    pub fn verdict(&self) -> String {
        if self.trials < MIN_TRIALS {
            return format!("{} vs {}: not testable on {} trials", self.a, self.b, self.trials);
        }
        let rel = match self.effect {
            e if e < 0.0 => "<",
            e if e > 0.0 => ">",
            _ => "=",
        };
        let word = if self.significant() { "significant" } else { "not significant" };
        format!("{} {rel} {}: {word}, p {}", self.a, self.b, self.p())
    }

    /// "= 0.120", or "≤ 0.004" where no resample was as extreme (the bootstrap's floor).
    pub fn p(&self) -> String {
        let floor = self.p_raw <= 1.0 / (RESAMPLES + 1) as f64 + 1e-15;
        format!("{} {}", if floor { "≤" } else { "=" }, p_text(self.p_value))
    }
}

pub fn p_text(p: f64) -> String {
    if p < 1e-3 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

/// Per trial, mean window MSE of `a` minus that of `b`, over the windows `keep` picks.
/// `a` and `b` score the same windows in the same order.
pub fn trial_differences(
    a: &[WindowScore],
    b: &[WindowScore],
    keep: &dyn Fn(&WindowScore) -> bool,
) -> Vec<f64> {
    let mut per: BTreeMap<u32, (f64, usize)> = BTreeMap::new();
    for (x, y) in a.iter().zip(b) {
        if keep(x) {
            let e = per.entry(x.trial).or_default();
            e.0 += x.mse - y.mse;
            e.1 += 1;
        }
    }
    per.values().map(|(s, n)| s / *n as f64).collect()
}

/// (effect, ci_low, ci_high, p) of per-trial differences `d`, from a seeded bootstrap;
/// p = 1 under `MIN_TRIALS` trials.
pub fn bootstrap(d: &[f64], resamples: usize, seed: u64) -> (f64, f64, f64, f64) {
    let n = d.len();
    if n == 0 {
        return (f64::NAN, f64::NAN, f64::NAN, 1.0);
    }
    let effect = d.iter().sum::<f64>() / n as f64;
    let mut rng = SplitMix64(seed);
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| (0..n).map(|_| d[(rng.next_u64() % n as u64) as usize]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (resamples - 1) as f64).round() as usize).min(resamples - 1)];
    let extreme = means.iter().filter(|m| (*m - effect).abs() >= effect.abs()).count();
    let p = if n < MIN_TRIALS { 1.0 } else { (1 + extreme) as f64 / (resamples + 1) as f64 };
    (effect, at(0.025), at(0.975), p.min(1.0))
}

/// Holm's step-down adjustment: the k-th smallest of m p-values times (m − k + 1), kept
/// monotone, capped at 1. Returned in the input's order.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&i, &j| p[i].total_cmp(&p[j]));
    let mut out = vec![0.0; m];
    let mut running: f64 = 0.0;
    for (k, &i) in order.iter().enumerate() {
        running = running.max(((m - k) as f64 * p[i]).min(1.0));
        out[i] = running;
    }
    out
}

/// A headline number over seeds: mean and a 95 % t-interval (none for one seed).
#[derive(Clone, Debug, Serialize)]
pub struct SeedCi {
    pub mean: f64,
    pub ci_low: Option<f64>,
    pub ci_high: Option<f64>,
    pub seeds: Vec<f64>,
}

/// The 0.975 quantile of Student's t with `df` degrees of freedom (exact to 3 decimals
/// for df ≤ 5; a three-term Cornish–Fisher expansion beyond, within 0.002 at df 6).
fn t975(df: usize) -> f64 {
    const T: [f64; 5] = [12.706, 4.303, 3.182, 2.776, 2.571];
    if (1..=5).contains(&df) {
        return T[df - 1];
    }
    let (z, n) = (1.959964f64, df as f64);
    z + (z.powi(3) + z) / (4.0 * n)
        + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * n * n)
        + (3.0 * z.powi(7) + 19.0 * z.powi(5) + 17.0 * z.powi(3) - 15.0 * z) / (384.0 * n.powi(3))
}

pub fn seed_ci(v: &[f64]) -> SeedCi {
    let n = v.len();
    let mean = v.iter().sum::<f64>() / n.max(1) as f64;
    if n < 2 {
        return SeedCi { mean, ci_low: None, ci_high: None, seeds: v.to_vec() };
    }
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    let half = t975(n - 1) * sd / (n as f64).sqrt();
    SeedCi { mean, ci_low: Some(mean - half), ci_high: Some(mean + half), seeds: v.to_vec() }
}

/// A fixed bootstrap seed per comparison (FNV-1a of its name): reruns give the same CI.
fn seed_of(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

/// `a` against `b` on the windows of `class` (or every window for `overall`).
fn compare_class(
    family: &str,
    set: &str,
    class: &str,
    a: (&str, &[WindowScore]),
    b: (&str, &[WindowScore]),
) -> Comparison {
    compare(family, set, class, None, &|_| true, a, b)
}

/// `a` against `b` on the windows of `class` (every class for `overall`) whose index
/// `keep_at` accepts, labelled with the onset `bucket` they were picked by.
pub fn compare(
    family: &str,
    set: &str,
    class: &str,
    bucket: Option<&str>,
    keep_at: &dyn Fn(usize) -> bool,
    (a, x): (&str, &[WindowScore]),
    (b, y): (&str, &[WindowScore]),
) -> Comparison {
    let of_class = |s: &WindowScore| class == "overall" || s.class.name() == class;
    let kept: Vec<usize> = (0..x.len().min(y.len())).filter(|&i| keep_at(i) && of_class(&x[i])).collect();
    let pick = |v: &[WindowScore]| kept.iter().map(|&i| v[i].clone()).collect::<Vec<_>>();
    let (x, y) = (pick(x), pick(y));
    let d = trial_differences(&x, &y, &|_| true);
    let name = match bucket {
        None => format!("{family}/{set}/{class}/{a}/{b}"),
        Some(k) => format!("{family}/{set}/{class}/{k}/{a}/{b}"),
    };
    let (effect, ci_low, ci_high, p) = bootstrap(&d, RESAMPLES, seed_of(&name));
    Comparison {
        family: family.into(),
        set: set.into(),
        class: class.into(),
        bucket: bucket.map(str::to_string),
        a: a.into(),
        b: b.into(),
        a_mse: summarize(&x).mse,
        b_mse: summarize(&y).mse,
        effect,
        ci_low,
        ci_high,
        p_value: p,
        p_raw: p,
        trials: d.len(),
    }
}

/// Every comparison the report states in words: ZLIK against each baseline (RQ1, also on
/// the held-out wording), both Monolithics (RQ2) and the other models on the new
/// embodiment (RQ4), overall and per class; RQ3's true description against each rival
/// description, per column; ZLIK on the held-out wording against the standard wording
/// (the same trials). Holm runs within each family.
pub fn comparisons(sc: &Scores) -> Vec<Comparison> {
    let mut out = vec![];
    let classes = |v: &[WindowScore]| -> Vec<String> {
        let mut c = vec!["overall".to_string()];
        c.extend(
            DamageClass::ALL
                .iter()
                .filter(|k| v.iter().any(|s| s.class == **k))
                .map(|k| k.name().to_string()),
        );
        c
    };
    // Each per-class experiment: its reference model against each other model it names.
    for e in EXPERIMENTS.iter().filter(|e| e.scoring == Scoring::Own) {
        for set in e.sets {
            let Some(models) = sc.sets.get(*set) else { continue };
            let Some(reference) = models.get(e.reference()) else { continue };
            let family = family(e, set);
            for rival in e.models[1..].iter().filter_map(|r| models.get_key_value(*r)) {
                for class in classes(reference) {
                    out.push(compare_class(
                        &family,
                        set,
                        &class,
                        (e.reference(), reference),
                        (rival.0, rival.1),
                    ));
                }
            }
        }
    }
    let rq3 = experiment("rq3").expect("RQ3 is in the experiment table");
    for (set, by_desc) in &sc.rq3 {
        let family = family(rq3, set);
        for c in RQ3_CLASSES {
            let Some(own) = by_desc.get(c.name()) else { continue };
            for d in RQ3_CLASSES.iter().filter(|d| **d != c) {
                if let Some(rival) = by_desc.get(d.name()) {
                    let b = format!("{} description", d.name());
                    out.push(compare_class(&family, set, c.name(), ("true description", own), (&b, rival)));
                }
            }
        }
    }
    for e in EXPERIMENTS.iter().filter(|e| e.scoring == Scoring::Onset) {
        for (set, o) in sc.onset.iter().filter(|(set, _)| e.sets.contains(&set.as_str())) {
            out.extend(super::onset::comparisons(e, set, o));
        }
    }
    let zlik_on = |set: &str| sc.sets.get(set).and_then(|m| m.get("zlik"));
    if let (Some(held), Some(std)) = (zlik_on(HELDOUT_SET), zlik_on(FWD_SET)) {
        for class in classes(std) {
            let a = ("zlik, held-out wording", held.as_slice());
            out.push(compare_class("Wording", HELDOUT_SET, &class, a, ("zlik, standard wording", std)));
        }
    }
    let names: std::collections::BTreeSet<String> = out.iter().map(|c| c.family.clone()).collect();
    for family in names {
        let idx: Vec<usize> = (0..out.len()).filter(|&i| out[i].family == family).collect();
        let adjusted = holm(&idx.iter().map(|&i| out[i].p_raw).collect::<Vec<_>>());
        for (&i, p) in idx.iter().zip(adjusted) {
            out[i].p_value = p;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::schema::DamageClass;

    fn w(trial: u32, mse: f64) -> WindowScore {
        WindowScore {
            class: DamageClass::None,
            trial,
            t: 0,
            mse,
            channel_mse: [0.0; 6],
            pos_mean: 0.0,
            pos_end: 0.0,
            yaw_mean: 0.0,
            yaw_end: 0.0,
        }
    }

    #[test]
    fn differences_are_per_trial_means() {
        // Trial 0 has three windows, trial 1 one: the trial, not the window, is the unit.
        let a = [w(0, 1.0), w(0, 2.0), w(0, 3.0), w(1, 10.0)];
        let b = [w(0, 0.0), w(0, 0.0), w(0, 0.0), w(1, 4.0)];
        assert_eq!(trial_differences(&a, &b, &|_| true), [2.0, 6.0]);
        assert_eq!(trial_differences(&a, &b, &|s| s.trial == 1), [6.0]);
    }

    #[test]
    fn bootstrap_finds_a_clear_effect_and_none_where_there_is_none() {
        let mut rng = SplitMix64(3);
        let noise: Vec<f64> = (0..60).map(|_| (rng.next_u64() % 1000) as f64 / 1000.0 - 0.5).collect();
        let mean = noise.iter().sum::<f64>() / 60.0;
        let centred: Vec<f64> = noise.iter().map(|x| x - mean).collect();
        let (e, lo, hi, p) = bootstrap(&centred, RESAMPLES, 1);
        assert!(e.abs() < 1e-12 && lo < 0.0 && hi > 0.0 && p > 0.9, "{e} [{lo}, {hi}] p {p}");
        let shifted: Vec<f64> = centred.iter().map(|x| x - 0.3).collect();
        let (e, lo, hi, p) = bootstrap(&shifted, RESAMPLES, 1);
        assert!((e + 0.3).abs() < 1e-12 && hi < 0.0 && lo < e && p < 1e-3, "{e} [{lo}, {hi}] p {p}");
        // The CI's half-width is about 1.96 standard errors (uniform noise: sd = 0.289).
        let se = 0.289 / 60f64.sqrt();
        assert!(((hi - lo) / 2.0 / se - 1.96).abs() < 0.25, "half-width {}", (hi - lo) / 2.0);
        assert_eq!(bootstrap(&shifted, RESAMPLES, 1), bootstrap(&shifted, RESAMPLES, 1), "seeded");
        // One trial resamples to itself: no test, however large the difference.
        assert_eq!(bootstrap(&[0.3], RESAMPLES, 1).3, 1.0);
        assert_eq!(bootstrap(&shifted[..4], RESAMPLES, 1).3, 1.0);
    }

    #[test]
    fn holm_by_hand() {
        // Sorted 0.01, 0.02, 0.03, 0.5 × 4, 3, 2, 1 = 0.04, 0.06, 0.06 (monotone), 0.5.
        let got = holm(&[0.03, 0.5, 0.01, 0.02]);
        let want = [0.06, 0.5, 0.04, 0.06];
        assert!(got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-12), "{got:?}");
        assert_eq!(holm(&[0.9, 0.8]), [1.0, 1.0]);
    }

    #[test]
    fn seed_interval() {
        let c = seed_ci(&[1.0, 2.0, 3.0]);
        // sd 1, t(2) = 4.303: mean ± 4.303 / √3.
        assert!((c.ci_high.unwrap() - 2.0 - 4.303 / 3f64.sqrt()).abs() < 1e-9);
        assert!(seed_ci(&[1.0]).ci_low.is_none());
        for (df, t) in [(6, 2.447), (10, 2.228), (30, 2.042)] {
            assert!((t975(df) - t).abs() < 0.002, "t975({df}) = {}", t975(df));
        }
    }
}
