//! Loading the sets a stage trains on, splitting them by trial, and the per-trial vectors
//! (sentence embeddings or z_x) that windows are paired with.
use crate::data::batch::{all_windows, group_count, BatchStream};
use crate::data::window::{assemble, split_trials, Batch, Normalizer, TrialSeries, WindowSpec};
use crate::error::{Error, Result};
use crate::rng::SplitMix64;
use crate::sim::describe::with_paraphrases;
use crate::text::EmbeddingTable;
use std::path::Path;
use std::sync::Arc;

pub use crate::data::sets::{load_set, set_dir};

/// Training and validation trials (a seeded split by trial) and the training-split
/// normaliser.
pub struct Split {
    pub train: Arc<Vec<TrialSeries>>,
    pub val: Vec<TrialSeries>,
    pub norm: Normalizer,
}

pub fn split(trials: Vec<TrialSeries>, val_fraction: f64, seed: u64) -> Split {
    let ids: Vec<String> = trials.iter().map(|t| t.trial_id.clone()).collect();
    let (tr, va, _) = split_trials(&ids, (val_fraction, 0.0), seed);
    let train: Vec<TrialSeries> = tr.iter().map(|&i| trials[i].clone()).collect();
    let val = va.iter().map(|&i| trials[i].clone()).collect();
    let norm = Normalizer::fit(&train.iter().collect::<Vec<_>>());
    Split { train: Arc::new(train), val, norm }
}

/// The part of an onset copy whose windows straddle its onset — first future step t with
/// 0 ≤ τ = t − t₀ < H: a healthy history turning damaged, the damaged sentence (the
/// monitor's from t₀ on), a damaged future — as a trial of its own, so every window of it
/// (at the training stride, the first at τ = max(0, H − t₀)) is one of them. `None` for a
/// trial without an onset or too short for one such window.
pub fn straddling(t: &TrialSeries, spec: &WindowSpec) -> Option<TrialSeries> {
    let o = t.onset.as_ref()?;
    let (h, p) = (spec.history, spec.horizon);
    let first = o.row.max(h);
    let last = (o.row + h - 1).min(t.rows.len().checked_sub(p)?);
    if first > last {
        return None;
    }
    let (start, end) = (first - h, last + p);
    Some(TrialSeries {
        trial_id: format!("{}@onset", t.trial_id),
        rows: t.rows[start..end].to_vec(),
        poses: t.poses[start..=end.min(t.poses.len() - 1)].to_vec(),
        onset: None,
        ..t.clone()
    })
}

/// `[train] onset_set`: the straddling part (`straddling`) of every onset copy whose
/// source trial trains, appended to the training trials; validation and the normaliser
/// stay the source set's. A copy follows its source into its split because the split
/// is seeded over ids sorted by name, and a copy's id differs from its source's by the
/// set-name prefix alone (`train_4wd_onset-00017` ↔ `train_4wd_damaged-00017`).
pub fn add_onset_windows(
    data: &mut Split,
    copies: Vec<TrialSeries>,
    (set, dir): (&str, &Path),
    spec: &WindowSpec,
    (val_fraction, seed): (f64, u64),
) -> Result<usize> {
    if copies.iter().all(|t| t.onset.is_none()) {
        return Err(Error::data(
            dir,
            format!("[train] onset_set = {set:?}: no trial carries an onset record; name an onset set (train_4wd_onset)"),
        ));
    }
    let number = |id: &str| id.rsplit_once('-').map_or(id.to_string(), |(_, n)| n.to_string());
    let training: std::collections::HashSet<String> =
        data.train.iter().map(|t| number(&t.trial_id)).collect();
    let ids: Vec<String> = copies.iter().map(|t| t.trial_id.clone()).collect();
    let (tr, _, _) = split_trials(&ids, (val_fraction, 0.0), seed);
    let mut added = vec![];
    for i in tr {
        if !training.contains(&number(&ids[i])) {
            return Err(Error::data(
                dir,
                format!(
                    "trial {} has no training trial of the same number in the damaged set: {set} is                      not an onset copy of it; regenerate it (`zlik generate`) or name its copy",
                    ids[i]
                ),
            ));
        }
        added.extend(straddling(&copies[i], spec));
    }
    let windows = all_windows(&added, spec).len();
    Arc::make_mut(&mut data.train).extend(added);
    Ok(windows)
}

/// Row `i` = the vector of trial `i`'s description, looked up in `table`.
pub fn trial_vectors(trials: &[TrialSeries], table: &EmbeddingTable, path: &Path) -> Result<Vec<f32>> {
    text_rows(trials, table, path, 0)
}

/// Trial `t`'s descriptions: its own, then `k` paraphrases of its stored health.
pub fn trial_descriptions(t: &TrialSeries, k: usize) -> Vec<String> {
    with_paraphrases(&t.description, &t.health, &t.trial_id, k)
}

/// Rows `i·(k+1) + j` = the vector of trial `i`'s description `j` (`trial_descriptions`).
pub fn text_rows(trials: &[TrialSeries], table: &EmbeddingTable, path: &Path, k: usize) -> Result<Vec<f32>> {
    let wanted: Vec<String> = trials.iter().flat_map(|t| trial_descriptions(t, k)).collect();
    table.lookup(&wanted, path).map_err(|e| match k {
        0 => e,
        _ => Error::Invalid(format!(
            "{e}\n(the config asks for {k} paraphrases per trial: build the table with \
             `zlik embed --data DIR --paraphrases {k}`, or let `zlik reproduce` do it)"
        )),
    })
}

/// Every paraphrase the trials of `set` train with at `k` per trial (the embed stage
/// tables them beside the stored descriptions).
pub fn paraphrase_sentences(data: &Path, set: &str, k: usize) -> Result<Vec<String>> {
    if k == 0 {
        return Ok(vec![]);
    }
    Ok(load_set(data, set)?.iter().flat_map(|t| trial_descriptions(t, k).into_iter().skip(1)).collect())
}

/// The rows of `per_trial` ([rows, dim]) picked by `rows` (a batch's `text`).
pub fn gather(per_trial: &[f32], dim: usize, rows: &[u32]) -> Vec<f32> {
    rows.iter().flat_map(|&t| per_trial[t as usize * dim..(t as usize + 1) * dim].iter().copied()).collect()
}

/// Paraphrase augmentation: each trial of a batch is told description `j` of its `n`
/// this epoch, one seeded draw per (epoch, trial), so all its windows agree.
pub fn draw_descriptions(mut b: Batch, n: usize, seed: u64, epoch: usize) -> Batch {
    for (row, &t) in b.text.iter_mut().zip(&b.trial) {
        let j = match n {
            0 | 1 => 0,
            _ => {
                let key =
                    seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (t as u64).rotate_left(32);
                SplitMix64(key).next_u64() % n as u64
            }
        };
        *row = t * n.max(1) as u32 + j as u32;
    }
    b
}

/// A fixed set of evaluation batches: every window (or an even subsample of at most
/// `cap`), in order.
pub fn eval_batches(
    trials: &[TrialSeries],
    spec: &WindowSpec,
    norm: &Normalizer,
    batch: usize,
    cap: usize,
) -> Vec<Batch> {
    grouped_eval_batches(trials, spec, norm, (batch, 1), cap)
}

/// `eval_batches` in runs of `group` consecutive windows of one trial (`[vicreg] pool`):
/// `batch` runs per batch, at most `cap` windows in all.
pub fn grouped_eval_batches(
    trials: &[TrialSeries],
    spec: &WindowSpec,
    norm: &Normalizer,
    (batch, group): (usize, usize),
    cap: usize,
) -> Vec<Batch> {
    let group = group.max(1);
    let mut w: Vec<Vec<(u32, u32)>> = all_windows(trials, spec)
        .chunk_by(|a, b| a.0 == b.0)
        .flat_map(|t| t.chunks_exact(group).map(<[_]>::to_vec))
        .collect();
    let cap = cap / group;
    if cap > 0 && w.len() > cap {
        let step = w.len() as f64 / cap as f64;
        w = (0..cap).map(|i| w[(i as f64 * step) as usize].clone()).collect();
    }
    w.concat()
        .chunks(batch.max(1) * group)
        .map(|picks| {
            let mut b = Batch::default();
            assemble(trials, picks, spec, norm, &mut b);
            b
        })
        .collect()
}

/// How an epoch's training batches are drawn.
#[derive(Clone, Copy, Debug)]
pub struct Draw {
    /// Examples per batch: windows, or runs of `group` windows.
    pub batch: usize,
    pub seed: u64,
    /// Each trial is told one of its `paraphrases + 1` descriptions (`draw_descriptions`).
    pub paraphrases: usize,
    /// Windows of one trial per example (VICReg's per-trial pooling; 1: single windows).
    pub group: usize,
}

/// One epoch of shuffled training batches, assembled on a background thread.
pub fn epoch_stream(s: &Split, spec: WindowSpec, d: Draw, epoch: usize) -> impl Iterator<Item = Batch> {
    let epoch_seed = d.seed.wrapping_add((epoch as u64 + 1).wrapping_mul(0xA076_1D64_78BD_642F));
    BatchStream::spawn_grouped(s.train.clone(), spec, s.norm.clone(), (d.batch, d.group), 1, epoch_seed, 4)
        .map(move |b| draw_descriptions(b, d.paraphrases + 1, epoch_seed, epoch))
}

pub fn batches_per_epoch(s: &Split, spec: &WindowSpec, d: &Draw) -> usize {
    match d.group {
        0 | 1 => all_windows(&s.train, spec).len(),
        g => group_count(&s.train, spec, g),
    }
    .div_ceil(d.batch.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each trial's windows agree on one description per epoch, rows stay inside the
    /// trial's block, the draw moves between epochs, and without paraphrases it is the trial.
    #[test]
    fn each_trial_draws_one_of_its_descriptions_per_epoch() {
        let trial: Vec<u32> = (0..40).flat_map(|t| [t, t, t]).collect();
        let b = Batch { text: trial.clone(), trial: trial.clone(), size: trial.len(), ..Batch::default() };
        assert_eq!(draw_descriptions(b.clone(), 1, 9, 0).text, trial);
        let n = 4u32;
        let epochs: Vec<Vec<u32>> =
            (0..3).map(|e| draw_descriptions(b.clone(), n as usize, 9, e).text).collect();
        for rows in &epochs {
            for (w, (&r, &t)) in rows.iter().zip(&trial).enumerate() {
                assert!(r / n == t, "window {w}: row {r} is not trial {t}'s");
                assert_eq!(r, rows[w - w % 3], "trial {t}'s windows disagree");
            }
            let used: std::collections::HashSet<u32> = rows.iter().map(|r| r % n).collect();
            assert_eq!(used.len(), n as usize, "every description is drawn: {used:?}");
        }
        assert_ne!(epochs[0], epochs[1]);
        assert_eq!(epochs[2], draw_descriptions(b, n as usize, 9, 2).text, "deterministic");
    }

    fn trial(id: &str, rows: usize, onset_row: Option<usize>) -> TrialSeries {
        use crate::data::window::TrialOnset;
        TrialSeries {
            trial_id: id.into(),
            class: crate::data::schema::DamageClass::TirePuncture,
            description: "The front left tyre is flat.".into(),
            health: serde_json::Value::Null,
            // Row k carries k, so a cut shows where it came from.
            rows: (0..rows).map(|k| [k as f32; 8]).collect(),
            poses: (0..=rows).map(|k| [k as f64; 6]).collect(),
            onset: onset_row.map(|row| TrialOnset {
                row,
                description_before: "All fine.".into(),
                health_before: serde_json::json!({}),
            }),
        }
    }

    /// Every window of the cut is one whose first future step lies in [t₀, t₀ + H): its
    /// history starts H before, and τ runs from max(0, H − t₀) up to H − 1.
    #[test]
    fn the_straddling_part_holds_exactly_the_windows_across_the_onset() {
        let spec = WindowSpec { history: 10, horizon: 3, stride: 1 };
        for (onset, first_tau) in [(25usize, 0usize), (6, 4)] {
            let cut = straddling(&trial("a-00001", 60, Some(onset)), &spec).expect("a cut");
            assert!(cut.onset.is_none() && cut.description == "The front left tyre is flat.");
            assert_eq!(cut.poses.len(), cut.rows.len() + 1);
            let taus: Vec<i64> = spec
                .starts(cut.rows.len())
                .map(|t| cut.rows[t][0] as i64 - onset as i64) // the source row of the first future step
                .collect();
            assert_eq!(taus, (first_tau as i64..10).collect::<Vec<_>>(), "onset {onset}");
        }
        assert!(straddling(&trial("a", 60, None), &spec).is_none());
        assert!(straddling(&trial("a", 12, Some(11)), &spec).is_none(), "too short for one window");
    }

    /// Only copies of training trials join (never a validation trial's copy), the
    /// normaliser and validation stay the source's, and a set that is no copy is named.
    #[test]
    fn onset_copies_join_training_with_their_sources_split() {
        let spec = WindowSpec { history: 10, horizon: 3, stride: 4 };
        let source: Vec<TrialSeries> = (0..20).map(|i| trial(&format!("dmg-{i:05}"), 60, None)).collect();
        let mut data = split(source, 0.25, 3);
        let (norm, val) = (data.norm.clone(), data.val.clone());
        let copies: Vec<TrialSeries> = (0..20).map(|i| trial(&format!("ons-{i:05}"), 60, Some(30))).collect();
        let dir = Path::new("ons");
        let n = add_onset_windows(&mut data, copies.clone(), ("ons", dir), &spec, (0.25, 3)).unwrap();
        assert_eq!(data.train.len(), 15 + 15);
        assert_eq!(n, 15 * 3, "τ = 0, 4, 8 per copy");
        assert_eq!((data.norm, data.val.len()), (norm, val.len()));
        let number = |id: &str| id.rsplit_once('-').unwrap().1.trim_end_matches("@onset").to_string();
        for v in &val {
            assert!(data.train.iter().all(|t| number(&t.trial_id) != number(&v.trial_id)), "{}", v.trial_id);
        }
        let mut other = split((0..20).map(|i| trial(&format!("dmg-{i:05}"), 60, None)).collect(), 0.25, 4);
        let e =
            add_onset_windows(&mut other, copies, ("ons", dir), &spec, (0.25, 3)).unwrap_err().to_string();
        assert!(e.contains("not an onset copy") && e.contains("ons"), "{e}");
        let plain: Vec<TrialSeries> = (0..20).map(|i| trial(&format!("ons-{i:05}"), 60, None)).collect();
        let e = add_onset_windows(&mut other, plain, ("ons", dir), &spec, (0.25, 4)).unwrap_err().to_string();
        assert!(e.contains("no trial carries an onset record"), "{e}");
    }

    #[test]
    fn a_missing_set_is_named_not_replaced_by_the_root() {
        let root = std::env::temp_dir().join(format!("zlik-sets-{}", std::process::id()));
        std::fs::create_dir_all(root.join("train_a")).unwrap();
        std::fs::write(root.join("train_a/x.mcap"), b"").unwrap();
        std::fs::write(root.join("flat.mcap"), b"").unwrap();
        let e = super::set_dir(&root, "test_fwd_test").unwrap_err().to_string();
        assert!(e.contains("no set `test_fwd_test`") && e.contains("sets here: ."), "{e}");
        assert_eq!(super::set_dir(&root, ".").unwrap(), root.join("."));
        assert_eq!(super::set_dir(&root, "train_a").unwrap(), root.join("train_a"));
        std::fs::remove_dir_all(&root).ok();
    }
}
