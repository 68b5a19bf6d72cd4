//! What the description buys in the loop (docs/experiments.md, "What the description
//! buys"): after the event (a strike, or a cold start's first MPPI step) ZLIK told the
//! truth is placed between `zlik-blind` (the same model without the text: what the
//! history alone tells) and the simulator oracle (the ceiling), with `zlik-health` (told
//! the true health vector) beside it.
//!
//! The unit of every test is a damage draw: the episodes of one (class, draw) on every
//! course share the draw, so they are averaged into one cluster value before
//! resampling. Pre-specified primary test: ZLIK-truth − `zlik-blind` on the post-event
//! mean CTE, damaged classes pooled; its Holm family is the class rows of that one
//! comparison. Fewer than 30 clusters: an exact sign-flip test (all 2ⁿ sign patterns
//! up to n = 20, else 2²⁰ seeded ones) gives the p-value; the CI is always the cluster
//! bootstrap's.
use super::drive::Episode;
use crate::data::schema::DamageClass;
use crate::eval::stats::{bootstrap, holm, p_text, RESAMPLES};
use crate::rng::SplitMix64;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write;

pub const TRUTH: &str = "zlik (true description)";
pub const BLIND: &str = "zlik-blind";
pub const HEALTH: &str = "zlik-health (true health)";
pub const ORACLE: &str = "oracle (simulator)";

/// The four planners a section places, by their drive.md labels.
#[derive(Clone, Debug)]
pub struct Roles {
    pub truth: String,
    pub blind: String,
    pub health: String,
    pub oracle: String,
}

impl Roles {
    /// Time paused while planning; `realtime`: the learned planners in real time, against
    /// the oracle (which always plans paused: it bounds what a model could do).
    pub fn new(realtime: bool) -> Self {
        let l = |m: &str| if realtime { super::realtime::label(m) } else { m.to_string() };
        Self { truth: l(TRUTH), blind: l(BLIND), health: l(HEALTH), oracle: ORACLE.into() }
    }
    fn all(&self) -> [&str; 4] {
        [&self.blind, &self.truth, &self.health, &self.oracle]
    }
}

/// Below this many clusters the p-value comes from the sign-flip test.
const SIGN_FLIP_BELOW: usize = 30;
/// Sign patterns enumerated exactly up to this many clusters.
const EXACT_UP_TO: usize = 20;

/// One paired comparison over draw clusters.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Clustered {
    pub a: String,
    pub b: String,
    pub a_mean: f64,
    pub b_mean: f64,
    /// Mean over clusters of (a − b): negative, `a` tracks closer.
    pub effect: f64,
    pub ci_low: f64,
    pub ci_high: f64,
    pub p_raw: f64,
    /// Holm over the family's rows (the primary comparison's classes), else = p_raw.
    pub p_value: f64,
    /// "sign-flip (exact)", "sign-flip (2^20 draws)" or "cluster bootstrap".
    pub test: String,
    pub clusters: usize,
}

/// A recovered share (blind − x) / (blind − oracle) with its cluster-bootstrap CI.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Share {
    pub of: String,
    pub share: f64,
    pub ci_low: f64,
    pub ci_high: f64,
    pub clusters: usize,
}

/// A row of the section: a class (or all damaged) and its tests.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Row {
    pub class: String,
    /// Post-event mean CTE (m) per planner over the struck episodes.
    pub post_mean_cte: BTreeMap<String, f64>,
    /// Failures (off road, rolled over) inside the post-event window, as a fraction.
    pub failed: BTreeMap<String, f64>,
    /// `zlik-blind` − oracle: the headroom.
    pub headroom: Option<Clustered>,
    /// ZLIK-truth − `zlik-blind`: the primary test.
    pub primary: Option<Clustered>,
    /// `zlik-health` − `zlik-blind`.
    pub health: Option<Clustered>,
    pub recovered: Vec<Share>,
}

/// (class, draw) → planner → its post-event mean CTE, averaged over courses.
type Clusters = BTreeMap<(DamageClass, usize), BTreeMap<String, f64>>;

/// Per (class, draw) cluster, the mean over courses of planner `m`'s post-event mean
/// CTE, for the clusters every planner in `need` was struck in.
fn clusters(episodes: &[Episode], classes: &[DamageClass], need: &[&str]) -> Clusters {
    let mut sum: BTreeMap<(DamageClass, usize), BTreeMap<String, (f64, usize)>> = BTreeMap::new();
    for e in episodes.iter().filter(|e| classes.contains(&e.class) && need.contains(&e.model.as_str())) {
        if let Some(v) = e.post_mean_cte {
            let s = sum.entry((e.class, e.draw)).or_default().entry(e.model.clone()).or_default();
            *s = (s.0 + v, s.1 + 1);
        }
    }
    sum.into_iter()
        .filter(|(_, by)| {
            need.iter().all(|m| by.contains_key(*m)) && by.values().all(|v| v.1 == by[need[0]].1)
        })
        .map(|(k, by)| (k, by.into_iter().map(|(m, (s, n))| (m, s / n as f64)).collect()))
        .collect()
}

/// The two-sided p-value of the mean of `d` under random sign flips.
fn sign_flip(d: &[f64], seed: u64) -> (f64, String) {
    let n = d.len();
    let observed = d.iter().sum::<f64>().abs() - 1e-12;
    let flipped = |bits: u64| -> f64 {
        d.iter().enumerate().map(|(i, x)| if bits >> i & 1 == 1 { -x } else { *x }).sum::<f64>().abs()
    };
    if n <= EXACT_UP_TO {
        let total = 1u64 << n;
        let hits = (0..total).filter(|&b| flipped(b) >= observed).count();
        return (hits as f64 / total as f64, "sign-flip (exact)".into());
    }
    let draws = 1usize << 20;
    let mut rng = SplitMix64(seed);
    let hits = (0..draws)
        .filter(|_| {
            let s: f64 = d.iter().map(|x| if rng.next_u64() & 1 == 1 { -x } else { *x }).sum();
            s.abs() >= observed
        })
        .count();
    ((hits + 1) as f64 / (draws + 1) as f64, "sign-flip (2^20 draws)".into())
}

fn seed_of(label: &str, a: &str, b: &str) -> u64 {
    label.bytes().chain(a.bytes()).chain(b.bytes()).fold(11u64, |h, x| h.wrapping_mul(31) ^ x as u64)
}

fn compare(label: &str, cl: &Clusters, a: &str, b: &str) -> Option<Clustered> {
    let pairs: Vec<(f64, f64)> = cl.values().map(|by| (by[a], by[b])).collect();
    if pairs.is_empty() {
        return None;
    }
    let d: Vec<f64> = pairs.iter().map(|(x, y)| x - y).collect();
    let seed = seed_of(label, a, b);
    let (effect, lo, hi, p_boot) = bootstrap(&d, RESAMPLES, seed);
    let (p, test) = match d.len() < SIGN_FLIP_BELOW {
        true => sign_flip(&d, seed),
        false => (p_boot, "cluster bootstrap".into()),
    };
    let n = pairs.len() as f64;
    Some(Clustered {
        a: a.into(),
        b: b.into(),
        a_mean: pairs.iter().map(|x| x.0).sum::<f64>() / n,
        b_mean: pairs.iter().map(|x| x.1).sum::<f64>() / n,
        effect,
        ci_low: lo,
        ci_high: hi,
        p_raw: p,
        p_value: p,
        test,
        clusters: pairs.len(),
    })
}

/// (blind − x) / (blind − oracle) over the clusters, with a percentile CI from resampling
/// clusters (the ratio of resampled means).
fn share(label: &str, cl: &Clusters, r: &Roles, x: &str) -> Option<Share> {
    let (b, o) = (r.blind.as_str(), r.oracle.as_str());
    let v: Vec<(f64, f64)> = cl.values().map(|by| (by[b] - by[x], by[b] - by[o])).collect();
    let n = v.len();
    if n == 0 {
        return None;
    }
    let ratio = |idx: &mut dyn Iterator<Item = usize>| {
        let (mut num, mut den) = (0.0, 0.0);
        for i in idx {
            num += v[i].0;
            den += v[i].1;
        }
        num / den
    };
    let point = ratio(&mut (0..n));
    let mut rng = SplitMix64(seed_of(label, x, "share"));
    let mut r: Vec<f64> = (0..RESAMPLES)
        .map(|_| ratio(&mut (0..n).map(|_| (rng.next_u64() % n as u64) as usize)))
        .filter(|x| x.is_finite())
        .collect();
    r.sort_by(f64::total_cmp);
    let at =
        |q: f64| r.get(((q * (r.len().max(1) - 1) as f64).round()) as usize).copied().unwrap_or(f64::NAN);
    Some(Share { of: x.into(), share: point, ci_low: at(0.025), ci_high: at(0.975), clusters: n })
}

/// Every damaged class, then all of them pooled; `None` when the drive lacks the
/// blind control or the oracle, or no episode had an event (a pilot of those two alone
/// gets the headroom rows).
pub fn rows(episodes: &[Episode], classes: &[DamageClass], window_s: f64, r: &Roles) -> Option<Vec<Row>> {
    let has = |m: &str| episodes.iter().any(|e| e.model == m && e.post_mean_cte.is_some());
    if !(has(&r.blind) && has(&r.oracle)) {
        return None;
    }
    let damaged: Vec<DamageClass> = classes.iter().copied().filter(|c| *c != DamageClass::None).collect();
    let planners: Vec<&str> = r.all().into_iter().filter(|m| has(m)).collect();
    let (truth, blind, health, oracle) =
        (r.truth.as_str(), r.blind.as_str(), r.health.as_str(), r.oracle.as_str());
    let mut out = vec![];
    let groups = damaged
        .iter()
        .map(|c| (c.name().to_string(), vec![*c]))
        .chain([("all damaged".into(), damaged.clone())]);
    for (label, of) in groups {
        let cl = clusters(episodes, &of, &planners);
        let struck: Vec<&Episode> =
            episodes.iter().filter(|e| of.contains(&e.class) && e.post_mean_cte.is_some()).collect();
        let mut post = BTreeMap::new();
        let mut failed = BTreeMap::new();
        for m in &planners {
            let es: Vec<&&Episode> = struck.iter().filter(|e| e.model == *m).collect();
            let n = es.len().max(1) as f64;
            post.insert(m.to_string(), es.iter().filter_map(|e| e.post_mean_cte).sum::<f64>() / n);
            let t0 = |e: &Episode| e.onset_s.unwrap_or(f64::INFINITY);
            let fails =
                es.iter().filter(|e| (e.left_road || e.rolled_over) && e.time_s <= t0(e) + window_s + 1e-9);
            failed.insert(m.to_string(), fails.count() as f64 / n);
        }
        out.push(Row {
            class: label.clone(),
            post_mean_cte: post,
            failed,
            headroom: compare(&label, &cl, blind, oracle),
            primary: planners.contains(&truth).then(|| compare(&label, &cl, truth, blind)).flatten(),
            health: planners.contains(&health).then(|| compare(&label, &cl, health, blind)).flatten(),
            recovered: [truth, health]
                .iter()
                .filter(|m| planners.contains(m))
                .filter_map(|m| share(&label, &cl, r, m))
                .collect(),
        });
    }
    // The primary test's Holm family: its class rows (the pooled row is the test itself).
    let classes_p: Vec<f64> =
        out[..out.len() - 1].iter().map(|r| r.primary.as_ref().map_or(1.0, |c| c.p_raw)).collect();
    for (r, p) in out.iter_mut().zip(holm(&classes_p)) {
        if let Some(c) = &mut r.primary {
            c.p_value = p;
        }
    }
    Some(out)
}

fn mm(x: f64) -> String {
    format!("{:+.1}", x * 1e3)
}

/// drive.md's section.
pub fn section(rows: &[Row], window_s: f64, r: &Roles) -> String {
    let mut md = String::new();
    let when = if r.truth == TRUTH { "" } else { ", in real time" };
    let _ = writeln!(md, "## What the description buys: the {window_s} s after the event{when}\n");
    let _ = writeln!(md, "Post-event mean CTE (m) and failures in the window (off road or rolled) per planner; `zlik-blind` is ZLIK without the text, the oracle the ceiling. Tests pair draws (a draw's episodes on every course are one cluster); Δ in mm, 95 % cluster-bootstrap CI; p from a sign-flip test under 30 clusters (every sign pattern up to 20, else 2^20 seeded ones), else the cluster bootstrap. Primary: ZLIK-truth − `zlik-blind`, all damaged (its class rows Holm-corrected). Recovered: the share of the `zlik-blind` → oracle gap a planner closes.\n");
    let names = r.all();
    let _ = writeln!(md, "| class | {} | headroom: blind − oracle | primary: truth − blind | health − blind | recovered (truth; health) |", names.join(" | "));
    let _ = writeln!(md, "|---|{}---|---|---|---|", "---|".repeat(names.len()));
    let test = |c: &Option<Clustered>| match c {
        Some(c) => format!(
            "{} [{}, {}], p {} ({})",
            mm(c.effect),
            mm(c.ci_low),
            mm(c.ci_high),
            p_text(c.p_value),
            c.clusters
        ),
        None => "—".into(),
    };
    for r in rows {
        let cells: Vec<String> = names
            .iter()
            .map(|m| match (r.post_mean_cte.get(*m), r.failed.get(*m)) {
                (Some(c), Some(f)) => format!("{c:.3}, {:.0} % failed", f * 100.0),
                _ => "—".into(),
            })
            .collect();
        let shares: Vec<String> = r
            .recovered
            .iter()
            .map(|s| format!("{:.0} % [{:.0}, {:.0}]", s.share * 100.0, s.ci_low * 100.0, s.ci_high * 100.0))
            .collect();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} |",
            r.class,
            cells.join(" | "),
            test(&r.headroom),
            test(&r.primary),
            test(&r.health),
            shares.join("; ")
        );
    }
    let _ = writeln!(md);
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sign_flip_test_is_exact_on_small_samples() {
        // Four positive differences: only the two all-same-sign patterns are as extreme.
        let (p, how) = sign_flip(&[1.0, 2.0, 3.0, 4.0], 1);
        assert_eq!((p, how.as_str()), (2.0 / 16.0, "sign-flip (exact)"));
        let (p, _) = sign_flip(&[1.0, -1.0, 1.0, -1.0], 1);
        assert_eq!(p, 1.0);
        let d: Vec<f64> = (0..24).map(|i| 1.0 + i as f64 * 0.1).collect();
        let (p, how) = sign_flip(&d, 1);
        assert!(p < 1e-4 && how.contains("2^20"), "{p} {how}");
    }

    fn ep(model: &str, course: &str, class: DamageClass, draw: usize, post: f64) -> Episode {
        let st = crate::plan::drive::EpisodeStats {
            onset_step: Some(60),
            post_cte_sum: post * 60.0,
            post_n: 60,
            n: 100,
            completed: true,
            ..Default::default()
        };
        let paused = crate::plan::realtime::Latency::Paused;
        Episode::new(model.into(), course, class, draw, None, st, vec![], paused)
    }

    /// Episodes of one draw on two courses are one cluster; a planner half way between
    /// blind and oracle recovers half the gap; the primary test sees the difference.
    #[test]
    fn draws_are_clusters_and_the_recovered_share_is_the_gap_closed() {
        let c = DamageClass::TirePuncture;
        let mut es = vec![];
        for draw in 0..6 {
            for (k, course) in ["a", "b"].iter().enumerate() {
                let noise = 0.001 * (draw as f64) + 0.002 * k as f64;
                es.push(ep(BLIND, course, c, draw, 0.05 + noise));
                es.push(ep(TRUTH, course, c, draw, 0.03 + noise));
                es.push(ep(ORACLE, course, c, draw, 0.01 + noise));
            }
        }
        let paused = Roles::new(false);
        let rows = rows(&es, &[DamageClass::None, c], 3.0, &paused).expect("rows");
        assert_eq!(rows.len(), 2, "the class and all damaged");
        let all = &rows[1];
        let primary = all.primary.as_ref().unwrap();
        assert_eq!(primary.clusters, 6, "6 draws, not 12 episodes");
        assert!((primary.effect + 0.02).abs() < 1e-12 && primary.test == "sign-flip (exact)");
        assert!((primary.p_raw - 2.0 / 64.0).abs() < 1e-12, "{}", primary.p_raw);
        let s = &all.recovered[0];
        assert!((s.share - 0.5).abs() < 1e-9 && s.ci_low <= 0.5 && s.ci_high >= 0.5, "{s:?}");
        assert!((all.headroom.as_ref().unwrap().effect - 0.04).abs() < 1e-12);
        assert!(section(&rows, 3.0, &paused).contains("| all damaged |"));
        // Without the blind control there is nothing to place ZLIK between.
        let no_blind: Vec<Episode> = es.into_iter().filter(|e| e.model != BLIND).collect();
        assert!(super::rows(&no_blind, &[c], 3.0, &paused).is_none());
        assert!(super::rows(&no_blind, &[c], 3.0, &Roles::new(true)).is_none(), "no real-time episodes");
    }
}
