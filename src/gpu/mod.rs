//! The wgpu backend. A training step is *recorded*: every kernel launch appends a
//! dispatch to one open compute pass of one command encoder, and nothing reaches the
//! GPU until `flush()` (one submit) or a read-back. We measured why: a submit+wait
//! costs 60-90 µs on lavapipe, a dispatch inside an open pass 10-15 µs.
//!
//! By job: `pipelines` (kernel descriptors, modules as compiled, the pipeline cache),
//! `recorder` (the open pass, the uniform arena, submits), `buffers` (pooled
//! allocation, upload, read-back), `profile` (per-kernel dispatch counts and times), `validation` (the Vulkan
//! validation layer's errors);
//! `kernels` and `fused` are the op interface's launchers, `params` the kernel
//! families' interfaces, `multi` the generated many-tensor kernels.
mod buffers;
pub mod cases;
pub mod catalog;
pub mod context;
mod fused;
mod kernels;
mod multi;
mod params;
mod pipelines;
mod profile;
mod recorder;
pub mod validation;

pub use context::{AdapterChoice, AdapterReport};
use pipelines::Pipe;
pub(crate) use pipelines::{generated_source, module_source, Access, Compiler, Kernel, FIRST_OUTPUT};
use recorder::Recorder;
pub(crate) use recorder::PARAM_BYTES;

impl GpuBackend {
    /// The same device with another matmul kernel, and the row-kernel shape that goes
    /// with it (tests hold every design against the CPU). `None` if this adapter cannot
    /// run `k`.
    pub fn with_matmul(mut self, k: MatmulKernel) -> Option<Self> {
        if !MatmulKernel::available(&self.report).contains(&k) {
            return None;
        }
        // The tiled design is the GPU profile, whose row kernels are a workgroup per row;
        // the lanes and subgroup designs go with lane-per-row kernels (software Vulkan).
        self.design.matmul = k;
        self.design.row_lanes = k != MatmulKernel::Tiled;
        Some(self)
    }

    /// The same device told it may bind at most `n` storage buffers per kernel (never
    /// more than the adapter allows): tests run the many-tensor kernels of `multi.rs` as
    /// the most limited adapters (WebGPU's default, 8) would.
    pub fn with_storage_buffer_limit(mut self, n: u32) -> Self {
        self.report.max_storage_buffers_per_stage = self.report.max_storage_buffers_per_stage.min(n);
        self
    }
}
pub use crate::storage::GpuBuffer;

use crate::error::{Error, Result};
use crate::storage::gpu_pool::Pool;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

pub struct GpuBackend {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pub report: AdapterReport,
    pool: Arc<Pool>,
    rec: Mutex<Recorder>,
    pipes: Mutex<HashMap<(&'static str, &'static str), Arc<Pipe>>>,
    modules: Mutex<HashMap<&'static str, wgpu::ShaderModule>>,
    errors: Arc<Mutex<Vec<String>>>,
    param_align: u64,
    /// How kernels are shaped for this adapter.
    pub design: AdapterProfile,
    /// `ZLIK_GPU_PROFILE=1`: time every dispatch on its own (see `profile_last`).
    profile: bool,
    /// Dispatches kept for a replay on another WebGPU implementation (`cases.rs`).
    capture: Mutex<Option<Vec<cases::Captured>>>,
}

/// How a `GpuBackend` shapes its kernels, decided once from the adapter's report (no
/// launcher infers "is this software Vulkan" from another choice).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AdapterProfile {
    /// Which matmul design runs (see `shaders/matmul*.wgsl`).
    pub matmul: MatmulKernel,
    /// Row kernels (softmax, LayerNorm) as an invocation per row
    /// (software Vulkan: lanes of a CPU core) instead of a workgroup per row.
    pub row_lanes: bool,
    /// The tiled design's 128x128 tile fits (256 invocations, 16 KiB of workgroup
    /// memory); products of at least 128x128 use it, smaller ones 64x64.
    pub large_tiles: bool,
}

impl AdapterProfile {
    pub fn for_adapter(r: &AdapterReport) -> Self {
        AdapterProfile {
            matmul: MatmulKernel::choose(r),
            row_lanes: r.is_software,
            large_tiles: r.max_invocations >= 256 && r.shared_memory_bytes >= 16 * 1024,
        }
    }
}

/// The WGSL matmul designs: workgroup-memory tiles for GPUs; for software Vulkan
/// (lavapipe runs invocations as SIMD lanes of CPU threads, where barriers are coroutine
/// switches and storage loads are per-lane gathers) a barrier-free register-block kernel,
/// and a subgroup-broadcast kernel where subgroups are 8 lanes wide.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatmulKernel {
    Tiled,
    Lanes,
    Subgroup,
}

impl MatmulKernel {
    /// The designs this adapter can run (`Subgroup` needs subgroups of exactly 8).
    pub fn available(report: &AdapterReport) -> Vec<Self> {
        let mut v = vec![Self::Tiled, Self::Lanes];
        if report.subgroups && report.subgroup_sizes == (8, 8) {
            v.push(Self::Subgroup);
        }
        v
    }

    /// The fastest available design; `ZLIK_WGSL_MATMUL=tiled|lanes|subgroup` overrides
    /// it when that design is available.
    fn choose(report: &AdapterReport) -> Self {
        let available = Self::available(report);
        let wanted = match std::env::var("ZLIK_WGSL_MATMUL").as_deref() {
            Ok("tiled") => Some(Self::Tiled),
            Ok("lanes") => Some(Self::Lanes),
            Ok("subgroup") => Some(Self::Subgroup),
            _ => None,
        };
        match wanted {
            Some(k) if available.contains(&k) => k,
            _ if !report.is_software => Self::Tiled,
            _ if available.contains(&Self::Subgroup) => Self::Subgroup,
            _ => Self::Lanes,
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A panic while holding a lock leaves plain data behind; keep going.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl GpuBackend {
    pub fn new(choice: AdapterChoice) -> Result<Self> {
        let (_inst, adapters) = context::enumerate();
        let adapter = context::pick(adapters, choice)?;
        Self::from_adapter(&adapter)
    }

    pub fn from_adapter(adapter: &wgpu::Adapter) -> Result<Self> {
        let limits = context::requested_limits(adapter);
        // The designs follow what the device was granted, not what the adapter offers.
        let report = AdapterReport::with_limits(adapter, &limits);
        if validation::enabled() && validation::layer_manifest().is_none() {
            return Err(Error::Gpu {
                context: format!("opening {} with ZLIK_VULKAN_VALIDATION=1", report.name),
                message: "Khronos' Vulkan validation layer is not installed (no \
                          VkLayer_khronos_validation.json in VK_LAYER_PATH or the system folders): \
                          run scripts/install_deps.sh, or apt-get install vulkan-validationlayers"
                    .into(),
            });
        }
        let (device, queue) = context::open(adapter, limits)?;
        let errors: Arc<Mutex<Vec<String>>> = Arc::default();
        let sink = errors.clone();
        // Validation/OOM errors arrive here instead of panicking; `check()` turns them
        // into `Error::Gpu` at the next flush or read-back.
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            lock(&sink).push(e.to_string());
        }));
        let sink = errors.clone();
        device.set_device_lost_callback(move |reason, msg| {
            lock(&sink).push(format!("device lost ({reason:?}): {msg}"));
        });
        let param_align = (device.limits().min_uniform_buffer_offset_alignment as u64).max(PARAM_BYTES);
        Ok(Self {
            design: AdapterProfile::for_adapter(&report),
            report,
            device,
            queue,
            pool: Arc::default(),
            rec: Mutex::default(),
            pipes: Mutex::default(),
            modules: Mutex::default(),
            errors,
            param_align,
            profile: std::env::var("ZLIK_GPU_PROFILE").is_ok_and(|v| v == "1"),
            capture: Mutex::default(),
        })
    }

    fn check(&self, context: &str) -> Result<()> {
        let mut errs = lock(&self.errors);
        errs.extend(validation::take().into_iter().map(|m| format!("Vulkan validation: {m}")));
        if errs.is_empty() {
            return Ok(());
        }
        let message = errs.join("; ");
        errs.clear();
        Err(Error::Gpu { context: context.to_string(), message })
    }
}

/// 1-D launch of `n` workgroups, folded into 2-D past the 65,535-per-dimension limit;
/// kernels rebuild the linear id with `linear_group()` and bounds-check it.
pub(crate) fn groups_for(n: usize) -> [u32; 3] {
    let n = n.max(1) as u32;
    let x = n.min(65_535);
    [x, n.div_ceil(x), 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An adapter as `AdapterReport::with_limits` describes it, granted `l`.
    fn report(l: &wgpu::Limits, software: bool, subgroup_sizes: (u32, u32)) -> AdapterReport {
        AdapterReport {
            name: "test".into(),
            backend: "Vulkan".into(),
            device_type: if software { "Cpu" } else { "DiscreteGpu" }.into(),
            driver: String::new(),
            driver_info: String::new(),
            max_workgroup_size: (l.max_compute_workgroup_size_x, l.max_compute_workgroup_size_y, 64),
            max_invocations: l.max_compute_invocations_per_workgroup,
            shared_memory_bytes: l.max_compute_workgroup_storage_size,
            max_storage_buffer_bytes: l.max_storage_buffer_binding_size,
            max_storage_buffers_per_stage: l.max_storage_buffers_per_shader_stage,
            subgroup_sizes,
            subgroups: software,
            shader_f16: false,
            timestamps: false,
            is_software: software,
        }
    }

    /// What a device opened with WebGPU's default limits (`ZLIK_GPU_LIMITS=webgpu`, any
    /// browser) runs: the 128×128 tiles still fit (256 invocations, 16 KiB), and the
    /// optimizer's generated kernels take 1 tensor (AdamW) and 7 (Σ g²) per dispatch
    /// within 8 storage buffers. Lavapipe keeps its subgroup and lane designs.
    #[test]
    fn designs_at_webgpu_default_limits() {
        let l = wgpu::Limits::default();
        assert_eq!(l.max_storage_buffers_per_shader_stage, 8);
        let gpu = AdapterProfile::for_adapter(&report(&l, false, (32, 32)));
        assert_eq!((gpu.matmul, gpu.row_lanes, gpu.large_tiles), (MatmulKernel::Tiled, false, true));
        let soft = AdapterProfile::for_adapter(&report(&l, true, (8, 8)));
        assert_eq!((soft.matmul, soft.row_lanes), (MatmulKernel::Subgroup, true));
        assert_eq!((multi::adamw_group(8), multi::sumsq_group(8)), (1, 7));
        // Less workgroup memory than the defaults: the 64×64 tiles.
        let small = wgpu::Limits { max_compute_workgroup_storage_size: 8192, ..l };
        assert!(!AdapterProfile::for_adapter(&report(&small, false, (32, 32))).large_tiles);
    }
}
