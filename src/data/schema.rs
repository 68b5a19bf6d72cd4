//! The two message types of a ZLIK shard (docs/data.md, "Shards (MCAP)"), their JSON Schemas (so Foxglove
//! and any other MCAP tool can show them), and the checks a reader applies to each.
use serde::{Deserialize, Serialize};

pub const TRIAL_TOPIC: &str = "/zlik/trial";
pub const STEP_TOPIC: &str = "/zlik/step";
pub const TRIAL_SCHEMA: &str = "zlik.Trial";
pub const STEP_SCHEMA: &str = "zlik.Step";
/// Written as channel metadata `zlik.schema_version`; a reader rejects any version it
/// does not know (an absent key is read as this version, so other producers need not
/// set it).
pub const SCHEMA_VERSION: &str = "1";
/// `zlik.Trial` with an `onset` record (damage that strikes mid-drive). Shards holding
/// such trials carry it on the trial channel, so a reader that knows only version 1
/// refuses them by name instead of reading the damaged description as the whole
/// trial's; shards without onsets keep version 1, byte for byte.
pub const ONSET_SCHEMA_VERSION: &str = "2";
/// The trial-channel versions this reader knows.
pub const TRIAL_SCHEMA_VERSIONS: [&str; 2] = [SCHEMA_VERSION, ONSET_SCHEMA_VERSION];

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
pub enum Drivetrain {
    #[serde(rename = "4WD")]
    Awd,
    #[serde(rename = "FWD")]
    Fwd,
    #[serde(rename = "RWD")]
    Rwd,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum DamageClass {
    None,
    TirePuncture,
    TireSuspension,
    MultiTireSuspension,
    BrokenAxle,
    Fall,
    /// A real recording whose damage nobody labelled (`zlik data import-ros2`): never
    /// simulated, in no per-class table.
    Unknown,
}

impl DamageClass {
    pub const ALL: [DamageClass; 6] = [
        DamageClass::None,
        DamageClass::TirePuncture,
        DamageClass::TireSuspension,
        DamageClass::MultiTireSuspension,
        DamageClass::BrokenAxle,
        DamageClass::Fall,
    ];
    pub fn name(self) -> &'static str {
        match self {
            DamageClass::None => "none",
            DamageClass::TirePuncture => "tire_puncture",
            DamageClass::TireSuspension => "tire_suspension",
            DamageClass::MultiTireSuspension => "multi_tire_suspension",
            DamageClass::BrokenAxle => "broken_axle",
            DamageClass::Fall => "fall",
            DamageClass::Unknown => "unknown",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleInfo {
    pub id: String,
    pub mass_kg: f64,
    pub drivetrain: Drivetrain,
    pub wheelbase_m: f64,
    pub track_m: f64,
}

/// `/zlik/trial`: one per trial, before its steps. `damage_class` is an evaluation
/// label, never model input; `health` is the producer's structured health state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    pub trial_id: String,
    pub rate_hz: f64,
    pub vehicle: VehicleInfo,
    pub damage_class: DamageClass,
    pub health: serde_json::Value,
    pub description: String,
    /// Damage that strikes mid-drive: before `onset.onset_s` the car is in
    /// `onset.health_before` and the monitor says `onset.description_before`; `health`
    /// and `description` hold from the onset on. Absent: one state for the whole trial.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onset: Option<OnsetRecord>,
}

/// When and how a trial's damage struck (`zlik.Trial` schema version 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnsetRecord {
    /// Seconds from the trial's first step; the first damaged motion is the step from
    /// this sample to the next.
    pub onset_s: f64,
    /// Seconds a puncture took to deflate fully (0: at once).
    pub deflate_s: f64,
    /// Seconds a damaged suspension took to collapse (0: at once).
    pub collapse_s: f64,
    pub health_before: serde_json::Value,
    pub description_before: String,
}

impl OnsetRecord {
    /// The first problem with the record of a trial lasting `duration_s`, as (field, why).
    pub fn problem(&self, duration_s: f64) -> Option<(&'static str, String)> {
        if !(self.onset_s.is_finite() && self.onset_s >= 0.0 && self.onset_s < duration_s) {
            return Some((
                "onset.onset_s",
                format!("{} lies outside the trial [0, {duration_s}) s", self.onset_s),
            ));
        }
        for (f, v) in [("onset.deflate_s", self.deflate_s), ("onset.collapse_s", self.collapse_s)] {
            if !(v.is_finite() && v >= 0.0) {
                return Some((f, format!("{v}: a transition time is finite seconds ≥ 0")));
            }
        }
        if !self.health_before.is_object() {
            return Some((
                "onset.health_before",
                "must be a JSON object (the structured health state)".into(),
            ));
        }
        None
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Actuation {
    pub throttle: f64,
    pub steer: f64,
    pub brake: f64,
}

/// `/zlik/step`: one per sample; `cmd` is what the driver asks for during [t, t + dt).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Step {
    pub trial_id: String,
    pub step: u64,
    pub t: f64,
    pub pose: [f64; 6],
    pub cmd: [f64; 2],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twist: Option<[f64; 6]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuation: Option<Actuation>,
}

impl Step {
    /// The first non-finite number, as (field, index).
    pub fn non_finite(&self) -> Option<(&'static str, usize)> {
        let bad = |v: &[f64]| v.iter().position(|x| !x.is_finite());
        if !self.t.is_finite() {
            return Some(("t", 0));
        }
        if let Some(i) = bad(&self.pose) {
            return Some(("pose", i));
        }
        if let Some(i) = bad(&self.cmd) {
            return Some(("cmd", i));
        }
        if let Some(i) = self.twist.as_ref().and_then(|t| bad(t)) {
            return Some(("twist", i));
        }
        if let Some(a) = &self.actuation {
            if let Some(i) = bad(&[a.throttle, a.steer, a.brake]) {
                return Some(("actuation", i));
            }
        }
        None
    }
}

fn num_array(n: usize, what: &str) -> serde_json::Value {
    serde_json::json!({"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n,
        "description": what})
}

/// JSON Schema (draft 2020-12) of `zlik.Trial` version 1 (no onset; the text older
/// shards carry, kept as it was).
pub fn trial_schema() -> String {
    trial_schema_value(false).to_string()
}

/// JSON Schema of `zlik.Trial` version 2: version 1 plus the optional `onset` record.
pub fn onset_trial_schema() -> String {
    trial_schema_value(true).to_string()
}

fn trial_schema_value(onset: bool) -> serde_json::Value {
    let mut v = serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": TRIAL_SCHEMA,
        "type": "object",
        "required": ["trial_id", "rate_hz", "vehicle", "damage_class", "health", "description"],
        "properties": {
            "trial_id": {"type": "string"},
            "rate_hz": {"type": "number", "description": "sample rate; ZLIK uses 20 Hz"},
            "vehicle": {
                "type": "object",
                "required": ["id", "mass_kg", "drivetrain", "wheelbase_m", "track_m"],
                "properties": {
                    "id": {"type": "string"},
                    "mass_kg": {"type": "number"},
                    "drivetrain": {"enum": ["4WD", "FWD", "RWD"]},
                    "wheelbase_m": {"type": "number"},
                    "track_m": {"type": "number"}
                }
            },
            "damage_class": {"enum": DamageClass::ALL.iter().chain([&DamageClass::Unknown]).map(|c| c.name()).collect::<Vec<_>>(),
                "description": "evaluation label only, never model input"},
            "health": {"type": "object", "description": "structured per-wheel health state"},
            "description": {"type": "string", "description": "natural-language damage report"}
        }
    });
    if onset {
        v["properties"]["onset"] = serde_json::json!({
                "type": "object",
                "description": "damage that strikes mid-drive (schema version 2): health and description hold from onset_s on",
                "required": ["onset_s", "deflate_s", "collapse_s", "health_before", "description_before"],
                "additionalProperties": false,
                "properties": {
                    "onset_s": {"type": "number", "minimum": 0, "description": "seconds from the trial's first step"},
                    "deflate_s": {"type": "number", "minimum": 0},
                    "collapse_s": {"type": "number", "minimum": 0},
                    "health_before": {"type": "object"},
                    "description_before": {"type": "string"}
                }
        });
    }
    v
}

/// JSON Schema (draft 2020-12) of `zlik.Step`.
pub fn step_schema() -> String {
    serde_json::json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": STEP_SCHEMA,
        "type": "object",
        "required": ["trial_id", "step", "t", "pose", "cmd"],
        "properties": {
            "trial_id": {"type": "string"},
            "step": {"type": "integer", "minimum": 0},
            "t": {"type": "number", "description": "seconds from trial start"},
            "pose": num_array(6, "[x, y, z, roll, pitch, yaw]: ENU metres, ZYX Euler radians"),
            "cmd": num_array(2, "[v, omega]: commanded m/s and rad/s during [t, t+dt)"),
            "twist": num_array(6, "[vx, vy, vz, wx, wy, wz] in the body frame"),
            "actuation": {"type": "object", "properties": {
                "throttle": {"type": "number"}, "steer": {"type": "number"}, "brake": {"type": "number"}}}
        }
    })
    .to_string()
}
