//! Finding an adapter and opening a headless device: no surface, no window system, so
//! the same code runs on a GPU server, in CI on lavapipe, and inside a Python process.
use crate::error::{Error, Result};

/// What `zlik doctor` prints about one adapter.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AdapterReport {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub driver_info: String,
    pub max_workgroup_size: (u32, u32, u32),
    pub max_invocations: u32,
    pub shared_memory_bytes: u32,
    pub max_storage_buffer_bytes: u64,
    pub max_storage_buffers_per_stage: u32,
    pub subgroup_sizes: (u32, u32),
    /// Subgroup operations in shaders (`wgpu::Features::SUBGROUP`).
    pub subgroups: bool,
    pub shader_f16: bool,
    pub timestamps: bool,
    pub is_software: bool,
}

impl AdapterReport {
    /// The adapter with the limits it offers.
    pub fn of(a: &wgpu::Adapter) -> Self {
        Self::with_limits(a, &a.limits())
    }

    /// The adapter with the limits `l` a device of it was granted: what the kernel
    /// designs are chosen from (`AdapterProfile::for_adapter`).
    pub fn with_limits(a: &wgpu::Adapter, l: &wgpu::Limits) -> Self {
        let info = a.get_info();
        let f = a.features();
        Self {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: info.driver.clone(),
            driver_info: info.driver_info.clone(),
            max_workgroup_size: (
                l.max_compute_workgroup_size_x,
                l.max_compute_workgroup_size_y,
                l.max_compute_workgroup_size_z,
            ),
            max_invocations: l.max_compute_invocations_per_workgroup,
            shared_memory_bytes: l.max_compute_workgroup_storage_size,
            max_storage_buffer_bytes: l.max_storage_buffer_binding_size,
            max_storage_buffers_per_stage: l.max_storage_buffers_per_shader_stage,
            subgroup_sizes: (info.subgroup_min_size, info.subgroup_max_size),
            subgroups: f.contains(wgpu::Features::SUBGROUP),
            shader_f16: f.contains(wgpu::Features::SHADER_F16),
            timestamps: f.contains(wgpu::Features::TIMESTAMP_QUERY),
            is_software: info.device_type == wgpu::DeviceType::Cpu,
        }
    }
}

/// Which adapter to open.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdapterChoice {
    /// The best hardware GPU; fails if there is none.
    Gpu,
    /// A software rasterizer (Mesa lavapipe / llvmpipe).
    Software,
}

pub const INSTALL_HINT: &str = "install a Vulkan driver: on Debian/Ubuntu run \
    `scripts/install_lavapipe.sh` (Mesa lavapipe, software Vulkan), or your GPU vendor's \
    Vulkan driver; check with `zlik doctor`";

pub fn instance() -> wgpu::Instance {
    // Vulkan only: it is the one API that covers NVIDIA/AMD/Intel servers and lavapipe;
    // GL would silently pick a slower, feature-poor path.
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::VULKAN;
    // The validation layer only on request: it slows every call, and debug builds
    // would otherwise load it wherever it is installed. Its messages reach us through
    // VK_EXT_debug_utils, which wgpu enables with DEBUG.
    let validate = super::validation::enabled();
    desc.flags.set(wgpu::InstanceFlags::VALIDATION, validate);
    if validate {
        desc.flags.insert(wgpu::InstanceFlags::DEBUG);
    }
    wgpu::Instance::new(desc)
}

pub fn enumerate() -> (wgpu::Instance, Vec<wgpu::Adapter>) {
    let inst = instance();
    let adapters = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::VULKAN));
    (inst, adapters)
}

fn rank(a: &wgpu::Adapter) -> u32 {
    match a.get_info().device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// Pick the adapter for `choice`; the error lists everything that was found.
pub fn pick(adapters: Vec<wgpu::Adapter>, choice: AdapterChoice) -> Result<wgpu::Adapter> {
    let found: Vec<String> = adapters
        .iter()
        .map(|a| {
            let i = a.get_info();
            format!("{} ({:?}, {:?})", i.name, i.backend, i.device_type)
        })
        .collect();
    let mut candidates: Vec<wgpu::Adapter> = adapters
        .into_iter()
        .filter(|a| {
            let sw = a.get_info().device_type == wgpu::DeviceType::Cpu;
            match choice {
                AdapterChoice::Gpu => !sw,
                AdapterChoice::Software => sw,
            }
        })
        .collect();
    candidates.sort_by_key(rank);
    // One GPU of several: `ZLIK_GPU=i` takes the i-th hardware adapter in Vulkan's order
    // (the Ray driver gives each task its own; README, "Running a study on a cluster").
    if let (AdapterChoice::Gpu, Ok(v)) = (choice, std::env::var("ZLIK_GPU")) {
        let n = candidates.len();
        let i: usize = v
            .trim()
            .parse()
            .map_err(|_| Error::Invalid(format!("ZLIK_GPU={v}: give the index of a GPU (0 … {n} − 1)")))?;
        if i >= n {
            return Err(Error::NoAdapter(format!(
                "ZLIK_GPU={i}, but there are {n} hardware GPU adapters: {}",
                found.join(", ")
            )));
        }
        return Ok(candidates.swap_remove(i));
    }
    candidates.into_iter().next().ok_or_else(|| {
        let what = match choice {
            AdapterChoice::Gpu => "a hardware GPU adapter",
            AdapterChoice::Software => "the lavapipe software adapter",
        };
        let tried = if found.is_empty() { "no Vulkan adapters at all".to_string() } else { found.join(", ") };
        Error::NoAdapter(format!(
            "no wgpu adapter: wanted {what} through Vulkan; found: {tried}. To fix: {INSTALL_HINT}"
        ))
    })
}

/// The limits a device is opened with: the adapter's own (the default: WebGPU's
/// defaults cap storage buffers at 128 MiB, too small for a paper-sized batch of
/// activations), or WebGPU's defaults, what any WebGPU implementation grants
/// (`ZLIK_GPU_LIMITS=webgpu`: the test command runs the kernel tests so once).
pub fn requested_limits(adapter: &wgpu::Adapter) -> wgpu::Limits {
    match std::env::var("ZLIK_GPU_LIMITS").as_deref() {
        Ok("webgpu") => wgpu::Limits::default(),
        _ => adapter.limits(),
    }
}

/// Open a device with `limits` (see [`requested_limits`]).
pub fn open(adapter: &wgpu::Adapter, limits: wgpu::Limits) -> Result<(wgpu::Device, wgpu::Queue)> {
    let desc = wgpu::DeviceDescriptor {
        label: Some("zlik"),
        // Subgroup operations where offered: lavapipe's matmul uses them.
        required_features: adapter.features() & wgpu::Features::SUBGROUP,
        required_limits: limits,
        experimental_features: wgpu::ExperimentalFeatures::disabled(),
        memory_hints: wgpu::MemoryHints::Performance,
        trace: wgpu::Trace::Off,
    };
    pollster::block_on(adapter.request_device(&desc)).map_err(|e| Error::Gpu {
        context: format!("opening device on {}", adapter.get_info().name),
        message: e.to_string(),
    })
}
