//! The trainer end to end on a tiny simulated dataset: a killed-and-resumed run equals
//! an uninterrupted one bit for bit (CPU backend), every model trains, the fine-tune
//! budget is exact, and bad inputs give named errors.
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use zlik::models::config::RunConfig;
use zlik::models::ModelKind;
use zlik::rng::SplitMix64;
use zlik::text::{dataset_descriptions, EmbeddingTable};
use zlik::train::checkpoint::Checkpoint;
use zlik::train::run::{self, Stage};
use zlik::train::FitOptions;
use zlik::Device;

/// A `tiny` dataset and a random 128-d z_x table for its descriptions, made once.
pub(crate) fn dataset() -> &'static (PathBuf, PathBuf) {
    static D: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    D.get_or_init(|| {
        let root = std::env::temp_dir().join(format!("zlik-train-runs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let bar = indicatif::ProgressBar::hidden();
        for set in zlik::sim::generate::preset("tiny").unwrap() {
            zlik::sim::generate::generate_set(&set, &root, 0, &bar).unwrap();
        }
        let mut z = EmbeddingTable::new("random test vectors", 128);
        let mut r = SplitMix64(5);
        for s in dataset_descriptions(&[&root]).unwrap() {
            let v: Vec<f32> = (0..128).map(|_| r.next_f32() - 0.5).collect();
            z.push_raw(&s, &v).unwrap();
        }
        let zp = root.join("z.safetensors");
        z.save(&zp).unwrap();
        (root, zp)
    })
}

pub(crate) fn tiny_config() -> RunConfig {
    zlik::models::config::load_named("tiny").unwrap()
}

#[test]
fn tiny_is_quick_scaled_down() {
    let mut c = zlik::models::config::load_named("quick").unwrap();
    (c.zlik.d_model, c.zlik.d_ff, c.zlik.heads) = (16, 32, 2);
    for t in [&mut c.clean, &mut c.monolithic, &mut c.monolithic_large, &mut c.anycar] {
        (t.d_model, t.d_ff, t.heads) = (16, 32, 2);
    }
    for t in [&mut c.train, &mut c.finetune] {
        (t.batch, t.stride, t.epochs, t.max_steps, t.log_every, t.checkpoint_every) = (16, 25, 3, 9, 2, 4);
        t.max_val_windows = 64;
    }
    c.train.val_fraction = 0.2;
    assert_eq!(serde_json::to_string(&c).unwrap(), serde_json::to_string(&tiny_config()).unwrap());
}

pub(crate) fn stage(cfg: &RunConfig, run_dir: &Path, resume: bool, stop_after: Option<usize>) -> Stage {
    Stage {
        cfg: cfg.clone(),
        data: dataset().0.clone(),
        device: Device::cpu(),
        fit: FitOptions { run_dir: run_dir.to_path_buf(), resume, stop_after, progress: None },
    }
}

fn weights(dir: &Path) -> Vec<(String, Vec<f32>)> {
    let c = Checkpoint::load(&dir.join("checkpoint.safetensors")).unwrap();
    c.tensors.into_iter().map(|(k, (_, v))| (k, v)).collect()
}

#[test]
fn resumed_run_is_bit_identical_to_an_uninterrupted_one() {
    let (_, z) = dataset();
    let cfg = tiny_config();
    let base = std::env::temp_dir().join(format!("zlik-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (a, b) = (base.join("straight"), base.join("killed"));
    let full = run::train(&stage(&cfg, &a, false, None), ModelKind::Zlik, Some(z)).unwrap();
    // Killed at step 5 (mid-epoch, between checkpoints), then resumed to the end.
    let part = run::train(&stage(&cfg, &b, false, Some(5)), ModelKind::Zlik, Some(z)).unwrap();
    assert_eq!(part.step, 5);
    let err = run::train(&stage(&cfg, &b, false, None), ModelKind::Zlik, Some(z)).unwrap_err().to_string();
    assert!(err.contains("--resume"), "{err}");
    let resumed = run::train(&stage(&cfg, &b, true, None), ModelKind::Zlik, Some(z)).unwrap();
    assert_eq!(full.step, 9);
    assert_eq!(resumed.step, full.step);
    assert_eq!(resumed.best_val, full.best_val);
    let (wa, wb) = (weights(&a), weights(&b));
    assert_eq!(wa.len(), wb.len());
    for ((ka, va), (kb, vb)) in wa.iter().zip(&wb) {
        assert_eq!(ka, kb);
        let same = va.iter().zip(vb).all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(same, "tensor {ka} differs after resume");
    }
    for f in ["best.safetensors", "metrics.jsonl", "curves.png"] {
        assert!(b.join(f).exists(), "{f} missing");
    }
    std::fs::remove_dir_all(&base).ok();
}

#[test]
fn every_model_trains_and_reloads_from_its_checkpoint() {
    let (_, z) = dataset();
    let cfg = tiny_config();
    let base = std::env::temp_dir().join(format!("zlik-models-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    for kind in ModelKind::ALL {
        let dir = base.join(kind.name());
        let st = run::train(&stage(&cfg, &dir, false, None), kind, Some(z)).unwrap();
        let v = st.best_val.expect("validation loss");
        assert!(v.is_finite() && v > 0.0, "{kind}: validation loss {v}");
        let loaded = run::load_model(&dir, &Device::cpu()).unwrap();
        assert_eq!(loaded.kind, kind);
        assert_eq!(loaded.cfg, cfg);
    }
    // AnyCar fine-tuned on exactly 20 s of damaged test-vehicle driving.
    let ft = base.join("anycar-ft");
    let st = run::finetune(&stage(&cfg, &ft, false, None), &base.join("anycar"), 20.0, None).unwrap();
    assert!(st.step > 0);
    let c = Checkpoint::load(&ft.join("best.safetensors")).unwrap();
    assert_eq!(c.meta["finetune_seconds"], "20");
    std::fs::remove_dir_all(&base).ok();
}

#[test]
fn training_inputs_are_checked_with_the_fix_named() {
    let (root, z) = dataset();
    let cfg = tiny_config();
    let dir = std::env::temp_dir().join(format!("zlik-bad-{}", std::process::id()));
    let err =
        |k, d: Option<&Path>| run::train(&stage(&cfg, &dir, false, None), k, d).unwrap_err().to_string();
    let m = err(ModelKind::Zlik, None);
    assert!(m.contains("--damage") && m.contains("embed-damage"), "{m}");
    // A sentence table (384-d) where the z_x table (128-d) belongs.
    let wrong = root.join("wrong-dim.safetensors");
    let mut t = EmbeddingTable::new("x", 384);
    t.push("a", &[1.0; 384]).unwrap();
    t.save(&wrong).unwrap();
    let m = err(ModelKind::Zlik, Some(&wrong));
    assert!(m.contains("384") && m.contains("damage_dim"), "{m}");
    // A table that lacks the dataset's descriptions.
    let mut t = EmbeddingTable::new("x", 128);
    t.push_raw("something else", &[0.5; 128]).unwrap();
    let partial = root.join("partial.safetensors");
    t.save(&partial).unwrap();
    let m = err(ModelKind::Monolithic, Some(&partial));
    assert!(m.contains("not in the embedding table") && m.contains("zlik embed"), "{m}");
    // A corrupt checkpoint.
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("best.safetensors"), b"\x10\x00\x00\x00\x00\x00\x00\x00{broken").unwrap();
    let m = run::load_model(&dir, &Device::cpu()).err().expect("must fail").to_string();
    assert!(m.contains("best.safetensors") && m.contains("corrupt"), "{m}");
    std::fs::remove_dir_all(&dir).ok();
    let _ = z;
}

/// Paraphrase augmentation: a table without the paraphrases is refused with
/// the command that builds one; with them the model trains on other vectors than without,
/// and a killed run still resumes bit for bit.
#[test]
fn paraphrase_augmentation_trains_on_tabled_paraphrases_and_resumes() {
    let (root, plain) = dataset();
    let mut cfg = tiny_config();
    cfg.train.paraphrases = 3;
    let base = std::env::temp_dir().join(format!("zlik-paraphrase-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let m = run::train(&stage(&cfg, &base.join("refused"), false, None), ModelKind::Zlik, Some(plain))
        .unwrap_err()
        .to_string();
    assert!(m.contains("not in the embedding table") && m.contains("--paraphrases 3"), "{m}");
    // The plain table's vectors for the stored descriptions, random ones for paraphrases.
    let old = EmbeddingTable::load(plain).unwrap();
    let mut z = EmbeddingTable::new("random test vectors", 128);
    let mut r = SplitMix64(6);
    let index = old.index();
    let sentences = zlik::text::dataset_sentences(&[root], 3).unwrap();
    assert!(sentences.len() > 2 * index.len(), "{} sentences, {} stored", sentences.len(), index.len());
    for s in &sentences {
        let v: Vec<f32> = match index.get(s.as_str()) {
            Some(&i) => old.row(i).to_vec(),
            None => (0..128).map(|_| r.next_f32() - 0.5).collect(),
        };
        z.push_raw(s, &v).unwrap();
    }
    let zp = base.join("z-paraphrased.safetensors");
    z.save(&zp).unwrap();
    let (a, b, c) = (base.join("a"), base.join("b"), base.join("plain"));
    let full = run::train(&stage(&cfg, &a, false, None), ModelKind::Zlik, Some(&zp)).unwrap();
    run::train(&stage(&tiny_config(), &c, false, None), ModelKind::Zlik, Some(&zp)).unwrap();
    assert_ne!(weights(&a), weights(&c), "the paraphrases changed nothing");
    run::train(&stage(&cfg, &b, false, Some(5)), ModelKind::Zlik, Some(&zp)).unwrap();
    let resumed = run::train(&stage(&cfg, &b, true, None), ModelKind::Zlik, Some(&zp)).unwrap();
    assert_eq!((resumed.step, resumed.best_val), (full.step, full.best_val));
    assert!(weights(&a) == weights(&b), "a resumed paraphrase run differs");
    std::fs::remove_dir_all(&base).ok();
}

/// Per-trial pooling (`[vicreg] pool`): pre-training on runs of windows of one
/// trial trains to finite losses with fewer, larger examples, differs from single
/// windows, and resumes bit for bit. The 128-d test table stands in for sentence vectors.
#[test]
fn pooled_pretraining_trains_and_resumes() {
    let (_, table) = dataset();
    let mut plain = tiny_config();
    plain.pretrain.batch = 4;
    let mut pooled = plain.clone();
    pooled.vicreg.pool = 3;
    let base = std::env::temp_dir().join(format!("zlik-pool-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (a, b, c) = (base.join("a"), base.join("b"), base.join("plain"));
    let full = run::pretrain(&stage(&pooled, &a, false, None), table).unwrap();
    let single = run::pretrain(&stage(&plain, &c, false, None), table).unwrap();
    let loss = full.epochs.last().unwrap().train_loss;
    assert!(loss.is_finite() && loss > 0.0, "pooled loss {loss}");
    // 9 training trials x 5 windows: 45 single windows, or 9 runs of 3, per epoch.
    assert!(full.step * 3 < single.step, "{} pooled steps vs {} single", full.step, single.step);
    assert_ne!(weights(&a), weights(&c));
    run::pretrain(&stage(&pooled, &b, false, Some(5)), table).unwrap();
    let resumed = run::pretrain(&stage(&pooled, &b, true, None), table).unwrap();
    assert_eq!(resumed.step, full.step);
    assert!(weights(&a) == weights(&b), "a resumed pooled pre-training differs");
    std::fs::remove_dir_all(&base).ok();
}

#[test]
fn finetune_budget_is_exact_and_reproducible() {
    let (root, _) = dataset();
    let pool = zlik::train::data::load_set(root, "test_fwd_finetune").unwrap();
    for secs in [20.0, 45.0] {
        let a = run::select_budget(&pool, secs, 0.05, 3);
        let b = run::select_budget(&pool, secs, 0.05, 3);
        let rows: usize = a.iter().map(|t| t.rows.len()).sum();
        assert_eq!(rows, (secs / 0.05) as usize);
        assert!(a.iter().all(|t| t.class != zlik::data::schema::DamageClass::None));
        assert_eq!(
            a.iter().map(|t| &t.trial_id).collect::<Vec<_>>(),
            b.iter().map(|t| &t.trial_id).collect::<Vec<_>>()
        );
    }
    assert_eq!(zlik::cli::parse_budget("5m").unwrap().secs, 300.0);
    assert_eq!(zlik::cli::parse_budget("1m30s").unwrap().secs, 90.0);
    assert_eq!(zlik::cli::parse_budget("90").unwrap().secs, 90.0);
    assert!(zlik::cli::parse_budget("soon").is_err());
    assert!(zlik::cli::parse_budget("0s").is_err());
}
