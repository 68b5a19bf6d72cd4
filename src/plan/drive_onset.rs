//! Closed loop with a mid-course onset (docs/experiments.md, "Damage onset"): the car
//! drives healthy, the damage strikes `lead_m` before the course's first demanding
//! section (a corner, the lane change), and the health monitor's sentence reaches the
//! planner `announce_delay_s` later. Each episode is scored over the `window_s` after
//! the strike as well as over the whole course; ZLIK told the truth is compared with
//! every other planner, episode pair by episode pair (a paired bootstrap, Holm over the
//! rivals).
use super::course::Course;
use super::drive::Episode;
use crate::data::schema::DamageClass;
use crate::data::RATE_HZ;
use crate::error::{Error, Result};
use crate::eval::stats::{bootstrap, holm, p_text, RESAMPLES};
use crate::sim::damage::{draw_transition, Health, Onset};
use serde::{Deserialize, Serialize};
use std::fmt::Write;

/// `[drive.onset]` of a drive config.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DriveOnset {
    /// Metres of course before the first demanding section where the damage strikes.
    pub lead_m: f64,
    /// Seconds from the strike until the planner is told the damaged sentence; negative:
    /// the monitor speaks that long (at the course speed) before the damage strikes.
    #[serde(default)]
    pub announce_delay_s: f64,
    /// Seconds after the strike that the post-onset metrics cover.
    #[serde(default = "default_window")]
    pub window_s: f64,
}

fn default_window() -> f64 {
    3.0
}

impl DriveOnset {
    pub fn validate(&self) -> Result<()> {
        let finite_at_least = |field: &str, v: f64, min: f64, strict: bool| {
            let ok = v.is_finite() && if strict { v > min } else { v >= min };
            if ok {
                return Ok(());
            }
            Err(Error::Config {
                field: format!("[drive.onset] {field}"),
                value: v.to_string(),
                allowed: format!("a finite number {} {min}", if strict { ">" } else { ">=" }),
            })
        };
        finite_at_least("lead_m", self.lead_m, 0.0, true)?;
        finite_at_least("announce_delay_s", self.announce_delay_s, -60.0, false)?;
        finite_at_least("window_s", self.window_s, 0.0, true)
    }
}

/// The post-event window of a cold start (no `[drive.onset]`): 3 s.
pub const COLD_WINDOW_STEPS: usize = 3 * RATE_HZ as usize;

/// When the planner is told the damaged sentence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Announce {
    /// This many steps after the strike.
    After(usize),
    /// When the car reaches this arc length (m), before the strike.
    AheadAt(f64),
}

/// One episode's onset: where it strikes and how the damage arrives.
#[derive(Clone, Debug)]
pub struct EpisodeOnset {
    pub at_m: f64,
    pub transition: Onset,
    pub announce: Announce,
    pub window_steps: usize,
}

/// Where and how the damage of draw `seed` strikes on `course`; a named error when the
/// course has no demanding section, the strike would fall in the warm-up, or the
/// announcement would come after the episode's time limit.
pub fn place(
    o: &DriveOnset,
    warmup_m: f64,
    course: &Course,
    health: &Health,
    seed: u64,
    limit_s: f64,
) -> Result<EpisodeOnset> {
    let problem = |why: String| Error::Input {
        op: "drive",
        problem: format!("[drive.onset] on course {}: {why}", course.name),
    };
    let Some(demanding) = course.demanding_from_m() else {
        return Err(problem("it has no corner or lane change to strike before; use another course".into()));
    };
    let at_m = demanding - o.lead_m;
    if at_m <= warmup_m {
        return Err(problem(format!(
            "lead_m = {} puts the strike at {at_m:.1} m, inside the warm-up (it ends at {warmup_m:.1} m) (the demanding section starts at {demanding:.1} m)",
            o.lead_m
        )));
    }
    let announced_s = at_m / course.speed + o.announce_delay_s;
    if announced_s >= limit_s {
        return Err(problem(format!(
            "announce_delay_s = {} announces the damage at about {announced_s:.1} s, after the episode's {limit_s:.1} s limit",
            o.announce_delay_s
        )));
    }
    let announce = match o.announce_delay_s {
        d if d >= 0.0 => Announce::After((d * RATE_HZ).round() as usize),
        d => {
            let ahead_m = at_m + d * course.speed;
            if ahead_m <= warmup_m {
                return Err(problem(format!(
                    "announce_delay_s = {d} announces at {ahead_m:.1} m, inside the warm-up (it ends at {warmup_m:.1} m); \
                     give a later strike (smaller lead_m) or a shorter lead of the announcement"
                )));
            }
            Announce::AheadAt(ahead_m)
        }
    };
    let mut rng = crate::rng::SplitMix64(seed ^ 0x0A5E_7000_0000_0002);
    Ok(EpisodeOnset {
        at_m,
        transition: draw_transition(health, &mut rng),
        announce,
        window_steps: (o.window_s * RATE_HZ).round().max(1.0) as usize,
    })
}

/// A paired comparison of the first model with one rival on one metric.
struct Paired {
    rival: String,
    a: f64,
    b: f64,
    effect: f64,
    ci: (f64, f64),
    p_raw: f64,
    pairs: usize,
}

/// Per (course, class, draw) pair: `metric` of the first model minus the rival's.
fn pairs(
    episodes: &[Episode],
    first: &str,
    rival: &str,
    metric: &dyn Fn(&Episode) -> f64,
) -> Vec<(f64, f64)> {
    let struck = |e: &&Episode| e.onset_s.is_some();
    episodes
        .iter()
        .filter(|e| e.model == first)
        .filter(struck)
        .filter_map(|a| {
            let same =
                |b: &&Episode| (b.course.as_str(), b.class, b.draw) == (a.course.as_str(), a.class, a.draw);
            let b = episodes.iter().filter(|e| e.model == rival).filter(struck).find(same)?;
            Some((metric(a), metric(b)))
        })
        .collect()
}

/// The onset section of drive.md: per damaged class and over all of them, ZLIK told the
/// truth against each other planner on the post-onset mean CTE, with a paired bootstrap
/// CI and Holm-corrected p over the rivals of each row; the window's exits and
/// rollovers, and completion over the whole course.
pub fn section(episodes: &[Episode], classes: &[DamageClass], models: &[String], o: &DriveOnset) -> String {
    let mut md = String::new();
    let Some(first) = models.first() else { return md };
    let _ = writeln!(md, "## Damage onset: the {} s after the strike\n", o.window_s);
    let _ = writeln!(md, "The car drives healthy; the damage strikes {} m before the course's first corner or lane change (a puncture deflates over 0.3–1 s, a suspension collapses over 0.1–0.3 s, a shaft snaps at once) and the planner is told {} s later. Post-onset mean CTE per model (m), failures inside the window (off road or rolled), completions over the course:\n", o.lead_m, o.announce_delay_s);
    let _ = writeln!(md, "| class | model | struck | post-onset mean CTE | post-onset max CTE | failed in window | completed |\n|---|---|---|---|---|---|---|");
    let in_window = |e: &Episode| {
        let t0 = e.onset_s.unwrap_or(f64::INFINITY);
        (e.left_road || e.rolled_over) && e.time_s <= t0 + o.window_s + 1e-9
    };
    for &class in classes {
        for m in models {
            let all: Vec<&Episode> = episodes.iter().filter(|e| e.class == class && &e.model == m).collect();
            if all.is_empty() {
                continue;
            }
            // An episode that fails before the strike point is never struck: it counts
            // in `struck` and `completed`, not in the post-onset means.
            let es: Vec<&Episode> = all.iter().copied().filter(|e| e.onset_s.is_some()).collect();
            let (mean, max) = if es.is_empty() {
                ("—".to_string(), "—".to_string())
            } else {
                let n = es.len() as f64;
                (
                    format!("{:.3}", es.iter().filter_map(|e| e.post_mean_cte).sum::<f64>() / n),
                    format!("{:.3}", es.iter().filter_map(|e| e.post_max_cte).fold(0.0, f64::max)),
                )
            };
            let _ = writeln!(
                md,
                "| {} | {m} | {}/{} | {mean} | {max} | {}/{} | {}/{} |",
                class.name(),
                es.len(),
                all.len(),
                es.iter().filter(|e| in_window(e)).count(),
                es.len(),
                all.iter().filter(|e| e.completed).count(),
                all.len()
            );
        }
    }
    let _ = writeln!(md, "\nPaired: {first} against each planner on the post-onset mean CTE (Δ = its − the rival's, m; negative: {first} tracks closer; 95 % bootstrap CI over episode pairs; p Holm-corrected over the rivals of each row):\n");
    let _ = writeln!(
        md,
        "| class | rival | {first} | rival | Δ | 95 % CI | p | pairs |\n|---|---|---|---|---|---|---|---|"
    );
    let damaged: Vec<DamageClass> = classes.iter().copied().filter(|c| *c != DamageClass::None).collect();
    let rows: Vec<(String, Vec<DamageClass>)> = damaged
        .iter()
        .map(|c| (c.name().to_string(), vec![*c]))
        .chain([("all damaged".to_string(), damaged.clone())])
        .collect();
    for (label, of_classes) in rows {
        let subset: Vec<Episode> =
            episodes.iter().filter(|e| of_classes.contains(&e.class)).cloned().collect();
        let mut row: Vec<Paired> = models[1..]
            .iter()
            .map(|rival| {
                let v = pairs(&subset, first, rival, &|e| e.post_mean_cte.unwrap_or(f64::NAN));
                let d: Vec<f64> = v.iter().map(|(a, b)| a - b).collect();
                let seed =
                    label.bytes().chain(rival.bytes()).fold(7u64, |h, b| h.wrapping_mul(31) ^ b as u64);
                let (effect, lo, hi, p) = bootstrap(&d, RESAMPLES, seed);
                let n = v.len().max(1) as f64;
                Paired {
                    rival: rival.clone(),
                    a: v.iter().map(|x| x.0).sum::<f64>() / n,
                    b: v.iter().map(|x| x.1).sum::<f64>() / n,
                    effect,
                    ci: (lo, hi),
                    p_raw: p,
                    pairs: v.len(),
                }
            })
            .collect();
        let adjusted = holm(&row.iter().map(|r| r.p_raw).collect::<Vec<_>>());
        for (r, p) in row.iter_mut().zip(adjusted) {
            if r.pairs == 0 {
                let _ = writeln!(md, "| {label} | {} | — | — | — | — | — | 0 |", r.rival);
                continue;
            }
            let star = if p < 0.05 { " *" } else { "" };
            let _ = writeln!(
                md,
                "| {label} | {} | {:.3} | {:.3} | {:+.4} | [{:+.4}, {:+.4}] | {}{star} | {} |",
                r.rival,
                r.a,
                r.b,
                r.effect,
                r.ci.0,
                r.ci.1,
                p_text(p),
                r.pairs
            );
        }
    }
    let _ = writeln!(md);
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::drive::{episode, warmup_end_m, DriveFile, EpisodeStats, Planner};
    use crate::plan::realtime::Latency;
    use crate::sim::damage::draw;
    use crate::sim::vehicle::VehicleConfig;

    fn tiny() -> (DriveFile, VehicleConfig) {
        (DriveFile::load_named("drive-onset-tiny").unwrap(), VehicleConfig::builtin("test_fwd").unwrap())
    }

    #[test]
    fn impossible_onsets_are_named_before_anything_drives() {
        let e =
            DriveFile::parse("base = \"drive-onset\"\n[drive.onset]\nannounce_delay_s = -100\n", "x.toml");
        assert!(e.unwrap_err().to_string().contains("announce_delay_s"));
        let (f, car) = tiny();
        let o = f.drive.onset.clone().unwrap();
        let health = draw(DamageClass::BrokenAxle, car.drivetrain, &mut crate::rng::SplitMix64(1));
        let corner = Course::builtin("corner", 7.0, 1.0).unwrap();
        let warmup_m = warmup_end_m(&f.drive, &car, &corner);
        let straight = Course::builtin("straight", 7.0, 1.0).unwrap();
        let e = place(&o, warmup_m, &straight, &health, 1, 20.0).unwrap_err().to_string();
        assert!(e.contains("straight") && e.contains("no corner or lane change"), "{e}");
        let e = place(&DriveOnset { lead_m: 25.0, ..o.clone() }, warmup_m, &corner, &health, 1, 20.0);
        assert!(e.unwrap_err().to_string().contains("inside the warm-up"));
        let e =
            place(&DriveOnset { announce_delay_s: 30.0, ..o.clone() }, warmup_m, &corner, &health, 1, 20.0);
        assert!(e.unwrap_err().to_string().contains("after the episode's 20.0 s limit"));
        assert!(place(&o, warmup_m, &corner, &health, 1, 20.0).is_ok());
        let early = DriveOnset { announce_delay_s: -5.0, ..o.clone() };
        let e = place(&early, warmup_m, &corner, &health, 1, 20.0).unwrap_err().to_string();
        assert!(e.contains("announce_delay_s = -5") && e.contains("inside the warm-up"), "{e}");
    }

    /// Told in advance, the planner hears the damaged sentence before the strike, at the
    /// arc length the delay puts it; told at the strike, on its step; and the car is the
    /// same either way (only what the planner hears moves).
    #[test]
    fn a_pre_announced_onset_is_told_before_the_damage_strikes() {
        let (f, car) = tiny();
        let course = Course::builtin("corner", 7.0, 1.0).unwrap();
        let health = draw(DamageClass::TirePuncture, car.drivetrain, &mut crate::rng::SplitMix64(2));
        let warmup_m = warmup_end_m(&f.drive, &car, &course);
        let at = |delay: f64| {
            let o = DriveOnset { announce_delay_s: delay, ..f.drive.onset.clone().unwrap() };
            place(&o, warmup_m, &course, &health, 2, 8.0).unwrap()
        };
        let (told_at_strike, ahead) = (at(0.0), at(-0.5));
        assert_eq!(told_at_strike.announce, Announce::After(0));
        assert_eq!(ahead.announce, Announce::AheadAt(ahead.at_m - 0.5 * 7.0));
        let drive = |o: &EpisodeOnset| {
            episode(&f, &car, &course, &health, Planner::Oracle, 8.0, Some(o), Latency::Paused).unwrap()
        };
        let ((p0, s0), (p1, s1)) = (drive(&told_at_strike), drive(&ahead));
        assert_eq!(s0.announce_step, s0.onset_step);
        let (strike, told) = (s1.onset_step.unwrap(), s1.announce_step.unwrap());
        assert!(told + 7 <= strike && strike <= told + 13, "told at step {told}, struck at {strike}");
        assert_eq!(p0, p1, "the oracle reads no sentence: the same drive");
    }

    /// A cold start stands still through the warm-up (a standstill history), is damaged
    /// from its first step, and its post-event window starts when MPPI takes over.
    #[test]
    fn a_cold_start_waits_at_rest_and_scores_the_drive_away() {
        let (mut f, car) = tiny();
        f.drive.onset = None;
        f.drive.cold_start = true;
        let course = Course::builtin("corner", 7.0, 1.0).unwrap();
        let health = draw(DamageClass::TirePuncture, car.drivetrain, &mut crate::rng::SplitMix64(3));
        let (path, st) =
            episode(&f, &car, &course, &health, Planner::Oracle, 12.0, None, Latency::Paused).unwrap();
        let warmup = (f.drive.warmup_s * RATE_HZ) as usize;
        assert_eq!(st.onset_step, Some(warmup));
        let moved = |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
        assert!(
            moved(path[0], path[warmup - 1]) < 0.05,
            "moved {} m at rest",
            moved(path[0], path[warmup - 1])
        );
        assert!(moved(path[warmup], path[warmup + 40]) > 3.0, "MPPI drives it away");
        assert_eq!(st.post_n, COLD_WINDOW_STEPS);
        let both = "base = \"drive-onset\"\n[drive]\ncold_start = true\n";
        assert!(DriveFile::parse(both, "c.toml").unwrap_err().to_string().contains("cold_start"));
    }

    /// The oracle drives the same path as on the healthy car until the strike, bit for
    /// bit, and another one after it.
    #[test]
    fn an_episode_is_the_healthy_one_until_the_damage_strikes() {
        let (f, car) = tiny();
        let course = Course::builtin("corner", 7.0, 1.0).unwrap();
        let health = draw(DamageClass::BrokenAxle, car.drivetrain, &mut crate::rng::SplitMix64(4));
        let o = place(
            f.drive.onset.as_ref().unwrap(),
            warmup_end_m(&f.drive, &car, &course),
            &course,
            &health,
            4,
            8.0,
        )
        .unwrap();
        let (healthy, _) =
            episode(&f, &car, &course, &Health::default(), Planner::Oracle, 8.0, None, Latency::Paused)
                .unwrap();
        let (struck, st) =
            episode(&f, &car, &course, &health, Planner::Oracle, 8.0, Some(&o), Latency::Paused).unwrap();
        let k = st.onset_step.expect("struck");
        assert!(k >= (f.drive.warmup_s * RATE_HZ) as usize, "struck at step {k}, in the warm-up");
        assert_eq!(healthy[..k], struck[..k], "before the strike");
        assert_ne!(healthy[k + 5..k + 20], struck[k + 5..k + 20], "after the strike");
        assert_eq!(st.post_n, o.window_steps.min(struck.len() - k));
    }

    #[test]
    fn the_section_pairs_struck_episodes_and_counts_the_rest() {
        let o = DriveOnset { lead_m: 7.0, announce_delay_s: 0.0, window_s: 3.0 };
        let ep = |model: &str, draw: usize, post: Option<f64>| {
            let st = EpisodeStats {
                onset_step: post.map(|_| 60),
                post_cte_sum: post.unwrap_or(0.0) * 60.0,
                post_n: 60,
                n: 100,
                completed: true,
                ..Default::default()
            };
            Episode::new(
                model.into(),
                "corner",
                DamageClass::TirePuncture,
                draw,
                None,
                st,
                vec![],
                Latency::Paused,
            )
        };
        let mut episodes = vec![];
        for i in 0..6 {
            let base = 0.1 + 0.01 * i as f64;
            episodes.push(ep("a", i, Some(base)));
            episodes.push(ep("b", i, Some(base + 0.05)));
        }
        episodes.push(ep("a", 6, None));
        episodes.push(ep("b", 6, Some(0.2)));
        let md = section(&episodes, &[DamageClass::TirePuncture], &["a".into(), "b".into()], &o);
        assert!(md.contains("| tire_puncture | a | 6/7 | 0.125 |"), "{md}");
        assert!(md.contains("| tire_puncture | b | 0.125 | 0.175 | -0.0500 | [-0.0500, -0.0500] |"), "{md}");
        assert!(md.contains("| 6 |\n"), "{md}");
    }
}
