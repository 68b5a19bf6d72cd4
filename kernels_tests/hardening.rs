//! Regression tests of the hardening issue (#14), one per fault class that needs a
//! trained run: prediction requests, resuming with another config, two trainers on one
//! run folder. (Shard, set and config faults are unit tests beside their readers.)
use super::train_runs::{dataset, stage, tiny_config};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use zlik::cli::predict::predict_json;
use zlik::deploy::Predictor;
use zlik::models::ModelKind;
use zlik::train::run;
use zlik::Device;

/// A CleanTransformer (no description needed) trained for a few steps, made once.
fn clean_run() -> &'static PathBuf {
    static R: OnceLock<PathBuf> = OnceLock::new();
    R.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("zlik-hardening-clean-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        run::train(&stage(&tiny_config(), &dir, false, None), ModelKind::Clean, Some(&dataset().1)).unwrap();
        dir
    })
}

fn request(b: usize, h: usize, p: usize, value: f32) -> String {
    let hist = vec![vec![[value; 8]; h]; b];
    let fut = vec![vec![[value; 2]; p]; b];
    serde_json::json!({"history": hist, "future_cmds": fut}).to_string()
}

#[test]
fn predict_requests_are_checked_row_by_row_and_outputs_must_be_finite() {
    let pred = Predictor::load(clean_run(), &Device::cpu(), None).unwrap();
    let (h, p) = (pred.history(), pred.horizon());
    let file = Path::new("req.json");
    let err = |text: &str| predict_json(&pred, text, file).unwrap_err().to_string();
    let ok = predict_json(&pred, &request(2, h, p, 0.1), file).unwrap();
    assert_eq!(ok["deltas"].as_array().unwrap().len(), 2);
    let e = err(&request(0, h, p, 0.1));
    assert!(e.contains("req.json") && e.contains("empty"), "{e}");
    // Ragged: rows of H − 1 and H + 1 steps have the right total length.
    let mut v: serde_json::Value = serde_json::from_str(&request(2, h, p, 0.1)).unwrap();
    v["history"][0].as_array_mut().unwrap().pop();
    let extra = v["history"][1][0].clone();
    v["history"][1].as_array_mut().unwrap().push(extra);
    let e = err(&v.to_string());
    assert!(e.contains("\"history\" row 0") && e.contains(&format!("takes {h}")), "{e}");
    let e = err(&request(1, h, p + 1, 0.1));
    assert!(e.contains("\"future_cmds\" row 0"), "{e}");
    // Extreme values overflow inside the model: an error, never `null` in the output.
    let e = format!("{:#}", predict_json(&pred, &request(1, h, p, 3e38), file).unwrap_err());
    assert!(e.contains("not finite"), "{e}");
}
