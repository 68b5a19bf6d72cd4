//! Reverse-mode automatic differentiation over the backend ops.
mod linear_ops;
mod nn_ops;
mod ops;
mod shape_ops;
mod tensor;

pub use nn_ops::BatchNormTensors;
pub(crate) use tensor::bump_param_epoch;
pub use tensor::{grad_enabled, no_grad, param_epoch, with_nan_check, Tensor};
