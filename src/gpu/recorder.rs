//! Recording: every dispatch joins the one open compute pass; its parameters take the
//! next slot of the uniform arena, written to the GPU once per submit (one buffer write
//! instead of one per dispatch).
use super::pipelines::{Access, Kernel};
use super::{lock, params, GpuBackend};
use crate::backend::{Counters, Storage};
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::sync::Arc;

/// Bytes of kernel parameters per dispatch: 32 words, read as `array<vec4<u32>, 8>`.
/// One uniform slot per dispatch: the largest parameter struct (`OptimParams`, 144 B)
/// fits; most adapters align uniform offsets to 256 B anyway.
pub(crate) const PARAM_BYTES: u64 = 256;
/// One uniform arena chunk; a step with more dispatches than fit uses several chunks.
const ARENA_CHUNK: u64 = 1 << 16;
/// A read-back that takes longer than this is reported as a hung device.
pub(super) const WAIT_LIMIT: std::time::Duration = std::time::Duration::from_secs(120);

struct ArenaChunk {
    buf: wgpu::Buffer,
    bytes: Vec<u8>,
}

#[derive(Default)]
pub(super) struct Recorder {
    encoder: Option<wgpu::CommandEncoder>,
    pass: Option<wgpu::ComputePass<'static>>,
    chunks: Vec<ArenaChunk>,
    chunk: usize,
    pub(super) counters: Counters,
    /// Per entry point: dispatches, and seconds when profiling (see `profile`).
    pub(super) by_kernel: HashMap<&'static str, (u64, f64)>,
}

impl GpuBackend {
    /// Record one dispatch: `inputs` are bindings 1.., `outputs` the kernel's output
    /// bindings, in the kernel's order.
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
        if groups.contains(&0) {
            return Ok(());
        }
        if inputs.iter().chain(outputs).any(|b| matches!(b, Storage::Cpu(_))) {
            return Err(Error::DeviceMismatch { op: k.entry, a: "wgpu".into(), b: "cpu".into() });
        }
        let pipe = self.pipe(k)?;
        // Only the buffers the entry point's code reaches are bound (`Kernel::bindings`).
        let mut raw = Vec::with_capacity(pipe.bindings.len());
        for &(slot, _) in &pipe.bindings {
            if let Storage::Gpu(g) = k.operand(slot, inputs, outputs) {
                raw.push((slot, g.clone()));
            }
        }
        // WebGPU forbids a buffer bound writable at one slot and at any other in the same
        // dispatch (wgpu checks only read against write); Dawn refuses the bind group.
        for (i, ((slot, g), (_, a))) in raw.iter().zip(&pipe.bindings).enumerate() {
            let twice = raw[..i].iter().zip(&pipe.bindings).find(|((_, h), (_, b))| {
                Arc::ptr_eq(g, h) && (*a == Access::ReadWrite || *b == Access::ReadWrite)
            });
            if let Some(((other, _), _)) = twice {
                return Err(Error::Invalid(format!(
                    "{}: one buffer at bindings {other} and {slot}, one of them writable (WebGPU forbids it)",
                    k.entry
                )));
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
        if let Some(c) = lock(&self.capture).as_mut() {
            let bindings =
                raw.iter().zip(&pipe.bindings).map(|((b, g), (_, a))| (*b, *a, g.clone())).collect();
            c.push(super::cases::Captured {
                module: k.file,
                entry: k.entry,
                params: block.to_vec(),
                bindings,
                groups,
            });
        }
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &rec.chunks[ci].buf,
                offset,
                size: wgpu::BufferSize::new(PARAM_BYTES),
            }),
        }];
        for (binding, g) in &raw {
            entries.push(wgpu::BindGroupEntry { binding: *binding, resource: g.raw().as_entire_binding() });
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
}

#[cfg(test)]
mod tests {
    use super::super::{multi, params::OptimParams, AdapterChoice, GpuBackend};

    /// A buffer at two writable slots of one dispatch is refused before recording (Dawn
    /// refuses such a bind group; wgpu on lavapipe would run it).
    #[test]
    fn one_buffer_at_two_writable_slots_is_refused() {
        let Ok(g) = GpuBackend::new(AdapterChoice::Software) else {
            assert!(std::env::var("CI").map_or(true, |v| v != "true"), "CI=true and no lavapipe");
            return;
        };
        let k = multi::adamw_multi(1);
        let [grad, norm, x, v] = [0; 4].map(|_| g.alloc(4).unwrap());
        let p = OptimParams::default();
        let e = g.dispatch(&k, &p, &[&grad, &norm], &[&x, &x, &v], [1, 1, 1]).unwrap_err().to_string();
        assert!(e.contains("one buffer at bindings") && e.contains("forbids"), "{e}");
        let m = g.alloc(4).unwrap();
        g.dispatch(&k, &p, &[&grad, &norm], &[&x, &m, &v], [1, 1, 1]).unwrap();
    }
}
