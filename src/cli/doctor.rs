//! `zlik doctor`: what hardware we can run on, and why a device is chosen.
use crate::gpu::context::{self, AdapterReport, INSTALL_HINT};
use crate::gpu::AdapterChoice;

/// `json`: one object (cpu, env, adapters, auto) on stdout instead of the text.
pub fn run(json: bool) -> anyhow::Result<()> {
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
    let env: Vec<(&str, String)> = ["ZLIK_DEVICE", "VK_ICD_FILENAMES", "VK_DRIVER_FILES"]
        .into_iter()
        .filter_map(|var| std::env::var(var).ok().map(|v| (var, v)))
        .collect();
    let (_inst, adapters) = context::enumerate();
    let reports: Vec<AdapterReport> = adapters.iter().map(AdapterReport::of).collect();
    let auto = context::pick(adapters, AdapterChoice::Gpu).ok().map(|a| a.get_info().name);
    if json {
        let j = serde_json::json!({
            "version": env!("CARGO_PKG_VERSION"),
            "cpu": {"threads": threads, "simd": simd},
            "env": env.iter().cloned().collect::<std::collections::BTreeMap<_, _>>(),
            "adapters": reports,
            "auto": auto.as_ref().map_or_else(|| "cpu".to_string(), |n| format!("wgpu:{n}")),
        });
        println!("{j}");
        return Ok(());
    }
    println!("zlik {} doctor", env!("CARGO_PKG_VERSION"));
    println!("cpu backend: rayon {threads} threads, gemm micro-kernels: {simd}");
    for (var, v) in &env {
        println!("env {var}={v}");
    }
    if reports.is_empty() {
        println!("wgpu adapters: none found through Vulkan.\n  To fix: {INSTALL_HINT}");
    }
    for (i, r) in reports.iter().enumerate() {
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
    match auto {
        Some(name) => {
            println!("--device auto -> wgpu on {name} (a hardware GPU is preferred over the CPU backend)")
        }
        None => println!(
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
