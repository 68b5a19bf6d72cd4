//! Layers with parameters, losses and the optimizer, built on the autograd ops.
mod layers;
mod loss;
mod optim;

pub use layers::{BatchNorm1d, LayerNorm, Linear, MultiHeadAttention};
pub use loss::{vicreg, VicregTerms, VicregWeights};

/// The individual VICReg terms of one branch.
pub mod loss_terms {
    pub use super::loss::{covariance_term as covariance, variance_term as variance};
}
pub use optim::AdamW;

use crate::autograd::Tensor;

/// Anything holding trainable tensors.
pub trait Module {
    fn params(&self) -> Vec<Tensor>;

    /// State that is not trained but must be saved (BatchNorm running statistics).
    fn buffers(&self) -> Vec<Tensor> {
        vec![]
    }

    fn num_params(&self) -> usize {
        self.params().iter().map(|p| p.numel()).sum()
    }

    /// Freeze (or unfreeze) every parameter.
    fn set_trainable(&self, on: bool) {
        for p in self.params() {
            p.set_requires_grad(on);
        }
    }
}
