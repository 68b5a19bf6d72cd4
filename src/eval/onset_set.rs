//! `zlik score` on an onset set: trained runs scored by time since onset, with the
//! checkpoints alone — the onset experiment's buckets and paired statistics
//! (`eval::onset`) for any onset set and any runs, such as a run trained with
//! `[train] onset_set` against one without, on the validation copies of the damaged
//! training set (docs/experiments.md, "Training for the onset"). Each run is told the
//! monitor's sentence; the first is also told "no damage". The metric's normaliser is
//! the first run's, for every run.
use super::onset::{bucket, descriptions, tabulate, windows, BucketTables, OnsetScores, BUCKETS};
use super::score::{score, Windows};
use super::set::predict_windows;
use super::stats::{compare, holm, Comparison};
use crate::data::window::{split_trials, TrialSeries};
use crate::deploy::Predictor;
use crate::error::{Error, Result};
use serde::Serialize;
use std::path::Path;

#[derive(Serialize)]
pub struct OnsetSetScore {
    pub data: String,
    /// Run labels, in `--run` order; the first is the reference.
    pub runs: Vec<String>,
    /// Only the trials the first run held out for validation (`[train] val_fraction`, `seed`).
    pub validation_only: bool,
    pub trials: usize,
    /// bucket → class|overall → run (and the first told "no damage", `no_damage`) → metrics.
    pub buckets: BucketTables,
    /// Family *Onset validation*: the first run against each other run, per bucket and
    /// class; family *Onset*: the first run told the truth against told "no damage".
    pub comparisons: Vec<Comparison>,
}

/// The trials `cfg` held out for validation: the seeded split of training, which an
/// onset copy shares with its source (`train::data::add_onset_windows`).
fn validation_trials(trials: Vec<TrialSeries>, runs: &[(String, Predictor)]) -> Result<Vec<TrialSeries>> {
    let split_of = |p: &Predictor| (p.model.cfg.train.val_fraction, p.model.cfg.train.seed);
    let first = split_of(&runs[0].1);
    if let Some((label, _)) = runs.iter().find(|(_, p)| split_of(p) != first) {
        return Err(Error::Invalid(format!(
            "--validation: run {label} split its training data otherwise than {} ([train] val_fraction, seed); \
             compare runs with one split",
            runs[0].0
        )));
    }
    let ids: Vec<String> = trials.iter().map(|t| t.trial_id.clone()).collect();
    let (_, val, _) = split_trials(&ids, (first.0, 0.0), first.1);
    let keep: std::collections::HashSet<usize> = val.into_iter().collect();
    Ok(trials.into_iter().enumerate().filter(|(i, _)| keep.contains(i)).map(|(_, t)| t).collect())
}

pub fn score_onset_set(
    runs: &[(String, Predictor)],
    data: &Path,
    validation_only: bool,
) -> Result<OnsetSetScore> {
    let Some((_, first)) = runs.first() else { return Err(Error::Invalid("no run to score".into())) };
    let (h, p) = (first.history(), first.horizon());
    if let Some((label, _)) = runs.iter().find(|(_, r)| (r.history(), r.horizon()) != (h, p)) {
        return Err(Error::Invalid(format!(
            "run {label} predicts from another window than {} (history {h}, horizon {p}): paired scores \
             need the same windows",
            runs[0].0
        )));
    }
    let mut trials = crate::data::sets::load_set(data, ".")?;
    if validation_only {
        trials = validation_trials(trials, runs)?;
    }
    let (picks, tau) = windows(&trials, h, p, data)?;
    let (told, healthy) = descriptions(&trials, &picks);
    let mut sc = OnsetScores { tau, history: h, ..Default::default() };
    let scored = |pred: &Predictor, said: &[String]| -> Result<Vec<super::score::WindowScore>> {
        let deltas = predict_windows(pred, &trials, &picks, said)?;
        let w = Windows { trials: &trials, picks: &picks, descriptions: said };
        Ok(score(&deltas, &w, p, &first.model.norm))
    };
    for (label, pred) in runs {
        sc.models.insert(label.clone(), scored(pred, &told)?);
    }
    if first.uses_damage() {
        sc.models.insert(no_damage(&runs[0].0), scored(first, &healthy)?);
    }
    let comparisons = paired(runs, &sc, &data.display().to_string());
    Ok(OnsetSetScore {
        data: data.display().to_string(),
        runs: runs.iter().map(|(l, _)| l.clone()).collect(),
        validation_only,
        trials: trials.len(),
        buckets: tabulate(&sc),
        comparisons,
    })
}

/// The label of run `label` told "no damage" on every window.
pub fn no_damage(label: &str) -> String {
    format!("{label} (no damage)")
}

/// Per bucket and class: the first run against each other run and against itself told
/// "no damage", Holm-corrected within each family.
fn paired(runs: &[(String, Predictor)], sc: &OnsetScores, set: &str) -> Vec<Comparison> {
    let reference = &runs[0].0;
    let none = no_damage(reference);
    let truth = &sc.models[reference];
    let classes = super::onset::classes_and_overall(truth);
    let rivals = runs[1..]
        .iter()
        .map(|(l, _)| ("Onset validation", l.as_str()))
        .chain(sc.models.contains_key(&none).then_some(("Onset", none.as_str())));
    let mut out = vec![];
    for (family, rival) in rivals {
        for b in BUCKETS {
            let keep = |i: usize| bucket(sc.tau[i], sc.history) == b;
            for class in &classes {
                let (a, r) = ((reference.as_str(), truth.as_slice()), (rival, sc.models[rival].as_slice()));
                out.push(compare(family, set, class, Some(b), &keep, a, r));
            }
        }
    }
    for family in ["Onset validation", "Onset"] {
        let idx: Vec<usize> = (0..out.len()).filter(|&i| out[i].family == family).collect();
        for (&i, p) in idx.iter().zip(holm(&idx.iter().map(|&i| out[i].p_raw).collect::<Vec<_>>())) {
            out[i].p_value = p;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use crate::data::window::split_trials;

    /// An onset copy's trials fall into the validation split with their sources: the
    /// split is seeded over ids sorted by name, which a common set-name prefix keeps.
    #[test]
    fn a_copy_shares_its_sources_validation_split() {
        let ids = |set: &str| (0..57).map(|i| format!("{set}-{i:05}")).collect::<Vec<_>>();
        for seed in [0, 1, 17] {
            let a = split_trials(&ids("train_4wd_damaged"), (0.1, 0.0), seed);
            let b = split_trials(&ids("train_4wd_onset"), (0.1, 0.0), seed);
            assert_eq!(a, b, "seed {seed}");
            assert_eq!(a.1.len(), 6);
        }
    }
}
