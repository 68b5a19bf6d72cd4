//! Kinodynamics models (docs/method.md steps 3–4).
pub mod baselines;
pub mod config;
pub mod health;
mod kind;
pub use kind::{param_floor, Conditioning, Model, ModelKind};
pub mod tsa;
pub mod vicreg;
pub mod zlik;

use std::cell::Cell;

/// Per-forward context: training mode and the dropout seeds of this step. Each dropout
/// site draws a fresh seed, so masks differ between sites and steps but are
/// reproducible from (step seed, call order).
pub struct Ctx {
    pub training: bool,
    seed: u32,
    calls: Cell<u32>,
}

impl Ctx {
    pub fn train(step_seed: u32) -> Self {
        Self { training: true, seed: step_seed, calls: Cell::new(0) }
    }
    pub fn eval() -> Self {
        Self { training: false, seed: 0, calls: Cell::new(0) }
    }
    /// `rate` while training, 0 in evaluation (the fused residual ops take a rate).
    pub fn dropout(&self, rate: f32) -> f32 {
        if self.training {
            rate
        } else {
            0.0
        }
    }
    pub fn next_seed(&self) -> u32 {
        let c = self.calls.get();
        self.calls.set(c + 1);
        crate::rng::pcg(self.seed.wrapping_mul(0x9E37_79B9) ^ c.wrapping_mul(0x85EB_CA6B))
    }
}
