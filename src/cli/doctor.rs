//! `zlik doctor`: what hardware we can run on, and why a device is chosen.
use crate::gpu::context::{self, AdapterReport, INSTALL_HINT};
use crate::gpu::AdapterChoice;

pub fn run() -> anyhow::Result<()> {
    println!("zlik {} doctor", env!("CARGO_PKG_VERSION"));
    let threads = rayon::current_num_threads();
    #[cfg(target_arch = "x86_64")]
    let simd = if std::arch::is_x86_feature_detected!("avx512f") {
        "AVX-512"
    } else if std::arch::is_x86_feature_detected!("fma") {
        "AVX2+FMA"
    } else {
        "SSE"
    };
    #[cfg(not(target_arch = "x86_64"))]
    let simd = "native";
    println!("cpu backend: rayon {threads} threads, gemm micro-kernels: {simd}");
    for var in ["ZLIK_DEVICE", "VK_ICD_FILENAMES", "VK_DRIVER_FILES"] {
        if let Ok(v) = std::env::var(var) {
            println!("env {var}={v}");
        }
    }
    let (_inst, adapters) = context::enumerate();
    if adapters.is_empty() {
        println!("wgpu adapters: none found through Vulkan.\n  To fix: {INSTALL_HINT}");
    }
    for (i, a) in adapters.iter().enumerate() {
        let r = AdapterReport::of(a);
        println!("adapter {i}: {}", r.name);
        println!("  backend {} | type {} | driver {} {}", r.backend, r.device_type, r.driver, r.driver_info);
        let (x, y, z) = r.max_workgroup_size;
        println!(
            "  max workgroup {x}x{y}x{z}, {} invocations | workgroup memory {} KiB | storage buffer {} MiB, \
             {} per kernel",
            r.max_invocations,
            r.shared_memory_bytes / 1024,
            r.max_storage_buffer_bytes >> 20,
            r.max_storage_buffers_per_stage
        );
        println!(
            "  subgroups {} (size {}..{}) | shader f16 {} | timestamps {}",
            yes(r.subgroups),
            r.subgroup_sizes.0,
            r.subgroup_sizes.1,
            yes(r.shader_f16),
            yes(r.timestamps)
        );
    }
    let gpu = context::pick(adapters, AdapterChoice::Gpu);
    match gpu {
        Ok(a) => println!(
            "--device auto -> wgpu on {} (a hardware GPU is preferred over the CPU backend)",
            a.get_info().name
        ),
        Err(_) => println!(
            "--device auto -> cpu backend (no hardware GPU; lavapipe runs WGSL on the CPU slower \
             than the native backend, pick it with --device lavapipe)"
        ),
    }
    Ok(())
}

fn yes(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}
