//! Buffer pool. Creating (and first binding) a wgpu buffer costs far more than a kernel
//! on small tensors, so freed buffers go back to a free list keyed by size class.
//!
//! A buffer freed while the step is still being recorded may be handed to a later
//! kernel of the same recording (commands execute in order), but not to an upload:
//! `queue.write_buffer` lands *before* the pending encoder runs, so it would clobber a
//! value that earlier recorded commands still have to read. Each free entry remembers
//! the recording epoch it was freed in.
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

pub(crate) const USAGE: wgpu::BufferUsages =
    wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_SRC).union(wgpu::BufferUsages::COPY_DST);

/// Round up to a size class (powers of two and 1.5x steps, at least 256 B) so that
/// slightly different shapes share buffers without wasting more than a third.
pub(crate) fn size_class(bytes: u64) -> u64 {
    let b = bytes.max(256);
    let p = b.next_power_of_two();
    if b <= p / 4 * 3 {
        p / 4 * 3
    } else {
        p
    }
}

#[derive(Default)]
pub(crate) struct Pool {
    free: Mutex<HashMap<u64, Vec<(wgpu::Buffer, u64)>>>,
    /// Recording epoch (= number of submits so far).
    pub(crate) epoch: std::sync::atomic::AtomicU64,
}

impl Pool {
    /// A free buffer of this class, or `None`. `for_upload` only accepts buffers freed
    /// before the current recording began.
    pub(crate) fn take(&self, class: u64, for_upload: bool) -> Option<wgpu::Buffer> {
        let now = self.epoch.load(std::sync::atomic::Ordering::Relaxed);
        let mut free = self.free.lock().ok()?;
        let list = free.get_mut(&class)?;
        let pos = list.iter().rposition(|(_, e)| !for_upload || *e < now)?;
        Some(list.swap_remove(pos).0)
    }

    pub(crate) fn give(&self, buf: wgpu::Buffer) {
        let now = self.epoch.load(std::sync::atomic::Ordering::Relaxed);
        if let Ok(mut free) = self.free.lock() {
            free.entry(buf.size()).or_default().push((buf, now));
        }
    }
}

/// A device buffer holding `len` f32 values; goes back to its pool when dropped.
pub struct GpuBuffer {
    pub(crate) buf: Option<wgpu::Buffer>,
    pub len: usize,
    pub(crate) pool: Arc<Pool>,
}

impl GpuBuffer {
    pub(crate) fn raw(&self) -> &wgpu::Buffer {
        // Only `Drop` takes the buffer out.
        self.buf.as_ref().expect("GpuBuffer used after drop")
    }
}

impl Drop for GpuBuffer {
    fn drop(&mut self) {
        if let Some(b) = self.buf.take() {
            self.pool.give(b);
        }
    }
}
