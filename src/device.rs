//! Device selection: `--device gpu|lavapipe|cpu|auto` or `ZLIK_DEVICE`.
use crate::backend::{Backend, Counters};
use crate::cpu::CpuBackend;
use crate::error::{Error, Result};
use crate::gpu::{AdapterChoice, GpuBackend};
use std::sync::Arc;

/// A handle to one backend; cheap to clone, shared by every tensor on it.
#[derive(Clone)]
pub struct Device(pub Arc<dyn Backend>);

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DeviceKind {
    /// The best hardware GPU (Vulkan); an error if there is none.
    Gpu,
    /// Mesa lavapipe: WGSL kernels on the CPU through software Vulkan.
    Lavapipe,
    /// The native CPU backend (rayon + gemm).
    Cpu,
    /// A hardware GPU when there is one, else the native CPU backend.
    Auto,
}

impl std::str::FromStr for DeviceKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "gpu" => Ok(Self::Gpu),
            "lavapipe" | "software" => Ok(Self::Lavapipe),
            "cpu" => Ok(Self::Cpu),
            "auto" | "" => Ok(Self::Auto),
            other => Err(Error::Invalid(format!(
                "unknown device `{other}`: use gpu, lavapipe, cpu or auto (flag --device or ZLIK_DEVICE)"
            ))),
        }
    }
}

impl Device {
    pub fn cpu() -> Self {
        crate::cpu::tune_allocator();
        Device(Arc::new(CpuBackend))
    }

    pub fn open(kind: DeviceKind) -> Result<Self> {
        Ok(match kind {
            DeviceKind::Cpu => Self::cpu(),
            DeviceKind::Gpu => Device(Arc::new(GpuBackend::new(AdapterChoice::Gpu)?)),
            DeviceKind::Lavapipe => Device(Arc::new(GpuBackend::new(AdapterChoice::Software)?)),
            DeviceKind::Auto => match GpuBackend::new(AdapterChoice::Gpu) {
                Ok(g) => Device(Arc::new(g)),
                Err(_) => Self::cpu(),
            },
        })
    }

    pub fn name(&self) -> String {
        self.0.name()
    }
    pub fn is_gpu(&self) -> bool {
        self.0.is_gpu()
    }
    pub fn counters(&self) -> Counters {
        self.0.counters()
    }
    pub fn dispatches_by_kernel(&self) -> Vec<(&'static str, u64, f64)> {
        self.0.dispatches_by_kernel()
    }
    /// Submit recorded work (a no-op on the CPU backend).
    pub fn flush(&self) -> Result<()> {
        self.0.flush()
    }
    /// Submit and wait for the device to go idle.
    pub fn sync(&self) -> Result<()> {
        self.0.sync()
    }
    pub fn same(&self, other: &Device) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl std::fmt::Debug for Device {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Device({})", self.name())
    }
}
