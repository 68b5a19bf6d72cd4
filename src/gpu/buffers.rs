//! Tensor memory on the device: pooled buffers by size class (a step reuses last
//! step's), uploads through the queue, and read-back through a staging buffer (storage
//! buffers cannot be mapped; a MAP_READ copy can).
use super::recorder::WAIT_LIMIT;
use super::{lock, GpuBackend};
use crate::backend::Storage;
use crate::error::{Error, Result};
use crate::storage::gpu_pool::{size_class, USAGE};
use crate::storage::GpuBuffer;
use std::sync::Arc;

impl GpuBackend {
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
}
