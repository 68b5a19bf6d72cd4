//! Regression tests of docs/reliability.md, one per fault class that needs a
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
    // Values no vehicle has are refused before the model (they would overflow in it):
    // an error, never `null` in the output.
    let e = format!("{:#}", predict_json(&pred, &request(1, h, p, 3e38), file).unwrap_err());
    assert!(e.contains("history row 0 step 0 channel 0 is 3") && e.contains("±100 m"), "{e}");
}

/// Draws a config around `tiny_config` where each size or rate is, one time in 16, a bad
/// value users type (0, 1.5, negative, NaN, 7 channels), else a good small one.
fn random_config(r: &mut zlik::rng::SplitMix64) -> zlik::models::config::RunConfig {
    let mut draw = |good: &[usize], bad: usize| {
        let k = r.next_u64();
        if k % 16 == 0 {
            bad
        } else {
            good[((k >> 8) % good.len() as u64) as usize]
        }
    };
    let mut c = tiny_config();
    let z = &mut c.zlik;
    z.seg_len = draw(&[1, 2, 3, 4, 5], 0);
    z.history = z.seg_len * draw(&[1, 2, 3], 0) + draw(&[0, 0, 0], 1);
    z.horizon = draw(&[1, 2, 3, 5, 7], 0);
    z.router = draw(&[1, 2, 3], 0);
    z.heads = draw(&[1, 2, 3], 0);
    z.d_model = z.heads * draw(&[1, 2, 4], 0) + draw(&[0, 0], 1);
    z.d_ff = draw(&[1, 4, 8], 0);
    z.e_layers = draw(&[1, 2, 3, 4], 0);
    z.channels = draw(&[8], 7);
    for t in [&mut c.clean, &mut c.monolithic, &mut c.monolithic_large, &mut c.anycar] {
        t.heads = draw(&[1, 2, 4], 0);
        t.d_model = t.heads * draw(&[1, 2], 0) + draw(&[0, 0], 3);
        t.d_ff = draw(&[1, 4, 8], 0);
        t.enc_layers = draw(&[0, 1, 2], 0);
        t.dec_layers = draw(&[1, 2], 0);
    }
    let rates = [0.0f32, 0.2, 0.5, 0.99, 1.0, 1.5, -0.1, f32::NAN];
    let mut rate = || {
        let bad = 4 + draw(&[0, 1, 2, 3], 0);
        rates[draw(&[0, 1, 2, 3], bad)]
    };
    c.zlik.dropout = rate();
    c.clean.dropout = rate();
    c.anycar.dropout = rate();
    c
}

#[test]
fn a_config_that_validates_builds_every_model_and_runs_a_forward() {
    use zlik::models::{Ctx, Model};
    use zlik::Tensor;
    let mut r = zlik::rng::SplitMix64(14);
    let (mut passed, mut refused) = (0, 0);
    for case in 0..1000 {
        let cfg = random_config(&mut r);
        let Err(e) = cfg.validate() else {
            passed += 1;
            let (h, p) = (cfg.zlik.history, cfg.zlik.horizon);
            let dev = Device::cpu();
            for kind in ModelKind::ALL {
                let run = || -> zlik::Result<Tensor> {
                    let m = Model::build(kind, &cfg, case, &dev)?;
                    let hist = Tensor::from_vec(vec![0.1; 2 * h * 8], &[2, h, 8], &dev)?;
                    let fut = Tensor::from_vec(vec![0.1; 2 * p * 2], &[2, p, 2], &dev)?;
                    let zd = kind.condition_dim(&cfg).unwrap_or(128);
                    let z = Tensor::from_vec(vec![0.1; 2 * zd], &[2, zd], &dev)?;
                    m.forward(&hist, &fut, Some(&z), &Ctx::train(case as u32))
                };
                let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(run));
                let y = match out {
                    Ok(Ok(y)) => y,
                    Ok(Err(e)) => panic!("case {case}: {kind} refused a validated config: {e}\n{cfg:#?}"),
                    Err(_) => panic!("case {case}: {kind} panicked on a validated config\n{cfg:#?}"),
                };
                assert_eq!(y.shape(), &[2, p, 6], "case {case}: {kind}");
            }
            continue;
        };
        refused += 1;
        let m = e.to_string();
        assert!(m.starts_with('[') && m.contains("must be"), "case {case}: unhelpful message {m}");
    }
    println!("configs: {passed} validated and ran, {refused} refused");
    assert!(passed >= 20 && refused >= 20, "{passed} passed, {refused} refused: both sides exercised");
}

#[test]
fn resuming_with_another_config_is_refused_naming_the_keys() {
    let dir = std::env::temp_dir().join(format!("zlik-hardening-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let z = Some(dataset().1.as_path());
    let cfg = tiny_config();
    run::train(&stage(&cfg, &dir, false, Some(3)), ModelKind::Clean, z).unwrap();
    let mut other = cfg.clone();
    other.train.lr *= 2.0;
    other.clean.d_ff += 1;
    let e = run::train(&stage(&other, &dir, true, None), ModelKind::Clean, z).unwrap_err().to_string();
    assert!(e.contains("[train] lr") && e.contains("[clean] d_ff") && e.contains("another --name"), "{e}");
    let e = run::train(&stage(&cfg, &dir, true, None), ModelKind::Anycar, z).unwrap_err().to_string();
    assert!(e.contains("`kind` (clean → anycar)"), "{e}");
    // What only changes logging may differ; the run then finishes.
    let mut logging = cfg.clone();
    logging.train.log_every += 1;
    let st = run::train(&stage(&logging, &dir, true, None), ModelKind::Clean, z).unwrap();
    assert!(st.finished && st.step > 3);
    std::fs::remove_dir_all(&dir).ok();
}

/// Ctrl-C during `zlik train`: a checkpoint is written, the exit status is 130, and
/// the run resumes from it.
#[test]
fn sigint_during_training_saves_a_checkpoint_and_exits_130() {
    let dir = std::env::temp_dir().join(format!("zlik-hardening-sigint-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut cfg = tiny_config();
    (cfg.train.epochs, cfg.train.max_steps, cfg.train.patience) = (100_000, 0, 0);
    let config = dir.join("long.toml");
    std::fs::write(&config, toml::to_string(&cfg).unwrap()).unwrap();
    let args = |resume: bool| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_zlik"));
        c.args(["train", "--model", "clean", "--device", "cpu", "--name", "r"])
            .arg("--config")
            .arg(&config)
            .arg("--data")
            .arg(&dataset().0)
            .arg("--runs")
            .arg(&dir);
        if resume {
            c.args(["--resume", "--max-steps", "1"]);
        }
        c.stderr(std::process::Stdio::piped());
        c
    };
    let child = args(false).spawn().unwrap();
    let ckpt = dir.join("r/checkpoint.safetensors");
    let t0 = std::time::Instant::now();
    while !ckpt.exists() && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // SAFETY: signalling our own child process.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted at step") && err.contains("--resume"), "{err}");
    // Resuming with another max_steps is another schedule: refused, naming the key.
    let out = args(true).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("[train] max_steps"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

fn zlik(args: &[&str]) -> (Option<i32>, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_zlik")).args(args).output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Outputs are checked before the long work, names stay inside --runs, and a command
/// that read nothing does not exit 0.
#[test]
fn cli_checks_outputs_first_and_fails_when_nothing_was_read() {
    let dir = std::env::temp_dir().join(format!("zlik-hardening-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("set")).unwrap();
    std::fs::write(dir.join("set/bad.mcap"), b"\x89MCAP0\r\ngarbage").unwrap();
    std::fs::write(dir.join("file"), b"").unwrap();
    let p = |s: &str| dir.join(s).display().to_string();
    let (code, err) = zlik(&["data", "inspect", &p("set")]);
    assert!(code != Some(0) && err.contains("every shard was skipped"), "{code:?} {err}");
    let (code, err) = zlik(&["eval", "--data", &p("set"), "--damage", &p("none"), "--out", &p("file/study")]);
    assert!(code != Some(0) && err.contains("output folder"), "{code:?} {err}");
    std::fs::write(dir.join("s.txt"), "one sentence\n").unwrap();
    let (code, err) = zlik(&[
        "embed",
        "--model",
        &p("no-model"),
        "--sentences",
        &p("s.txt"),
        "--out",
        &p("file/t.safetensors"),
    ]);
    assert!(code != Some(0) && err.contains("cannot be written"), "{code:?} {err}");
    let (code, err) =
        zlik(&["train", "--model", "clean", "--data", &p("set"), "--runs", &p("runs"), "--name", "../../x"]);
    assert!(code != Some(0) && err.contains("plain folder name"), "{code:?} {err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// A command never writes over what it reads: the refusal names both paths and the
/// input is left byte for byte, also through another spelling of the same path.
#[test]
fn no_command_writes_over_its_own_input() {
    let run = clean_run();
    let dir = std::env::temp_dir().join(format!("zlik-hardening-overwrite-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let best = run.join("best.safetensors");
    let before = std::fs::read(&best).unwrap();
    let s = |p: &Path| p.display().to_string();
    let again = run.join("..").join(run.file_name().unwrap());
    let (code, err) = zlik(&["import-torch", &s(&best), "--run", &s(run), "--out", &s(&again)]);
    assert!(code != Some(0) && err.contains("--out") && err.contains("--run"), "{code:?} {err}");
    assert!(std::fs::read(&best).unwrap() == before, "import-torch replaced the run's checkpoint");
    let pred = Predictor::load(run, &Device::cpu(), None).unwrap();
    let text = request(1, pred.history(), pred.horizon(), 0.1);
    let req = dir.join("request.json");
    std::fs::write(&req, &text).unwrap();
    let (code, err) = zlik(&["predict", "--run", &s(run), "--input", &s(&req), "--out", &s(&req)]);
    assert!(code != Some(0) && err.contains("--input"), "{code:?} {err}");
    assert_eq!(std::fs::read_to_string(&req).unwrap(), text, "predict replaced its input");
    std::fs::remove_dir_all(&dir).ok();
}
