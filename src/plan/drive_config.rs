//! The drive protocol as data (configs/drive.toml and its overlays): `[drive]`, the
//! controller's `[mppi]` and the `[tune]` grid, each number checked by name.
use super::course::Course;
use super::mppi::MppiConfig;
use super::realtime::RealtimeConfig;
use crate::data::schema::DamageClass;
use crate::data::RATE_HZ;
use crate::error::{Error, Result};
use crate::models::config::Check;
use serde::{Deserialize, Serialize};

/// `[drive]` of configs/drive.toml.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DriveConfig {
    pub vehicle: String,
    pub courses: Vec<String>,
    pub classes: Vec<DamageClass>,
    /// Damage draws per class (the same draws for every model: paired comparisons).
    pub draws: usize,
    /// Target speed on every course (m/s).
    pub speed: f64,
    pub warmup_s: f64,
    pub replan_hz: f64,
    pub off_road_m: f64,
    /// Completion: the end reached within this × the time the oracle (the simulator as
    /// MPPI's model) takes on the healthy car.
    pub time_factor: f64,
    pub seed: u64,
    /// Damage that strikes mid-course (docs/experiments.md, "Damage onset"); absent:
    /// every episode is damaged from its start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onset: Option<super::drive_onset::DriveOnset>,
    /// Each planner's fixed latency for `zlik drive --realtime`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realtime: Option<RealtimeConfig>,
    /// Every severity of a draw raised to at least this (0: the draws as they are;
    /// `Health::with_severity_floor`), so a scenario tests damage strong enough to matter.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub severity_min: f64,
    /// The car stands still through the warm-up (a standstill history), damaged from the
    /// start, and MPPI drives it away from rest: the post-event metrics cover the first
    /// `[drive.onset] window_s` (3 s without one) of MPPI's driving.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub cold_start: bool,
    /// The planners that drive, by key (`plan::drive_study::PLANNERS`' keys and
    /// `oracle`); empty: all of them (a pilot drives the two it chooses on).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub planners: Vec<String>,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// configs/drive.toml: the protocol and the controller.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DriveFile {
    pub drive: DriveConfig,
    pub mppi: MppiConfig,
    /// The grid `zlik drive --tune` sweeps (the controller's one tuning).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tune: Option<super::tune::TuneGrid>,
}

impl DriveFile {
    /// `name` as a path to a TOML file if one exists there, else a built-in drive config.
    pub fn load_named(name: &str) -> Result<Self> {
        use crate::builtin::{find, names, DRIVE_CONFIGS};
        let p = std::path::Path::new(name);
        if p.exists() {
            let text = crate::util::read_text(p, "drive config", "pass a TOML file or a built-in name")?;
            return Self::parse(&text, &p.display().to_string());
        }
        let Some(text) = find(&DRIVE_CONFIGS, name) else {
            return Err(Error::NotFound(format!(
                "drive config {name:?}: no such file, and the built-in ones are {}",
                names(&DRIVE_CONFIGS)
            )));
        };
        Self::parse(text, &format!("configs/{name}.toml (built in)"))
    }

    /// A drive config's text. `base = "NAME"` at its top makes it an overlay: the named
    /// config's tables, with this file's keys replacing theirs (so a preset restates
    /// only its matrix, and the tuned controller lives in one file).
    pub fn parse(text: &str, label: &str) -> Result<Self> {
        let table = Self::resolve(text, label, 0)?;
        let f: DriveFile = table
            .clone()
            .try_into()
            .map_err(|e| Error::ConfigFile { file: label.into(), problem: e.to_string() })?;
        if let Some(field) = crate::util::non_finite_number(&toml::Value::Table(table.clone())) {
            return Err(Error::Config {
                field,
                value: "not finite".into(),
                allowed: "a finite number".into(),
            });
        }
        f.mppi.validate()?;
        f.drive.validate()?;
        if let Some(t) = &f.tune {
            t.validate()?;
        }
        Ok(f)
    }
}

impl DriveConfig {
    /// Every field in its range; the error names `[drive] field`.
    pub fn validate(&self) -> Result<()> {
        let c = Check("drive");
        if self.courses.is_empty() || self.classes.is_empty() {
            return Err(c.fail("courses / classes", "[]", "at least one of each"));
        }
        c.size("draws", self.draws)?;
        for name in &self.courses {
            Course::builtin(name, 1.0, 1.0)?; // unknown names fail here, before any driving
        }
        crate::sim::vehicle::VehicleConfig::builtin(&self.vehicle)?;
        let steps_per_plan = RATE_HZ / self.replan_hz;
        if !(steps_per_plan >= 1.0 && steps_per_plan.fract() == 0.0) {
            let allowed = "20 Hz divided by a whole number (20, 10, 5, …)";
            return Err(c.fail("replan_hz", self.replan_hz, allowed));
        }
        c.above("speed", self.speed, 0.0)?;
        c.at_least("warmup_s", self.warmup_s, 0.0)?;
        c.above("off_road_m", self.off_road_m, 0.0)?;
        c.at_least("time_factor", self.time_factor, 1.0)?;
        if let Some(r) = &self.realtime {
            r.validate()?;
        }
        super::drive_study::check_planners(&self.planners)?;
        if !(0.0..=1.0).contains(&self.severity_min) {
            return Err(c.fail("severity_min", self.severity_min, "a severity in [0, 1]"));
        }
        match &self.onset {
            Some(_) if self.cold_start => Err(c.fail(
                "cold_start",
                true,
                "false with [drive.onset]: a cold start is damaged from its first step, an onset strikes mid-course",
            )),
            Some(o) => o.validate(),
            None => Ok(()),
        }
    }
}

impl DriveFile {
    fn resolve(text: &str, label: &str, depth: usize) -> Result<toml::Table> {
        let file = |problem: String| Error::ConfigFile { file: label.into(), problem };
        let mut table: toml::Table = toml::from_str(text).map_err(|e| file(e.to_string()))?;
        let Some(base) = table.remove("base") else { return Ok(table) };
        let Some(name) = base.as_str() else { return Err(file("`base` must be a config name".into())) };
        let Some(text) = crate::builtin::find(&crate::builtin::DRIVE_CONFIGS, name) else {
            return Err(file(format!(
                "base {name:?} is not a built-in drive config ({})",
                crate::builtin::names(&crate::builtin::DRIVE_CONFIGS)
            )));
        };
        if depth > 4 {
            return Err(file("`base` chains more than 4 deep (a cycle?)".into()));
        }
        let mut merged = Self::resolve(text, &format!("configs/{name}.toml (built in)"), depth + 1)?;
        overlay(&mut merged, table);
        Ok(merged)
    }
}

/// `top`'s keys into `base`, tables merged key by key, anything else replaced.
fn overlay(base: &mut toml::Table, top: toml::Table) {
    for (k, v) in top {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => overlay(b, t),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The presets are overlays of configs/drive.toml: their own keys, its controller.
    #[test]
    fn drive_presets_overlay_the_tuned_controller() {
        let base = DriveFile::load_named("drive").unwrap();
        let tiny = DriveFile::load_named("drive-tiny").unwrap();
        let paper = DriveFile::load_named("drive-paper").unwrap();
        assert_eq!(tiny.mppi.samples, 16);
        assert_eq!(tiny.drive.courses, ["straight"]);
        assert_eq!(MppiConfig { samples: base.mppi.samples, ..tiny.mppi.clone() }, base.mppi);
        assert_eq!(paper.mppi, base.mppi);
        assert_eq!(paper.drive.courses.len(), super::super::course::NAMES.len());
        assert_eq!((paper.drive.draws, paper.drive.speed), (5, base.drive.speed));
        // The latent family: the pilot's choices, the controls among its planners, and
        // the announcement before, at and after the strike.
        let latent = DriveFile::load_named("drive-latent").unwrap();
        assert!(latent.drive.planners.iter().any(|p| p == "zlik-blind") && latent.drive.onset.is_some());
        let delay = |n: &str| DriveFile::load_named(n).unwrap().drive.onset.unwrap().announce_delay_s;
        assert!(
            delay("drive-preannounced") < 0.0
                && delay("drive-latent") == 0.0
                && delay("drive-latent-late") > 0.0
        );
        let cold = DriveFile::load_named("drive-cold").unwrap().drive;
        assert!(cold.cold_start && cold.onset.is_none() && cold.severity_min == latent.drive.severity_min);
        for name in ["drive-latent-quick", "drive-latent-paper", "drive-latent-tiny"] {
            assert_eq!(DriveFile::load_named(name).unwrap().mppi.horizon, base.mppi.horizon, "{name}");
        }
        let e =
            DriveFile::parse("base = \"drive\"\n[drive]\nplanners = [\"zlik\", \"zlik-deaf\"]\n", "p.toml")
                .unwrap_err()
                .to_string();
        assert!(e.contains("zlik-deaf") && e.contains("zlik-blind, zlik-health, oracle"), "{e}");
        let e = DriveFile::parse("base = \"drive\"\n[drive]\nseverity_min = 1.5\n", "s.toml").unwrap_err();
        assert!(e.to_string().contains("severity_min"), "{e}");
        let e = DriveFile::parse("base = \"moon\"\n[drive]\ndraws = 1\n", "x.toml").unwrap_err().to_string();
        assert!(e.contains("x.toml") && e.contains("drive-tiny"), "{e}");
        let e = DriveFile::parse("base = \"drive\"\n[drive]\ndraws = \"two\"\n", "y.toml").unwrap_err();
        assert!(matches!(e, Error::ConfigFile { .. }), "{e}");
    }
}
