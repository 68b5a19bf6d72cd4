//! Training: the shared loop (`fit`), its two tasks (kinodynamics, VICReg), checkpoints,
//! and the stages the CLI runs.
/// The checkpoint format lives in `persist`; this path stays for existing callers.
pub use crate::persist::checkpoint;
pub mod data;
pub mod fit;
pub mod guard;
pub mod run;
pub mod tasks;
pub mod torch_import;

pub use fit::{fit, FitOptions, Task, TrainState};
