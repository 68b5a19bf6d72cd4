//! The seed corpus (fuzz/corpus, committed; `ZLIK_FUZZ_WRITE_SEEDS=1` rewrites it from
//! our writers) and the tiny trained run the predict target loads.
use std::path::{Path, PathBuf};
use zlik::data::schema::*;
use zlik::data::shard::ShardWriter;

fn trial(id: &str, class: DamageClass) -> Trial {
    Trial {
        trial_id: id.into(),
        rate_hz: 20.0,
        vehicle: VehicleInfo {
            id: "train_4wd".into(),
            mass_kg: 1888.0,
            drivetrain: Drivetrain::Awd,
            wheelbase_m: 2.9,
            track_m: 1.65,
        },
        damage_class: class,
        health: serde_json::json!({"wheels": [{"pressure": 0.2}, {"pressure": 1.0}]}),
        description: "The front left tire is flat.".into(),
        onset: None,
    }
}

fn steps(id: &str, n: u64, extras: bool) -> Vec<Step> {
    (0..n)
        .map(|k| {
            let t = k as f64 * 0.05;
            Step {
                trial_id: id.into(),
                step: k,
                t,
                pose: [2.0 * t, 0.1 * t * t, 0.01, 0.002, -0.001, 0.05 * t],
                cmd: [2.0, 0.1],
                twist: extras.then_some([2.0, 0.0, 0.0, 0.0, 0.0, 0.05]),
                actuation: extras.then_some(Actuation { throttle: 0.3, steer: 0.1, brake: 0.0 }),
            }
        })
        .collect()
}

fn shard(path: &Path, compression: Option<mcap::Compression>, trials: &[(&str, DamageClass, u64, bool)]) {
    let mut w = ShardWriter::create_named(path, TRIAL_SCHEMA, STEP_SCHEMA, compression).expect("seed shard");
    for (i, &(id, class, n, extras)) in trials.iter().enumerate() {
        w.write_trial(&trial(id, class), &steps(id, n, extras), i as u64 * 30_000_000_000)
            .expect("seed trial");
    }
    w.finish().expect("seed shard");
}

fn npy(descr: &str, shape: &str, values: &[f64], version: u8) -> Vec<u8> {
    let mut h = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}").into_bytes();
    let pre = if version == 1 { 10 } else { 12 };
    while (h.len() + pre + 1) % 64 != 0 {
        h.push(b' ');
    }
    h.push(b'\n');
    let mut b = vec![0x93, b'N', b'U', b'M', b'P', b'Y', version, 0];
    if version == 1 {
        b.extend((h.len() as u16).to_le_bytes());
    } else {
        b.extend((h.len() as u32).to_le_bytes());
    }
    b.extend(h);
    for &x in values {
        if descr == "<f4" {
            b.extend((x as f32).to_le_bytes());
        } else {
            b.extend(x.to_le_bytes());
        }
    }
    b
}

fn request(b: usize, h: usize, p: usize, pose: bool) -> serde_json::Value {
    let mut v = serde_json::json!({
        "history": vec![vec![[0.1, 0.0, 0.0, 0.0, 0.0, 0.005, 2.0, 0.1]; h]; b],
        "future_cmds": vec![vec![[2.0, 0.1]; p]; b],
    });
    if pose {
        v["pose"] = serde_json::json!(vec![[0.0, 0.0, 0.0, 0.0, 0.0, 0.3]; b]);
        v["description"] = serde_json::json!(vec!["The front left tire is flat."; b]);
    }
    v
}

pub fn write_all(dir: &Path) {
    let sub = |s: &str| {
        let d = dir.join(s);
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("corpus folder");
        d
    };
    let d = sub("shard");
    use mcap::Compression::{Lz4, Zstd};
    let (puncture, none, fall, axle) =
        (DamageClass::TirePuncture, DamageClass::None, DamageClass::Fall, DamageClass::BrokenAxle);
    shard(&d.join("zstd.mcap"), Some(Zstd), &[("a0", puncture, 30, false), ("a1", none, 20, false)]);
    shard(&d.join("lz4.mcap"), Some(Lz4), &[("b0", fall, 25, true)]);
    // The same trial id as zstd.mcap: the folder target then sees a duplicate.
    shard(&d.join("raw.mcap"), None, &[("a1", axle, 12, true)]);
    let d = sub("npy");
    std::fs::write(d.join("f4.npy"), npy("<f4", "(2, 3)", &[1.0, 0.0, 0.5, 0.0, 2.0, 1.0], 1)).expect("seed");
    std::fs::write(d.join("f8-v2.npy"), npy("<f8", "(1, 4)", &[0.5, 0.5, 0.5, 0.5], 2)).expect("seed");
    let d = sub("predict");
    std::fs::write(d.join("two.json"), request(2, 40, 10, false).to_string()).expect("seed");
    std::fs::write(d.join("pose.json"), request(1, 40, 10, true).to_string()).expect("seed");
    // `sub` empties the folder; clean-tiny-format1.safetensors (a format-1 file written
    // before format 2 existed) is kept aside and restored.
    let old = std::fs::read(dir.join("checkpoint/clean-tiny-format1.safetensors")).ok();
    let d = sub("checkpoint");
    if let Some(b) = old {
        std::fs::write(d.join("clean-tiny-format1.safetensors"), b).expect("seed");
    }
    let run = tiny_run(&crate::targets::scratch().join("seed-run"));
    std::fs::copy(run.join("best.safetensors"), d.join("clean-tiny.safetensors")).expect("seed");
    let d = sub("config");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for c in ["quick", "paper"] {
        std::fs::copy(root.join(format!("configs/{c}.toml")), d.join(format!("{c}.toml"))).expect("seed");
    }
    println!("seed corpus written to {}", dir.display());
}

/// A CleanTransformer (d 16) trained for 2 steps on 6 simulated healthy trials.
pub fn tiny_run(dir: &Path) -> PathBuf {
    use zlik::sim::generate::{generate_set, Mix, SetSpec};
    let _ = std::fs::remove_dir_all(dir);
    let mut cfg = zlik::models::config::load_named("quick").expect("quick config");
    for t in [&mut cfg.clean, &mut cfg.monolithic, &mut cfg.monolithic_large, &mut cfg.anycar] {
        (t.d_model, t.d_ff, t.heads) = (16, 32, 2);
    }
    (cfg.train.batch, cfg.train.stride, cfg.train.max_steps, cfg.train.val_fraction) = (16, 25, 2, 0.2);
    let set = SetSpec {
        name: "train_4wd_healthy".into(),
        vehicle: "train_4wd".into(),
        trials: 6,
        mix: Mix::Healthy,
        physics_of: None,
        wording: Default::default(),
        onset_window_s: None,
    };
    generate_set(&set, &dir.join("data"), 0, &indicatif::ProgressBar::hidden()).expect("tiny set");
    let run_dir = dir.join("clean");
    let stage = zlik::train::run::Stage {
        cfg,
        data: dir.join("data"),
        device: zlik::Device::cpu(),
        fit: zlik::train::FitOptions {
            run_dir: run_dir.clone(),
            resume: false,
            stop_after: None,
            progress: None,
        },
    };
    zlik::train::run::train(&stage, zlik::models::ModelKind::Clean, None).expect("tiny run trains");
    run_dir
}
