//! Loading the sets a stage trains on, splitting them by trial, and the per-trial vectors
//! (sentence embeddings or z_x) that windows are paired with.
use crate::data::batch::{all_windows, BatchStream};
use crate::data::window::{assemble, split_trials, Batch, Normalizer, TrialSeries, WindowSpec};
use crate::error::Result;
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

/// Row `i` = the vector of trial `i`'s description, looked up in `table`.
pub fn trial_vectors(trials: &[TrialSeries], table: &EmbeddingTable, path: &Path) -> Result<Vec<f32>> {
    let wanted: Vec<String> = trials.iter().map(|t| t.description.clone()).collect();
    table.lookup(&wanted, path)
}

/// The rows of `per_trial` ([trials, dim]) picked by a batch's trial indices.
pub fn gather(per_trial: &[f32], dim: usize, batch: &Batch) -> Vec<f32> {
    batch
        .trial
        .iter()
        .flat_map(|&t| per_trial[t as usize * dim..(t as usize + 1) * dim].iter().copied())
        .collect()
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
    let mut w = all_windows(trials, spec);
    if cap > 0 && w.len() > cap {
        let step = w.len() as f64 / cap as f64;
        w = (0..cap).map(|i| w[(i as f64 * step) as usize]).collect();
    }
    w.chunks(batch.max(1))
        .map(|picks| {
            let mut b = Batch::default();
            assemble(trials, picks, spec, norm, &mut b);
            b
        })
        .collect()
}

/// One epoch of shuffled training batches, assembled on a background thread.
pub fn epoch_stream(s: &Split, spec: WindowSpec, batch: usize, seed: u64, epoch: usize) -> BatchStream {
    let epoch_seed = seed.wrapping_add((epoch as u64 + 1).wrapping_mul(0xA076_1D64_78BD_642F));
    BatchStream::spawn(s.train.clone(), spec, s.norm.clone(), batch, 1, epoch_seed, 4)
}

pub fn batches_per_epoch(s: &Split, spec: &WindowSpec, batch: usize) -> usize {
    all_windows(&s.train, spec).len().div_ceil(batch.max(1))
}

#[cfg(test)]
mod tests {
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
