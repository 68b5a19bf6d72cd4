//! `zlik bench plan`: one planning call's rollouts (K command sequences from one state,
//! horizon T: ⌈T/P⌉ batched model calls plus the host-side window slides) with an
//! untrained model of a config's sizes (ZLIK unless `--model`); timing only.
use crate::data::window::{Normalizer, CHANNELS};
use crate::deploy::Predictor;
use crate::device::Device;
use crate::error::Result;
use crate::models::config::RunConfig;
use crate::models::{Model, ModelKind};
use crate::persist::Loaded;
use crate::plan::PlanState;
use crate::rng::SplitMix64;
use serde::Serialize;
use std::time::Instant;

#[derive(Serialize)]
pub struct PlanTime {
    pub k: usize,
    pub t: usize,
    pub model_calls: usize,
    /// Median wall time of one planning call (ms), the history encoded once for all K
    /// samples (`Predictor::shared_encoder`, what planners run).
    pub ms: f64,
    /// The same calls with the encoder run per sample (the path before), alternated
    /// with the shared ones in one run.
    pub per_sample_ms: f64,
}

/// Median of `reps` timed calls (after one untimed) per (K, T) and path, the two paths
/// alternating call by call.
pub fn time_plans(
    kind: ModelKind,
    cfg: &RunConfig,
    dev: &Device,
    ks: &[usize],
    ts: &[usize],
    reps: usize,
) -> Result<Vec<PlanTime>> {
    let model = Model::build(kind, cfg, 0, dev)?;
    let norm = Normalizer { mean: [0.0; CHANNELS], std: [1.0; CHANNELS] };
    let loaded = Loaded { kind, model, cfg: cfg.clone(), norm, meta: Default::default() };
    let mut p = Predictor::from_loaded(loaded, dev);
    let rng = &mut SplitMix64(1);
    let h = cfg.zlik.history;
    let history: Vec<f32> = (0..h * CHANNELS).map(|_| rng.normal() * 0.5).collect();
    // The kind's own conditioning width (z_x, or zlik-health's health vector).
    let z: Vec<f32> = (0..p.damage_dim()).map(|_| rng.normal() * 0.1).collect();
    let state = PlanState { history, pose: [0.0; 6] };
    let mut out = vec![];
    for &t in ts {
        for &k in ks {
            let cmds: Vec<f32> = (0..k * t * 2).map(|_| rng.normal()).collect();
            let mut times = [vec![], vec![]];
            for rep in 0..=reps.max(1) {
                for shared in [true, false] {
                    p.shared_encoder = shared;
                    let t0 = Instant::now();
                    p.rollouts(&state, &cmds, k, t, Some(&z))?;
                    if rep > 0 {
                        times[usize::from(!shared)].push(t0.elapsed().as_secs_f64() * 1e3);
                    }
                }
            }
            let median = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            let [mut a, mut b] = times;
            out.push(PlanTime {
                k,
                t,
                model_calls: t.div_ceil(cfg.zlik.horizon),
                ms: median(&mut a),
                per_sample_ms: median(&mut b),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    /// Every kind plans, each handed its own conditioning width.
    #[test]
    fn every_kind_times_a_planning_call() {
        let cfg = crate::models::config::load_named("tiny").unwrap();
        for kind in crate::models::ModelKind::ALL {
            let t = super::time_plans(kind, &cfg, &crate::device::Device::cpu(), &[4], &[2], 1)
                .unwrap_or_else(|e| panic!("{kind}: {e}"));
            assert!(t.len() == 1 && t[0].ms > 0.0, "{kind}");
        }
    }
}
