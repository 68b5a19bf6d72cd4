//! `zlik drive`: every model over the same matrix of courses × damage classes × draws,
//! each draw the same damage for every model (paired), then `drive.md`, `drive.json`
//! and one figure of the driven paths per class.
use super::course::Course;
use super::drive::{episode, DriveFile, Episode, Planner};
use super::realtime::Latency;
use crate::data::schema::DamageClass;
use crate::deploy::Predictor;
use crate::error::{Error, Result};
use crate::report::drive_plots::{driven_paths, DrivenRun};
use crate::rng::SplitMix64;
use crate::sim::damage::{draw, Health};
use crate::sim::describe::describe;
use crate::sim::vehicle::VehicleConfig;
use std::fmt::Write;
use std::path::Path;

/// Which description a damage-aware model is given.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Told {
    /// The true description of the draw.
    Truth,
    /// A healthy car's description, whatever the damage.
    NoDamage,
}

pub struct DriveModel<'a> {
    pub label: String,
    /// `None`: the simulator itself plans (the oracle).
    pub predictor: Option<&'a Predictor>,
    pub told: Told,
    /// Whether simulated time runs on while it plans.
    pub latency: Latency,
}

/// Seed of draw `i` of `class`: the same for every model.
fn draw_seed(seed: u64, class: DamageClass, i: usize) -> u64 {
    let mut r = SplitMix64(seed ^ (class as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ i as u64);
    r.next_u64()
}

/// Drive every model over the matrix; `progress(done, total)` after each episode.
pub fn run(f: &DriveFile, models: &[DriveModel], progress: &dyn Fn(usize, usize)) -> Result<DriveRun> {
    let d = &f.drive;
    let car = VehicleConfig::builtin(&d.vehicle)?;
    let scale = car.wheelbase_m / 2.9;
    for p in models.iter().filter_map(|m| m.predictor) {
        let h = p.history() as f64 / crate::data::RATE_HZ;
        if h > d.warmup_s + 1e-9 {
            return Err(Error::Config {
                field: "[drive] warmup_s".into(),
                value: d.warmup_s.to_string(),
                allowed: format!(">= {h} s, the H rows of history the models read"),
            });
        }
    }
    // Courses the car cannot drive are named before any simulation: a turn tighter than
    // the steering allows, or a speed the controller may not command.
    let min_turn = car.wheelbase_m / car.max_steer_rad.tan();
    for name in &d.courses {
        let c = Course::builtin(name, d.speed * scale.sqrt(), scale)?;
        if c.min_radius() < min_turn {
            return Err(Error::Input {
                op: "drive",
                problem: format!(
                    "course {name}: a {:.1} m turn, tighter than {}'s {min_turn:.1} m turning radius",
                    c.min_radius(),
                    d.vehicle
                ),
            });
        }
        if c.speed > f.mppi.v_max || c.speed < f.mppi.v_min {
            return Err(Error::Input {
                op: "drive",
                problem: format!("course {name}: speed {:.1} m/s is outside [mppi] v_min..v_max", c.speed),
            });
        }
    }
    let total = d.courses.len() * d.classes.len() * d.draws * models.len();
    let mut out = Vec::with_capacity(total);
    let mut references = vec![];
    for course_name in &d.courses {
        let course = Course::builtin(course_name, d.speed * scale.sqrt(), scale)?;
        let reference = healthy_reference(f, &car, &course)?;
        references.push(Reference { course: course_name.clone(), time_s: reference });
        let limit_s = d.time_factor * reference;
        let warmup_m = super::drive::warmup_end_m(d, &car, &course);
        for &class in &d.classes {
            for i in 0..d.draws {
                let s = draw_seed(d.seed, class, i);
                let health =
                    draw(class, car.drivetrain, &mut SplitMix64(s)).with_severity_floor(d.severity_min);
                let truth = describe(&health, s);
                let no_damage = Health::default();
                let healthy = describe(&no_damage, s);
                let onset = d
                    .onset
                    .as_ref()
                    .map(|o| super::drive_onset::place(o, warmup_m, &course, &health, s, limit_s))
                    .transpose()?;
                for m in models {
                    // With an onset the planner hears "no damage" until the monitor speaks.
                    let (description, announced) = match (m.told, &onset) {
                        (Told::Truth, None) => (truth.clone(), None),
                        (Told::Truth, Some(_)) => (healthy.clone(), Some(truth.clone())),
                        (Told::NoDamage, _) => (healthy.clone(), None),
                    };
                    let reads = m.predictor.is_some_and(|p| p.model.kind.takes_condition());
                    // The sentence, or for zlik-health the state it describes.
                    let state = |text: &String| if *text == truth { &health } else { &no_damage };
                    let condition = |text: &String| match m.predictor {
                        Some(p) if reads => p.condition(text, state(text)),
                        _ => Ok(None),
                    };
                    let z = condition(&description)?;
                    let z_announced = announced.as_ref().map(condition).transpose()?.flatten();
                    let planner = match m.predictor {
                        Some(predictor) => Planner::Learned {
                            predictor,
                            z: z.as_deref(),
                            z_announced: z_announced.as_deref(),
                        },
                        None => Planner::Oracle,
                    };
                    let (path, st) =
                        episode(f, &car, &course, &health, planner, limit_s, onset.as_ref(), m.latency)?;
                    let description = announced.unwrap_or(description);
                    out.push(Episode::new(
                        m.label.clone(),
                        course_name,
                        class,
                        i,
                        reads.then_some(description),
                        st,
                        path,
                        m.latency,
                    ));
                    progress(out.len(), total);
                }
            }
        }
    }
    Ok(DriveRun { references, episodes: out })
}

/// The time (s) the oracle takes on `course` with the healthy car: the yardstick of
/// completion. A controller that cannot finish even then is a config error.
pub fn healthy_reference(f: &DriveFile, car: &VehicleConfig, course: &Course) -> Result<f64> {
    let cap = f.drive.warmup_s + 3.0 * course.length() / course.speed;
    let (_, st) = episode(f, car, course, &Health::default(), Planner::Oracle, cap, None, Latency::Paused)?;
    if !st.completed {
        return Err(Error::Input {
            op: "drive",
            problem: format!(
                "course {}: the controller does not finish it on the healthy car even with the simulator as \
                 its model (stopped after {:.1} s, {}); retune [mppi] (`zlik drive --tune`)",
                course.name,
                st.time_s,
                if st.rolled_over {
                    "rolled over"
                } else if st.left_road {
                    "left the road"
                } else {
                    "out of time"
                }
            ),
        });
    }
    Ok(st.time_s)
}

/// The healthy oracle's time on one course.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Reference {
    pub course: String,
    pub time_s: f64,
}

/// Every episode of a drive, and the completion yardsticks.
pub struct DriveRun {
    pub references: Vec<Reference>,
    pub episodes: Vec<Episode>,
}

/// The learned planners of a drive study, in report order: (key in `[drive] planners`,
/// run label, label in drive.md, what it is told). The two controls bracket ZLIK:
/// `zlik-blind` reads no damage input at all, `zlik-health` the true health vector.
pub const PLANNERS: [(&str, &str, &str, Told); 6] = [
    ("zlik", "zlik", "zlik (true description)", Told::Truth),
    ("zlik-no-damage", "zlik", "zlik (\"no damage\")", Told::NoDamage),
    ("clean", "clean", "clean", Told::Truth),
    ("anycar", "anycar", "anycar (zero-shot)", Told::Truth),
    ("zlik-blind", "zlik-blind", "zlik-blind", Told::Truth),
    ("zlik-health", "zlik-health", "zlik-health (true health)", Told::Truth),
];

/// The simulator as the planner's model, the ceiling (`[drive] planners` key).
pub const ORACLE: &str = "oracle";

/// `[drive] planners`: every key names a planner (empty: all of them).
pub fn check_planners(keys: &[String]) -> Result<()> {
    let known: Vec<&str> = PLANNERS.iter().map(|p| p.0).chain([ORACLE]).collect();
    match keys.iter().find(|k| !known.contains(&k.as_str())) {
        Some(k) => Err(Error::Config {
            field: "[drive] planners".into(),
            value: k.clone(),
            allowed: known.join(", "),
        }),
        None => Ok(()),
    }
}

/// Every model of a study folder (`PLANNERS`, then the simulator as the oracle) over
/// `f`'s matrix, reported in
/// `out`. Runs not trained are left out with a warning. With `realtime`, each learned
/// planner also drives in real time (`super::realtime`): `Fixed` takes its latency from
/// `[drive.realtime]`, `Measured` its measured wall time. Returns the episode count.
pub fn drive_study(
    runs: &Path,
    f: &DriveFile,
    out: &Path,
    dev: &crate::device::Device,
    encoder: Option<&Path>,
    realtime: Option<Latency>,
    progress: &dyn Fn(usize, usize),
) -> Result<usize> {
    crate::util::ensure_writable_dir(out)?; // before minutes of driving, not after
    let load = |name: &str| -> Result<Option<Predictor>> {
        let dir = runs.join(name);
        if !dir.join(crate::persist::BEST).exists() {
            log::warn!("{}: no trained run, left out of the drive", dir.display());
            return Ok(None);
        }
        Predictor::load(&dir, dev, encoder).map(Some)
    };
    let wanted = |key: &str| f.drive.planners.is_empty() || f.drive.planners.iter().any(|k| k == key);
    let mut loaded: Vec<(&str, Predictor)> = vec![];
    for (_, run, ..) in PLANNERS.into_iter().filter(|p| wanted(p.0)) {
        if !loaded.iter().any(|(r, _)| *r == run) {
            if let Some(p) = load(run)? {
                loaded.push((run, p));
            }
        }
    }
    if loaded.is_empty() {
        let runs_named: Vec<&str> = PLANNERS.iter().filter(|p| wanted(p.0)).map(|p| p.1).collect();
        return Err(Error::NotFound(format!(
            "{}: none of {} is trained there; run `zlik reproduce` first",
            runs.display(),
            runs_named.join(", ")
        )));
    }
    let paused = Latency::Paused;
    // (label, the planner's name in [drive.realtime], predictor, told)
    let mut planners: Vec<(&str, &str, Option<&Predictor>, Told)> = vec![];
    for (key, run, label, told) in PLANNERS {
        if let Some((_, p)) = loaded.iter().find(|(r, _)| *r == run).filter(|_| wanted(key)) {
            planners.push((label, run, Some(p), told));
        }
    }
    // The ceiling: the simulator itself as the planner's model (the same MPPI).
    if wanted(ORACLE) {
        planners.push(("oracle (simulator)", "oracle", None, Told::Truth));
    }
    let mut models = vec![];
    for &(label, name, predictor, told) in &planners {
        models.push(DriveModel { label: label.into(), predictor, told, latency: paused });
        // The oracle bounds what a model could do, not what computing costs: it plans
        // with time paused only.
        if predictor.is_none() {
            continue;
        }
        let latency = match realtime {
            None | Some(Latency::Paused) => continue,
            Some(Latency::Measured) => Latency::Measured,
            Some(Latency::Fixed(_)) => {
                let Some(r) = &f.drive.realtime else {
                    return Err(Error::Config {
                        field: "[drive.realtime]".into(),
                        value: "absent".into(),
                        allowed:
                            "each planner's latency_ms (configs/drive.toml has them), or --realtime measured"
                                .into(),
                    });
                };
                Latency::Fixed(r.latency_s(name)?)
            }
        };
        models.push(DriveModel { label: super::realtime::label(label), predictor, told, latency });
    }
    let drive = run(f, &models, progress)?;
    write_report(f, &drive, out)?;
    Ok(drive.episodes.len())
}

/// `drive.md`, `drive.json` and `drive_<class>.png` (first course, first draw) in `out`.
pub fn write_report(f: &DriveFile, drive: &DriveRun, out: &Path) -> Result<()> {
    crate::util::ensure_writable_dir(out)?;
    let episodes = &drive.episodes;
    let d = &f.drive;
    let mut md = String::new();
    let _ = writeln!(md, "# Closed-loop MPPI on `{}` (zero-shot)\n", d.vehicle);
    let _ = writeln!(
        md,
        "Courses {:?} at {} m/s; {} draws per class, the same damage for every model. MPPI K = {}, T = {}, \
         replanning at {} Hz after {} s of pure pursuit; off the road = more than {} m from the course; \
         completed = the end within {}× the time the oracle (the simulator as MPPI's model) takes on the healthy car \
         ({}). Errors are over the MPPI part; steer rate = mean |Δω| between commands.\n",
        d.courses,
        d.speed,
        d.draws,
        f.mppi.samples,
        f.mppi.horizon,
        d.replan_hz,
        d.warmup_s,
        d.off_road_m,
        d.time_factor,
        drive.references.iter().map(|r| format!("{} {:.1} s", r.course, r.time_s)).collect::<Vec<_>>().join(", ")
    );
    let models: Vec<String> = {
        let mut seen = vec![];
        for e in episodes {
            if !seen.contains(&e.model) {
                seen.push(e.model.clone());
            }
        }
        seen
    };
    for &class in &d.classes {
        let _ = writeln!(md, "## {}\n", class.name());
        let _ = writeln!(md, "| model | mean CTE (m) | max CTE (m) | speed err (m/s) | steer rate (rad/s) | completed | off road | rolled | time (s) | plan (ms) |");
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|");
        for m in &models {
            let es: Vec<&Episode> = episodes.iter().filter(|e| e.class == class && &e.model == m).collect();
            if es.is_empty() {
                continue;
            }
            let n = es.len() as f64;
            let mean = |f: &dyn Fn(&Episode) -> f64| es.iter().map(|e| f(e)).sum::<f64>() / n;
            let count = |f: &dyn Fn(&Episode) -> bool| es.iter().filter(|e| f(e)).count();
            let _ = writeln!(
                md,
                "| {m} | {:.3} | {:.3} | {:.3} | {:.3} | {}/{} | {} | {} | {:.1} | {:.1} |",
                mean(&|e| e.mean_cte),
                es.iter().map(|e| e.max_cte).fold(0.0, f64::max),
                mean(&|e| e.mean_speed_err),
                mean(&|e| e.mean_steer_rate),
                count(&|e| e.completed),
                es.len(),
                count(&|e| e.left_road),
                count(&|e| e.rolled_over),
                mean(&|e| e.time_s),
                mean(&|e| e.plan_ms),
            );
        }
        let _ = writeln!(md);
        let figure = out.join(format!("drive_{}.png", class.name()));
        if let Some(first) = d.courses.first() {
            let car = VehicleConfig::builtin(&d.vehicle)?;
            let scale = car.wheelbase_m / 2.9;
            let course = Course::builtin(first, d.speed, scale)?;
            let runs: Vec<DrivenRun> = episodes
                .iter()
                .filter(|e| e.class == class && &e.course == first && e.draw == 0)
                .map(|e| DrivenRun {
                    label: e.model.clone(),
                    path: e.path.clone(),
                    cte: course.cte_along(&e.path),
                })
                .collect();
            let title = format!("{} on {first}, draw 0", class.name());
            driven_paths(&figure, &title, &course.points, &runs)?;
            let _ = writeln!(
                md,
                "![{}]({})\n",
                class.name(),
                figure.file_name().and_then(|n| n.to_str()).unwrap_or("")
            );
        }
    }
    md.push_str(&paired_section(episodes, &d.classes, &models));
    if let Some(o) = &d.onset {
        md.push_str(&super::drive_onset::section(episodes, &d.classes, &models, o));
    }
    let window_s = d.onset.as_ref().map_or(3.0, |o| o.window_s);
    let mut headroom = serde_json::Map::new();
    for (key, realtime) in [("paused", false), ("real_time", true)] {
        let roles = super::headroom::Roles::new(realtime);
        if let Some(rows) = super::headroom::rows(episodes, &d.classes, window_s, &roles) {
            md.push_str(&super::headroom::section(&rows, window_s, &roles));
            headroom.insert(key.into(), serde_json::json!(rows));
        }
    }
    md.push_str(&super::realtime::section(episodes, &models));
    let latency = super::realtime::latency_summary(episodes);
    let mut json = serde_json::json!({"config": f, "references": drive.references, "latency": latency, "episodes": episodes});
    if !headroom.is_empty() {
        json["headroom"] = serde_json::Value::Object(headroom);
    }
    crate::util::write_atomic(&out.join("drive.md"), md.as_bytes())?;
    let text = serde_json::to_string_pretty(&json).map_err(|e| Error::Invalid(format!("drive.json: {e}")))?;
    crate::util::write_atomic(&out.join("drive.json"), text.as_bytes())
}

/// Paired comparisons of the first model (ZLIK told the truth) with each other model
/// (the oracle too: the distance to the ceiling), per class: on the same course and draw, who tracked better. An episode that
/// did not complete loses to one that did, whatever its CTE.
fn paired_section(episodes: &[Episode], classes: &[DamageClass], models: &[String]) -> String {
    let mut md = String::new();
    let Some(first) = models.first() else { return md };
    let rivals: Vec<&String> = models[1..].iter().collect();
    if rivals.is_empty() {
        return md;
    }
    let _ = writeln!(md, "## Paired: {first} against each model\n");
    let _ = writeln!(
        md,
        "Per episode pair (same course, damage draw and seeds): wins/ties/losses for {first} \
         (completing beats not completing; then the lower mean CTE, ties within 1 cm), and the mean \
         paired CTE difference (its − rival's; negative: {first} tracks closer).\n"
    );
    let _ = writeln!(md, "| class | {} |", rivals.iter().map(|r| r.as_str()).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(md, "|---|{}", "---|".repeat(rivals.len()));
    for &class in classes {
        let mut row = format!("| {} |", class.name());
        for rival in &rivals {
            let (mut w, mut t, mut l, mut diff, mut n) = (0, 0, 0, 0.0, 0);
            for a in episodes.iter().filter(|e| e.class == class && &e.model == first) {
                let Some(b) = episodes.iter().find(|e| {
                    &e.model == *rival && e.class == class && e.course == a.course && e.draw == a.draw
                }) else {
                    continue;
                };
                let d = a.mean_cte - b.mean_cte;
                match (a.completed, b.completed) {
                    (true, false) => w += 1,
                    (false, true) => l += 1,
                    _ if d.abs() <= 0.01 => t += 1,
                    _ if d < 0.0 => w += 1,
                    _ => l += 1,
                }
                diff += d;
                n += 1;
            }
            let _ = write!(row, " {w}/{t}/{l}, {:+.3} m |", diff / n.max(1) as f64);
        }
        let _ = writeln!(md, "{row}");
    }
    let _ = writeln!(md);
    md
}
