//! Where a step's GPU time goes: dispatches per entry point always, and with
//! `ZLIK_GPU_PROFILE=1` each dispatch's time, run on its own.
use super::{lock, GpuBackend};
use crate::error::Result;

impl GpuBackend {
    /// Profiling mode: run the dispatch just recorded on its own and charge its time to
    /// its kernel. Each charge includes one submit+wait (~0.1 ms on lavapipe), so the
    /// figures rank kernels rather than time a step.
    pub(super) fn profile_last(&self, entry: &'static str) -> Result<()> {
        let t0 = std::time::Instant::now();
        let idx = self.submit(|_| {})?;
        self.wait(idx)?;
        lock(&self.rec).by_kernel.entry(entry).or_default().1 += t0.elapsed().as_secs_f64();
        Ok(())
    }

    pub(crate) fn by_kernel_now(&self) -> Vec<(&'static str, u64, f64)> {
        lock(&self.rec).by_kernel.iter().map(|(k, (n, t))| (*k, *n, *t)).collect()
    }
}
