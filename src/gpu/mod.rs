//! The wgpu backend. A training step is *recorded*: every kernel launch appends a
//! dispatch to one open compute pass of one command encoder, and nothing reaches the
//! GPU until `flush()` (one submit) or a read-back. We measured why: a submit+wait
//! costs 60-90 µs on lavapipe, a dispatch inside an open pass 10-15 µs.
pub mod catalog;
pub mod context;
mod fused;
mod kernels;
mod multi;
mod params;

pub use context::{AdapterChoice, AdapterReport};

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

use crate::backend::{Counters, Storage};
use crate::error::{Error, Result};
use crate::storage::gpu_pool::{size_class, Pool, USAGE};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Bytes of kernel parameters per dispatch: 32 words, read as `array<vec4<u32>, 8>`.
/// One uniform slot per dispatch: the largest parameter struct (`OptimParams`, 144 B)
/// fits; most adapters align uniform offsets to 256 B anyway.
const PARAM_BYTES: u64 = 256;
/// One uniform arena chunk; a step with more dispatches than fit uses several chunks.
const ARENA_CHUNK: u64 = 1 << 16;
/// A read-back that takes longer than this is reported as a hung device.
const WAIT_LIMIT: Duration = Duration::from_secs(120);

#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Access {
    Read,
    ReadWrite,
}

/// One WGSL entry point. Binding convention of every shader file: 0 = parameter block,
/// 1..=8 = read-only inputs, 9..=12 = read-write outputs (updated in place or written).
#[derive(Clone, Copy)]
pub(crate) struct Kernel {
    pub file: &'static str,
    pub src: &'static str,
    /// The WGSL declaration of its family's parameter struct (`KernelParams::WGSL`).
    pub params: &'static str,
    pub entry: &'static str,
    pub inputs: u32,
    pub outputs: u32,
    /// Binding of the first output: `FIRST_OUTPUT` for the kernels in `shaders/`,
    /// right after the inputs for generated many-tensor kernels (`multi.rs`).
    pub first_output: u32,
}

pub(crate) const FIRST_OUTPUT: u32 = 9;

/// The (file name, source) of a kernel whose WGSL is made at run time (specialised or
/// generated), made once per process and kept for it: pipelines and modules are cached
/// by file name, so each distinct source needs a name of its own that lives as long.
pub(crate) fn generated_source(file: String, make: impl FnOnce() -> String) -> (&'static str, &'static str) {
    type Sources = std::collections::HashMap<String, (&'static str, &'static str)>;
    static CACHE: Mutex<Option<Sources>> = Mutex::new(None);
    let mut cache = lock(&CACHE);
    let sources = cache.get_or_insert_with(Sources::new);
    if let Some(&entry) = sources.get(&file) {
        return entry;
    }
    let entry: (&'static str, &'static str) =
        (Box::leak(file.clone().into_boxed_str()), Box::leak(make().into_boxed_str()));
    sources.insert(file, entry);
    entry
}

/// Which WGSL front end a module is written for.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Compiler {
    /// The WGSL specification (Dawn, browsers): subgroup built-ins need `enable subgroups;`.
    Spec,
    /// naga, which wgpu uses: it still refuses that directive while it accepts the
    /// built-ins without it (https://github.com/gfx-rs/wgpu/issues/8202).
    Naga,
}

/// A kernel's module exactly as it is compiled: its parameter struct, `common.wgsl`,
/// then its file(s); enable directives first, as WGSL requires.
pub(crate) fn module_source(k: &Kernel, compiler: Compiler) -> String {
    let body = format!("{}\n{}\n{}", k.params, include_str!("../../shaders/common.wgsl"), k.src);
    let (enables, rest): (Vec<&str>, Vec<&str>) =
        body.lines().partition(|l| l.trim_start().starts_with("enable "));
    match compiler {
        Compiler::Naga | Compiler::Spec if enables.is_empty() => body,
        Compiler::Naga => rest.join("\n"),
        Compiler::Spec => format!("{}\n{}", enables.join("\n"), rest.join("\n")),
    }
}

impl Kernel {
    pub(crate) fn bindings(&self) -> impl Iterator<Item = (u32, Access)> {
        let first_output = self.first_output;
        (1..=self.inputs)
            .map(|b| (b, Access::Read))
            .chain((0..self.outputs).map(move |o| (first_output + o, Access::ReadWrite)))
    }
}

struct Pipe {
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
}

struct ArenaChunk {
    buf: wgpu::Buffer,
    bytes: Vec<u8>,
}

#[derive(Default)]
struct Recorder {
    encoder: Option<wgpu::CommandEncoder>,
    pass: Option<wgpu::ComputePass<'static>>,
    chunks: Vec<ArenaChunk>,
    chunk: usize,
    counters: Counters,
    /// Per entry point: dispatches, and seconds when profiling (see `profile`).
    by_kernel: HashMap<&'static str, (u64, f64)>,
}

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
        let report = AdapterReport::of(adapter);
        let (device, queue) = context::open(adapter)?;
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
        })
    }

    fn check(&self, context: &str) -> Result<()> {
        let mut errs = lock(&self.errors);
        if errs.is_empty() {
            return Ok(());
        }
        let message = errs.join("; ");
        errs.clear();
        Err(Error::Gpu { context: context.to_string(), message })
    }

    fn pipe(&self, k: &Kernel) -> Result<Arc<Pipe>> {
        if let Some(p) = lock(&self.pipes).get(&(k.file, k.entry)) {
            return Ok(p.clone());
        }
        let module = {
            let mut modules = lock(&self.modules);
            modules
                .entry(k.file)
                .or_insert_with(|| {
                    let src = module_source(k, Compiler::Naga);
                    self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                        label: Some(k.file),
                        source: wgpu::ShaderSource::Wgsl(src.into()),
                    })
                })
                .clone()
        };
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }];
        for (binding, a) in k.bindings() {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: a == Access::Read },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        let layout = self.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(k.entry),
            entries: &entries,
        });
        let pl = self.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(k.entry),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(k.entry),
            layout: Some(&pl),
            module: &module,
            entry_point: Some(k.entry),
            compilation_options: Default::default(),
            cache: None,
        });
        self.check(&format!("compiling {}::{}", k.file, k.entry))?;
        let p = Arc::new(Pipe { pipeline, layout });
        lock(&self.pipes).insert((k.file, k.entry), p.clone());
        Ok(p)
    }

    /// A fresh output buffer for `len` f32s (contents undefined).
    pub(crate) fn alloc(&self, len: usize) -> Result<Storage> {
        self.alloc_for(len, false)
    }

    fn alloc_for(&self, len: usize, for_upload: bool) -> Result<Storage> {
        let class = size_class(len as u64 * 4);
        let buf = match self.pool.take(class, for_upload) {
            Some(b) => b,
            None => self.create_buffer(len, class)?,
        };
        Ok(Storage::Gpu(Arc::new(GpuBuffer { buf: Some(buf), len, pool: self.pool.clone() })))
    }

    /// A new pooled-size buffer; too-large or out-of-memory requests become errors here,
    /// at the allocation that caused them, instead of poisoning later commands.
    fn create_buffer(&self, len: usize, class: u64) -> Result<wgpu::Buffer> {
        let limit = self.device.limits().max_storage_buffer_binding_size;
        if class > limit {
            return Err(Error::Gpu {
                context: format!("allocating a tensor of {len} f32 ({} MiB)", (len * 4) >> 20),
                message: format!(
                    "larger than this adapter's {} MiB storage-buffer limit; use a smaller batch",
                    limit >> 20
                ),
            });
        }
        lock(&self.rec).counters.buffers_created += 1;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: class,
            usage: USAGE,
            mapped_at_creation: false,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu {
                context: format!("allocating a tensor of {len} f32 ({} MiB)", (len * 4) >> 20),
                message: format!("{e}; free tensors or use a smaller batch"),
            });
        }
        Ok(buf)
    }

    pub(crate) fn upload_words(&self, data: &[u8], len: usize) -> Result<Storage> {
        let s = self.alloc_for(len, true)?;
        if let Storage::Gpu(b) = &s {
            if !data.is_empty() {
                self.queue.write_buffer(b.raw(), 0, data);
            }
        }
        lock(&self.rec).counters.bytes_uploaded += data.len() as u64;
        Ok(s)
    }

    /// Record one dispatch. `bufs` bind to bindings 1.. in the kernel's order.
    pub(crate) fn dispatch<T: params::KernelParams>(
        &self,
        k: &Kernel,
        params: &T,
        inputs: &[&Storage],
        outputs: &[&Storage],
        groups: [u32; 3],
    ) -> Result<()> {
        debug_assert_eq!(k.params, T::WGSL, "{}: launched with another family's parameters", k.entry);
        debug_assert_eq!(inputs.len(), k.inputs as usize, "{}: inputs", k.entry);
        debug_assert_eq!(outputs.len(), k.outputs as usize, "{}: outputs", k.entry);
        let bufs: Vec<&Storage> = inputs.iter().chain(outputs).copied().collect();
        if groups.contains(&0) {
            return Ok(());
        }
        let pipe = self.pipe(k)?;
        let mut raw = Vec::with_capacity(bufs.len());
        for b in bufs {
            match b {
                Storage::Gpu(g) => raw.push(g.clone()),
                Storage::Cpu(_) => {
                    return Err(Error::DeviceMismatch { op: k.entry, a: "wgpu".into(), b: "cpu".into() })
                }
            }
        }
        let mut rec = lock(&self.rec);
        // Parameters go to the uniform arena; the whole arena is written once per flush.
        if rec.chunk >= rec.chunks.len() {
            let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("params"),
                size: ARENA_CHUNK,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            rec.chunks.push(ArenaChunk { buf, bytes: Vec::new() });
        }
        let ci = rec.chunk;
        let offset = rec.chunks[ci].bytes.len() as u64;
        let mut block = [0u8; PARAM_BYTES as usize];
        let bytes = bytemuck::bytes_of(params);
        block[..bytes.len()].copy_from_slice(bytes);
        let chunk = &mut rec.chunks[ci];
        chunk.bytes.extend_from_slice(&block);
        chunk.bytes.resize((offset + self.param_align) as usize, 0);
        if chunk.bytes.len() as u64 + self.param_align > ARENA_CHUNK {
            rec.chunk += 1;
        }
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &rec.chunks[ci].buf,
                offset,
                size: wgpu::BufferSize::new(PARAM_BYTES),
            }),
        }];
        for ((binding, _), g) in k.bindings().zip(&raw) {
            entries.push(wgpu::BindGroupEntry { binding, resource: g.raw().as_entire_binding() });
        }
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipe.layout,
            entries: &entries,
        });
        if rec.pass.is_none() {
            if rec.encoder.is_none() {
                rec.encoder = Some(self.device.create_command_encoder(&Default::default()));
            }
            let enc = rec.encoder.as_mut().expect("encoder just created");
            let pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
            rec.pass = Some(pass.forget_lifetime());
        }
        let pass = rec.pass.as_mut().expect("pass just opened");
        pass.set_pipeline(&pipe.pipeline);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
        rec.counters.dispatches += 1;
        rec.by_kernel.entry(k.entry).or_default().0 += 1;
        drop(rec);
        if self.profile {
            self.profile_last(k.entry)?;
        }
        Ok(())
    }

    /// Profiling mode: run the dispatch just recorded on its own and charge its time to
    /// its kernel. Each charge includes one submit+wait (~0.1 ms on lavapipe), so the
    /// figures rank kernels rather than time a step.
    fn profile_last(&self, entry: &'static str) -> Result<()> {
        let t0 = std::time::Instant::now();
        let idx = self.submit(|_| {})?;
        self.wait(idx)?;
        lock(&self.rec).by_kernel.entry(entry).or_default().1 += t0.elapsed().as_secs_f64();
        Ok(())
    }

    /// Submit everything recorded so far as one command buffer.
    pub(crate) fn submit(
        &self,
        extra: impl FnOnce(&mut wgpu::CommandEncoder),
    ) -> Result<wgpu::SubmissionIndex> {
        let mut rec = lock(&self.rec);
        rec.pass = None; // ends the compute pass
        let mut enc =
            rec.encoder.take().unwrap_or_else(|| self.device.create_command_encoder(&Default::default()));
        extra(&mut enc);
        for c in rec.chunks.iter_mut() {
            if !c.bytes.is_empty() {
                self.queue.write_buffer(&c.buf, 0, &c.bytes);
                c.bytes.clear();
            }
        }
        rec.chunk = 0;
        let idx = self.queue.submit([enc.finish()]);
        rec.counters.submits += 1;
        self.pool.epoch.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        drop(rec);
        self.check("submitting recorded kernels")?;
        Ok(idx)
    }

    pub(crate) fn read(&self, s: &GpuBuffer) -> Result<Vec<f32>> {
        let bytes = (s.len as u64 * 4).max(4);
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let idx = self.submit(|enc| enc.copy_buffer_to_buffer(s.raw(), 0, &staging, 0, bytes))?;
        let slice = staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.wait(idx)?;
        match rx.recv_timeout(WAIT_LIMIT) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                return Err(Error::Gpu {
                    context: "mapping a read-back buffer".into(),
                    message: e.to_string(),
                })
            }
            Err(_) => {
                return Err(Error::Gpu {
                    context: "mapping a read-back buffer".into(),
                    message: "timed out".into(),
                })
            }
        }
        let out: Vec<f32> = {
            let view = slice.get_mapped_range().map_err(|e| Error::Gpu {
                context: "mapping a read-back buffer".into(),
                message: format!("{e:?}"),
            })?;
            bytemuck::cast_slice::<u8, f32>(&view[..])[..s.len].to_vec()
        };
        staging.unmap();
        lock(&self.rec).counters.bytes_downloaded += s.len as u64 * 4;
        self.check("reading back a tensor")?;
        Ok(out)
    }

    /// Block until submission `idx` has finished; a hung device becomes an error.
    pub(crate) fn wait(&self, idx: wgpu::SubmissionIndex) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Wait { submission_index: Some(idx), timeout: Some(WAIT_LIMIT) })
            .map_err(|e| Error::Gpu { context: "waiting for the GPU".into(), message: e.to_string() })?;
        self.check("waiting for the GPU")
    }

    pub(crate) fn counters_now(&self) -> Counters {
        lock(&self.rec).counters
    }

    pub(crate) fn by_kernel_now(&self) -> Vec<(&'static str, u64, f64)> {
        lock(&self.rec).by_kernel.iter().map(|(k, (n, t))| (*k, *n, *t)).collect()
    }
}

/// 1-D launch of `n` workgroups, folded into 2-D past the 65,535-per-dimension limit;
/// kernels rebuild the linear id with `linear_group()` and bounds-check it.
pub(crate) fn groups_for(n: usize) -> [u32; 3] {
    let n = n.max(1) as u32;
    let x = n.min(65_535);
    [x, n.div_ceil(x), 1]
}
