//! Every rule of docs/data.md, "Shards (MCAP)" the reader enforces, one failure per test.
use super::*;

fn trial(id: &str) -> Trial {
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
        damage_class: DamageClass::TirePuncture,
        health: serde_json::json!({"wheels": []}),
        description: "The front left tire is flat.".into(),
        onset: None,
    }
}

fn steps(id: &str, n: u64) -> Vec<Step> {
    (0..n)
        .map(|k| {
            let t = k as f64 * 0.05;
            Step {
                trial_id: id.into(),
                step: k,
                t,
                pose: [t, 0.1 * t, 0.0, 0.0, 0.0, 0.01 * t],
                cmd: [1.0, 0.0],
                twist: None,
                actuation: None,
            }
        })
        .collect()
}

fn dir() -> tempdir::Dir {
    tempdir::Dir::new()
}

/// A minimal temp dir (no extra crate): removed on drop.
mod tempdir {
    pub struct Dir(pub std::path::PathBuf);
    impl Dir {
        pub fn new() -> Self {
            static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
            let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let p = std::env::temp_dir().join(format!("zlik-shard-{}-{n}", std::process::id()));
            let _ = std::fs::remove_dir_all(&p);
            std::fs::create_dir_all(&p).expect("temp dir");
            Dir(p)
        }
        pub fn file(&self, name: &str) -> std::path::PathBuf {
            self.0.join(name)
        }
    }
    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

fn good_shard(path: &Path, ids: &[&str]) {
    let mut w = ShardWriter::create(path).unwrap();
    for (i, id) in ids.iter().enumerate() {
        w.write_trial(&trial(id), &steps(id, 60), i as u64 * 30_000_000_000).unwrap();
    }
    w.finish().unwrap();
}

fn err(path: &Path) -> ShardProblem {
    read_shard(path, 20.0).expect_err("the reader must reject this shard")
}

#[test]
fn round_trip_several_trials() {
    let d = dir();
    let f = d.file("a.mcap");
    good_shard(&f, &["t0", "t1", "t2"]);
    let trials = read_shard(&f, 20.0).unwrap();
    assert_eq!(trials.len(), 3);
    assert_eq!(trials[1].meta, trial("t1"));
    assert_eq!(trials[1].poses.len(), 60);
    assert_eq!(trials[1].poses[10], steps("t1", 60)[10].pose);
}

#[test]
fn truncated_file() {
    let d = dir();
    let f = d.file("a.mcap");
    good_shard(&f, &["t0", "t1"]);
    let bytes = std::fs::read(&f).unwrap();
    std::fs::write(&f, &bytes[..bytes.len() / 2]).unwrap();
    let e = err(&f);
    assert!(e.to_string().contains("a.mcap") && e.message.contains("truncated"), "{e}");
}

#[test]
fn flipped_bytes() {
    let d = dir();
    let f = d.file("a.mcap");
    good_shard(&f, &["t0", "t1"]);
    let mut bytes = std::fs::read(&f).unwrap();
    let mid = bytes.len() / 3;
    for b in &mut bytes[mid..mid + 16] {
        *b ^= 0x5a;
    }
    std::fs::write(&f, &bytes).unwrap();
    let e = err(&f);
    assert!(e.to_string().contains("a.mcap"), "{e}");
}

#[test]
fn wrong_schema_name() {
    let d = dir();
    let f = d.file("a.mcap");
    let mut w =
        ShardWriter::create_named(&f, "zlik.TrialV2", STEP_SCHEMA, Some(mcap::Compression::Zstd)).unwrap();
    w.write_trial(&trial("t0"), &steps("t0", 5), 0).unwrap();
    w.finish().unwrap();
    let e = err(&f);
    assert!(e.message.contains("zlik.TrialV2") && e.message.contains("expected `zlik.Trial`"), "{e}");
}

fn shard_with_step(f: &Path, step_json: &str) {
    let mut w = ShardWriter::create(f).unwrap();
    w.write_trial(&trial("t0"), &steps("t0", 3), 0).unwrap();
    w.write_json(false, 200_000_000, step_json.as_bytes()).unwrap();
    w.finish().unwrap();
}

#[test]
fn nan_pose() {
    let d = dir();
    let f = d.file("a.mcap");
    // serde_json writes NaN as null; a hand-written producer may write NaN itself.
    shard_with_step(&f, r#"{"trial_id":"t0","step":3,"t":0.15,"pose":[0,0,null,0,0,0],"cmd":[1,0]}"#);
    let e = err(&f);
    assert_eq!((e.trial.as_deref(), e.field.as_deref()), (Some("t0"), Some("pose")), "{e}");
    shard_with_step(&f, r#"{"trial_id":"t0","step":3,"t":0.15,"pose":[0,0,NaN,0,0,0],"cmd":[1,0]}"#);
    let e = err(&f);
    assert_eq!((e.trial.as_deref(), e.field.as_deref()), (Some("t0"), Some("pose")), "{e}");
    assert!(e.message.contains("NaN"), "{e}");
    shard_with_step(&f, r#"{"trial_id":"t0","step":3,"t":0.15,"pose":[0,0,0,0,0,0],"cmd":[-Infinity,0]}"#);
    let e = err(&f);
    assert_eq!((e.trial.as_deref(), e.field.as_deref()), (Some("t0"), Some("cmd")), "{e}");
}

#[test]
fn missing_field() {
    let d = dir();
    let f = d.file("a.mcap");
    shard_with_step(&f, r#"{"trial_id":"t0","step":3,"t":0.15,"pose":[0,0,0,0,0,0]}"#);
    let e = err(&f);
    assert_eq!((e.trial.as_deref(), e.field.as_deref()), (Some("t0"), Some("cmd")), "{e}");
    let mut t = serde_json::to_value(trial("t1")).unwrap();
    t.as_object_mut().unwrap().remove("description");
    let mut w = ShardWriter::create(&f).unwrap();
    w.write_json(true, 0, t.to_string().as_bytes()).unwrap();
    w.finish().unwrap();
    let e = err(&f);
    assert!(e.trial.as_deref() == Some("t1") && e.message.contains("description"), "{e}");
}

#[test]
fn non_monotonic_step() {
    let d = dir();
    let f = d.file("a.mcap");
    shard_with_step(&f, r#"{"trial_id":"t0","step":7,"t":0.35,"pose":[0,0,0,0,0,0],"cmd":[1,0]}"#);
    let e = err(&f);
    assert_eq!(e.field.as_deref(), Some("step"), "{e}");
    assert!(e.message.contains("non-monotonic"), "{e}");
}

#[test]
fn wrong_rate() {
    let d = dir();
    let f = d.file("a.mcap");
    good_shard(&f, &["t0"]);
    let e = read_shard(&f, 10.0).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("rate_hz"), "{e}");
    assert!(e.message.contains("20") && e.message.contains("10"), "{e}");
}

#[test]
fn empty_directory_and_partial_dataset() {
    let d = dir();
    let e = read_dir(&d.0, 20.0).unwrap_err();
    assert!(matches!(&e, crate::Error::Data { path, .. } if path == &d.0), "a Data error: {e:?}");
    let e = e.to_string();
    assert!(e.contains("no .mcap files"), "{e}");
    good_shard(&d.file("a.mcap"), &["t0", "t1"]);
    std::fs::write(d.file("b.mcap"), b"\x89MCAP0\r\ngarbage").unwrap();
    let (trials, problems) = read_dir(&d.0, 20.0).unwrap();
    assert_eq!(trials.len(), 2, "the good shard still loads");
    assert_eq!(problems.len(), 1);
    assert!(problems[0].file.ends_with("b.mcap"), "{:?}", problems[0]);
}

fn shard_compressed(f: &Path, compression: Option<mcap::Compression>) {
    let mut w = ShardWriter::create_named(f, TRIAL_SCHEMA, STEP_SCHEMA, compression).unwrap();
    w.write_trial(&trial("t0"), &steps("t0", 60), 0).unwrap();
    w.finish().unwrap();
}

#[test]
fn chunk_crc_mismatch_is_caught() {
    // Uncompressed chunks, so one changed digit still parses as JSON: only the CRC sees it.
    let d = dir();
    let f = d.file("a.mcap");
    shard_compressed(&f, None);
    let mut bytes = std::fs::read(&f).unwrap();
    let at = bytes.windows(8).position(|w| w == b"\"pose\":[").expect("a pose in the chunk") + 8;
    let digit = (at..at + 20).find(|&i| bytes[i].is_ascii_digit()).unwrap();
    bytes[digit] = if bytes[digit] == b'1' { b'2' } else { b'1' };
    std::fs::write(&f, &bytes).unwrap();
    let e = err(&f);
    assert!(e.message.contains("CRC"), "{e}");
}

#[test]
fn lz4_and_uncompressed_chunks_load() {
    let d = dir();
    for (name, c) in [("lz4.mcap", Some(mcap::Compression::Lz4)), ("raw.mcap", None)] {
        let f = d.file(name);
        shard_compressed(&f, c);
        assert_eq!(
            read_shard(&f, 20.0).unwrap()[0].poses,
            steps("t0", 60).iter().map(|s| s.pose).collect::<Vec<_>>()
        );
    }
}

#[test]
fn file_without_zlik_topics_names_the_topics_it_has() {
    let d = dir();
    let f = d.file("bag.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&f).unwrap())).unwrap();
    let ch = w.add_channel(0, "/odom", "cdr", &BTreeMap::new()).unwrap();
    let header = MessageHeader { channel_id: ch, sequence: 1, log_time: 0, publish_time: 0 };
    w.write_to_known_channel(&header, &[0, 1, 2, 3]).unwrap();
    w.finish().unwrap();
    drop(w);
    let e = err(&f);
    assert!(e.message.contains("/odom") && e.message.contains("/zlik/trial"), "{e}");
}

#[test]
fn trial_without_steps_and_non_object_health() {
    let d = dir();
    let f = d.file("a.mcap");
    let mut w = ShardWriter::create(&f).unwrap();
    w.write_trial(&trial("t0"), &steps("t0", 3), 0).unwrap();
    w.write_trial(&trial("t1"), &[], 1).unwrap();
    w.finish().unwrap();
    let e = err(&f);
    assert_eq!((e.trial.as_deref(), e.field.as_deref()), (Some("t1"), Some("step")), "{e}");
    let mut t = trial("t2");
    t.health = serde_json::json!([1, 2]);
    let mut w = ShardWriter::create(&f).unwrap();
    w.write_trial(&t, &steps("t2", 3), 0).unwrap();
    w.finish().unwrap();
    let e = err(&f);
    assert_eq!(e.field.as_deref(), Some("health"), "{e}");
}

#[test]
fn the_same_trial_in_two_shards_refuses_the_set() {
    let d = dir();
    good_shard(&d.file("a.mcap"), &["t0", "t1"]);
    good_shard(&d.file("b.mcap"), &["t2", "t1"]);
    let e = read_dir(&d.0, 20.0).unwrap_err().to_string();
    assert!(e.contains("`t1`") && e.contains("a.mcap") && e.contains("b.mcap"), "{e}");
}

/// Shards carry Foxglove's `/tf` and `/zlik/pose`, one of each per step; a shard from
/// before them (only the two zlik topics, log times from 0) gains them through
/// `export-foxglove`, and reads back to the same trials.
#[test]
fn foxglove_channels_are_written_and_added_to_old_shards() {
    use crate::data::foxglove::{add_to_shard, POSE_TOPIC, SIM_EPOCH_NS, TF_TOPIC};
    let d = dir();
    let new = d.file("new.mcap");
    good_shard(&new, &["a", "b"]);
    let counts = |p: &Path| {
        let bytes = std::fs::read(p).unwrap();
        let mut c: BTreeMap<String, (usize, u64)> = BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let e = c.entry(m.channel.topic.clone()).or_insert((0, u64::MAX));
            *e = (e.0 + 1, e.1.min(m.log_time));
        }
        c
    };
    let c = counts(&new);
    assert_eq!((c[TF_TOPIC].0, c[POSE_TOPIC].0, c[STEP_TOPIC].0), (120, 120, 120));
    // The old layout: the same messages without the Foxglove topics.
    let old = d.file("old.mcap");
    let bytes = std::fs::read(&new).unwrap();
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&old).unwrap())).unwrap();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != TF_TOPIC && m.channel.topic != POSE_TOPIC {
            w.write(&m).unwrap();
        }
    }
    w.finish().unwrap();
    drop(w);
    let before = read_shard(&old, 20.0).unwrap();
    assert!(!counts(&old).contains_key(TF_TOPIC));
    assert!(add_to_shard(&old).unwrap(), "the old shard gains the channels");
    assert!(!add_to_shard(&old).unwrap(), "a second run leaves it alone");
    let c = counts(&old);
    assert_eq!((c[TF_TOPIC].0, c[POSE_TOPIC].0), (120, 120));
    assert!(c[STEP_TOPIC].1 >= SIM_EPOCH_NS, "log times from 0 move to a real epoch");
    let after = read_shard(&old, 20.0).unwrap();
    assert_eq!(before.len(), after.len());
    for (a, b) in before.iter().zip(&after) {
        assert_eq!((&a.meta, &a.t, &a.poses, &a.cmds), (&b.meta, &b.t, &b.poses, &b.cmds));
    }
}

fn onset_trial(id: &str, onset_s: f64) -> Trial {
    Trial {
        onset: Some(OnsetRecord {
            onset_s,
            deflate_s: 0.5,
            collapse_s: 0.2,
            health_before: serde_json::json!({"wheels": []}),
            description_before: "Health check passed: nothing is broken.".into(),
        }),
        ..trial(id)
    }
}

/// The trial channel's `zlik.schema_version`, read with the mcap crate's own reader.
fn trial_channel_version(path: &Path) -> String {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
    let ch = summary.channels.values().find(|c| c.topic == TRIAL_TOPIC).expect("a trial channel");
    ch.metadata.get("zlik.schema_version").cloned().unwrap_or_default()
}

#[test]
fn onset_trials_round_trip_under_schema_version_2_and_plain_shards_stay_version_1() {
    let d = dir();
    let (plain, onset) = (d.file("plain.mcap"), d.file("onset.mcap"));
    good_shard(&plain, &["t0"]);
    assert_eq!(trial_channel_version(&plain), SCHEMA_VERSION);
    let mut w = ShardWriter::create_onset(&onset).unwrap();
    w.write_trial(&onset_trial("o1", 1.5), &steps("o1", 60), 0).unwrap();
    w.write_trial(&trial("o2"), &steps("o2", 60), 30_000_000_000).unwrap();
    w.finish().unwrap();
    assert_eq!(trial_channel_version(&onset), ONSET_SCHEMA_VERSION);
    let back = read_shard(&onset, 20.0).unwrap();
    assert_eq!(back[0].meta, onset_trial("o1", 1.5));
    assert_eq!(back[1].meta.onset, None, "a trial of an onset shard may have none");
    // A version-1 shard cannot carry an onset: its readers would silently drop it.
    let mut v1 = ShardWriter::create(&d.file("v1.mcap")).unwrap();
    let e = v1.write_trial(&onset_trial("o1", 1.5), &steps("o1", 60), 0).unwrap_err().to_string();
    assert!(e.contains("create_onset"), "{e}");
}

#[test]
fn an_onset_outside_its_trial_is_named() {
    let d = dir();
    let f = d.file("a.mcap");
    let mut w = ShardWriter::create_onset(&f).unwrap();
    // 60 steps at 20 Hz: the trial lasts 3 s.
    w.write_trial(&onset_trial("late", 3.0), &steps("late", 60), 0).unwrap();
    w.finish().unwrap();
    let e = err(&f);
    assert_eq!((e.trial.as_deref(), e.field.as_deref()), (Some("late"), Some("onset.onset_s")), "{e}");
    assert!(e.message.contains("outside the trial"), "{e}");
    let mut bad = onset_trial("neg", 1.0);
    bad.onset.as_mut().unwrap().deflate_s = -0.2;
    let mut w = ShardWriter::create_onset(&f).unwrap();
    w.write_trial(&bad, &steps("neg", 60), 0).unwrap();
    w.finish().unwrap();
    assert_eq!(err(&f).field.as_deref(), Some("onset.deflate_s"));
}

#[test]
fn an_unknown_trial_schema_version_is_refused_by_name() {
    let d = dir();
    let f = d.file("a.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&f).unwrap())).unwrap();
    let meta = BTreeMap::from([("zlik.schema_version".to_string(), "3".to_string())]);
    let s = w.add_schema(TRIAL_SCHEMA, "jsonschema", onset_trial_schema().as_bytes()).unwrap();
    let ch = w.add_channel(s, TRIAL_TOPIC, "json", &meta).unwrap();
    let header = MessageHeader { channel_id: ch, sequence: 1, log_time: 0, publish_time: 0 };
    w.write_to_known_channel(&header, &serde_json::to_vec(&trial("t")).unwrap()).unwrap();
    w.finish().unwrap();
    let e = err(&f);
    assert!(e.message.contains("schema version 3") && e.message.contains("knows 1, 2"), "{e}");
}

/// A shard our writer made before onsets existed (committed on 2026-12-15) loads as it
/// did: every trial damaged from its first step.
#[test]
fn a_shard_written_before_onsets_loads_unchanged() {
    let f = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("kernels_tests/fixtures/shards/v1_written_2026-12-15.mcap");
    assert_eq!(trial_channel_version(&f), SCHEMA_VERSION);
    let trials = read_shard(&f, 20.0).unwrap();
    assert!(!trials.is_empty());
    assert!(trials.iter().all(|t| t.meta.onset.is_none()));
    let series = crate::data::window::TrialSeries::from_trial(&trials[0]);
    assert_eq!(series.description_at(0), trials[0].meta.description);
}
