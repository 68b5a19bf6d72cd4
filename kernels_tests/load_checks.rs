//! One load check for every entry point (docs/reliability.md, "Checkpoints and other
//! files read"): a checkpoint edited with its checksums recomputed, or a PyTorch state
//! dict, is refused the same way by predict (`Predictor::load`: also `score` and
//! Python's `Model.load`), eval (`persist::load_model`), resume and import-torch, each
//! error naming the tensor or field. And inputs no vehicle produces are refused.
use super::train_runs::{dataset, stage, tiny_config};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use zlik::deploy::{rollout_batch, Predictor};
use zlik::models::ModelKind;
use zlik::nn::Module;
use zlik::train::checkpoint::Checkpoint;
use zlik::train::run;
use zlik::Device;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("zlik-load-checks-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A ZLIK run (its best checkpoint carries the z_x rows) and a pre-training run (its
/// text head has BatchNorm counters), a few steps each, made once.
fn runs() -> &'static (PathBuf, PathBuf) {
    static R: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    R.get_or_init(|| {
        let (zlik, pre) = (temp("zlik"), temp("pretrain"));
        let z = dataset().1.as_path();
        run::train(&stage(&tiny_config(), &zlik, false, None), ModelKind::Zlik, Some(z)).unwrap();
        run::pretrain(&stage(&tiny_config(), &pre, false, None), z).unwrap();
        (zlik, pre)
    })
}

/// A copy of run folder `from` whose two checkpoints went through `edit` (checksums
/// recomputed on save, as a tool that rewrites the file would).
fn tampered(from: &Path, name: &str, edit: impl Fn(&mut Checkpoint)) -> PathBuf {
    let dir = temp(name);
    for f in ["best.safetensors", "checkpoint.safetensors"] {
        let mut c = Checkpoint::load(&from.join(f)).unwrap();
        edit(&mut c);
        c.save(&dir.join(f)).unwrap();
    }
    dir
}

/// The errors of the model entry points on `dir`: predict and eval.
fn model_errors(dir: &Path) -> [String; 2] {
    let dev = Device::cpu();
    let predict = Predictor::load(dir, &dev, None).err().map(|e| e.to_string());
    let eval = zlik::persist::load_model(dir, &dev).err().map(|e| e.to_string());
    [
        predict.unwrap_or_else(|| "predict accepted it".into()),
        eval.unwrap_or_else(|| "eval accepted it".into()),
    ]
}

#[test]
fn every_entry_point_refuses_the_same_tampered_checkpoint() {
    let (zlik, pre) = runs();
    let std0 = tampered(zlik, "std0", |c| {
        let mut n: serde_json::Value = serde_json::from_str(&c.meta["normalizer"]).unwrap();
        n["std"][2] = 0.0.into();
        c.meta.insert("normalizer".into(), n.to_string());
    });
    for e in model_errors(&std0) {
        assert!(e.contains("`normalizer`") && e.contains("channel 2"), "{e}");
    }
    let rows = tampered(zlik, "rows", |c| {
        let (shape, v) = c.tensors["damage.z"].clone();
        c.tensors.insert("damage.z".into(), (vec![shape[0], 3], v[..shape[0] * 3].to_vec()));
    });
    for e in model_errors(&rows) {
        assert!(e.contains("`damage.z`") && e.contains("[") && e.contains("3]"), "{e}");
    }
    // A negative BatchNorm count in a pre-training run: refused on resume and when the
    // text head is loaded to embed sentences.
    let counter = "text_head.bn1.num_batches_tracked";
    let neg = tampered(pre, "counter", |c| {
        c.tensors.get_mut(counter).expect("the text head has a BatchNorm count").1[0] = -3.0;
    });
    let e =
        zlik::persist::load_text_head(&neg, &Device::cpu()).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(e.contains(counter) && e.contains("-3"), "{e}");
    let resume = run::pretrain(&stage(&tiny_config(), &neg, true, None), &dataset().1);
    let e = resume.expect_err("resume refused").to_string();
    assert!(e.contains(counter), "{e}");
}

#[test]
fn a_trainer_state_the_plan_cannot_reach_is_not_resumed() {
    let (zlik, _) = runs();
    let far = tampered(zlik, "step", |c| {
        let mut st: serde_json::Value = serde_json::from_str(&c.meta["state"]).unwrap();
        st["step"] = 1_000_000_000u64.into();
        st["finished"] = false.into();
        c.meta.insert("state".into(), st.to_string());
    });
    let z = Some(dataset().1.as_path());
    let e = run::train(&stage(&tiny_config(), &far, true, None), ModelKind::Zlik, z).expect_err("refused");
    let e = e.to_string();
    assert!(e.contains("trainer state") && e.contains("1000000000"), "{e}");
}

/// import-torch's state dict passes the same gate: non-finite weights and counters that
/// are not 0-d whole numbers are refused by name.
#[test]
fn imported_weights_are_checked_like_stored_ones() {
    use zlik::train::torch_import::{assign, read_state_dict};
    let dev = Device::cpu();
    let head = zlik::models::vicreg::TextHead::new(8, 4, &mut zlik::rng::SplitMix64(1), &dev).unwrap();
    let dir = temp("import");
    let state = |name: &str, edit: &dyn Fn(&mut Checkpoint)| {
        let mut c = Checkpoint::new();
        c.put_named(&head.named_tensors()).unwrap();
        edit(&mut c);
        let p = dir.join(format!("{name}.safetensors"));
        c.save(&p).unwrap();
        (read_state_dict(&p).unwrap(), p)
    };
    let (good, p) = state("good", &|_| {});
    assign(&head, &good, &p).unwrap();
    let weight = head.named_tensors()[0].0.clone();
    let (sd, p) = state("nan", &|c| c.tensors.get_mut(&weight).unwrap().1[1] = f32::NAN);
    let e = assign(&head, &sd, &p).unwrap_err().to_string();
    assert!(e.contains(&weight) && e.contains("NaN"), "{e}");
    let counter = "bn1.num_batches_tracked";
    let (sd, p) = state("wide", &|c| {
        c.tensors.insert(counter.into(), (vec![2], vec![1.0, 2.0]));
    });
    let e = assign(&head, &sd, &p).unwrap_err().to_string();
    assert!(e.contains(counter) && e.contains("shape [2]"), "{e}");
    let (sd, p) = state("negative", &|c| c.tensors.get_mut(counter).unwrap().1[0] = -1.0);
    let e = assign(&head, &sd, &p).unwrap_err().to_string();
    assert!(e.contains(counter) && e.contains("-1"), "{e}");
}

/// History rows, commands and start poses a vehicle cannot have: refused by row, step
/// and channel before the model runs.
#[test]
fn predict_refuses_states_no_vehicle_has() {
    let (zlik, _) = runs();
    let pred = Predictor::load(zlik, &Device::cpu(), None).unwrap();
    let (h, p) = (pred.history(), pred.horizon());
    let z = vec![0.0; pred.damage_dim()];
    let (hist, fut) = (vec![0.01f32; h * 8], vec![0.5f32; p * 2]);
    pred.predict(1, &hist, &fut, Some(&z)).unwrap();
    let mut yaw = hist.clone();
    yaw[3 * 8 + 5] = 1e30;
    let e = pred.predict(1, &yaw, &fut, Some(&z)).unwrap_err().to_string();
    assert!(e.contains("history row 0 step 3 channel 5") && e.contains("[−π, π]"), "{e}");
    let mut fast = fut.clone();
    fast[1] = -1e6;
    let e = pred.predict(1, &hist, &fast, Some(&z)).unwrap_err().to_string();
    assert!(e.contains("future_cmds row 0 step 0 channel 1"), "{e}");
    let deltas = vec![0.0f32; p * 6];
    let mut pose = vec![0.0f64; 6];
    rollout_batch(&pose, &deltas, p).unwrap();
    pose[0] = 1e308;
    let e = rollout_batch(&pose, &deltas, p).unwrap_err().to_string();
    assert!(e.contains("pose row 0 channel 0") && e.contains("1e7 m"), "{e}");
}

/// A set only a later model reads is checked with the rest before a study trains, and
/// a set name cannot leave the dataset.
#[test]
fn every_set_the_config_names_is_checked_up_front() {
    let mut cfg = tiny_config();
    run::check_sets(&cfg, &dataset().0).unwrap();
    cfg.data.healthy_set = "train_4wd_healthyy".into();
    let e = run::check_sets(&cfg, &dataset().0).unwrap_err().to_string();
    assert!(e.contains("[data] healthy_set = \"train_4wd_healthyy\"") && e.contains("sets here"), "{e}");
    cfg.data.healthy_set = "../elsewhere".into();
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("[data] healthy_set") && e.contains("inside the dataset"), "{e}");
}
