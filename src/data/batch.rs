//! The batch scheduler: a background thread shuffles the windows of each epoch with a
//! seeded generator, assembles contiguous f32 batches and hands them to the trainer
//! through a bounded channel, so batch preparation overlaps the training step.
use super::window::{assemble, Batch, Normalizer, TrialSeries, WindowSpec};
use crate::rng::SplitMix64;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Every window `(trial, t)` of `trials` under `spec`.
pub fn all_windows(trials: &[TrialSeries], spec: &WindowSpec) -> Vec<(u32, u32)> {
    trials
        .iter()
        .enumerate()
        .flat_map(|(i, t)| spec.starts(t.rows.len()).map(move |s| (i as u32, s as u32)))
        .collect()
}

pub struct BatchStream {
    rx: Receiver<Batch>,
    handle: Option<JoinHandle<()>>,
}

/// Fisher–Yates with `rng`.
fn shuffle<T>(v: &mut [T], rng: &mut SplitMix64) {
    for i in (1..v.len()).rev() {
        v.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
}

/// Runs of `group` windows of one trial, in shuffled order (VICReg's per-trial pooling,
/// `[vicreg] pool`): each trial's windows are shuffled and cut into full runs; the few
/// that fill no run sit this epoch out. `windows` is `all_windows`' trial-major order.
pub fn grouped_order(windows: &[(u32, u32)], group: usize, rng: &mut SplitMix64) -> Vec<(u32, u32)> {
    let mut runs: Vec<Vec<(u32, u32)>> = Vec::new();
    for trial in windows.chunk_by(|a, b| a.0 == b.0) {
        let mut w = trial.to_vec();
        shuffle(&mut w, rng);
        runs.extend(w.chunks_exact(group).map(<[_]>::to_vec));
    }
    shuffle(&mut runs, rng);
    runs.concat()
}

/// How many runs of `group` windows an epoch has (`grouped_order`).
pub fn group_count(trials: &[TrialSeries], spec: &WindowSpec, group: usize) -> usize {
    trials.iter().map(|t| spec.starts(t.rows.len()).count() / group.max(1)).sum()
}

impl BatchStream {
    /// Batches of `batch` windows for `epochs` epochs (the last partial batch of an
    /// epoch is kept). The order depends only on `seed` and the epoch number.
    pub fn spawn(
        trials: Arc<Vec<TrialSeries>>,
        spec: WindowSpec,
        norm: Normalizer,
        batch: usize,
        epochs: usize,
        seed: u64,
        depth: usize,
    ) -> Self {
        Self::spawn_grouped(trials, spec, norm, (batch, 1), epochs, seed, depth)
    }

    /// With `group > 1`, batches of `batch` runs of `group` windows of one trial each
    /// (`grouped_order`), so `batch · group` windows.
    pub fn spawn_grouped(
        trials: Arc<Vec<TrialSeries>>,
        spec: WindowSpec,
        norm: Normalizer,
        (batch, group): (usize, usize),
        epochs: usize,
        seed: u64,
        depth: usize,
    ) -> Self {
        let (tx, rx) = sync_channel(depth.max(1));
        let group = group.max(1);
        let handle = std::thread::spawn(move || {
            let mut windows = all_windows(&trials, &spec);
            for epoch in 0..epochs {
                let mut rng = SplitMix64(seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9));
                let grouped;
                let order = if group == 1 {
                    shuffle(&mut windows, &mut rng); // in place, epoch after epoch
                    &windows
                } else {
                    grouped = grouped_order(&windows, group, &mut rng);
                    &grouped
                };
                for picks in order.chunks(batch.max(1) * group) {
                    let mut b = Batch::default();
                    assemble(&trials, picks, &spec, &norm, &mut b);
                    if tx.send(b).is_err() {
                        return; // the consumer hung up
                    }
                }
            }
        });
        Self { rx, handle: Some(handle) }
    }
}

impl Iterator for BatchStream {
    type Item = Batch;
    fn next(&mut self) -> Option<Batch> {
        self.rx.recv().ok()
    }
}

impl Drop for BatchStream {
    fn drop(&mut self) {
        // Dropping the receiver first makes the producer's next send fail and return.
        let (_, dead) = sync_channel(1);
        drop(std::mem::replace(&mut self.rx, dead));
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::pose::{rollout, Pose};
    use crate::data::schema::DamageClass;

    fn series(n: usize, seed: u64) -> TrialSeries {
        let mut rng = SplitMix64(seed);
        let rows = (0..n).map(|_| std::array::from_fn(|_| rng.next_f32())).collect();
        TrialSeries {
            trial_id: format!("t{seed}"),
            class: DamageClass::None,
            description: String::new(),
            health: serde_json::Value::Null,
            rows,
            poses: vec![],
            onset: None,
        }
    }

    #[test]
    fn windows_stay_inside_trials_and_follow_spec_2_1() {
        let spec = WindowSpec { history: 40, horizon: 10, stride: 1 };
        let trials = vec![series(60, 1), series(49, 2), series(200, 3)];
        let w = all_windows(&trials, &spec);
        // 60 rows: t in 40..=50 → 11 windows; 49 rows: none; 200 rows: 40..=190 → 151.
        assert_eq!(w.len(), 11 + 151);
        let norm = Normalizer { mean: [0.0; 8], std: [1.0; 8] };
        let mut b = Batch::default();
        assemble(&trials, &[(2, 100)], &spec, &norm, &mut b);
        let rows = &trials[2].rows;
        assert_eq!(&b.history[..8], &rows[60][..]); // first history row is t − H
        assert_eq!(&b.history[39 * 8..], &rows[99][..]); // last is t − 1
        assert_eq!(&b.future_cmds[..2], &rows[100][6..]); // u_t
        assert_eq!(&b.targets[..6], &rows[100][..6]); // delta_t, driven by u_t
        assert_eq!(&b.targets[54..], &rows[109][..6]); // delta_{t+P−1}
    }

    #[test]
    fn shuffles_reproducibly() {
        let spec = WindowSpec { history: 4, horizon: 2, stride: 1 };
        let trials = Arc::new(vec![series(50, 1), series(50, 2)]);
        let norm = Normalizer { mean: [0.0; 8], std: [1.0; 8] };
        let order = |seed| -> Vec<u32> {
            BatchStream::spawn(trials.clone(), spec, norm.clone(), 8, 2, seed, 2)
                .flat_map(|b| b.trial)
                .collect()
        };
        let a = order(5);
        assert_eq!(a, order(5));
        assert_ne!(a, order(6));
        assert_eq!(a.len(), 2 * 2 * 45);
    }

    /// Per-trial pooling: every run of `group` windows is one trial's, no window repeats
    /// within an epoch, and only the remainder of each trial sits out.
    #[test]
    fn grouped_batches_hold_runs_of_one_trial() {
        let spec = WindowSpec { history: 4, horizon: 2, stride: 1 };
        let trials = Arc::new(vec![series(50, 1), series(30, 2), series(9, 3)]);
        let norm = Normalizer { mean: [0.0; 8], std: [1.0; 8] };
        let g = 4;
        let batches: Vec<Batch> =
            BatchStream::spawn_grouped(trials.clone(), spec, norm, (3, g), 1, 7, 2).collect();
        let picks: Vec<u32> = batches.iter().flat_map(|b| b.trial.clone()).collect();
        // 45, 25 and 4 windows: 11 + 6 + 1 runs.
        assert_eq!(group_count(&trials, &spec, g), 18);
        assert_eq!(picks.len(), 18 * g);
        assert!(batches.iter().all(|b| b.size % g == 0));
        for run in picks.chunks(g) {
            assert!(run.iter().all(|&t| t == run[0]), "a run mixes trials: {run:?}");
        }
        let per: Vec<usize> = (0..3).map(|t| picks.iter().filter(|&&x| x == t).count()).collect();
        assert_eq!(per, [44, 24, 4]);
        let hist: std::collections::HashSet<Vec<u32>> = batches
            .iter()
            .flat_map(|b| b.history.chunks(4 * 8).map(|h| h.iter().map(|x| x.to_bits()).collect()))
            .collect();
        assert_eq!(hist.len(), picks.len(), "a window was drawn twice");
    }

    #[test]
    fn deltas_integrate_back_to_poses() {
        // The trial → rows path keeps f64 deltas exact enough: rebuild poses.
        let poses: Vec<Pose> = (0..400)
            .map(|k| {
                let t = k as f64 * 0.05;
                [
                    100.0 + 5.0 * t,
                    3.0 * (0.2 * t).sin(),
                    0.0,
                    0.01,
                    -0.02,
                    crate::data::pose::wrap_angle(0.4 * t),
                ]
            })
            .collect();
        let ds = crate::data::pose::deltas(&poses);
        let back = rollout(&poses[0], &ds);
        let worst =
            poses.iter().zip(&back).map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1])).fold(0.0, f64::max);
        assert!(worst < 1e-4, "{worst}");
    }
}
