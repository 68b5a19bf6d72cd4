//! The whole study of docs/experiments.md as one call: generate → embed → pretrain → embed-damage →
//! train every model → fine-tune AnyCar → eval → closed-loop drive (the graph is
//! [`super::stages`]). A stage whose output is already there and valid is skipped; an
//! interrupted training stage resumes from its checkpoint.
use super::stages::graph;
use crate::choice::Choice;
use crate::device::Device;
use crate::error::Result;
use crate::eval::study::Results;
use crate::models::config::RunConfig;
use crate::sim::generate::Preset;
use crate::train::run::Stage;
use crate::train::FitOptions;
use crate::util::ProgressBarFn;
use std::path::{Path, PathBuf};

/// Everything one study needs. The data goes to `<datasets>/<preset>`, the runs, the
/// damage table and the report to `<runs>/<preset>/`.
pub struct StudyPlan<'a> {
    pub preset: Preset,
    /// The config every training stage uses (the caller applies step caps and the like).
    pub config: RunConfig,
    pub datasets: &'a Path,
    pub runs: &'a Path,
    pub device: &'a Device,
    /// Seed of the simulated datasets (training seeds come from the config).
    pub seed: u64,
    /// Training seeds: seed i trains with the config's seeds + i, into
    /// `eval::seeds::seed_dir(study, i)` (seed 0: the study folder itself).
    pub seeds: usize,
    /// Score every n-th window of each test trial.
    pub eval_stride: usize,
    /// The sentence-encoder folder, asked for only when the sentence table must be (re)built.
    pub encoder: &'a dyn Fn() -> Result<PathBuf>,
    /// Makes the progress bars (generation, embedding, training, scoring); `None`: none.
    pub progress: Option<ProgressBarFn>,
    /// The closed-loop stages: (drive config — `drive`, `drive-tiny`, a path —, the
    /// folder of the study it writes); empty: none.
    pub drives: Vec<(String, String)>,
}

/// One stage's wall time, and whether it ran or was up to date.
#[derive(Clone, Debug)]
pub struct StageTime {
    pub name: String,
    pub seconds: f64,
    pub skipped: bool,
}

pub struct StudyOutcome {
    pub stages: Vec<StageTime>,
    pub results: Results,
    /// The folder holding `report.md`, `results.json`, the figures and every run.
    pub study: PathBuf,
}

impl StudyPlan<'_> {
    pub fn data_dir(&self) -> PathBuf {
        self.datasets.join(self.preset.name())
    }

    pub fn study_dir(&self) -> PathBuf {
        self.runs.join(self.preset.name())
    }

    /// Seed i's folder (seed 0: the study folder itself).
    pub fn seed_dir(&self, i: usize) -> PathBuf {
        crate::eval::seeds::seed_dir(&self.study_dir(), i)
    }

    /// Seed i's config: every training seed moved by i.
    pub(super) fn seed_config(&self, i: usize) -> RunConfig {
        let mut c = self.config.clone();
        for s in [&mut c.train.seed, &mut c.pretrain.seed, &mut c.finetune.seed] {
            *s += i as u64;
        }
        c
    }

    pub(super) fn stage(&self, dir: &Path, cfg: &RunConfig, name: &str) -> Stage {
        Stage {
            cfg: cfg.clone(),
            data: self.data_dir(),
            device: self.device.clone(),
            fit: FitOptions {
                run_dir: dir.join(name),
                resume: true,
                stop_after: None,
                progress: self.progress,
            },
        }
    }
}

/// Run (or finish) the study of `plan`: every node of [`graph`], in order; each stage is
/// logged as it ends.
pub fn run(plan: &StudyPlan) -> Result<StudyOutcome> {
    let mut stages = vec![];
    let mut results = None;
    for node in graph(plan) {
        let (time, r) = plan.run_node(&node)?;
        stages.push(time);
        results = r.or(results);
    }
    let results =
        results.ok_or_else(|| crate::error::Error::Invalid("the study graph has no eval stage".into()))?;
    Ok(StudyOutcome { stages, results, study: plan.study_dir() })
}
