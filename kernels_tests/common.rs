//! Shared helpers: devices, seeded data, tolerance checks that print the worst element.
use std::sync::OnceLock;
use zlik::gpu::{AdapterChoice, GpuBackend};
use zlik::rng::SplitMix64;
use zlik::{Device, Tensor};

/// The wgpu device all kernel tests share (a hardware GPU if present, else lavapipe).
/// Under `CI=true` a missing adapter fails the test instead of skipping it.
pub fn gpu() -> Option<Device> {
    static GPU: OnceLock<Option<Device>> = OnceLock::new();
    GPU.get_or_init(|| {
        // The sink that fails a check on a Vulkan validation error.
        if zlik::gpu::validation::enabled() {
            zlik::logger::init();
        }
        let opened =
            GpuBackend::new(AdapterChoice::Gpu).or_else(|_| GpuBackend::new(AdapterChoice::Software));
        match opened {
            Ok(g) => {
                eprintln!("kernel tests run on adapter: {} [{}]", g.report.name, g.report.driver_info);
                Some(Device(std::sync::Arc::new(g)))
            }
            Err(e) if std::env::var("CI").is_ok_and(|v| v == "true") => {
                panic!("CI=true and no wgpu adapter: {e}")
            }
            Err(e) => {
                eprintln!("SKIP wgpu half of the test: {e}");
                None
            }
        }
    })
    .clone()
}

/// A private wgpu device forced to the given matmul kernel.
pub fn gpu_with(k: zlik::gpu::MatmulKernel) -> Option<Device> {
    gpu()?;
    let g = GpuBackend::new(AdapterChoice::Gpu).or_else(|_| GpuBackend::new(AdapterChoice::Software)).ok()?;
    Some(Device(std::sync::Arc::new(g.with_matmul(k)?)))
}

/// A private wgpu device that may bind at most `n` storage buffers per kernel.
pub fn gpu_with_binding_limit(n: u32) -> Option<Device> {
    gpu()?;
    let g = GpuBackend::new(AdapterChoice::Gpu).or_else(|_| GpuBackend::new(AdapterChoice::Software)).ok()?;
    Some(Device(std::sync::Arc::new(g.with_storage_buffer_limit(n))))
}

pub fn cpu() -> Device {
    Device::cpu()
}

pub fn randv(n: usize, seed: u64) -> Vec<f32> {
    let mut r = SplitMix64(seed);
    (0..n).map(|_| r.next_f32() * 2.0 - 1.0).collect()
}

pub fn tensor(data: &[f32], shape: &[usize], dev: &Device) -> Tensor {
    Tensor::from_vec(data.to_vec(), shape, dev).expect("tensor")
}

/// llm.c-style check: every |got − want| ≤ atol + rtol·|want|; on failure print the
/// worst element and a few mismatches.
pub fn assert_close(what: &str, got: &[f32], want: &[f32], atol: f32, rtol: f32) {
    assert_eq!(got.len(), want.len(), "{what}: lengths {} vs {}", got.len(), want.len());
    let mut worst = (0usize, 0.0f32);
    let mut bad = Vec::new();
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let err = (g - w).abs();
        let tol = atol + rtol * w.abs();
        let excess = if err.is_nan() { f32::INFINITY } else { err / tol };
        if excess > worst.1 {
            worst = (i, excess);
        }
        if (err.is_nan() || err > tol) && bad.len() < 5 {
            bad.push(format!("  [{i}] got {g} want {w} (|Δ| {err:.3e} > tol {tol:.3e})"));
        }
    }
    let (i, x) = worst;
    if !bad.is_empty() {
        panic!(
            "{what}: mismatch; worst element [{i}] got {} want {} ({x:.2}x tolerance)\n{}",
            got[i],
            want[i],
            bad.join("\n")
        );
    }
}
