//! The planner API on a trained tiny ZLIK: K rollouts from one state equal the
//! same windows through `predict` + `rollout_batch`, chained windows equal a by-hand
//! slide, and the closed loop runs end to end.
use super::train_runs::{dataset, stage, tiny_config};
use std::path::PathBuf;
use std::sync::OnceLock;
use zlik::deploy::{rollout_batch, Predictor};
use zlik::models::ModelKind;
use zlik::plan::PlanState;
use zlik::train::run;
use zlik::Device;

pub fn zlik_run() -> &'static PathBuf {
    static R: OnceLock<PathBuf> = OnceLock::new();
    R.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("zlik-planning-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        run::train(&stage(&tiny_config(), &dir, false, None), ModelKind::Zlik, Some(&dataset().1)).unwrap();
        dir
    })
}

fn wave(n: usize, k: f32, amp: f32) -> Vec<f32> {
    (0..n).map(|i| ((i as f32) * k).sin() * amp).collect()
}

/// `n` command pairs: `base` plus a wave on the first channel, 0.4 × the wave on the second.
fn commands(n: usize, freq: f32, base: f32) -> Vec<f32> {
    wave(2 * n, freq, 1.0)
        .iter()
        .enumerate()
        .map(|(i, v)| if i % 2 == 0 { base + v } else { 0.4 * v })
        .collect()
}

fn setup() -> (Predictor, PlanState, Vec<f32>) {
    let p = Predictor::load(zlik_run(), &Device::cpu(), None).unwrap();
    let sentence = p
        .model
        .meta
        .get("damage.sentences")
        .map(|s| serde_json::from_str::<Vec<String>>(s).unwrap()[0].clone());
    let z = p.embed(&[sentence.expect("a trained sentence")]).unwrap();
    let h = p.history();
    let mut hist = wave(h * 8, 0.31, 0.2);
    for r in 0..h {
        hist[r * 8] += 0.4; // ~8 m/s forward
        hist[r * 8 + 6] = 8.0;
    }
    (p, PlanState { history: hist, pose: [3.0, -1.0, 0.4, 0.0, 0.0, 0.7] }, z)
}

fn close(a: &[f32], b: &[f64], what: &str) {
    let worst = a.iter().zip(b).map(|(x, y)| (*x as f64 - y).abs()).fold(0.0, f64::max);
    assert!(worst < 1e-4, "{what}: max |Δ| {worst}");
}

#[test]
fn k_rollouts_equal_predict_and_rollout_batch() {
    let (p, st, z) = setup();
    let (k, t) = (3, p.horizon());
    let cmds: Vec<f32> = wave(k * t * 2, 0.7, 1.0)
        .iter()
        .enumerate()
        .map(|(i, v)| if i % 2 == 0 { 7.0 + v } else { 0.3 * v })
        .collect();
    let r = p.rollouts(&st, &cmds, k, t, Some(&z)).unwrap();
    let d = p.predict(k, &st.history.repeat(k), &cmds, Some(&z.repeat(k))).unwrap();
    let want = rollout_batch(&st.pose.repeat(k), &d, t).unwrap();
    close(&r.poses, &want, "one window");
    assert!(r.finite.iter().all(|f| *f));
}

/// T = 2P + 3: three model calls, the window sliding over predicted deltas and the
/// commands driven, by hand here.
/// A planning call encodes the shared history once for all K samples; its rollouts
/// equal the per-sample path's within 1e-5 (m, rad), over chained windows too.
#[test]
fn the_shared_encoder_plan_equals_the_per_sample_plan() {
    let (mut p, st, z) = setup();
    let (k, t) = (16, 2 * p.horizon() + 1);
    let cmds = commands(k * t, 0.37, 6.0);
    assert!(p.shared_encoder, "planners share the encoder by default");
    let shared = p.rollouts(&st, &cmds, k, t, Some(&z)).unwrap();
    p.shared_encoder = false;
    let each = p.rollouts(&st, &cmds, k, t, Some(&z)).unwrap();
    assert_eq!(shared.finite, each.finite);
    let worst = shared.poses.iter().zip(&each.poses).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "shared encoder vs per sample: max |Δ| {worst}");
}

/// The planning call on the wgpu backend (a hardware GPU, else lavapipe): the
/// channel-major decoder with its folded cross-attention runs on the WGSL kernels and
/// plans what the CPU plans, within 1e-4 (m, rad).
#[test]
fn the_shared_encoder_plan_on_the_gpu_equals_the_cpu_plan() {
    let Some(gpu) = super::common::gpu() else { return };
    let (p, st, z) = setup();
    let (k, t) = (16, p.horizon() + 2);
    let cmds = commands(k * t, 0.23, 6.0);
    let cpu = p.rollouts(&st, &cmds, k, t, Some(&z)).unwrap();
    let pg = Predictor::load(zlik_run(), &gpu, None).unwrap();
    assert!(pg.shared_encoder);
    let on_gpu = pg.rollouts(&st, &cmds, k, t, Some(&z)).unwrap();
    assert_eq!(cpu.finite, on_gpu.finite);
    let worst = cpu.poses.iter().zip(&on_gpu.poses).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst < 1e-4, "GPU vs CPU plan: max |Δ| {worst}");
}

#[test]
fn chained_rollouts_slide_the_window_by_p() {
    let (p, st, z) = setup();
    let (h, pp) = (p.history(), p.horizon());
    let t = 2 * pp + 3;
    let cmds: Vec<f32> = (0..t).flat_map(|j| [6.0 + 0.1 * j as f32, 0.2 - 0.02 * j as f32]).collect();
    let r = p.rollouts(&st, &cmds, 1, t, Some(&z)).unwrap();
    let (mut hist, mut pose, mut want) = (st.history.clone(), st.pose, vec![]);
    for start in (0..t).step_by(pp) {
        let fut: Vec<f32> = (0..pp)
            .flat_map(|j| {
                let s = (start + j).min(t - 1);
                [cmds[2 * s], cmds[2 * s + 1]]
            })
            .collect();
        let d = p.predict(1, &hist, &fut, Some(&z)).unwrap();
        let poses = rollout_batch(&pose, &d, pp).unwrap();
        want.extend_from_slice(&poses[..(t - start).min(pp) * 6]);
        pose = std::array::from_fn(|c| poses[(pp - 1) * 6 + c]);
        let mut rows = hist[pp * 8..].to_vec();
        for j in 0..pp {
            rows.extend_from_slice(&d[j * 6..j * 6 + 6]);
            rows.extend_from_slice(&fut[j * 2..j * 2 + 2]);
        }
        assert_eq!(rows.len(), h * 8);
        hist = rows;
    }
    close(&r.poses, &want, "three chained windows");
}

/// B states × the same K sequences in one call: block b equals state b's own rollouts.
#[test]
fn batched_states_broadcast_against_the_same_samples() {
    let (p, st, z) = setup();
    let (k, t) = (4, p.horizon() + 2);
    let cmds = commands(k * t, 0.37, 6.5);
    let mut other = st.clone();
    other.history.iter_mut().enumerate().for_each(|(i, x)| *x += 0.05 * ((i % 8) as f32 - 3.0));
    other.pose = [-2.0, 5.0, 0.0, 0.01, 0.0, -1.2];
    let both = p.rollouts_batched(&[st.clone(), other.clone()], &cmds, k, t, Some(&z)).unwrap();
    assert_eq!((both.k, both.t), (2 * k, t));
    for (b, one) in [&st, &other].into_iter().enumerate() {
        let r = p.rollouts(one, &cmds, k, t, Some(&z)).unwrap();
        let block = &both.poses[b * k * t * 6..(b + 1) * k * t * 6];
        let want: Vec<f64> = r.poses.iter().map(|&x| x as f64).collect();
        close(block, &want, &format!("state {b}"));
    }
    let e = p.rollouts_batched(&[], &cmds, k, t, Some(&z)).unwrap_err().to_string();
    assert!(e.contains("B = 0"), "{e}");
}

#[test]
fn planner_inputs_are_checked_before_the_model_runs() {
    let (p, st, z) = setup();
    let t = p.horizon();
    let e = p.rollouts(&st, &vec![1.0; 3 * t * 2 - 1], 3, t, Some(&z)).unwrap_err().to_string();
    assert!(e.contains("[K, T, 2]"), "{e}");
    let mut nan = vec![1.0; 2 * t * 2];
    nan[2 * t * 2 - 1] = f32::NAN;
    let e = p.rollouts(&st, &nan, 2, t, Some(&z)).unwrap_err().to_string();
    assert!(e.contains("non-finite command") && e.contains("sample 1"), "{e}");
    let short = PlanState { history: st.history[8..].to_vec(), pose: st.pose };
    let e = p.rollouts(&short, &vec![1.0; t * 2], 1, t, Some(&z)).unwrap_err().to_string();
    assert!(e.contains("history must be"), "{e}");
    let e = p.rollouts(&st, &vec![1.0; t * 2], 1, t, None).unwrap_err().to_string();
    assert!(e.contains("needs a damage description"), "{e}");
}

/// The loop end to end: MPPI over the tiny model on two damage classes, report written.
#[test]
fn a_tiny_closed_loop_drive_writes_its_report() {
    use zlik::plan::drive::DriveFile;
    use zlik::plan::drive_study::{run, write_report, DriveModel, Told};
    use zlik::plan::realtime::Latency;
    let f = DriveFile::load_named("drive-tiny").unwrap();
    // Each draw's description is a new sentence, which ZLIK embeds with a sentence
    // encoder (the pytest suite drives it with MiniLM); CleanTransformer needs none.
    let clean_dir = std::env::temp_dir().join(format!("zlik-planning-clean-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&clean_dir);
    run::train(&stage(&tiny_config(), &clean_dir, false, None), ModelKind::Clean, Some(&dataset().1))
        .unwrap();
    let clean = Predictor::load(&clean_dir, &Device::cpu(), None).unwrap();
    let model = |label: &str, predictor, latency| DriveModel {
        label: label.into(),
        predictor,
        told: Told::Truth,
        latency,
    };
    let models = [model("clean", Some(&clean), Latency::Paused), model("oracle", None, Latency::Paused)];
    let drive = run(&f, &models, &|_, _| {}).unwrap();
    let episodes = &drive.episodes;
    assert_eq!(episodes.len(), 4, "1 course x 2 classes x 1 draw x 2 models");
    // The simulator as the model keeps the healthy car on a straight (the ceiling).
    let oracle = episodes
        .iter()
        .find(|e| e.model == "oracle" && e.class == zlik::data::schema::DamageClass::None)
        .unwrap();
    assert!(oracle.completed && oracle.max_cte < 1.0, "{oracle:?}");
    assert!(episodes.iter().all(|e| e.time_s > f.drive.warmup_s && e.mean_cte.is_finite()), "{episodes:?}");
    // Completion is measured against the healthy oracle's own time on the course.
    assert_eq!(drive.references.len(), 1);
    assert!((drive.references[0].time_s - oracle.time_s).abs() < 1e-9, "{:?}", drive.references);
    let again = run(&f, &models, &|_, _| {}).unwrap();
    assert_eq!(
        format!("{:?}", again.episodes.iter().map(|e| e.mean_cte).collect::<Vec<_>>()),
        format!("{:?}", episodes.iter().map(|e| e.mean_cte).collect::<Vec<_>>()),
        "seeded: the same drive again"
    );
    // In real time: no latency drives exactly as time paused; 120 ms, past the 100 ms
    // replanning period, delays every plan, so fewer are made, each one late.
    let rt = [
        model("clean", Some(&clean), Latency::Paused),
        model("clean, real time", Some(&clean), Latency::Fixed(0.12)),
        model("oracle", None, Latency::Paused),
        model("oracle, real time", None, Latency::Fixed(0.0)),
    ];
    let timed = run(&f, &rt, &|_, _| {}).unwrap();
    let of = |m: &str| timed.episodes.iter().filter(|e| e.model == m).collect::<Vec<_>>();
    for (a, b) in of("oracle").iter().zip(of("oracle, real time")) {
        assert_eq!(
            (a.mean_cte, a.time_s, a.completed),
            (b.mean_cte, b.time_s, b.completed),
            "latency 0 = paused"
        );
        assert_eq!((b.latency_ms, b.late_plans), (Some(0.0), 0));
    }
    for (a, b) in of("clean").iter().zip(of("clean, real time")) {
        let plans = |e: &zlik::plan::drive::Episode| e.plan_ms_all.len() as f64 / e.time_s;
        assert!(b.late_plans > 0 && b.late_plans == b.plan_ms_all.len(), "{b:?}");
        assert!(plans(b) < plans(a), "late plans delay the next: {} vs {} per s", plans(b), plans(a));
        assert_eq!(b.latency_ms, Some(120.0));
        assert!(a.mean_cte != b.mean_cte, "the latency changed nothing: {a:?}");
    }
    write_report(&f, &timed, &clean_dir.join("drive-rt")).unwrap();
    let md = std::fs::read_to_string(clean_dir.join("drive-rt/drive.md")).unwrap();
    assert!(md.contains("## Latency in the loop") && md.contains("| clean | real time | 120 |"), "{md}");
    // The paired difference carries its bootstrap CI and p: "+0.012 [+0.004, +0.020], p = …".
    let row = md.lines().find(|l| l.starts_with("| clean | real time |")).unwrap_or_default();
    let cell = row.trim_end_matches(" |").rsplit(" | ").next().unwrap_or_default();
    assert!(cell.contains(" [") && cell.contains("], p = ") && cell.ends_with("pairs)"), "{row}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(clean_dir.join("drive-rt/drive.json")).unwrap())
            .unwrap();
    assert!(
        json["latency"]["clean, real time"]["p99_ms"].as_f64().is_some_and(|p| p > 0.0),
        "{}",
        json["latency"]
    );
    let out = clean_dir.join("drive");
    write_report(&f, &drive, &out).unwrap();
    let md = std::fs::read_to_string(out.join("drive.md")).unwrap();
    assert!(md.contains("## broken_axle") && md.contains("| clean |"), "{md}");
    assert!(md.contains("## Paired: clean against each model"), "{md}");
    assert!(out.join("drive_none.png").exists());
    std::fs::remove_dir_all(&clean_dir).ok();
}
