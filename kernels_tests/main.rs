//! Kernel tests: every WGSL kernel against the CPU backend (forward and backward),
//! every CPU backward against central finite differences, tiny models trained on both
//! backends, the one-submit-per-step counter, and error messages.
mod checkpoint_format;
mod common;
mod config_fields;
mod cross_backend;
mod errors;
mod gradcheck;
mod hardening;
mod layering;
mod load_checks;
mod planning;
mod portability;
mod reproduce;
mod ros2_import;
mod text;
mod threads;
mod train_runs;
mod training;
