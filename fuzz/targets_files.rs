//! Fuzz targets for the files users hand over from elsewhere: PyTorch state dicts
//! (`import-torch`), a checkpoint's metadata (format 3: normaliser, trainer state, z_x
//! rows, format key), drive configs, and ROS 2 bags. Each checks the one property its
//! loader promises: whatever is accepted can be used as it is.
use crate::mutate::{self, Rng};
use crate::targets::{scratch, Target, Verdict};
use crate::targets_model::{header, with_header};
use serde_json::Value;
use std::path::Path;
use zlik::nn::Module;

/// A state dict for `zlik import-torch`: tensors renamed, reshaped, retyped (int64
/// counters, f16), values flipped to NaN; then the strict loader into the tiny run's
/// model. Accepted means every weight finite and every counter a whole count.
pub struct StateDict {
    pub model: zlik::persist::Loaded,
}

impl Target for StateDict {
    fn name(&self) -> &'static str {
        "state-dict"
    }
    fn mutate(&self, r: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
        let Some((mut h, at)) = header(input).filter(|_| r.below(4) != 0) else {
            let mut b = input.to_vec();
            mutate::bytes(r, &mut b, other);
            return b;
        };
        let names: Vec<String> = h.as_object().map(|o| o.keys().cloned().collect()).unwrap_or_default();
        let pick =
            names.get(r.below(names.len().max(1))).filter(|n| *n != "__metadata__" && h[*n].is_object());
        if let Some(name) = pick {
            match r.below(4) {
                0 => h[name]["dtype"] = Value::from(*r.pick(&["I64", "F16", "F64", "I32", "BOOL"])),
                1 => h[name]["shape"] = serde_json::json!(*r.pick(&[&[][..], &[2], &[1, 1], &[0]])),
                2 => {
                    let v = h[name].clone();
                    h[format!("{name}.num_batches_tracked")] = v;
                }
                _ => mutate::json(r, &mut h),
            }
        }
        let mut data = input[at.min(input.len())..].to_vec();
        if r.chance(3) && data.len() >= 4 {
            let i = 4 * r.below(data.len() / 4);
            data[i..i + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        }
        with_header(&h, &data)
    }
    fn check(&self, input: &[u8]) -> Verdict {
        use zlik::train::torch_import::{assign, read_state_dict};
        let path = scratch().join("state.safetensors");
        let _ = std::fs::write(&path, input);
        let Ok(sd) = read_state_dict(&path) else { return Ok(false) };
        let m = &self.model.model;
        if assign(m, &sd, &path).is_err() {
            return Ok(false);
        }
        for (name, t, role) in m.named_tensors() {
            let v = t.to_vec().map_err(|e| e.to_string())?;
            let bad = match role {
                zlik::nn::Role::Counter => v.iter().any(|x| *x < 0.0 || x.fract() != 0.0),
                _ => v.iter().any(|x| !x.is_finite()),
            };
            if bad {
                return Err(format!("tensor {name} accepted with a non-finite weight or a bad count"));
            }
        }
        Ok(true)
    }
}

/// A checkpoint's string metadata (the tensors, and so their checksums, untouched):
/// normaliser, trainer state, z_x sentences, format key, kind. Then `Predictor::load`
/// and one prediction. Accepted means a usable normaliser and a finite prediction.
pub struct CheckpointMeta;

impl Target for CheckpointMeta {
    fn name(&self) -> &'static str {
        "checkpoint-meta"
    }
    fn mutate(&self, r: &mut Rng, input: &[u8], _other: &[u8]) -> Vec<u8> {
        let Some((mut h, at)) = header(input) else { return input.to_vec() };
        let keys: Vec<String> =
            h["__metadata__"].as_object().map(|o| o.keys().cloned().collect()).unwrap_or_default();
        if keys.is_empty() {
            return input.to_vec();
        }
        let k = r.pick(&keys).clone();
        let meta = &mut h["__metadata__"][&k];
        match meta.as_str().map(serde_json::from_str::<Value>) {
            // A JSON document inside a string (normaliser, state, sentences): mutate it.
            Some(Ok(mut v)) if r.chance(4) || !v.is_string() => {
                mutate::json(r, &mut v);
                *meta = Value::from(v.to_string());
            }
            _ => *meta = Value::from(*r.pick(&["", "3", "4", "zlik-model-1", "clean", "[]", "{}", "nan"])),
        }
        with_header(&h, &input[at.min(input.len())..])
    }
    fn check(&self, input: &[u8]) -> Verdict {
        let dir = scratch().join("meta-run");
        let _ = std::fs::create_dir_all(&dir);
        let _ = std::fs::write(dir.join("best.safetensors"), input);
        let Ok(pred) = zlik::deploy::Predictor::load(&dir, &zlik::Device::cpu(), None) else {
            return Ok(false);
        };
        pred.model.norm.check().map_err(|e| format!("a normaliser accepted that fails its check: {e}"))?;
        let (h, p) = (pred.history(), pred.horizon());
        if h * p > 1 << 16 {
            return Ok(true);
        }
        let takes_input = pred.model.kind.takes_condition();
        let z = takes_input.then(|| vec![0.0; pred.damage_dim()]);
        match pred.predict(1, &vec![0.01; h * 8], &vec![0.5; p * 2], z.as_deref()) {
            Ok(y) if y.len() == p * 6 && y.iter().all(|x| x.is_finite()) => Ok(true),
            Ok(y) => Err(format!("a prediction of {} values (or non-finite) for P = {p}", y.len())),
            Err(_) => Ok(false),
        }
    }
}

/// A drive config (the built-in ones as seeds; `base =` overlays included): values set
/// to NaN, ±∞, 0, negatives, keys removed or repeated. Accepted means every number
/// finite and the controller's ranges held.
pub struct DriveConfig;

impl Target for DriveConfig {
    fn name(&self) -> &'static str {
        "drive-config"
    }
    fn mutate(&self, r: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
        let text = String::from_utf8_lossy(input).into_owned();
        let Some(mut v) = text.parse::<toml::Value>().ok().filter(|_| r.below(5) != 0) else {
            let mut b = input.to_vec();
            mutate::bytes(r, &mut b, other);
            return b;
        };
        // A random table on the way down, then one key in it.
        let mut at = &mut v;
        while let Some(t) = at.as_table_mut() {
            let keys: Vec<String> = t.keys().cloned().collect();
            if keys.is_empty() {
                break;
            }
            let k = r.pick(&keys).clone();
            if !t[&k].is_table() || r.chance(3) {
                let x = match r.below(6) {
                    0 => toml::Value::Float(*r.pick(&[
                        f64::NAN,
                        f64::INFINITY,
                        -f64::INFINITY,
                        -1.0,
                        0.0,
                        1e300,
                    ])),
                    1 => toml::Value::Integer(*r.pick(&[0, -1, 1, 1 << 40])),
                    2 => toml::Value::String(r.pick(&["", "drive", "nowhere", "none"]).to_string()),
                    3 => toml::Value::Array(vec![]),
                    4 => {
                        t.remove(&k);
                        break;
                    }
                    _ => toml::Value::Float(0.5),
                };
                t.insert(k, x);
                break;
            }
            at = &mut t[&k];
        }
        toml::to_string(&v).unwrap_or(text).into_bytes()
    }
    fn check(&self, input: &[u8]) -> Verdict {
        let Ok(text) = std::str::from_utf8(input) else { return Ok(false) };
        let Ok(f) = zlik::plan::drive::DriveFile::parse(text, "fuzz.toml") else { return Ok(false) };
        let v = toml::Value::try_from(&f).map_err(|e| e.to_string())?;
        if let Some(field) = zlik::util::non_finite_number(&v) {
            return Err(format!("{field} accepted while not finite"));
        }
        let m = &f.mppi;
        let w = &m.weights;
        let ranges = m.temperature > 0.0
            && m.v_min <= m.v_max
            && m.omega_max >= 0.0
            && m.tilt_limit > 0.0
            && (0.0..1.0).contains(&m.noise_correlation)
            && [w.path, w.speed, w.tilt, w.effort, w.steer_rate].iter().all(|x| *x >= 0.0)
            && f.drive.speed > 0.0
            && f.drive.time_factor >= 1.0;
        if !ranges {
            return Err(format!("a controller out of range accepted: {m:?}"));
        }
        Ok(true)
    }
}

/// A ROS 2 bag (one `.mcap`, the committed `rosbags` fixtures as seeds), bytes and
/// message payloads mutated; then `import`. Accepted means the shard it wrote loads with
/// the trials the report lists, every value finite.
pub struct Ros2Bag;

impl Target for Ros2Bag {
    fn name(&self) -> &'static str {
        "ros2-bag"
    }
    fn mutate(&self, r: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
        let mut b = input.to_vec();
        if r.chance(2) {
            // Inside the records, past the magic and header (most flips then reach a
            // message, a chunk length or a CRC rather than the magic).
            let i = 32 + r.below(b.len().saturating_sub(32).max(1));
            for k in 0..1 + r.below(8) {
                if let Some(x) = b.get_mut(i + k) {
                    *x = r.below(256) as u8;
                }
            }
            return b;
        }
        mutate::bytes(r, &mut b, other);
        b
    }
    fn check(&self, input: &[u8]) -> Verdict {
        use zlik::data::ros2::{import, ImportOptions, Stamps};
        let dir = scratch().join("ros2");
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::create_dir_all(&dir);
        let bag = dir.join("bag.mcap");
        let _ = std::fs::write(&bag, input);
        let Ok(vehicle) = zlik::sim::vehicle::VehicleConfig::builtin("scale_10th") else {
            return Err("no built-in vehicle".into());
        };
        let o = ImportOptions {
            odom: "/odom".into(),
            child_frame: "base_link".into(),
            cmd: "/cmd_vel".into(),
            stamps: Stamps::Header,
            gap_s: 0.5,
            min_trial_s: 1.0,
            max_trial_s: 600.0,
            vehicle: vehicle.info(),
            description: "The rear left half-shaft is snapped.".into(),
            damage_class: zlik::data::schema::DamageClass::BrokenAxle,
            ranges: vec![],
        };
        let out = dir.join("out");
        let Ok(rep) = import(&bag, &out, &o, &mut |_| {}) else {
            let left: Vec<_> =
                std::fs::read_dir(&out).map(|d| d.flatten().map(|e| e.path()).collect()).unwrap_or_default();
            if !left.is_empty() {
                return Err(format!("a failed import left files behind: {left:?}"));
            }
            return Ok(false);
        };
        let trials = zlik::data::shard::read_shard(&out.join("bag.mcap"), 20.0).map_err(|e| e.to_string())?;
        let listed: Vec<(String, usize)> =
            trials.iter().map(|t| (t.meta.trial_id.clone(), t.t.len())).collect();
        if listed != rep.trials {
            return Err(format!("the report lists {:?}, the shard holds {listed:?}", rep.trials));
        }
        let finite = trials
            .iter()
            .all(|t| t.poses.iter().flatten().chain(t.cmds.iter().flatten()).all(|x| x.is_finite()));
        if !finite {
            return Err("a non-finite pose or command imported".into());
        }
        Ok(true)
    }
}

/// The fixture bags of `kernels_tests/fixtures/ros2` (written by `rosbags`).
pub fn ros2_seeds(root: &Path) -> Vec<Vec<u8>> {
    let dir = root.join("kernels_tests/fixtures/ros2");
    let mut out = vec![];
    for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Ok(b) = std::fs::read(e.path().join(format!("{name}.mcap"))) {
            out.push(b);
        }
    }
    out.sort();
    out
}
