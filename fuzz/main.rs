//! A mutation fuzzer on the stable toolchain: every reader of outside input —
//! shards (raw bytes, and structure-aware: decompress, mutate the JSON records,
//! recompress), a folder of shards, the predict JSON path with a tiny trained
//! checkpoint, `.npy`, checkpoint files, configs; and what users bring from elsewhere:
//! PyTorch state dicts, a checkpoint's metadata, drive configs, ROS 2 bags. Properties: no panic, at most 1 GiB
//! live per case (an allocator that counts), and anything accepted is valid.
//!
//! `cargo test --test fuzz` runs a 30 s smoke pass (part of the test command);
//! `scripts/fuzz.sh [SECONDS]` a longer one. Env: ZLIK_FUZZ_SECONDS, ZLIK_FUZZ_SEED
//! (`random` for a fresh one), ZLIK_FUZZ_ONLY (a target name), ZLIK_FUZZ_REPLAY=FILE
//! (run that input once through ZLIK_FUZZ_ONLY's check, panics shown), ZLIK_FUZZ_WRITE_SEEDS=1
//! (regenerate fuzz/corpus from our writers). Failing inputs go to target/fuzz-failures/.
mod mutate;
mod seeds;
mod targets;
mod targets_files;
mod targets_model;

use mutate::Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
use std::time::{Duration, Instant};
use targets::Target;

const MEMORY_CAP: usize = 1 << 30;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

/// The system allocator, counting live bytes: an allocation past the cap fails (the
/// process aborts, and the case's input is in target/fuzz-failures/current-*).
struct Counting;

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let now = LIVE.fetch_add(l.size(), Relaxed) + l.size();
        if now > MEMORY_CAP {
            LIVE.fetch_sub(l.size(), Relaxed);
            return std::ptr::null_mut();
        }
        PEAK.fetch_max(now, Relaxed);
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size(), Relaxed);
        System.dealloc(p, l)
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// A target's inputs: the seeds, then accepted mutants.
type Pool = Vec<Vec<u8>>;

#[derive(Default)]
struct Stats {
    cases: usize,
    accepted: usize,
    refused: usize,
    failures: usize,
    slowest: Duration,
    peak: usize,
}

fn env(key: &str) -> Option<String> {
    std::env::var(key).ok().filter(|v| !v.is_empty())
}

fn corpus(dir: &Path) -> Vec<Vec<u8>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|r| r.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    files.sort();
    files.iter().filter_map(|f| std::fs::read(f).ok()).collect()
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let corpus_dir = root.join("fuzz/corpus");
    if env("ZLIK_FUZZ_WRITE_SEEDS").is_some() {
        seeds::write_all(&corpus_dir);
        return;
    }
    let seconds: f64 = env("ZLIK_FUZZ_SECONDS").and_then(|s| s.parse().ok()).unwrap_or(30.0);
    let seed: u64 = match env("ZLIK_FUZZ_SEED").as_deref() {
        Some("random") => std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(1, |d| d.as_nanos() as u64),
        Some(s) => s.parse().unwrap_or(0),
        None => 0,
    };
    let t_setup = Instant::now();
    let run = seeds::tiny_run(&targets::scratch().join("run"));
    let pred = zlik::deploy::Predictor::load(&run, &zlik::Device::cpu(), None).expect("tiny run loads");
    let shards = corpus(&corpus_dir.join("shard"));
    // The tiny run's checkpoint seeds the state-dict and metadata targets (its names
    // carry `model.`, which import-torch strips, as from a zlik run).
    let best = std::fs::read(run.join("best.safetensors")).expect("tiny run's checkpoint");
    let model = zlik::persist::load_model(&run, &zlik::Device::cpu()).expect("tiny run loads");
    let mut all: Vec<(Box<dyn Target>, Pool)> = vec![
        (Box::new(targets::ShardBytes), shards.clone()),
        (Box::new(targets::ShardRecords), shards.clone()),
        (
            Box::new(targets::ShardDir),
            shards.iter().map(|s| targets::pack(std::slice::from_ref(s))).collect(),
        ),
        (Box::new(targets_model::Predict { pred }), corpus(&corpus_dir.join("predict"))),
        (Box::new(targets_model::Npy), corpus(&corpus_dir.join("npy"))),
        (Box::new(targets_model::CheckpointFile), corpus(&corpus_dir.join("checkpoint"))),
        (Box::new(targets_model::ConfigFile), corpus(&corpus_dir.join("config"))),
        (Box::new(targets_files::StateDict { model }), vec![best.clone()]),
        (Box::new(targets_files::CheckpointMeta), vec![best]),
        (
            Box::new(targets_files::DriveConfig),
            zlik::builtin::DRIVE_CONFIGS.iter().map(|(_, t)| t.as_bytes().to_vec()).collect(),
        ),
        (Box::new(targets_files::Ros2Bag), targets_files::ros2_seeds(root)),
    ];
    if let Some(only) = env("ZLIK_FUZZ_ONLY") {
        all.retain(|(t, _)| t.name() == only);
    }
    if let Some(file) = env("ZLIK_FUZZ_REPLAY") {
        let input = std::fs::read(&file).expect("ZLIK_FUZZ_REPLAY: a readable file");
        let (t, _) = all.first().expect("ZLIK_FUZZ_ONLY names the target to replay");
        println!("{} on {file}: {:?}", t.name(), t.check(&input));
        return;
    }
    for (t, pool) in &all {
        assert!(!pool.is_empty(), "no seeds for {}: run with ZLIK_FUZZ_WRITE_SEEDS=1", t.name());
    }
    let failures = root.join("target/fuzz-failures");
    let _ = std::fs::create_dir_all(&failures);
    let panic_msg = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let sink = panic_msg.clone();
    std::panic::set_hook(Box::new(move |info| {
        if let Ok(mut m) = sink.lock() {
            *m = info.to_string();
        }
    }));
    println!(
        "fuzz: {} targets, {seconds} s, seed {seed}, setup {:.1} s (tiny checkpoint trained)",
        all.len(),
        t_setup.elapsed().as_secs_f64()
    );
    let mut r = Rng(zlik::rng::SplitMix64(seed));
    let mut stats: Vec<Stats> = all.iter().map(|_| Stats::default()).collect();
    let deadline = Instant::now() + Duration::from_secs_f64(seconds);
    let mut i = 0;
    while Instant::now() < deadline {
        let k = i % all.len();
        i += 1;
        let (t, pool) = &mut all[k];
        let (a, b) = (r.below(pool.len()), r.below(pool.len()));
        let input = t.mutate(&mut r, &pool[a], &pool[b]);
        let current = failures.join(format!("current-{}", t.name()));
        let _ = std::fs::write(&current, &input);
        PEAK.store(LIVE.load(Relaxed), Relaxed);
        let base = LIVE.load(Relaxed);
        let t0 = Instant::now();
        let verdict = catch_unwind(AssertUnwindSafe(|| t.check(&input)));
        let s = &mut stats[k];
        s.cases += 1;
        s.slowest = s.slowest.max(t0.elapsed());
        s.peak = s.peak.max(PEAK.load(Relaxed).saturating_sub(base));
        let failure = match verdict {
            Ok(Ok(true)) => {
                s.accepted += 1;
                if pool.len() < 256 {
                    pool.push(input.clone()); // valid mutants seed further mutation
                }
                None
            }
            Ok(Ok(false)) => {
                s.refused += 1;
                None
            }
            Ok(Err(violation)) => Some(violation),
            Err(_) => Some(format!("panic: {}", panic_msg.lock().map(|m| m.clone()).unwrap_or_default())),
        };
        if let Some(why) = failure {
            s.failures += 1;
            let file = failures.join(format!("{}-{}.bin", t.name(), s.failures));
            let _ = std::fs::write(&file, &input);
            println!("FAIL {}: {why}\n  input: {}", t.name(), file.display());
        }
    }
    println!(
        "  {:<14} {:>7} {:>9} {:>8} {:>8} {:>10} {:>9}",
        "target", "cases", "accepted", "refused", "failed", "slowest", "peak"
    );
    for ((t, _), s) in all.iter().zip(&stats) {
        println!(
            "  {:<14} {:>7} {:>9} {:>8} {:>8} {:>8.1}ms {:>6.1}MiB",
            t.name(),
            s.cases,
            s.accepted,
            s.refused,
            s.failures,
            s.slowest.as_secs_f64() * 1e3,
            s.peak as f64 / (1 << 20) as f64
        );
    }
    let failed = stats.iter().filter(|s| s.failures > 0).count();
    let _ = std::fs::remove_dir_all(targets::scratch());
    // libtest's summary line, so the test command's total counts each target.
    println!(
        "test result: {}. {} passed; {failed} failed; 0 ignored",
        if failed == 0 { "ok" } else { "FAILED" },
        all.len() - failed
    );
    if failed > 0 {
        std::process::exit(1);
    }
}
