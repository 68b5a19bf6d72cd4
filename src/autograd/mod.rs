//! Reverse-mode automatic differentiation over the backend ops.
mod nn_ops;
mod ops;
mod shape_ops;
mod tensor;

pub use tensor::{grad_enabled, no_grad, with_nan_check, Tensor};
