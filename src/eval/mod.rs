//! Evaluation (SPEC §3): scoring, the four experiments, and the report.
pub mod report;
pub mod score;
pub mod separation;
pub mod set;
pub mod study;

use crate::data::window::Normalizer;
use crate::device::Device;
use crate::error::Result;
use crate::text::EmbeddingTable;
use std::path::Path;

pub struct EvalArgs<'a> {
    pub data: &'a Path,
    pub runs: &'a Path,
    /// Run folders are `<prefix><model>` (e.g. `q-zlik`).
    pub prefix: &'a str,
    pub damage: &'a Path,
    pub out: &'a Path,
    pub stride: usize,
    pub device: &'a Device,
    /// Makes the scoring progress bar (the CLI's); `None`: no bar.
    pub progress: Option<crate::util::ProgressBarFn>,
}

/// Run every experiment and write `report.md`, the figures and `results.json` to `out`.
pub fn evaluate(a: &EvalArgs) -> Result<study::Results> {
    crate::util::ensure_writable_dir(a.out)?; // before minutes of scoring, not after
    let z = EmbeddingTable::load(a.damage)?;
    let first = study::model_runs(a.runs, a.prefix);
    let cfg = match first.first() {
        Some((_, p)) => crate::persist::load_model(p, a.device)?.cfg,
        None => crate::models::config::load_named("quick")?,
    };
    // One metric normaliser for all models: the damaged training set's statistics.
    let damaged = crate::data::sets::load_set(a.data, &cfg.data.damaged_set)?;
    let reference = Normalizer::fit(&damaged.iter().collect::<Vec<_>>());
    let bar = a.progress.map_or_else(indicatif::ProgressBar::hidden, |make| make(0, "eval"));
    let st = study::Study {
        data: a.data,
        z: &z,
        z_path: a.damage,
        device: a.device,
        stride: a.stride,
        reference,
        bar,
    };
    let r = study::run_study(&st, a.runs, a.prefix)?;
    report::write(&r, a.out)?;
    Ok(r)
}
