//! Evaluation (docs/experiments.md): scoring, the four experiments, and the report.
pub mod experiments;
pub mod flip;
pub mod onset;
pub mod onset_set;
pub mod report;
pub mod score;
pub mod seeds;
pub mod separation;
pub mod set;
pub mod stats;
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
    /// Training seeds to pool: `runs` and `runs/seed1` … (`seeds::seed_dirs`); `None`:
    /// every seed folder found.
    pub seeds: Option<usize>,
}

/// The flip test (`flip`) with the first seed's ZLIK on the onset set, when both are
/// there; it needs the run's sentence encoder for the flipped sentences, and says so in
/// `meta.flip` when none is known.
fn flip_on_first_seed(
    a: &EvalArgs,
    dir: &Path,
    reference: &Normalizer,
    r: &mut study::Results,
) -> Result<()> {
    let (run, set) = (dir.join(format!("{}zlik", a.prefix)), experiments::ONSET_SET);
    if !run.join(crate::persist::BEST).exists() || !a.data.join(set).is_dir() {
        return Ok(());
    }
    let pred = crate::deploy::Predictor::load(&run, a.device, None)?;
    if !pred.can_embed_new() {
        let why =
            "not run: no sentence encoder for the flipped sentences (pass --encoder or set ZLIK_ENCODER)";
        log::warn!("the flip test is {why}");
        r.meta.insert("flip".into(), why.into());
        return Ok(());
    }
    let f = flip::flip_test(&pred, a.data, set, reference)?;
    if f.windows == 0 {
        return Ok(());
    }
    r.comparisons.extend(f.comparisons.iter().cloned());
    r.flip.insert(set.into(), f);
    Ok(())
}

/// Run every experiment and write `report.md`, the figures and `results.json` to `out`.
/// With several seeds the tables are the seeds' mean, each MSE carries its 95 % CI over
/// seeds, and the paired statistics pool the seeds per trial.
pub fn evaluate(a: &EvalArgs) -> Result<study::Results> {
    crate::util::ensure_writable_dir(a.out)?; // before minutes of scoring, not after
    let dirs = seeds::seed_dirs(a.runs, a.prefix, a.seeds)?;
    let first = study::model_runs(a.runs, a.prefix);
    let cfg = match first.first() {
        Some((_, p)) => crate::persist::load_model(p, a.device)?.cfg,
        None => crate::models::config::load_named("quick")?,
    };
    // One metric normaliser for all models: the damaged training set's statistics.
    let damaged = crate::data::sets::load_set(a.data, &cfg.data.damaged_set)?;
    let reference = Normalizer::fit(&damaged.iter().collect::<Vec<_>>());
    let mut all = vec![];
    for (i, dir) in dirs.iter().enumerate() {
        // Each seed pre-trained its own text head: its own z_x table.
        let z_path = if i == 0 { a.damage.to_path_buf() } else { dir.join("z.safetensors") };
        let z = EmbeddingTable::load(&z_path)?;
        let label = if dirs.len() > 1 { format!("eval seed {i}") } else { "eval".to_string() };
        let st = study::Study {
            data: a.data,
            z: &z,
            z_path: &z_path,
            device: a.device,
            stride: a.stride,
            reference: reference.clone(),
            bar: a.progress.map_or_else(indicatif::ProgressBar::hidden, |make| make(0, &label)),
        };
        all.push(study::score_study(&st, dir, a.prefix)?);
    }
    let pooled = seeds::pool(&all)?;
    let mut r = study::tabulate(&pooled);
    // Runs inside the output folder are named relative to it, so a study's results do not
    // depend on where it was trained (a cluster's mount point, a copied folder).
    if let Some(rel) = crate::util::relative_to(a.runs, a.out).filter(|r| !r.starts_with("..")) {
        let rel = if rel.as_os_str().is_empty() { ".".into() } else { rel.display().to_string() };
        r.meta.insert("runs".into(), rel);
    }
    r.comparisons = stats::comparisons(&pooled);
    flip_on_first_seed(a, &dirs[0], &reference, &mut r)?;
    if all.len() > 1 {
        r.seed_ci = seeds::seed_tables(&all.iter().map(study::tabulate).collect::<Vec<_>>());
    }
    report::write(&r, a.out)?;
    Ok(r)
}
