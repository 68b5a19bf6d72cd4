//! Fuzz targets behind a model: the predict JSON path end to end, `.npy` import,
//! checkpoint files (safetensors header + our metadata) and config files.
use crate::mutate::{self, Rng};
use crate::targets::{scratch, Target, Verdict};
use serde_json::Value;
use std::path::{Path, PathBuf};
use zlik::deploy::Predictor;
use zlik::models::{config::RunConfig, param_floor, Ctx, Model, ModelKind};
use zlik::{Device, Tensor};

/// `zlik predict`'s request → response path with a tiny trained checkpoint.
pub struct Predict {
    pub pred: Predictor,
}

fn request(r: &mut Rng, h: usize, p: usize) -> Value {
    let b = r.below(4);
    let len = |r: &mut Rng, n: usize| *r.pick(&[n, n, n, 0, n.saturating_sub(1), n + 1]);
    let val = |r: &mut Rng| if r.chance(8) { mutate::number(r) } else { Value::from(0.1) };
    let rows = |r: &mut Rng, n: usize, w: usize| -> Value {
        (0..b)
            .map(|_| (0..len(r, n)).map(|_| (0..w).map(|_| val(r)).collect::<Value>()).collect::<Value>())
            .collect()
    };
    let mut v = serde_json::json!({"history": rows(r, h, 8), "future_cmds": rows(r, p, 2)});
    if r.chance(2) {
        v["pose"] = (0..len(r, b)).map(|_| (0..6).map(|_| val(r)).collect::<Value>()).collect();
    }
    if r.chance(3) {
        v["description"] = Value::from("the rear left half-shaft is snapped");
    }
    v
}

impl Target for Predict {
    fn name(&self) -> &'static str {
        "predict-json"
    }
    fn mutate(&self, r: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
        match (r.below(3), serde_json::from_slice::<Value>(input)) {
            (0, _) => request(r, self.pred.history(), self.pred.horizon()).to_string().into_bytes(),
            (1, Ok(mut v)) => {
                mutate::json(r, &mut v);
                v.to_string().into_bytes()
            }
            _ => {
                let mut b = input.to_vec();
                mutate::bytes(r, &mut b, other);
                b
            }
        }
    }
    fn check(&self, input: &[u8]) -> Verdict {
        let Ok(text) = std::str::from_utf8(input) else { return Ok(false) };
        let Ok(out) = zlik::cli::predict::predict_json(&self.pred, text, Path::new("request.json")) else {
            return Ok(false);
        };
        let b = serde_json::from_str::<Value>(text).ok().and_then(|v| v["history"].as_array().map(Vec::len));
        let p = self.pred.horizon();
        let shaped = |key: &str| {
            out[key].as_array().is_some_and(|rows| {
                Some(rows.len()) == b
                    && rows.iter().all(|r| {
                        r.as_array().is_some_and(|steps| {
                            steps.len() == p
                                && steps.iter().all(|s| {
                                    s.as_array().is_some_and(|c| {
                                        c.len() == 6
                                            && c.iter().all(|x| x.as_f64().is_some_and(f64::is_finite))
                                    })
                                })
                        })
                    })
            })
        };
        if !shaped("deltas") || (out.get("poses").is_some() && !shaped("poses")) {
            return Err(format!("accepted, but the output is not [B={b:?}][{p}][6] finite numbers"));
        }
        Ok(true)
    }
}

/// `.npy` headers and bodies (`zlik embed --import`).
pub struct Npy;

impl Target for Npy {
    fn name(&self) -> &'static str {
        "npy"
    }
    fn mutate(&self, r: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
        let text = String::from_utf8_lossy(input);
        if r.chance(2) {
            if let Some(at) = text.find("'shape': (") {
                let dims = *r.pick(&[
                    "(0, 4)",
                    "(4611686018427387904, 8)",
                    "(3,)",
                    "(2, 2, 2)",
                    "(-1, 2)",
                    "(18446744073709551615, 1)",
                ]);
                let end = text[at..].find(')').map_or(text.len(), |e| at + e + 1);
                let mut b = input[..at + 9].to_vec();
                b.extend(dims.as_bytes());
                b.extend(&input[end.min(input.len())..]);
                return b;
            }
        }
        let mut b = input.to_vec();
        mutate::bytes(r, &mut b, other);
        b
    }
    fn check(&self, input: &[u8]) -> Verdict {
        match zlik::text::parse_npy(Path::new("fuzz.npy"), input) {
            Ok(((n, d), data)) if n.checked_mul(d) == Some(data.len()) => Ok(true),
            Ok(((n, d), data)) => Err(format!("shape [{n}, {d}] accepted with {} values", data.len())),
            Err(_) => Ok(false),
        }
    }
}

/// A checkpoint file: its safetensors header (shapes, offsets, dtypes) and our metadata
/// (the config TOML inside it, sizes capped), then the whole model loader.
pub struct CheckpointFile;

/// A safetensors file from its header JSON and the data after it.
pub fn with_header(h: &Value, data: &[u8]) -> Vec<u8> {
    let text = h.to_string().into_bytes();
    let mut b = (text.len() as u64).to_le_bytes().to_vec();
    b.extend(text);
    b.extend(data);
    b
}

/// The header JSON of a safetensors file and where its data begins.
pub fn header(b: &[u8]) -> Option<(Value, usize)> {
    let n = u64::from_le_bytes(b.get(..8)?.try_into().ok()?) as usize;
    let v = serde_json::from_slice(b.get(8..8usize.checked_add(n)?)?).ok()?;
    Some((v, 8 + n))
}

/// One config value set to a small or bad number (sizes stay ≤ 64: capped generation).
fn mutate_config(r: &mut Rng, toml_text: &str) -> String {
    let Ok(mut t) = toml_text.parse::<toml::Table>() else { return toml_text.to_string() };
    let sections: Vec<String> = t.keys().cloned().collect();
    if let Some(toml::Value::Table(sec)) = t.get_mut(r.pick(&sections)) {
        let keys: Vec<String> = sec.keys().cloned().collect();
        if !keys.is_empty() {
            let k = r.pick(&keys).clone();
            let v = match r.below(4) {
                0 => toml::Value::Float(*r.pick(&[1.5, -0.1, f64::NAN, f64::INFINITY, 0.0, 1e-9])),
                1 => toml::Value::String("x".into()),
                _ => toml::Value::Integer(*r.pick(&[0, 1, 2, 3, 4, 7, 8, 16, 64, -1])),
            };
            if r.chance(8) {
                sec.remove(&k);
            } else {
                sec.insert(k, v);
            }
        }
    }
    toml::to_string(&t).unwrap_or_default()
}

impl Target for CheckpointFile {
    fn name(&self) -> &'static str {
        "checkpoint"
    }
    fn mutate(&self, r: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
        let Some((mut h, data_at)) = header(input).filter(|_| r.below(4) != 0) else {
            let mut b = input.to_vec();
            mutate::bytes(r, &mut b, other);
            return b;
        };
        let config = h["__metadata__"]["config"].as_str().map(str::to_string);
        match config {
            Some(c) if r.chance(2) => h["__metadata__"]["config"] = Value::from(mutate_config(r, &c)),
            _ => mutate::json(r, &mut h),
        }
        with_header(&h, &input[data_at..])
    }
    fn check(&self, input: &[u8]) -> Verdict {
        let path = scratch().join("fuzz.safetensors");
        if let Ok(c) = zlik::train::checkpoint::Checkpoint::from_bytes(&path, input) {
            for (name, (shape, v)) in &c.tensors {
                let n = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
                if n != Some(v.len()) || !v.iter().all(|x| x.is_finite()) {
                    return Err(format!(
                        "tensor {name} {shape:?} accepted with {} values (or non-finite)",
                        v.len()
                    ));
                }
            }
        }
        let _ = std::fs::write(&path, input);
        match zlik::train::run::load_model(&path, &Device::cpu()) {
            Ok(l) => l
                .cfg
                .validate()
                .map(|_| true)
                .map_err(|e| format!("a model loaded with an invalid config: {e}")),
            Err(_) => Ok(false),
        }
    }
}

/// Config files: parse + validate; a config that validates (and is small) must build
/// every model and run a forward.
pub struct ConfigFile;

impl Target for ConfigFile {
    fn name(&self) -> &'static str {
        "config"
    }
    fn mutate(&self, r: &mut Rng, input: &[u8], other: &[u8]) -> Vec<u8> {
        let text = String::from_utf8_lossy(input).into_owned();
        match r.below(4) {
            0 | 1 => mutate_config(r, &text).into_bytes(),
            2 => {
                let mut lines: Vec<&str> = text.lines().collect();
                if !lines.is_empty() {
                    let i = r.below(lines.len());
                    if r.chance(2) {
                        lines.remove(i);
                    } else {
                        lines.insert(r.below(lines.len()), lines[i]);
                    }
                }
                lines.join("\n").into_bytes()
            }
            _ => {
                let mut b = input.to_vec();
                mutate::bytes(r, &mut b, other);
                b
            }
        }
    }
    fn check(&self, input: &[u8]) -> Verdict {
        let path: PathBuf = scratch().join("fuzz.toml");
        let _ = std::fs::write(&path, input);
        let Ok(cfg) = zlik::models::config::load(&path) else { return Ok(false) };
        if ModelKind::ALL.iter().any(|&k| param_floor(k, &cfg) > 1 << 20) {
            return Ok(true); // valid but too big to build inside the memory cap
        }
        forward_every_model(&cfg).map(|_| true)
    }
}

fn forward_every_model(cfg: &RunConfig) -> Result<(), String> {
    let dev = Device::cpu();
    let (h, p) = (cfg.zlik.history, cfg.zlik.horizon);
    for kind in ModelKind::ALL {
        let run = || -> zlik::Result<Vec<usize>> {
            let m = Model::build(kind, cfg, 0, &dev)?;
            let x = Tensor::from_vec(vec![0.1; h * 8], &[1, h, 8], &dev)?;
            let u = Tensor::from_vec(vec![0.1; p * 2], &[1, p, 2], &dev)?;
            let zd = kind.condition_dim(cfg).unwrap_or(cfg.zlik.damage_dim);
            let z = Tensor::from_vec(vec![0.1; zd], &[1, zd], &dev)?;
            Ok(m.forward(&x, &u, Some(&z), &Ctx::train(1))?.shape().to_vec())
        };
        match run() {
            Ok(s) if s == [1, p, 6] => {}
            Ok(s) => return Err(format!("{kind}: output shape {s:?} for a validated config")),
            Err(e) => return Err(format!("{kind}: a validated config failed to build or run: {e}")),
        }
    }
    Ok(())
}
