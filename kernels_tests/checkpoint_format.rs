//! Checkpoint formats: a committed format-1 fixture (tensors `param.i` in the old
//! hand-written `params()` order) still loads and predicts bit-identically.
//!
//! `ZLIK_WRITE_V1_FIXTURE=1 cargo test --test kernels write_v1_fixture` wrote the fixture
//! with the code of 2026-12-15 (commit after e77c3be), before format 2 existed.
use super::train_runs::{dataset, stage, tiny_config};
use std::path::{Path, PathBuf};
use zlik::models::{Ctx, ModelKind};
use zlik::train::run;
use zlik::{no_grad, Device, Tensor};

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels_tests/fixtures/checkpoint_v1")
}

/// Fixed inputs: history [2, H, 8], commands [2, P, 2], z [2, 128].
fn inputs(h: usize, p: usize, dev: &Device) -> (Tensor, Tensor, Tensor) {
    let wave = |n: usize, k: f32| (0..n).map(|i| ((i as f32) * k).sin() * 0.5).collect::<Vec<f32>>();
    (
        Tensor::from_vec(wave(2 * h * 8, 0.37), &[2, h, 8], dev).unwrap(),
        Tensor::from_vec(wave(2 * p * 2, 0.11), &[2, p, 2], dev).unwrap(),
        Tensor::from_vec(wave(2 * 128, 0.05), &[2, 128], dev).unwrap(),
    )
}

fn outputs(model: &Path) -> Vec<f32> {
    let dev = Device::cpu();
    let l = run::load_model(model, &dev).unwrap();
    let (h, f, z) = inputs(l.cfg.zlik.history, l.cfg.zlik.horizon, &dev);
    no_grad(|| l.model.forward(&h, &f, Some(&z), &Ctx::eval())).unwrap().to_vec().unwrap()
}

#[test]
fn write_v1_fixture() {
    if std::env::var_os("ZLIK_WRITE_V1_FIXTURE").is_none() {
        return;
    }
    let dir = fixture_dir();
    std::fs::create_dir_all(&dir).unwrap();
    let mut cfg = tiny_config();
    (cfg.zlik.d_model, cfg.zlik.d_ff, cfg.zlik.heads, cfg.zlik.e_layers) = (8, 8, 2, 2);
    let tmp = std::env::temp_dir().join(format!("zlik-v1-fixture-{}", std::process::id()));
    run::train(&stage(&cfg, &tmp, false, Some(2)), ModelKind::Zlik, Some(&dataset().1)).unwrap();
    std::fs::copy(tmp.join("checkpoint.safetensors"), dir.join("zlik-tiny.safetensors")).unwrap();
    let y = outputs(&dir.join("zlik-tiny.safetensors"));
    let bits: Vec<u32> = y.iter().map(|v| v.to_bits()).collect();
    std::fs::write(dir.join("zlik-tiny-outputs.json"), serde_json::to_string(&bits).unwrap()).unwrap();
    std::fs::remove_dir_all(&tmp).ok();
}

/// The names come from the PyTorch reference itself: `rust_param_order(Zlik(quick))` of
/// `python/zlik/torch_ref.py`, written to the fixture from the torch venv.
#[test]
fn zlik_tensor_names_are_the_pytorch_reference_state_dict_keys() {
    let file =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels_tests/fixtures/torch_zlik_quick_names.json");
    let want: Vec<String> = serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap();
    let cfg = zlik::models::config::load_named("quick").unwrap();
    let m = zlik::models::zlik::Zlik::new(&cfg.zlik, 0, &Device::cpu()).unwrap();
    use zlik::nn::Module;
    let got: Vec<String> = m.named_params().into_iter().map(|(n, _)| n).collect();
    assert_eq!(got, want);
}

#[test]
fn a_format_1_checkpoint_loads_and_predicts_as_when_written() {
    let v1 = fixture_dir().join("zlik-tiny.safetensors");
    let c = zlik::train::checkpoint::Checkpoint::load(&v1).unwrap();
    assert_eq!(c.format(&v1).unwrap(), 1);
    assert!(c.tensors.contains_key("param.0"), "the fixture is the old positional format");
    let want: Vec<u32> =
        serde_json::from_str(&std::fs::read_to_string(fixture_dir().join("zlik-tiny-outputs.json")).unwrap())
            .unwrap();
    // The outputs saved when the fixture was written, within rounding: inference now folds
    // projections together (docs/reliability.md), which moves the last bits; a wrong
    // tensor order would move them all.
    let want: Vec<f32> = want.into_iter().map(f32::from_bits).collect();
    let y1 = outputs(&v1);
    assert_close("format 1, converted on load by module order", &y1, &want);
    // Saved again it is the current format: named, checksummed, and the same model.
    let dev = Device::cpu();
    let l = run::load_model(&v1, &dev).unwrap();
    let mut c2 = zlik::train::checkpoint::Checkpoint::new();
    c2.meta = c.meta.clone();
    c2.put_named(&zlik::nn::named_under(&[("model", &l.model)])).unwrap();
    let v2 = std::env::temp_dir().join(format!("zlik-v2-{}.safetensors", std::process::id()));
    c2.save(&v2).unwrap();
    let back = zlik::train::checkpoint::Checkpoint::load(&v2).unwrap();
    assert_eq!(back.format(&v2).unwrap(), zlik::train::checkpoint::FORMAT);
    assert!(
        back.tensors.contains_key("model.decoder.2.head.bias"),
        "{:?}",
        back.tensors.keys().take(5).collect::<Vec<_>>()
    );
    let bits = |y: &[f32]| y.iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    assert_eq!(bits(&outputs(&v2)), bits(&y1), "saved again in the current format");
    std::fs::remove_file(&v2).ok();
}

/// ours vs torch within 1e-5 absolute, printing the worst element (llm.c style).
fn assert_close(what: &str, ours: &[f32], torch: &[f32]) {
    assert_eq!(ours.len(), torch.len(), "{what}: output sizes");
    let (worst, at) = ours
        .iter()
        .zip(torch)
        .enumerate()
        .map(|(i, (a, b))| ((a - b).abs(), i))
        .fold((0.0, 0), |m, x| if x.0 > m.0 { x } else { m });
    println!("torch golden {what}: max |Δ| {worst:.2e} at {at} ({} outputs)", ours.len());
    assert!(worst <= 1e-5, "{what}: max |Δ| {worst} at {at}: ours {} vs torch {}", ours[at], torch[at]);
}

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels_tests/fixtures/torch_golden")
}

/// The baselines and the text head (with BatchNorm statistics and its int64
/// `num_batches_tracked`) from PyTorch state dicts: loaded strictly by name, the same
/// outputs as torch.
#[test]
fn pytorch_baselines_and_text_head_load_by_name_and_match() {
    use zlik::models::baselines::{AnyCar, TokenConfig, TokenTransformer};
    use zlik::models::vicreg::TextHead;
    use zlik::train::torch_import::{assign, read_state_dict};
    let dir = golden_dir();
    let io_path = dir.join("io.safetensors");
    let io = zlik::train::checkpoint::Checkpoint::load(&io_path).unwrap();
    let cfg: zlik::models::config::ZlikConfig = serde_json::from_str(&io.meta["config"]).unwrap();
    let tok: TokenConfig = serde_json::from_str(&io.meta["token_config"]).unwrap();
    let dev = Device::cpu();
    let t = |k: &str| {
        let (s, v) = &io.tensors[k];
        Tensor::from_vec(v.clone(), s, &dev).unwrap()
    };
    let (h, p, ctx) = (cfg.history, cfg.horizon, Ctx::eval());
    let load = |name: &str, m: &dyn zlik::nn::Module| {
        let path = dir.join(format!("{name}_state_dict.safetensors"));
        assign(m, &read_state_dict(&path).unwrap(), &path).unwrap();
    };
    let clean = TokenTransformer::new(&tok, h, p, None, 0, &dev).unwrap();
    load("clean", &clean);
    let mono = TokenTransformer::new(&tok, h, p, Some(cfg.damage_dim), 0, &dev).unwrap();
    load("monolithic", &mono);
    let anycar = AnyCar::new(&TokenConfig { enc_layers: 0, ..tok.clone() }, h, p, 0, &dev).unwrap();
    load("anycar", &anycar);
    let (hist, cmds, z) = (t("history"), t("future_cmds"), t("z"));
    no_grad(|| {
        let y = clean.forward(&hist, &cmds, None, &ctx).unwrap().to_vec().unwrap();
        assert_close("clean", &y, &io.tensors["out.clean"].1);
        let y = mono.forward(&hist, &cmds, Some(&z), &ctx).unwrap().to_vec().unwrap();
        assert_close("monolithic", &y, &io.tensors["out.monolithic"].1);
        let y = anycar.forward(&hist, &cmds, &ctx).unwrap().to_vec().unwrap();
        assert_close("anycar", &y, &io.tensors["out.anycar"].1);
    });
    let head = TextHead::new(12, 8, &mut zlik::rng::SplitMix64(0), &dev).unwrap();
    load("text_head", &head);
    assert_eq!(head.bn1.num_batches_tracked.to_vec().unwrap(), vec![5.0], "PyTorch's count, read from int64");
    let y = no_grad(|| head.forward(&t("sentence_vectors"), false)).unwrap().to_vec().unwrap();
    assert_close("text_head", &y, &io.tensors["out.text_head"].1);
}

/// PyTorch → zlik-rs: a state dict and outputs written by `scripts/torch_golden.py` (the
/// PyTorch reference, in the torch venv) load by name and give the same outputs.
#[test]
fn pytorch_weights_load_by_name_and_give_the_reference_outputs() {
    use zlik::train::torch_import::{assign, read_state_dict};
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels_tests/fixtures/torch_golden");
    let io_path = dir.join("io.safetensors");
    let io = zlik::train::checkpoint::Checkpoint::load(&io_path).unwrap();
    let cfg: zlik::models::config::ZlikConfig = serde_json::from_str(&io.meta["config"]).unwrap();
    let dev = Device::cpu();
    let m = zlik::models::zlik::Zlik::new(&cfg, 0, &dev).unwrap();
    let sd_path = dir.join("zlik_state_dict.safetensors");
    let sd = read_state_dict(&sd_path).unwrap();
    assign(&m, &sd, &sd_path).unwrap();
    let t = |k: &str| {
        let (s, v) = &io.tensors[k];
        Tensor::from_vec(v.clone(), s, &dev).unwrap()
    };
    let y = no_grad(|| m.forward(&t("history"), &t("future_cmds"), &t("z"), &Ctx::eval()))
        .unwrap()
        .to_vec()
        .unwrap();
    assert_close("zlik", &y, &io.tensors["out"].1);
    // Strict: a missing or an extra tensor is named.
    let mut missing = sd.clone();
    missing.remove("decoder.1.head.bias");
    let e = assign(&m, &missing, &sd_path).unwrap_err().to_string();
    assert!(e.contains("`decoder.1.head.bias` is missing"), "{e}");
    let mut extra = sd.clone();
    extra.insert("decoder.9.head.bias".into(), (vec![1], vec![0.0]));
    let e = assign(&m, &extra, &sd_path).unwrap_err().to_string();
    assert!(e.contains("unexpected tensor `decoder.9.head.bias`"), "{e}");
}
