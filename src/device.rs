//! Device selection: `--device gpu|lavapipe|cpu|auto` or `ZLIK_DEVICE`.
use crate::backend::{Backend, Counters};
use crate::choice::Choice;
use crate::cpu::CpuBackend;
use crate::error::{Error, Result};
use crate::gpu::{AdapterChoice, GpuBackend};
use std::sync::Arc;

/// A handle to one backend; cheap to clone, shared by every tensor on it.
#[derive(Clone)]
pub struct Device(pub Arc<dyn Backend>);

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeviceKind {
    Gpu,
    Lavapipe,
    Cpu,
    Auto,
}

impl Choice for DeviceKind {
    const ALL: &'static [Self] = &[Self::Gpu, Self::Lavapipe, Self::Cpu, Self::Auto];
    fn name(self) -> &'static str {
        match self {
            Self::Gpu => "gpu",
            Self::Lavapipe => "lavapipe",
            Self::Cpu => "cpu",
            Self::Auto => "auto",
        }
    }
    fn help(self) -> &'static str {
        match self {
            Self::Gpu => "The best hardware GPU (Vulkan); an error if there is none",
            Self::Lavapipe => "Mesa lavapipe: WGSL kernels on the CPU through software Vulkan",
            Self::Cpu => "The native CPU backend (rayon + gemm)",
            Self::Auto => "A hardware GPU when there is one, else the native CPU backend",
        }
    }
    fn aliases(self) -> &'static [&'static str] {
        match self {
            Self::Lavapipe => &["software"],
            _ => &[],
        }
    }
}

impl std::str::FromStr for DeviceKind {
    type Err = Error;
    /// Any case; an empty value (an empty `ZLIK_DEVICE`) is `auto`.
    fn from_str(s: &str) -> Result<Self> {
        let low = s.to_ascii_lowercase();
        if low.is_empty() {
            return Ok(Self::Auto);
        }
        Self::from_name(&low).ok_or_else(|| {
            Error::Invalid(format!(
                "unknown device `{s}`: use {} (flag --device or ZLIK_DEVICE)",
                Self::names()
            ))
        })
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
