//! `zlik data import-ros2` against bags written by `rosbags` (an independent rosbag2
//! writer; scripts/ros2_fixtures.py made the committed fixtures): poses and commands on
//! the 20 Hz grid, trials split at gaps, and every faulty input named.
use std::path::{Path, PathBuf};
use zlik::data::ros2::{import, ImportOptions, ImportReport, Stamps};
use zlik::data::schema::DamageClass;
use zlik::data::shard::{read_shard, TrialData};
use zlik::sim::vehicle::VehicleConfig;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("kernels_tests/fixtures/ros2").join(name)
}

fn options(odom: &str, cmd: &str, vehicle: &str) -> ImportOptions {
    ImportOptions {
        odom: odom.into(),
        child_frame: "base_link".into(),
        cmd: cmd.into(),
        stamps: Stamps::Header,
        gap_s: 0.5,
        min_trial_s: 2.5,
        max_trial_s: 600.0,
        vehicle: VehicleConfig::builtin(vehicle).unwrap().info(),
        description: "The rear left half-shaft is snapped.".into(),
        damage_class: DamageClass::BrokenAxle,
        ranges: vec![],
    }
}

fn run(bag: &str, o: &ImportOptions) -> zlik::Result<(ImportReport, Vec<TrialData>)> {
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let out = std::env::temp_dir().join(format!("zlik-ros2-{bag}-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let rep = import(&fixture(bag), &out, o, &mut |_| {})?;
    let stem = Path::new(bag).file_stem().unwrap().to_str().unwrap();
    let trials = read_shard(&out.join(format!("{stem}.mcap")), 20.0).unwrap();
    std::fs::remove_dir_all(&out).ok();
    Ok((rep, trials))
}

/// Pose after t s of constant v, ω (the fixtures' own trajectories).
fn arc(t: f64, start: [f64; 6], v: f64, w: f64) -> [f64; 6] {
    let [x, y, z, roll, pitch, yaw] = start;
    if w == 0.0 {
        return [x + v * t * yaw.cos(), y + v * t * yaw.sin(), z, roll, pitch, yaw];
    }
    let r = v / w;
    [
        x + r * ((yaw + w * t).sin() - yaw.sin()),
        y - r * ((yaw + w * t).cos() - yaw.cos()),
        z,
        roll,
        pitch,
        yaw + w * t,
    ]
}

fn worst(trial: &TrialData, t0: f64, want: impl Fn(f64) -> [f64; 6]) -> (f64, f64) {
    let (mut pos, mut ang) = (0.0f64, 0.0f64);
    for (k, p) in trial.poses.iter().enumerate() {
        let q = want(t0 + k as f64 * 0.05);
        for c in 0..3 {
            pos = pos.max((p[c] - q[c]).abs());
            ang = ang.max(zlik::data::pose::wrap_angle(p[c + 3] - q[c + 3]).abs());
        }
    }
    (pos, ang)
}

#[test]
fn odometry_at_50_hz_lands_on_the_grid_with_its_commands() {
    let (rep, trials) = run("straight", &options("/odom", "/cmd_vel", "scale_10th")).unwrap();
    assert_eq!((rep.poses, rep.commands, trials.len()), (201, 40, 1));
    let t = &trials[0];
    assert_eq!(t.poses.len(), 81, "4 s at 20 Hz, both ends");
    let start = [10.0, -5.0, 0.2, 0.0, 0.0, 30f64.to_radians()];
    let (pos, ang) = worst(t, 0.0, |s| arc(s, start, 2.0, 0.0));
    assert!(pos < 1e-9 && ang < 1e-9, "straight line, interpolated: {pos} m, {ang} rad");
    assert!(t.cmds.iter().all(|c| *c == [2.0, 0.0]));
    assert_eq!(t.meta.damage_class, DamageClass::BrokenAxle);
    assert_eq!(t.meta.vehicle.id, "scale_10th");
    assert!(t.meta.description.contains("half-shaft"));
}

/// A 50 Hz source off our grid on a circle: within the bound of resample.rs,
/// a·τ²/8 with a = v²/r (3 m/s on a 4 m circle) and τ = 20 ms: 0.11 mm (reached: every
/// grid point falls midway between two samples).
#[test]
fn odometry_off_the_grid_is_within_the_interpolation_bound() {
    let (_, trials) = run("arc50", &options("/odom", "/cmd_vel", "scale_10th")).unwrap();
    let t = &trials[0];
    // The grid starts at the first pose, 7 ms into the fixture's clock.
    let (pos, ang) = worst(t, 0.007, |s| arc(s, [0.0; 6], 3.0, 0.75));
    let bound = 3.0 * 0.75 * 0.02f64.powi(2) / 8.0;
    assert!(pos <= bound * 1.01 && ang < 1e-9, "{pos} m (bound {bound} m), {ang} rad");
    assert!(pos > bound * 0.1, "off the grid, the error is real: {pos}");
}

#[test]
fn motion_capture_keeps_roll_and_the_circle() {
    let (_, trials) = run("turn", &options("/mocap/pose", "/cmd", "scale_10th")).unwrap();
    let t = &trials[0];
    let (pos, ang) = worst(t, 0.0, |s| arc(s, [0.0, 0.0, 0.0, 0.05, 0.0, 0.0], 2.5, 0.5));
    // 100 Hz samples fall on our grid every fifth one: taken as they are.
    assert!(pos < 1e-9 && ang < 1e-9, "{pos} m, {ang} rad");
    assert!(t.poses.iter().all(|p| (p[3] - 0.05).abs() < 1e-9), "ZYX roll survives the quaternion");
    assert!(t.cmds.iter().all(|c| *c == [2.5, 0.5]));
}

/// /tf at 30 Hz (off our grid) with a second, unrelated frame; Ackermann commands;
/// a camera topic that is most of the bytes.
#[test]
fn tf_at_30_hz_within_the_interpolation_bound_and_ackermann_commands() {
    let (_, trials) = run("extra", &options("/tf", "/drive", "scale_10th")).unwrap();
    let t = &trials[0];
    let (v, steer) = (1.2f64, 0.2f64);
    let wheelbase = VehicleConfig::builtin("scale_10th").unwrap().wheelbase_m;
    let w = v * steer.tan() / wheelbase;
    let (pos, ang) = worst(t, 0.0, |s| arc(s, [1.0, 2.0, 0.0, 0.0, 0.0, -0.3], v, w));
    // Linear interpolation of a path of acceleration a = v·ω misses by ≤ a·τ²/8 (τ = 1/30 s);
    // slerp at constant ω is exact.
    let bound = v * w * (1.0f64 / 30.0).powi(2) / 8.0;
    assert!(pos <= bound * 1.01 && ang < 1e-9, "{pos} m (bound {bound}), {ang} rad");
    assert!(pos > bound * 0.1, "the interpolation error is real, not zero: {pos}");
    for c in &t.cmds {
        // The message's float32 fields: v and δ as f32, ω = v·tan δ / wheelbase.
        let (v32, d32) = (v as f32 as f64, steer as f32 as f64);
        assert!((c[0] - v32).abs() < 1e-12 && (c[1] - v32 * d32.tan() / wheelbase).abs() < 1e-12, "{c:?}");
    }
}

/// Health by time range: the recording splits where it changes; what no range covers is
/// left out and reported.
#[test]
fn descriptions_by_time_range_split_and_label_trials() {
    let dir = std::env::temp_dir().join(format!("zlik-ros2-ranges-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("health.toml");
    std::fs::write(
        &file,
        "[[range]]\nfrom_s = 0.0\nto_s = 2.0\ndescription = \"All good, we think.\"\n\n\
         [[range]]\nfrom_s = 2.0\nto_s = 6.0\ndescription = \"The front-left tyre is flat.\"\n\
         damage_class = \"tire_puncture\"\n",
    )
    .unwrap();
    let ranges = zlik::data::ros2::read_ranges(&file).unwrap();
    let o = ImportOptions {
        ranges,
        min_trial_s: 1.0,
        max_trial_s: 600.0,
        damage_class: DamageClass::Unknown, // a range without a label gets this one
        ..options("/odom", "/cmd_vel", "scale_10th")
    };
    let (rep, trials) = run("straight", &o).unwrap();
    let got: Vec<(DamageClass, usize)> =
        trials.iter().map(|t| (t.meta.damage_class, t.poses.len())).collect();
    assert_eq!(got, [(DamageClass::Unknown, 40), (DamageClass::TirePuncture, 41)], "split at 2.0 s");
    assert_eq!(trials[1].meta.description, "The front-left tyre is flat.");
    assert!(rep.undescribed.is_empty());
    std::fs::write(&file, "[[range]]\nfrom_s = 0.0\nto_s = 3.0\ndescription = \"a\"\n[[range]]\nfrom_s = 2.0\nto_s = 4.0\ndescription = \"b\"\n").unwrap();
    let e = zlik::data::ros2::read_ranges(&file).unwrap_err().to_string();
    assert!(e.contains("health.toml") && e.contains("overlap"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_dropout_splits_the_recording_into_trials() {
    let (_, trials) = run("gap", &options("/odom", "/cmd_vel", "scale_10th")).unwrap();
    assert_eq!(trials.len(), 2);
    assert_eq!((trials[0].poses.len(), trials[1].poses.len()), (61, 61));
    let (pos, _) = worst(&trials[1], 85.0 * 0.05, |s| arc(s, [0.0; 6], 1.5, 0.2));
    assert!(pos < 1e-9, "the second trial starts after the gap: {pos}");
    assert_ne!(trials[0].meta.trial_id, trials[1].meta.trial_id);
}

/// One of our simulated trials, exported by rosbags at 20 Hz on our grid, comes back.
#[test]
fn a_simulated_trial_round_trips_through_a_ros2_bag() {
    let text = std::fs::read_to_string(fixture("roundtrip_trial.json")).unwrap();
    let want: serde_json::Value = serde_json::from_str(&text).unwrap();
    let steps = want["steps"].as_array().unwrap();
    let (_, trials) = run("roundtrip_20hz.mcap", &options("/odom", "/cmd_vel", "test_fwd")).unwrap();
    let t = &trials[0];
    assert_eq!(t.poses.len(), steps.len());
    let (mut pos, mut ang) = (0.0f64, 0.0f64);
    for (k, s) in steps.iter().enumerate() {
        let p: Vec<f64> = serde_json::from_value(s["pose"].clone()).unwrap();
        let c: Vec<f64> = serde_json::from_value(s["cmd"].clone()).unwrap();
        for i in 0..3 {
            pos = pos.max((t.poses[k][i] - p[i]).abs());
            ang = ang.max(zlik::data::pose::wrap_angle(t.poses[k][i + 3] - p[i + 3]).abs());
        }
        assert_eq!(t.cmds[k].to_vec(), c, "step {k}");
    }
    assert!(pos < 1e-6 && ang < 1e-6, "round trip: {pos} m, {ang} rad");
}

#[test]
fn faulty_bags_are_named_or_reported() {
    let o = options("/odom", "/cmd_vel", "scale_10th");
    let (rep, trials) = run("nan_quat", &o).unwrap();
    assert_eq!(rep.bad_poses, 5, "NaN quaternions are skipped and counted");
    assert_eq!(trials[0].poses.len(), 61, "a 0.3 s hole is interpolated across, not cut");
    let e = run("backwards", &o).unwrap_err().to_string();
    assert!(e.contains("message 40") && e.contains("--stamps log"), "{e}");
    let log = ImportOptions { stamps: Stamps::Log, ..options("/odom", "/cmd_vel", "scale_10th") };
    assert!(run("backwards", &log).is_ok(), "the bag's log times are in order");
    let e = run("straight", &options("/odometry", "/cmd_vel", "scale_10th")).unwrap_err().to_string();
    assert!(e.contains("no pose topic \"/odometry\"") && e.contains("/odom (nav_msgs/msg/Odometry)"), "{e}");
    let e = run("extra", &options("/tf", "/camera/image_raw", "scale_10th")).unwrap_err().to_string();
    assert!(e.contains("sensor_msgs/msg/Image") && e.contains("AckermannDriveStamped"), "{e}");
    // A recording cut short, and a sqlite3 one.
    let dir = std::env::temp_dir().join(format!("zlik-ros2-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bytes = std::fs::read(fixture("straight/straight.mcap")).unwrap();
    std::fs::write(dir.join("cut.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    let e = import(&dir.join("cut.mcap"), &dir.join("out"), &o, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("cut.mcap") && e.contains("mcap recover"), "{e}");
    std::fs::write(dir.join("rec.db3"), b"SQLite format 3\0").unwrap();
    let e = import(&dir.join("rec.db3"), &dir.join("out"), &o, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("rosbags-convert"), "{e}");
    // A bag handed to the shard reader is named as one, with the command that converts it.
    let e = read_shard(&fixture("straight/straight.mcap"), 20.0).unwrap_err().to_string();
    assert!(e.contains("/cmd_vel, /odom") && e.contains("zlik data import-ros2"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `zlik score` on an imported recording: a trained model scores every trial with the
/// checkpoint alone; `unknown` trials count overall but in no class row; a description
/// the run never saw needs the sentence encoder, and says so.
#[test]
fn an_imported_recording_is_scored_by_a_trained_model() {
    use zlik::deploy::Predictor;
    let run_dir = super::planning::zlik_run();
    let pred = Predictor::load(run_dir, &zlik::Device::cpu(), None).unwrap();
    let told: Vec<String> = serde_json::from_str(&pred.model.meta["damage.sentences"]).unwrap();
    let out = std::env::temp_dir().join(format!("zlik-ros2-score-{}", std::process::id()));
    let score = |class: DamageClass, description: &str| {
        let _ = std::fs::remove_dir_all(&out);
        let o = ImportOptions {
            damage_class: class,
            description: description.into(),
            ..options("/odom", "/cmd_vel", "scale_10th")
        };
        import(&fixture("gap"), &out, &o, &mut |_| {}).unwrap();
        zlik::eval::set::score_set(&pred, &out, 3)
    };
    let s = score(DamageClass::Unknown, &told[0]).unwrap();
    assert_eq!(s.trials.len(), 2, "the gap splits the recording into two trials");
    assert!(s.by_class.is_empty(), "unknown is no class row: {:?}", s.by_class.keys());
    let (h, p) = (pred.history(), pred.horizon());
    let trials = read_shard(&out.join("gap.mcap"), 20.0).unwrap();
    // Windows t = H, H+3, … while t + P ≤ rows (= poses − 1).
    let want: usize = trials.iter().map(|t| (t.poses.len() - 1 - p - h) / 3 + 1).sum();
    assert_eq!(s.overall.windows, want);
    assert_eq!(s.trials.iter().map(|t| t.summary.windows).sum::<usize>(), want);
    let m = &s.overall;
    for v in [m.mse, m.pos_err_m, m.pos_err_end_m, m.yaw_err_rad].into_iter().chain(s.delta_rmse) {
        assert!(v.is_finite() && v >= 0.0, "{m:?}");
    }
    assert!(m.pos_err_end_m > m.pos_err_m, "errors grow over the horizon: {m:?}");
    let labelled = score(DamageClass::BrokenAxle, &told[0]).unwrap();
    assert_eq!(labelled.by_class.keys().collect::<Vec<_>>(), ["broken_axle"]);
    assert_eq!(labelled.by_class["broken_axle"].mse, labelled.overall.mse);
    let e = score(DamageClass::Unknown, "A sentence this run has never seen.").err().unwrap().to_string();
    // Without an encoder, the error asks for one; with one (CI sets ZLIK_MINILM), this
    // test checkpoint has no text head to run it through, and says that.
    assert!(e.contains("--encoder") || e.contains("new sentences cannot be embedded"), "{e}");
    std::fs::remove_dir_all(&out).ok();
}

/// A corrupt length in the bag's summary (a channel's topic claiming 4 GB, a chunk of
/// 15 GB) is an error naming the file, not an abort: the declared length would be
/// reserved before it is read (both found by the fuzzer's `ros2-bag` target).
#[test]
fn a_corrupt_summary_length_is_an_error_not_an_abort() {
    let mut b = std::fs::read(fixture("straight/straight.mcap")).unwrap();
    let n = b.len();
    let start = u64::from_le_bytes(b[n - 37 + 9..n - 37 + 17].try_into().unwrap()) as usize;
    let mut at = start;
    while b[at] != 0x04 {
        at += 9 + u64::from_le_bytes(b[at + 1..at + 9].try_into().unwrap()) as usize;
    }
    let original = b.clone();
    // Channel: opcode, length, id u16, schema id u16, then the topic's u32 length.
    b[at + 9 + 4..at + 9 + 8].copy_from_slice(&0xF000_0000u32.to_le_bytes());
    let dir = std::env::temp_dir().join(format!("zlik-ros2-corrupt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let bag = dir.join("corrupt.mcap");
    let o = options("/odom", "/cmd_vel", "scale_10th");
    let import_err = |bytes: &[u8]| {
        std::fs::write(&bag, bytes).unwrap();
        let e = import(&bag, &dir.join("out"), &o, &mut |_| {}).unwrap_err().to_string();
        assert_eq!(std::fs::read_dir(dir.join("out")).map_or(0, |d| d.count()), 0, "nothing left behind");
        e
    };
    let e = import_err(&b);
    assert!(e.contains("corrupt.mcap") && e.contains("length field points past"), "{e}");
    // A chunk index whose chunk runs 15 GB past the file (the chunk would be reserved
    // before it is read).
    let mut b = original;
    let mut at = start;
    while b[at] != 0x08 {
        at += 9 + u64::from_le_bytes(b[at + 1..at + 9].try_into().unwrap()) as usize;
    }
    b[at + 9 + 24..at + 9 + 32].copy_from_slice(&15_468_750_242u64.to_le_bytes());
    let e = import_err(&b);
    assert!(e.contains("corrupt.mcap") && e.contains("index is corrupt"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
