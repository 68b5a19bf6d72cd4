//! The four experiments of docs/experiments.md over a folder of trained runs, into one results tree:
//! experiment → test set → class (or `overall`) → model → metrics.
use super::experiments::{
    model_order, models_on, Experiment, Scoring, EXPERIMENTS, FWD_SET, HELDOUT_SET, RQ3_SET,
};
use super::score::{predict, score, summarize, Summary, WindowScore, Windows};
use crate::data::batch::all_windows;
use crate::data::schema::DamageClass;
use crate::data::sets::load_set;
use crate::data::window::{Normalizer, TrialSeries, WindowSpec};
use crate::device::Device;
use crate::error::{Error, Result};
use crate::persist::{load_model, Loaded};
use crate::rng::SplitMix64;
use crate::text::EmbeddingTable;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Model label → run folder, in report order; runs not trained are left out.
pub fn model_runs(runs: &Path, prefix: &str) -> Vec<(String, PathBuf)> {
    model_order()
        .map(|m| (m.to_string(), runs.join(format!("{prefix}{m}"))))
        .filter(|(_, p)| p.join(crate::persist::BEST).exists())
        .collect()
}

pub type Table = BTreeMap<String, BTreeMap<String, Summary>>;
/// (model, true xy, predicted xy) of one example window.
pub type Example = (String, Vec<(f64, f64)>, Vec<(f64, f64)>);

#[derive(Serialize, Default)]
pub struct Results {
    pub meta: BTreeMap<String, String>,
    /// Each per-class experiment (`experiments::Scoring::Own`: rq1, rq2, rq4), under its
    /// key: set → class|overall → model → metrics.
    #[serde(flatten)]
    pub tables: BTreeMap<String, BTreeMap<String, Table>>,
    /// rq3: set → true class → description class → MSE (ZLIK).
    pub rq3: BTreeMap<String, Confusion>,
    /// Per true class of RQ3: the true description's margin over its closest rival.
    pub rq3_margin: BTreeMap<String, Margin>,
    /// Per true class of RQ3: is the true description's MSE the lowest of its column?
    pub rq3_diagonal_dominant: BTreeMap<String, bool>,
    /// RQ3's diagnosis: set → class → class → z_x centroid separation (diagonal: spread).
    pub rq3_separation: BTreeMap<String, super::separation::Separation>,
    /// Example trajectories: class → model → (true xy, predicted xy) over the horizon.
    #[serde(skip)]
    pub examples: BTreeMap<String, Vec<Example>>,
    /// Every comparison the report states in words, Holm-corrected per family.
    pub comparisons: Vec<super::stats::Comparison>,
    /// The onset experiment: set → time-since-onset bucket → class|overall → model →
    /// metrics (`onset::NO_DAMAGE` is ZLIK told "no damage").
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub onset: BTreeMap<String, super::onset::BucketTables>,
    /// How far the sentence moves ZLIK's prediction on each onset set: bucket →
    /// class|overall → mean shift and both MSEs.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub onset_shift: BTreeMap<String, super::onset::ShiftTables>,
    /// On each onset set: the flip test (the stated side swapped, `eval::flip`).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub flip: BTreeMap<String, super::flip::Flip>,
    /// On each onset set: model → MSE against the number of damaged history rows.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub onset_k_curve: BTreeMap<String, super::onset::KCurve>,
    /// With several training seeds: experiment → set → class → model → MSE over seeds.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub seed_ci: BTreeMap<String, BTreeMap<String, SeedTable>>,
}

/// class|overall → model → MSE over seeds.
pub type SeedTable = BTreeMap<String, BTreeMap<String, super::stats::SeedCi>>;

/// Every window score behind one seed's tables: what pooling seeds and the paired
/// statistics work from. Every model of a set scores the same windows, in one order.
#[derive(Clone, Default)]
pub struct Scores {
    /// set → model → window scores (RQ1/RQ2 on test_fwd_test, RQ4 on scale_10th_rq4).
    pub sets: BTreeMap<String, BTreeMap<String, Vec<WindowScore>>>,
    /// RQ3: set (train_4wd_test, and the held-out wording set) → description class →
    /// ZLIK's window scores when every window outside that class is told a sentence of it.
    pub rq3: BTreeMap<String, BTreeMap<String, Vec<WindowScore>>>,
    pub rq3_separation: BTreeMap<String, super::separation::Separation>,
    /// The onset experiment's window scores per onset set.
    pub onset: BTreeMap<String, super::onset::OnsetScores>,
    pub examples: BTreeMap<String, Vec<Example>>,
    pub meta: BTreeMap<String, String>,
}

pub const RQ3_CLASSES: [DamageClass; 4] =
    [DamageClass::BrokenAxle, DamageClass::Fall, DamageClass::None, DamageClass::MultiTireSuspension];

pub struct Study<'a> {
    pub data: &'a Path,
    pub z: &'a EmbeddingTable,
    pub z_path: &'a Path,
    pub device: &'a Device,
    pub stride: usize,
    /// The metric's normaliser (the damaged training set's statistics) for every model.
    pub reference: Normalizer,
    /// Advanced once per scoring pass (a model over a test set); hidden by default.
    pub bar: indicatif::ProgressBar,
}

struct Set {
    trials: Vec<TrialSeries>,
    picks: Vec<(u32, u32)>,
    history: usize,
    horizon: usize,
}

impl Study<'_> {
    fn set(&self, name: &str, history: usize, horizon: usize) -> Result<Set> {
        let trials = load_set(self.data, name)?;
        let spec = WindowSpec { history, horizon, stride: self.stride };
        let picks = all_windows(&trials, &spec);
        Ok(Set { trials, picks, history, horizon })
    }

    fn run(&self, m: &Loaded, s: &Set, descriptions: &[String]) -> Result<Vec<WindowScore>> {
        Ok(self.predict_and_score(m, s, descriptions)?.1)
    }

    fn predict_and_score(
        &self,
        m: &Loaded,
        s: &Set,
        descriptions: &[String],
    ) -> Result<(Vec<f64>, Vec<WindowScore>)> {
        let w = Windows { trials: &s.trials, picks: &s.picks, descriptions };
        let pred = predict(m, &w, Some((self.z, self.z_path)), self.device)?;
        let scores = score(&pred, &w, m.cfg.zlik.horizon, &self.reference);
        Ok((pred, scores))
    }

    fn own_descriptions(s: &Set) -> Vec<String> {
        s.picks.iter().map(|&(t, _)| s.trials[t as usize].description.clone()).collect()
    }

    /// model → window scores, each model told its trial's own description.
    fn scores(&self, models: &[(String, &Loaded)], s: &Set) -> Result<BTreeMap<String, Vec<WindowScore>>> {
        let descs = Self::own_descriptions(s);
        let mut all = BTreeMap::new();
        for (label, m) in models {
            self.bar.set_message(format!("{label}: {} windows", s.picks.len()));
            all.insert(label.clone(), self.run(m, s, &descs)?);
            self.bar.inc(1);
        }
        Ok(all)
    }

    /// `s` is test_fwd_test reworded (the held-out wording): the models that read the
    /// text are scored again; the others saw the same physics, so their scores carry over.
    fn reworded_scores(
        &self,
        models: &[(String, &Loaded)],
        s: &Set,
        sc: &Scores,
    ) -> Result<BTreeMap<String, Vec<WindowScore>>> {
        let source = self.set(FWD_SET, s.history, s.horizon)?;
        if s.picks != source.picks {
            return Err(Error::data(
                &self.data.join(HELDOUT_SET),
                format!("its windows differ from {FWD_SET}'s; regenerate the dataset (the set must be {FWD_SET} reworded)"),
            ));
        }
        let readers: Vec<(String, &Loaded)> =
            models.iter().filter(|(_, m)| m.kind.uses_damage()).cloned().collect();
        let mut out = self.scores(&readers, s)?;
        for (label, v) in sc.sets.get(FWD_SET).into_iter().flatten() {
            out.entry(label.clone()).or_insert_with(|| v.clone());
        }
        Ok(out)
    }

    /// The onset experiment on one set: its windows around each trial's onset (stride
    /// 1), each model told the monitor's sentence, the reference also told "no damage".
    fn onset_scores(
        &self,
        models: &[(String, &Loaded)],
        reference: &str,
        s: &Set,
        set: &str,
    ) -> Result<super::onset::OnsetScores> {
        let (picks, tau) = super::onset::windows(&s.trials, s.history, s.horizon, &self.data.join(set))?;
        let (told, healthy) = super::onset::descriptions(&s.trials, &picks);
        let near = Set { trials: s.trials.clone(), picks, ..*s };
        let mut out = super::onset::OnsetScores { tau, history: s.history, ..Default::default() };
        for (label, m) in models {
            self.bar.set_message(format!("{label}: {} onset windows", near.picks.len()));
            let (pred, scores) = self.predict_and_score(m, &near, &told)?;
            out.models.insert(label.clone(), scores);
            self.bar.inc(1);
            if label == reference {
                self.bar.set_message(format!("{label} told \"no damage\""));
                let (pred_none, scores) = self.predict_and_score(m, &near, &healthy)?;
                out.models.insert(super::onset::NO_DAMAGE.into(), scores);
                out.shift = super::onset::shift(&pred, &pred_none, m.cfg.zlik.horizon, &self.reference);
                self.bar.inc(1);
            }
        }
        Ok(out)
    }

    /// RQ3 on the training vehicle: every window of the 4 classes scored by ZLIK with its
    /// own description and with one drawn (seeded) from each other class's trials.
    fn rq3_scores(&self, zlik: &Loaded, s: &Set) -> Result<BTreeMap<String, Vec<WindowScore>>> {
        let mut rng = SplitMix64(17);
        let of_class = |c: DamageClass| -> Vec<&str> {
            s.trials.iter().filter(|t| t.class == c).map(|t| t.description.as_str()).collect()
        };
        let mut by_desc = BTreeMap::new();
        for desc_class in RQ3_CLASSES {
            let pool = of_class(desc_class);
            if pool.is_empty() {
                return Err(Error::Invalid(format!("RQ3: no {} trials in the test set", desc_class.name())));
            }
            let descs: Vec<String> = s
                .picks
                .iter()
                .map(|&(t, _)| {
                    let tr = &s.trials[t as usize];
                    if tr.class == desc_class {
                        tr.description.clone()
                    } else {
                        pool[(rng.next_u64() % pool.len() as u64) as usize].to_string()
                    }
                })
                .collect();
            self.bar.set_message(format!("zlik, {} descriptions", desc_class.name()));
            by_desc.insert(desc_class.name().to_string(), self.run(zlik, s, &descs)?);
            self.bar.inc(1);
        }
        Ok(by_desc)
    }
}

/// class|overall → metrics of one model's window scores.
fn by_class(scores: &[WindowScore]) -> BTreeMap<String, Summary> {
    let mut out = BTreeMap::new();
    for c in DamageClass::ALL {
        let v: Vec<&WindowScore> = scores.iter().filter(|s| s.class == c).collect();
        if !v.is_empty() {
            out.insert(c.name().to_string(), summarize(v));
        }
    }
    out.insert("overall".to_string(), summarize(scores));
    out
}

/// The table of `names` (those scored) over one set's window scores.
fn table(scores: &BTreeMap<String, Vec<WindowScore>>, names: &[&str]) -> Table {
    let mut t: Table = BTreeMap::new();
    for (label, sc) in scores.iter().filter(|(l, _)| names.contains(&l.as_str())) {
        for (class, sum) in by_class(sc) {
            t.entry(class).or_default().insert(label.clone(), sum);
        }
    }
    t
}

/// RQ3's matrix (true class → description class → MSE) and each column's margin.
fn confusion(by_desc: &BTreeMap<String, Vec<WindowScore>>) -> (Confusion, BTreeMap<String, Margin>) {
    let mut m = Confusion::new();
    let mut margins = BTreeMap::new();
    let col = |c: &DamageClass| &by_desc[c.name()];
    for true_class in RQ3_CLASSES.iter() {
        let own = col(true_class);
        let windows: Vec<usize> = (0..own.len()).filter(|&w| own[w].class == *true_class).collect();
        let row = m.entry(true_class.name().into()).or_default();
        for desc_class in RQ3_CLASSES.iter() {
            row.insert(desc_class.name().into(), summarize(windows.iter().map(|&w| &col(desc_class)[w])).mse);
        }
        let closest = RQ3_CLASSES
            .iter()
            .filter(|d| *d != true_class)
            .map(|d| margin(&windows, own, col(d), *d))
            .min_by(|a, b| a.margin.total_cmp(&b.margin));
        if let Some(c) = closest {
            margins.insert(true_class.name().to_string(), c);
        }
    }
    (m, margins)
}

/// true class → description class → MSE.
pub type Confusion = BTreeMap<String, BTreeMap<String, f64>>;

/// How much better a column's true description does than its closest rival: mean over
/// trials of (rival − own) window MSE, with its standard error over trials (windows of
/// one trial are not independent). Positive = the true description wins.
#[derive(Clone, Debug, Serialize)]
pub struct Margin {
    pub closest: String,
    pub margin: f64,
    pub std_err: f64,
    pub trials: usize,
}

fn margin(windows: &[usize], own: &[WindowScore], rival: &[WindowScore], rival_class: DamageClass) -> Margin {
    let mut per_trial: BTreeMap<u32, (f64, usize)> = BTreeMap::new();
    for &w in windows {
        let e = per_trial.entry(own[w].trial).or_default();
        e.0 += rival[w].mse - own[w].mse;
        e.1 += 1;
    }
    let d: Vec<f64> = per_trial.values().map(|(s, n)| s / *n as f64).collect();
    let n = d.len().max(1) as f64;
    let mean = d.iter().sum::<f64>() / n;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    Margin { closest: rival_class.name().into(), margin: mean, std_err: (var / n).sqrt(), trials: d.len() }
}

/// Every window score of one seed's runs in `runs` (run folders `<prefix><model>`).
pub fn score_study(st: &Study, runs: &Path, prefix: &str) -> Result<Scores> {
    let found = model_runs(runs, prefix);
    if found.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no trained runs named {prefix}zlik, {prefix}clean, …; train them with `zlik train`",
            runs.display()
        )));
    }
    let loaded: Vec<(String, Loaded)> =
        found.iter().map(|(l, p)| Ok((l.clone(), load_model(p, st.device)?))).collect::<Result<_>>()?;
    let (h, p) = (loaded[0].1.cfg.zlik.history, loaded[0].1.cfg.zlik.horizon);
    let pick = |names: &[&str]| -> Vec<(String, &Loaded)> {
        loaded.iter().filter(|(l, _)| names.contains(&l.as_str())).map(|(l, m)| (l.clone(), m)).collect()
    };
    let mut sc = Scores::default();
    sc.meta.insert("runs".into(), runs.display().to_string());
    sc.meta.insert("eval_stride".into(), st.stride.to_string());
    sc.meta.insert("models".into(), found.iter().map(|(l, _)| l.as_str()).collect::<Vec<_>>().join(", "));

    let zlik = loaded.iter().find(|(l, _)| l == "zlik").map(|(_, m)| m);
    // An experiment's usual set must be there (loading it names what is missing); the
    // others are scored when the dataset has them.
    let present = |set: &str| st.data.join(set).is_dir();
    let sets_of = |scoring: Scoring| {
        let mut v: Vec<&'static str> = vec![];
        for e in EXPERIMENTS.iter().filter(|e| e.scoring == scoring) {
            for (i, set) in e.sets.iter().enumerate() {
                if (i == 0 || present(set)) && !v.contains(set) {
                    v.push(set);
                }
            }
        }
        v
    };
    // Each set is scored once for every model some per-class experiment names on it.
    let own_sets = sets_of(Scoring::Own);
    let confusion_sets = if zlik.is_some() { sets_of(Scoring::Confusion) } else { vec![] };
    let onset_sets: Vec<(&Experiment, &str)> = EXPERIMENTS
        .iter()
        .filter(|e| e.scoring == Scoring::Onset)
        .flat_map(|e| e.sets.iter().filter(|s| present(s)).map(move |s| (e, *s)))
        .collect();
    let onset_passes: usize =
        onset_sets.iter().map(|(e, _)| pick(e.models).len() + pick(&[e.reference()]).len()).sum();
    let passes: usize = onset_passes
        + own_sets
            .iter()
            .map(|set| {
                let m = pick(&models_on(set));
                // The reworded set only re-scores the models that read the text.
                if *set == HELDOUT_SET {
                    m.iter().filter(|(_, m)| m.kind.uses_damage()).count()
                } else {
                    m.len()
                }
            })
            .sum::<usize>();
    st.bar.set_length((passes + confusion_sets.len() * RQ3_CLASSES.len()) as u64);
    let say = |line: &str| st.bar.suspend(|| log::info!("{line}"));

    for set in own_sets {
        say(&format!("scoring every model on {set}"));
        let s = st.set(set, h, p)?;
        let models = pick(&models_on(set));
        let scores =
            if set == HELDOUT_SET { st.reworded_scores(&models, &s, &sc)? } else { st.scores(&models, &s)? };
        if set == FWD_SET {
            examples(&mut sc.examples, &s, &scores, &loaded, st)?;
        }
        sc.sets.insert(set.into(), scores);
    }
    for (e, set) in onset_sets {
        say(&format!("damage onset on {set}"));
        let s = st.set(set, h, p)?;
        sc.onset.insert(set.into(), st.onset_scores(&pick(e.models), e.reference(), &s, set)?);
    }
    if let Some(zl) = zlik {
        for set in confusion_sets {
            say(&format!("RQ3 on {set}"));
            let s = st.set(set, h, p)?;
            sc.rq3.insert(set.into(), st.rq3_scores(zl, &s)?);
            let sep = super::separation::class_separation(st.z, st.z_path, &s.trials, &RQ3_CLASSES)?;
            sc.rq3_separation.insert(set.into(), sep);
        }
    }
    st.bar.finish_and_clear();
    Ok(sc)
}

/// The four experiments' tables from window scores (one seed's, or pooled).
pub fn tabulate(sc: &Scores) -> Results {
    let mut r = Results { meta: sc.meta.clone(), examples: sc.examples.clone(), ..Default::default() };
    for e in EXPERIMENTS.iter().filter(|e| e.scoring == Scoring::Own) {
        let tables = r.tables.entry(e.key.to_string()).or_default();
        for set in e.sets {
            if let Some(s) = sc.sets.get(*set) {
                tables.insert(set.to_string(), table(s, e.models));
            }
        }
    }
    for (set, by_desc) in &sc.rq3 {
        let (m, margins) = confusion(by_desc);
        if set == RQ3_SET {
            r.rq3_margin = margins;
            for (true_class, row) in &m {
                let own = row.get(true_class).copied().unwrap_or(f64::INFINITY);
                let dominant = row.iter().all(|(c, v)| c == true_class || own <= *v);
                r.rq3_diagonal_dominant.insert(true_class.clone(), dominant);
            }
        }
        r.rq3.insert(set.clone(), m);
    }
    r.rq3_separation = sc.rq3_separation.clone();
    let onset_reference = EXPERIMENTS.iter().find(|e| e.scoring == Scoring::Onset).map(|e| e.reference());
    for (set, o) in &sc.onset {
        r.onset.insert(set.clone(), super::onset::tabulate(o));
        r.onset_k_curve.insert(set.clone(), super::onset::k_curve(o));
        if let Some(reference) = onset_reference {
            r.onset_shift.insert(set.clone(), super::onset::shift_tables(o, reference));
        }
    }
    r
}

/// Per class, the window where ZLIK's error is median: true vs predicted xy paths of
/// every model, anchored at the current pose.
fn examples(
    out: &mut BTreeMap<String, Vec<Example>>,
    s: &Set,
    scores: &BTreeMap<String, Vec<WindowScore>>,
    loaded: &[(String, Loaded)],
    st: &Study,
) -> Result<()> {
    let Some(z) = scores.get("zlik").or_else(|| scores.values().next()) else { return Ok(()) };
    for c in DamageClass::ALL {
        let mut idx: Vec<usize> = (0..z.len()).filter(|&i| z[i].class == c).collect();
        if idx.is_empty() {
            continue;
        }
        idx.sort_by(|&a, &b| z[a].mse.total_cmp(&z[b].mse));
        let i = idx[idx.len() / 2];
        let (ti, t) = s.picks[i];
        let one = Set { trials: s.trials.clone(), picks: vec![(ti, t)], ..*s };
        let tr = &s.trials[ti as usize];
        let horizon = loaded[0].1.cfg.zlik.horizon;
        // In the body frame of the current pose (x ahead, y left): drift shows as y.
        let p0 = tr.poses[t as usize];
        let (cos, sin) = (p0[5].cos(), p0[5].sin());
        let body = move |q: &[f64; 6]| {
            let (dx, dy) = (q[0] - p0[0], q[1] - p0[1]);
            (cos * dx + sin * dy, -sin * dx + cos * dy)
        };
        let truth: Vec<(f64, f64)> = tr.poses[t as usize..=t as usize + horizon].iter().map(body).collect();
        let mut rows = vec![];
        for (label, m) in loaded {
            let w = Windows {
                trials: &one.trials,
                picks: &one.picks,
                descriptions: std::slice::from_ref(&tr.description),
            };
            let pd = predict(m, &w, Some((st.z, st.z_path)), st.device)?;
            let ds: Vec<[f64; 6]> = pd.chunks(6).map(|c| std::array::from_fn(|k| c[k])).collect();
            let path = crate::data::pose::rollout(&tr.poses[t as usize], &ds);
            let xy = path.iter().map(body).collect();
            rows.push((label.clone(), truth.clone(), xy));
        }
        out.insert(c.name().to_string(), rows);
    }
    Ok(())
}
