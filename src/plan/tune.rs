//! `zlik drive --tune`: the controller's one tuning, on the healthy car with the
//! simulator itself as MPPI's model (tuned once, then frozen for every model
//! and damage class). Every combination of the `[tune]` grid drives every course; the
//! settings that finish all of them are ranked by one score, fixed in the config.
use super::course::Course;
use super::drive::{episode, DriveFile, Planner};
use super::realtime::Latency;
use crate::error::{Error, Result};
use crate::sim::damage::Health;
use crate::sim::vehicle::VehicleConfig;
use serde::{Deserialize, Serialize};
use std::fmt::Write;
use std::path::Path;

/// `[tune]` of a drive config: the values tried for each `[mppi]` field (the others stay).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TuneGrid {
    pub temperature: Vec<f64>,
    /// σ of ω (rad/s); σ of v stays.
    pub noise_omega: Vec<f64>,
    pub noise_correlation: Vec<f64>,
    pub steer_rate: Vec<f64>,
    pub score: TuneScore,
}

/// score = mean CTE (m) + `speed_err` × mean speed error (m/s) + `steer_rate` × mean
/// |Δω| (rad/s per step), averaged over the courses.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TuneScore {
    pub speed_err: f64,
    pub steer_rate: f64,
}

/// One setting's drive of every course.
#[derive(Clone, Debug, Serialize)]
pub struct TuneRow {
    pub temperature: f64,
    pub noise_omega: f64,
    pub noise_correlation: f64,
    pub steer_rate: f64,
    pub mean_cte: f64,
    pub mean_speed_err: f64,
    pub mean_steer_rate: f64,
    /// Every course finished (no exit, no rollover, within 3× length / speed).
    pub finished_all: bool,
    pub score: f64,
}

impl TuneGrid {
    /// Each list non-empty and every value in its `[mppi]` field's range.
    pub fn validate(&self) -> Result<()> {
        let c = crate::models::config::Check("tune");
        for (f, vs, lo, hi) in [
            ("temperature", &self.temperature, f64::MIN_POSITIVE, f64::INFINITY),
            ("noise_omega", &self.noise_omega, 0.0, f64::INFINITY),
            ("noise_correlation", &self.noise_correlation, 0.0, 1.0),
            ("steer_rate", &self.steer_rate, 0.0, f64::INFINITY),
        ] {
            if vs.is_empty() {
                return Err(c.fail(f, "[]", "at least one value"));
            }
            for &v in vs {
                c.real(f, v, lo, hi, false)?;
            }
        }
        let c = crate::models::config::Check("tune.score");
        c.at_least("speed_err", self.score.speed_err, 0.0)?;
        c.at_least("steer_rate", self.score.steer_rate, 0.0)
    }

    fn settings(&self) -> Vec<[f64; 4]> {
        let mut out = vec![];
        for &a in &self.temperature {
            for &b in &self.noise_omega {
                for &c in &self.noise_correlation {
                    for &d in &self.steer_rate {
                        out.push([a, b, c, d]);
                    }
                }
            }
        }
        out
    }
}

/// Drive every setting over every course; rows best first (finished-all ones, by score).
pub fn sweep(f: &DriveFile, progress: &dyn Fn(usize, usize)) -> Result<Vec<TuneRow>> {
    let Some(grid) = &f.tune else {
        return Err(Error::Config {
            field: "[tune]".into(),
            value: "missing".into(),
            allowed: "a [tune] grid (see configs/drive.toml)".into(),
        });
    };
    let d = &f.drive;
    let car = VehicleConfig::builtin(&d.vehicle)?;
    let scale = car.wheelbase_m / 2.9;
    let courses: Vec<Course> =
        d.courses.iter().map(|c| Course::builtin(c, d.speed * scale.sqrt(), scale)).collect::<Result<_>>()?;
    let settings = grid.settings();
    let total = settings.len() * courses.len();
    let mut rows = Vec::with_capacity(settings.len());
    for (i, &[temperature, noise_omega, noise_correlation, steer_rate]) in settings.iter().enumerate() {
        let mut g = f.clone();
        g.mppi.temperature = temperature;
        g.mppi.noise[1] = noise_omega;
        g.mppi.noise_correlation = noise_correlation;
        g.mppi.weights.steer_rate = steer_rate;
        g.mppi.validate()?;
        let (mut cte, mut speed, mut chatter, mut all) = (0.0, 0.0, 0.0, true);
        for (j, course) in courses.iter().enumerate() {
            let cap = d.warmup_s + 3.0 * course.length() / course.speed;
            let (_, st) =
                episode(&g, &car, course, &Health::default(), Planner::Oracle, cap, None, Latency::Paused)?;
            let n = st.n.max(1) as f64;
            cte += st.cte_sum / n;
            speed += st.speed_err_sum / n;
            chatter += st.steer_rate_sum / n;
            all &= st.completed;
            progress(i * courses.len() + j + 1, total);
        }
        let c = courses.len() as f64;
        let (cte, speed, chatter) = (cte / c, speed / c, chatter / c);
        let score = cte + grid.score.speed_err * speed + grid.score.steer_rate * chatter;
        rows.push(TuneRow {
            temperature,
            noise_omega,
            noise_correlation,
            steer_rate,
            mean_cte: cte,
            mean_speed_err: speed,
            mean_steer_rate: chatter,
            finished_all: all,
            score,
        });
    }
    rows.sort_by(|a, b| b.finished_all.cmp(&a.finished_all).then(a.score.total_cmp(&b.score)));
    Ok(rows)
}

/// `tune.md` (the ranking, and the winner as `[mppi]` lines to paste) and `tune.json`.
pub fn write_tune_report(f: &DriveFile, rows: &[TuneRow], out: &Path) -> Result<String> {
    crate::util::ensure_writable_dir(out)?;
    let Some(grid) = &f.tune else { return Ok(String::new()) };
    let mut md = String::new();
    let _ = writeln!(md, "# MPPI tuning: the healthy `{}`, the simulator as the model\n", f.drive.vehicle);
    let _ = writeln!(
        md,
        "Courses {:?} at {} m/s, K = {}, T = {}. Score = mean CTE + {} × speed error + {} × steer rate \
         (mean |Δω| per step), averaged over the courses; only settings that finish every course rank.\n",
        f.drive.courses,
        f.drive.speed,
        f.mppi.samples,
        f.mppi.horizon,
        grid.score.speed_err,
        grid.score.steer_rate
    );
    let _ = writeln!(md, "| λ | σ_ω | β | steer_rate | mean CTE (m) | speed err (m/s) | steer rate (rad/s) | finished all | score |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {} | {:.3} |",
            r.temperature,
            r.noise_omega,
            r.noise_correlation,
            r.steer_rate,
            r.mean_cte,
            r.mean_speed_err,
            r.mean_steer_rate,
            if r.finished_all { "yes" } else { "no" },
            r.score
        );
    }
    let best = match rows.first() {
        Some(b) if b.finished_all => format!(
            "temperature = {}\nnoise = [{}, {}]\nnoise_correlation = {}\n[mppi.weights] steer_rate = {}",
            b.temperature, f.mppi.noise[0], b.noise_omega, b.noise_correlation, b.steer_rate
        ),
        _ => "no setting finished every course: widen the grid".into(),
    };
    let _ = writeln!(md, "\nChosen:\n\n```toml\n{best}\n```");
    crate::util::write_atomic(&out.join("tune.md"), md.as_bytes())?;
    let json = serde_json::json!({"config": f, "rows": rows});
    let text = serde_json::to_string_pretty(&json).map_err(|e| Error::Invalid(format!("tune.json: {e}")))?;
    crate::util::write_atomic(&out.join("tune.json"), text.as_bytes())?;
    Ok(best)
}
