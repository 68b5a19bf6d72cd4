//! A study as a library: the dataset folder a preset makes ([`dataset`]) and the
//! stage graph from simulation to report ([`stages`], walked by [`pipeline`]). The CLI's
//! `generate` and `reproduce` are thin callers of these.
pub mod dataset;
pub mod pipeline;
pub mod stages;

pub use pipeline::{run, StageTime, StudyOutcome, StudyPlan};
pub use stages::{graph, Needs, Node};
