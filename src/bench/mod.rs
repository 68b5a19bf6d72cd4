//! `zlik bench kernels`: throughput of the kernels that dominate a training step, per
//! backend, next to a baseline measured in the same run (numpy/OpenBLAS for matmul).
//! Benchmarks, not tests: no assertion depends on a time.
use crate::autograd::{no_grad, Tensor};
use crate::backend::AttnSpec;
use crate::device::{Device, DeviceKind};
use crate::error::Result;
use crate::gpu::{AdapterChoice, GpuBackend};
pub mod model;
pub mod plan;

use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

#[derive(Serialize)]
pub struct Measurement {
    pub bench: &'static str,
    pub backend: String,
    pub adapter: String,
    pub shape: Vec<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gflops: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gbps: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub us: Option<f64>,
}

/// CPU seconds this process has used, all threads (llvmpipe's workers included), from
/// /proc/self/stat; `None` off Linux. Unlike wall time it leaves out the time a VM's
/// host gives to its other guests ("steal"), which on a shared 2-core machine can double
/// a benchmark's wall time from one minute to the next.
pub fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name, which is in parentheses and may contain spaces;
    // utime and stime are fields 14 and 15, in USER_HZ ticks (100 per second on Linux).
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split(' ').collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Seconds per call of `f` (device-synchronised), after one warm-up call that also
/// compiles pipelines. Runs at least `min_reps` calls and at least `min_secs`.
fn time_per_call(
    dev: &Device,
    min_reps: usize,
    min_secs: f64,
    mut f: impl FnMut() -> Result<()>,
) -> Result<f64> {
    f()?;
    dev.sync()?;
    let t0 = Instant::now();
    let mut reps = 0;
    while reps < min_reps || t0.elapsed().as_secs_f64() < min_secs {
        f()?;
        dev.sync()?;
        reps += 1;
    }
    Ok(t0.elapsed().as_secs_f64() / reps as f64)
}

/// The CPU backend (always: it is the baseline) and the wgpu device `kind` names.
/// `auto` means what it means everywhere: a hardware GPU when there is one (so on a
/// CPU-only machine only the CPU backend; lavapipe is `--device lavapipe`).
fn open_devices(kind: DeviceKind) -> Vec<(String, Device)> {
    let gpu = |c| GpuBackend::new(c).map(|g| Device(Arc::new(g)));
    let mut out = vec![("cpu".to_string(), Device::cpu())];
    let wgpu = match kind {
        DeviceKind::Gpu => Some(gpu(AdapterChoice::Gpu)),
        DeviceKind::Lavapipe => Some(gpu(AdapterChoice::Software)),
        DeviceKind::Auto => gpu(AdapterChoice::Gpu).ok().map(Ok),
        DeviceKind::Cpu => None,
    };
    match wgpu {
        Some(Ok(d)) => out.push(("wgpu".to_string(), d)),
        Some(Err(e)) => log::warn!("wgpu backend skipped: {e}"),
        None => {}
    }
    out
}

fn python() -> String {
    if let Ok(p) = std::env::var("ZLIK_PYTHON") {
        return p;
    }
    if std::path::Path::new(".venv/bin/python3").exists() {
        return ".venv/bin/python3".into();
    }
    "python3".into()
}

/// numpy's GFLOP/s at each size, from `scripts/numpy_matmul.py`.
fn numpy_baseline(sizes: &[usize]) -> Vec<Measurement> {
    // Compiled in and run with `-c`, so the bench works outside the checkout.
    let script = include_str!("../../scripts/numpy_matmul.py");
    let out = std::process::Command::new(python())
        .args(["-c", script])
        .args(sizes.iter().map(|n| n.to_string()))
        .output();
    let Ok(out) = out.map_err(|e| log::warn!("numpy baseline skipped: {e}")) else {
        return vec![];
    };
    if !out.status.success() {
        log::warn!(
            "numpy baseline skipped ({}); install it with `python3 -m venv .venv && .venv/bin/pip install numpy`",
            String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("no output")
        );
        return vec![];
    }
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .map(|v| {
            let n = v["n"].as_u64().unwrap_or(0) as usize;
            Measurement {
                bench: "matmul",
                backend: "numpy".into(),
                adapter: format!("OpenBLAS via numpy {}", v["numpy"].as_str().unwrap_or("?")),
                shape: vec![n, n, n],
                gflops: v["gflops"].as_f64(),
                gbps: None,
                us: None,
            }
        })
        .collect()
}

fn zlik_rows(l: usize, d: usize) -> crate::backend::RowLayout {
    crate::backend::RowLayout::contiguous(l, d)
}

fn randn(shape: &[usize], dev: &Device) -> Result<Tensor> {
    let mut rng = crate::rng::SplitMix64(1);
    Tensor::randn(shape, 1.0, &mut rng, dev)
}

/// What to measure.
#[derive(Clone, Debug, Default)]
pub struct BenchOptions {
    /// Fewer sizes, shorter timing windows.
    pub quick: bool,
    /// Only the sections whose name starts with this (matmul, attention, layernorm,
    /// overhead).
    pub only: Option<String>,
    /// Add matmul 4096³ (a GPU's fraction of peak; minutes on a CPU).
    pub large: bool,
}

impl BenchOptions {
    fn sizes(&self) -> &'static [usize] {
        match (self.quick, self.large) {
            (true, _) => &[256, 1024],
            (false, false) => &[256, 512, 1024, 2048],
            (false, true) => &[256, 512, 1024, 2048, 4096],
        }
    }
    fn wants(&self, section: &str) -> bool {
        self.only.as_deref().is_none_or(|o| section.starts_with(o))
    }
}

fn bench_device(backend: &str, dev: &Device, o: &BenchOptions, out: &mut Vec<Measurement>) -> Result<()> {
    let adapter = dev.name();
    let m = |bench, shape: Vec<usize>| Measurement {
        bench,
        backend: backend.to_string(),
        adapter: adapter.clone(),
        shape,
        gflops: None,
        gbps: None,
        us: None,
    };
    let min_secs = if o.quick { 0.2 } else { 1.0 };
    let be = &*dev.0;
    no_grad(|| -> Result<()> {
        if o.wants("matmul") {
            for &n in o.sizes() {
                let (a, b) = (randn(&[n, n], dev)?, randn(&[n, n], dev)?);
                // Plain A·B, and x·Wᵀ: the layout every Linear layer runs.
                for (bench, tb) in [("matmul", false), ("matmul_bt", true)] {
                    let t = time_per_call(dev, 2, min_secs, || a.bmm(&b, false, tb).map(|_| ()))?;
                    let gflops = Some(2.0 * (n * n * n) as f64 / t / 1e9);
                    out.push(Measurement { gflops, ..m(bench, vec![n, n, n]) });
                }
            }
        }
        if o.wants("attention") {
            // benches/README.md's shape: B·D = 512 sequences of L = 10 segments, d 256, 4 heads.
            let (bd, l, d, h) = (512, 10, 256, 4);
            let (q, k, v) = (randn(&[bd, l, d], dev)?, randn(&[bd, l, d], dev)?, randn(&[bd, l, d], dev)?);
            let spec = AttnSpec {
                batch: bd,
                q_batch: bd,
                heads: h,
                lq: l,
                lk: l,
                dh: d / h,
                causal: false,
                dropout: 0.2,
                seed: 1,
                q_layout: zlik_rows(l, d),
                o_layout: zlik_rows(l, d),
                kv_layout: zlik_rows(l, d),
            };
            let t = time_per_call(dev, 3, min_secs, || {
                be.attention(q.data(), k.data(), v.data(), &spec).map(|_| ())
            })?;
            out.push(Measurement { us: Some(t * 1e6), ..m("attention_forward", vec![bd, l, d, h]) });
            let (o, lse) = be.attention(q.data(), k.data(), v.data(), &spec)?;
            let t = time_per_call(dev, 3, min_secs, || {
                let saved =
                    crate::backend::AttnSaved { q: q.data(), k: k.data(), v: v.data(), o: &o, lse: &lse };
                be.attention_backward(&saved, q.data(), &spec).map(|_| ())
            })?;
            out.push(Measurement { us: Some(t * 1e6), ..m("attention_backward", vec![bd, l, d, h]) });
        }
        if o.wants("layernorm") {
            // B·D·L rows of d_model; bytes moved = read x + write y.
            let (rows, cols) = (16_384, 256);
            let (x, g, bt) = (randn(&[rows, cols], dev)?, randn(&[cols], dev)?, randn(&[cols], dev)?);
            let t = time_per_call(dev, 3, min_secs, || {
                be.layernorm(
                    x.data(),
                    g.data(),
                    bt.data(),
                    &crate::backend::NormSpec { rows, cols, eps: 1e-5 },
                )
                .map(|_| ())
            })?;
            let gbps = Some(2.0 * (rows * cols * 4) as f64 / t / 1e9);
            out.push(Measurement { gbps, ..m("layernorm_forward", vec![rows, cols]) });
        }
        if o.wants("overhead") && dev.is_gpu() {
            let t = time_per_call(dev, 20, min_secs, || be.fill(1, 0.0).map(|_| ()))?;
            out.push(Measurement { us: Some(t * 1e6), ..m("submit_wait_1_dispatch", vec![1]) });
            let n = 1000;
            // Host-side recording cost alone (bind group + arena + pass), then the sync.
            dev.sync()?;
            let t0 = Instant::now();
            for _ in 0..n {
                be.fill(1, 0.0)?;
            }
            let rec = t0.elapsed().as_secs_f64();
            dev.sync()?;
            out.push(Measurement { us: Some(rec * 1e6 / n as f64), ..m("record_1_dispatch", vec![n]) });
            let t = time_per_call(dev, 2, min_secs, || (0..n).try_for_each(|_| be.fill(1, 0.0).map(|_| ())))?;
            out.push(Measurement { us: Some(t * 1e6 / n as f64), ..m("dispatch_in_open_pass", vec![n]) });
        }
        Ok(())
    })
}

/// Every measurement of `zlik bench kernels`: numpy's matmul first (on `cpu`/`auto`),
/// then each backend's.
pub fn kernels(kind: DeviceKind, o: &BenchOptions) -> Result<Vec<Measurement>> {
    let mut out = if o.wants("matmul") && matches!(kind, DeviceKind::Cpu | DeviceKind::Auto) {
        numpy_baseline(o.sizes())
    } else {
        vec![]
    };
    for (backend, dev) in open_devices(kind) {
        log::info!("benchmarking {backend}: {}", dev.name());
        bench_device(&backend, &dev, o, &mut out)?;
    }
    Ok(out)
}

/// One `zlik bench embed` measurement.
pub struct EmbedRate {
    pub backend: String,
    pub adapter: String,
    pub batch: usize,
    pub sentences_per_s: f64,
}

/// `zlik bench embed`: sentences/s of the native sentence encoder on typical damage
/// descriptions, batch 1 and batch 64, per backend.
pub fn embed(model: &std::path::Path, kind: DeviceKind) -> Result<Vec<EmbedRate>> {
    let base = [
        "The front left tire is completely flat.",
        "The rear left half-shaft is snapped.",
        "The vehicle fell from about 8 meters and landed hard.",
        "The right rear suspension spring is badly broken and that corner sags.",
    ];
    let sentences: Vec<String> = (0..64).map(|i| format!("{} (report {i})", base[i % base.len()])).collect();
    let mut out = vec![];
    for (name, dev) in open_devices(kind) {
        let enc = crate::text::SentenceEncoder::load(model, &dev)?;
        for batch in [1usize, 64] {
            let n = if batch == 1 { 16 } else { 64 };
            let s = &sentences[..n];
            enc.embed(s, batch, &|_| {})?; // warm-up: pipelines, allocator
            let t0 = Instant::now();
            enc.embed(s, batch, &|_| {})?;
            let dt = t0.elapsed().as_secs_f64();
            out.push(EmbedRate {
                backend: name.clone(),
                adapter: dev.name(),
                batch,
                sentences_per_s: n as f64 / dt,
            });
        }
    }
    Ok(out)
}
