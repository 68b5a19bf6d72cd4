//! Where tensor data lives: host memory for the CPU backend, pooled wgpu buffers for the
//! WGSL backend. Below `backend` and both backends (the op interface names `Storage`, each
//! backend computes on its own variant), so none of them imports another.
pub mod gpu_pool;

pub use gpu_pool::GpuBuffer;
use std::sync::{Arc, RwLock};

/// A flat f32 buffer living on one device.
#[derive(Clone)]
pub enum Storage {
    Cpu(Arc<RwLock<Vec<f32>>>),
    Gpu(Arc<GpuBuffer>),
}

impl Storage {
    pub fn len(&self) -> usize {
        match self {
            Storage::Cpu(v) => v.read().map(|v| v.len()).unwrap_or(0),
            Storage::Gpu(b) => b.len,
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
