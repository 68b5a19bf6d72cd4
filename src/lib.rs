//! zlik: a training framework for the ZLIK damage-conditioned kinodynamics model whose
//! compute runs as hand-written WGSL compute shaders through `wgpu`, with a native CPU
//! backend behind the same op interface.
//!
//! Shape letters, fixed everywhere: B batch, D channels (6 pose deltas + 2 commands),
//! L segments, C segment width, H history steps, P predicted steps, NH attention heads,
//! dh head width, d model width.
pub mod autograd;
pub mod backend;
pub mod bench;
pub mod builtin;
pub mod choice;
/// The `zlik` command line (the `cli` feature, on by default; the Python module builds
/// without it, so the library carries no CLI types).
#[cfg(feature = "cli")]
pub mod cli;
pub mod cpu;
pub mod data;
pub mod deploy;
pub mod device;
pub mod error;
pub mod eval;
pub mod gpu;
pub mod logger;
pub mod models;
pub mod nn;
pub mod persist;
pub mod plan;
pub mod report;
pub mod rng;
pub mod shape;
pub mod sim;
pub mod storage;
pub mod study;
pub mod text;
pub mod train;
pub mod util;

pub use autograd::{no_grad, Tensor};
pub use device::{Device, DeviceKind};
pub use error::{Error, Result};
