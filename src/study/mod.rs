//! A study as a library: the dataset folder a preset makes ([`dataset`]) and the
//! stage-by-stage pipeline from simulation to report ([`pipeline`]). The CLI's
//! `generate` and `reproduce` are thin callers of these.
pub mod dataset;
pub mod pipeline;

pub use pipeline::{run, StageTime, StudyOutcome, StudyPlan};
