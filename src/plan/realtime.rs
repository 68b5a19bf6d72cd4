//! Planning latency in the loop (`zlik drive --realtime`; docs/experiments.md, "Latency
//! in the loop"). By default simulated time stands still while the planner thinks. In
//! real time, a plan takes its latency to compute. Meanwhile the car drives the previous
//! plan, shifted by the time that has passed (the receding-horizon shift), and the new plan
//! starts where the car will be when it is ready. A call that runs past the replanning
//! period delays the next one. Studies use a fixed latency per planner (`[drive.realtime]`),
//! so they stay deterministic; the measured wall time of each call is an opt-in.
use super::drive::Episode;
use crate::error::{Error, Result};
use crate::eval::stats::{bootstrap, p_text, RESAMPLES};
use crate::models::config::Check;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write;

/// `[drive.realtime]`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RealtimeConfig {
    /// One planning call's latency (ms) per learned planner, by its study run name
    /// (`zlik`, `clean`, `anycar`). The oracle always plans with time paused.
    pub latency_ms: BTreeMap<String, f64>,
}

impl RealtimeConfig {
    pub fn validate(&self) -> Result<()> {
        let c = Check("drive.realtime");
        for (k, v) in &self.latency_ms {
            c.at_least(&format!("latency_ms.{k}"), *v, 0.0)?;
        }
        Ok(())
    }

    /// The fixed latency (s) of `planner`, or an error naming the key to add.
    pub fn latency_s(&self, planner: &str) -> Result<f64> {
        self.latency_ms.get(planner).map(|ms| ms / 1e3).ok_or_else(|| Error::Config {
            field: format!("[drive.realtime.latency_ms] {planner}"),
            value: "absent".into(),
            allowed: format!(
                "the planner's latency in ms (`zlik bench plan --model {planner}` measures it); given: {}",
                self.latency_ms.keys().cloned().collect::<Vec<_>>().join(", ")
            ),
        })
    }
}

/// How long a planning call takes in simulated time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Latency {
    /// Simulated time stands still while the planner thinks (the default protocol).
    Paused,
    /// Every call takes this many seconds (deterministic).
    Fixed(f64),
    /// Every call takes its measured wall time.
    Measured,
}

impl Latency {
    /// Control steps (of `dt`) a call that took `wall_s` occupies: its plan is driven from
    /// the first step after it is ready.
    pub fn steps(self, wall_s: f64, dt: f64) -> usize {
        let s = match self {
            Latency::Paused => return 0,
            Latency::Fixed(s) => s,
            Latency::Measured => wall_s,
        };
        (s / dt - 1e-9).ceil().max(0.0) as usize
    }

    /// The latency an episode reports (ms): `None` when time stood still.
    pub fn reported_ms(self, measured_mean_ms: f64) -> Option<f64> {
        match self {
            Latency::Paused => None,
            Latency::Fixed(s) => Some(s * 1e3),
            Latency::Measured => Some(measured_mean_ms),
        }
    }
}

/// The `q`-quantile (0 … 1) of `xs`, nearest rank; NaN when empty.
pub fn quantile(xs: &[f64], q: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// The label of `model`'s real-time twin.
pub fn label(model: &str) -> String {
    format!("{model}, real time")
}

/// Per planner: every planning call's measured wall time (ms), p50 and p99, over all its
/// episodes in either mode.
pub fn latency_summary(episodes: &[Episode]) -> serde_json::Value {
    let mut calls: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    for e in episodes {
        calls.entry(e.model.as_str()).or_default().extend(&e.plan_ms_all);
    }
    let rows: serde_json::Map<String, serde_json::Value> = calls
        .into_iter()
        .map(|(m, v)| {
            let j = serde_json::json!({"calls": v.len(), "p50_ms": quantile(&v, 0.5), "p99_ms": quantile(&v, 0.99)});
            (m.to_string(), j)
        })
        .collect();
    serde_json::Value::Object(rows)
}

/// drive.md's section: each planner with time paused and in real time, over all classes,
/// and the paired CTE difference (real time − paused, same course and draw).
pub fn section(episodes: &[Episode], models: &[String]) -> String {
    let mut md = String::new();
    let paused: Vec<&String> = models.iter().filter(|m| models.contains(&label(m))).collect();
    if paused.is_empty() {
        return md;
    }
    let _ = writeln!(md, "## Latency in the loop\n");
    let _ = writeln!(
        md,
        "Each planner with simulated time paused while it plans, and in real time: the car drives the \
         previous plan, shifted, while the planner computes for its latency, and the new plan starts where the \
         car will be when it is ready. Latency: the fixed one applied (`[drive.realtime]`) or, measured, the \
         mean; wall p50 / p99: every planning call of that row on this machine. Paired Δ CTE: real time − \
         paused, same course and draw, with a seeded bootstrap 95% CI over the pairs and its two-sided p.\n"
    );
    let _ = writeln!(
        md,
        "| planner | mode | latency (ms) | wall p50 / p99 (ms) | mean CTE (m) | completed | off road | rolled | late plans | paired Δ CTE (m) [95% CI] |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|");
    for m in paused {
        let rt = label(m);
        for (name, mode) in [(m.as_str(), "paused"), (rt.as_str(), "real time")] {
            let es: Vec<&Episode> = episodes.iter().filter(|e| e.model == name).collect();
            let n = es.len().max(1) as f64;
            let calls: Vec<f64> = es.iter().flat_map(|e| e.plan_ms_all.iter().copied()).collect();
            let count = |f: &dyn Fn(&Episode) -> bool| es.iter().filter(|e| f(e)).count();
            let latency = es.iter().filter_map(|e| e.latency_ms).sum::<f64>() / n;
            let diff = if mode == "paused" {
                "".to_string()
            } else {
                let pairs: Vec<f64> = es
                    .iter()
                    .filter_map(|a| {
                        let b = episodes.iter().find(|b| {
                            b.model == *m && b.course == a.course && b.class == a.class && b.draw == a.draw
                        })?;
                        Some(a.mean_cte - b.mean_cte)
                    })
                    .collect();
                // Seeded by the planner's name, so a report is the same on every run.
                let (mean, lo, hi, p) = bootstrap(&pairs, RESAMPLES, crate::util::fnv1a(m.as_bytes()));
                format!("{mean:+.3} [{lo:+.3}, {hi:+.3}], p = {} ({} pairs)", p_text(p), pairs.len())
            };
            let _ = writeln!(
                md,
                "| {m} | {mode} | {} | {:.1} / {:.1} | {:.3} | {}/{} | {} | {} | {} | {diff} |",
                if mode == "paused" { "0".to_string() } else { format!("{latency:.0}") },
                quantile(&calls, 0.5),
                quantile(&calls, 0.99),
                es.iter().map(|e| e.mean_cte).sum::<f64>() / n,
                count(&|e| e.completed),
                es.len(),
                count(&|e| e.left_road),
                count(&|e| e.rolled_over),
                es.iter().map(|e| e.late_plans).sum::<usize>(),
            );
        }
    }
    let _ = writeln!(md);
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_rounds_up_to_whole_control_steps() {
        let dt = 0.05;
        assert_eq!(Latency::Paused.steps(9.0, dt), 0);
        assert_eq!(Latency::Fixed(0.0).steps(9.0, dt), 0);
        assert_eq!(Latency::Fixed(0.05).steps(9.0, dt), 1, "exactly one step");
        assert_eq!(Latency::Fixed(0.084).steps(0.0, dt), 2);
        assert_eq!(Latency::Measured.steps(0.101, dt), 3);
        assert_eq!(quantile(&[3.0, 1.0, 2.0, 4.0], 0.5), 2.0);
        assert_eq!(quantile(&[3.0, 1.0, 2.0, 4.0], 0.99), 4.0);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
