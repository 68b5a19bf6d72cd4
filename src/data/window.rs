//! Samples of docs/data.md, "Conventions" cut from trials: at time t the history rows t−H … t−1 of
//! (delta, cmd), the future commands t … t+P−1 and the target deltas t … t+P−1 (each
//! future command drives its own target). Splits are by trial, seeded; normalisation
//! statistics come from the training split only. A trial ends at a watchdog reset, so
//! windows, which never leave their trial, never cross one.
use super::pose::deltas;
use super::schema::DamageClass;
use super::shard::TrialData;
use crate::rng::SplitMix64;
use serde::{Deserialize, Serialize};

/// A pose delta `[dx, dy, dz, droll, dpitch, dyaw]` (docs/data.md): the model's output.
pub const POSE_DIM: usize = 6;
/// A command `[v, ω]`.
pub const CMD_DIM: usize = 2;
/// D = 8 input channels: the 6 pose deltas, then the 2 commands.
pub const CHANNELS: usize = POSE_DIM + CMD_DIM;

/// One trial as model-ready columns (f64 deltas computed, stored as f32).
#[derive(Clone, Debug)]
pub struct TrialSeries {
    pub trial_id: String,
    pub class: DamageClass,
    pub description: String,
    /// The producer's structured health state (shard `health`; paraphrases are made from it).
    pub health: serde_json::Value,
    /// Row k = (delta_k, cmd_k), k = 0 … N−2.
    pub rows: Vec<[f32; CHANNELS]>,
    /// World pose s_k, k = 0 … N−1 (physical errors integrate from s_t).
    pub poses: Vec<[f64; 6]>,
    /// Damage that struck mid-drive: `description` holds from row `onset.row` on.
    pub onset: Option<TrialOnset>,
}

/// A trial's onset on its rows: row `row` (the step from pose `row` to the next) is the
/// first damaged motion; before it the monitor said `description_before`.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialOnset {
    pub row: usize,
    pub description_before: String,
    /// The structured health state before the onset (shard `onset.health_before`).
    pub health_before: serde_json::Value,
}

impl TrialSeries {
    /// What the health monitor says at row `k`: the description before the onset, then
    /// the damaged one (always the latter for a trial damaged from its start).
    pub fn description_at(&self, k: usize) -> &str {
        match &self.onset {
            Some(o) if k < o.row => &o.description_before,
            _ => &self.description,
        }
    }

    pub fn from_trial(t: &TrialData) -> Self {
        let rows = deltas(&t.poses)
            .iter()
            .zip(&t.cmds)
            .map(|(d, c)| {
                let mut r = [0.0f32; CHANNELS];
                for i in 0..6 {
                    r[i] = d[i] as f32;
                }
                r[6] = c[0] as f32;
                r[7] = c[1] as f32;
                r
            })
            .collect();
        Self {
            trial_id: t.meta.trial_id.clone(),
            class: t.meta.damage_class,
            description: t.meta.description.clone(),
            health: t.meta.health.clone(),
            rows,
            poses: t.poses.clone(),
            onset: t.meta.onset.as_ref().map(|o| TrialOnset {
                row: (o.onset_s * t.meta.rate_hz).round() as usize,
                description_before: o.description_before.clone(),
                health_before: o.health_before.clone(),
            }),
        }
    }
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub struct WindowSpec {
    /// History length H (steps).
    pub history: usize,
    /// Horizon P (steps).
    pub horizon: usize,
    pub stride: usize,
}

impl WindowSpec {
    /// Start times t of every window of a trial with `rows` rows.
    pub fn starts(&self, rows: usize) -> impl Iterator<Item = usize> + '_ {
        let last = rows.saturating_sub(self.horizon); // t + P − 1 ≤ rows − 1
        (self.history..=last).step_by(self.stride.max(1)).filter(move |&t| t + self.horizon <= rows)
    }
}

/// Per-channel z-score statistics (6 deltas, 2 commands).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Normalizer {
    pub mean: [f64; CHANNELS],
    pub std: [f64; CHANNELS],
}

impl Normalizer {
    /// Statistics over every row of `trials` (the training split).
    pub fn fit(trials: &[&TrialSeries]) -> Self {
        let mut n = 0f64;
        let mut sum = [0f64; CHANNELS];
        let mut sq = [0f64; CHANNELS];
        for t in trials {
            for r in &t.rows {
                n += 1.0;
                for c in 0..CHANNELS {
                    sum[c] += r[c] as f64;
                    sq[c] += (r[c] as f64).powi(2);
                }
            }
        }
        let mean = sum.map(|s| s / n.max(1.0));
        let mut std = [1.0; CHANNELS];
        for c in 0..CHANNELS {
            let var = sq[c] / n.max(1.0) - mean[c] * mean[c];
            // A constant channel (e.g. dz on flat ground) must not divide by ~0.
            std[c] = var.max(0.0).sqrt().max(1e-6);
        }
        Self { mean, std }
    }

    /// What a stored normaliser must be to be used: finite means, finite positive stds
    /// (`fit` never writes less than 1e-6). The error names the channel.
    pub fn check(&self) -> std::result::Result<(), String> {
        for c in 0..CHANNELS {
            let (m, s) = (self.mean[c], self.std[c]);
            if !m.is_finite() || !s.is_finite() || s <= 0.0 {
                return Err(format!(
                    "channel {c} has mean {m} and std {s}; a std must be finite and above 0 \
                     (the run's statistics are corrupt: retrain or restore the file)"
                ));
            }
        }
        Ok(())
    }

    pub fn apply(&self, c: usize, x: f32) -> f32 {
        ((x as f64 - self.mean[c]) / self.std[c]) as f32
    }
}

/// Trial-disjoint split: each trial goes to train / validation / test by a seeded
/// shuffle of trial ids (`fractions` = (validation, test)).
pub fn split_trials(
    ids: &[String],
    fractions: (f64, f64),
    seed: u64,
) -> (Vec<usize>, Vec<usize>, Vec<usize>) {
    let mut order: Vec<usize> = (0..ids.len()).collect();
    // Sort by id first so the split does not depend on file read order.
    order.sort_by(|&a, &b| ids[a].cmp(&ids[b]));
    let mut rng = SplitMix64(seed);
    for i in (1..order.len()).rev() {
        order.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    let n = ids.len();
    let n_val = (n as f64 * fractions.0).round() as usize;
    let n_test = (n as f64 * fractions.1).round() as usize;
    let val = order[..n_val].to_vec();
    let test = order[n_val..n_val + n_test].to_vec();
    let train = order[n_val + n_test..].to_vec();
    (train, val, test)
}

/// A batch of B windows, normalised, contiguous f32 in the model's layouts.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// `[B, H, 8]`.
    pub history: Vec<f32>,
    /// `[B, P, 2]`.
    pub future_cmds: Vec<f32>,
    /// `[B, P, 6]`.
    pub targets: Vec<f32>,
    /// Per window: index into the window set's trials (descriptions, labels).
    pub trial: Vec<u32>,
    /// Per window: the row of the per-trial text vectors it is paired with: `trial`, or
    /// with paraphrase augmentation the epoch's draw among the trial's descriptions.
    pub text: Vec<u32>,
    pub size: usize,
}

/// Fill `b` with the windows `(trial, t)` of `picks`.
pub fn assemble(
    trials: &[TrialSeries],
    picks: &[(u32, u32)],
    spec: &WindowSpec,
    norm: &Normalizer,
    b: &mut Batch,
) {
    let (h, p) = (spec.history, spec.horizon);
    b.history.clear();
    b.future_cmds.clear();
    b.targets.clear();
    b.trial.clear();
    b.text.clear();
    for &(ti, t) in picks {
        let rows = &trials[ti as usize].rows;
        let t = t as usize;
        for r in &rows[t - h..t] {
            b.history.extend((0..CHANNELS).map(|c| norm.apply(c, r[c])));
        }
        for r in &rows[t..t + p] {
            b.future_cmds.extend([norm.apply(6, r[6]), norm.apply(7, r[7])]);
            b.targets.extend((0..6).map(|c| norm.apply(c, r[c])));
        }
        b.trial.push(ti);
        b.text.push(ti);
    }
    b.size = picks.len();
}
