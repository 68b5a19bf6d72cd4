//! The whole study of docs/experiments.md as one call: generate → embed → pretrain → embed-damage →
//! train every model → fine-tune AnyCar → eval → closed-loop drive. A stage whose output is already there
//! and valid is skipped; an interrupted training stage resumes from its checkpoint.
use super::dataset;
use crate::choice::Choice;
use crate::device::Device;
use crate::error::Result;
use crate::eval::experiments::{Training, MODELS};
use crate::eval::study::Results;
use crate::models::config::RunConfig;
use crate::sim::generate::Preset;
use crate::text::{dataset_descriptions, embed_table, EmbeddingTable, SentenceEncoder};
use crate::train::fit::is_finished;
use crate::train::run::{self, Stage};
use crate::train::FitOptions;
use crate::util::ProgressBarFn;
use std::path::{Path, PathBuf};
use std::time::Instant;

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

    /// Seed i's config: every training seed moved by i.
    fn seed_config(&self, i: usize) -> RunConfig {
        let mut c = self.config.clone();
        for s in [&mut c.train.seed, &mut c.pretrain.seed, &mut c.finetune.seed] {
            *s += i as u64;
        }
        c
    }

    fn stage(&self, dir: &Path, cfg: &RunConfig, name: &str) -> Stage {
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

/// Log a stage's end and keep its wall time.
fn record(stages: &mut Vec<StageTime>, name: &str, t: Instant, skipped: bool) {
    let seconds = t.elapsed().as_secs_f64();
    log::info!("== {name}: {} ({seconds:.1} s)", if skipped { "up to date, skipped" } else { "done" });
    stages.push(StageTime { name: name.to_string(), seconds, skipped });
}

/// Run (or finish) the study of `plan`; each stage is logged as it ends.
pub fn run(plan: &StudyPlan) -> Result<StudyOutcome> {
    let (data, study) = (plan.data_dir(), plan.study_dir());
    let stages = &mut vec![];

    let t = Instant::now();
    let done = dataset::matches(plan.preset.name(), &data, plan.seed)?;
    if !done {
        // No manifest: an interrupted generation of ours (or an empty folder); redo it whole.
        dataset::generate(plan.preset.name(), &data, plan.seed, true, plan.progress)?;
    }
    let added = dataset::complete_derived(plan.preset.name(), &data, plan.seed, plan.progress)?;
    record(stages, "generate", t, done && added.is_empty());
    run::check_sets(&plan.config, &data)?;

    let t = Instant::now();
    let table_path = data.join("sentences.safetensors");
    let mut descriptions = dataset_descriptions(&[&data])?;
    // Paraphrase augmentation trains on sentences no shard holds.
    let c = &plan.config;
    let k = c.pretrain.paraphrases.max(c.train.paraphrases);
    descriptions.extend(crate::train::data::paraphrase_sentences(&data, &c.data.damaged_set, k)?);
    descriptions.sort();
    descriptions.dedup();
    let valid =
        EmbeddingTable::load(&table_path).is_ok_and(|tb| tb.lookup(&descriptions, &table_path).is_ok());
    if !valid {
        let model = (plan.encoder)()?;
        let enc = SentenceEncoder::load(&model, plan.device)?;
        let bar = plan
            .progress
            .map_or_else(indicatif::ProgressBar::hidden, |make| make(descriptions.len() as u64, "embedding"));
        let tb = embed_table(&enc, &model, &descriptions, 64, &|n| bar.inc(n as u64))?;
        bar.finish_and_clear();
        tb.save(&table_path)?;
    }
    record(stages, "embed", t, valid);

    for i in 0..plan.seeds.max(1) {
        train_seed(plan, i, &table_path, &descriptions, stages)?;
    }

    let t = Instant::now();
    let eval = crate::eval::EvalArgs {
        data: &data,
        runs: &study,
        prefix: "",
        damage: &study.join("z.safetensors"),
        out: &study,
        stride: plan.eval_stride,
        device: plan.device,
        progress: plan.progress,
        seeds: Some(plan.seeds.max(1)),
    };
    let results = crate::eval::evaluate(&eval)?;
    record(stages, "eval", t, false);

    for (name, folder) in &plan.drives {
        let t = Instant::now();
        let out = study.join(folder);
        let done = out.join("drive.json").exists();
        if !done {
            let f = crate::plan::drive::DriveFile::load_named(name)?;
            let encoder = (plan.encoder)()?;
            let d = &f.drive;
            let total = (d.courses.len() * d.classes.len() * d.draws) as u64;
            let bar =
                plan.progress.map_or_else(indicatif::ProgressBar::hidden, |make| make(total, "driving"));
            let tick = |done: usize, total: usize| {
                bar.set_length(total as u64);
                bar.set_position(done as u64)
            };
            crate::plan::drive_study::drive_study(&study, &f, &out, plan.device, Some(&encoder), &tick)?;
            bar.finish_and_clear();
        }
        record(stages, folder, t, done);
    }
    Ok(StudyOutcome { stages: std::mem::take(stages), results, study })
}

/// Seed i's training stages: pretrain → embed-damage → every model of the registry.
fn train_seed(
    plan: &StudyPlan,
    i: usize,
    table_path: &Path,
    descriptions: &[String],
    stages: &mut Vec<StageTime>,
) -> Result<()> {
    let dir = crate::eval::seeds::seed_dir(&plan.study_dir(), i);
    let cfg = plan.seed_config(i);
    let tag = if plan.seeds > 1 { format!(" (seed {i})") } else { String::new() };
    let t = Instant::now();
    let pretrained = is_finished(&dir.join("pretrain"));
    if !pretrained {
        run::pretrain(&plan.stage(&dir, &cfg, "pretrain"), table_path)?;
    }
    record(stages, &format!("pretrain{tag}"), t, pretrained);

    let t = Instant::now();
    let z_path = dir.join("z.safetensors");
    // A new pre-training invalidates the table built from the old one.
    let skip =
        pretrained && EmbeddingTable::load(&z_path).is_ok_and(|z| z.lookup(descriptions, &z_path).is_ok());
    if !skip {
        run::embed_damage(&dir.join("pretrain"), table_path, &z_path, plan.device)?;
    }
    record(stages, &format!("embed-damage{tag}"), t, skip);

    // Every model of the registry, in its order: the kinds, then fine-tunes of them.
    for m in &MODELS {
        let t = Instant::now();
        let skip = is_finished(&dir.join(m.label));
        let stage = plan.stage(&dir, &cfg, m.label);
        let name = match m.training {
            Training::Kind(kind) => {
                if !skip {
                    run::train(&stage, kind, Some(&z_path))?;
                }
                format!("train {kind}{tag}")
            }
            Training::Finetune { of, seconds } => {
                if !skip {
                    run::finetune(&stage, &dir.join(of), seconds, None)?;
                }
                format!("finetune {}{tag}", m.label)
            }
        };
        record(stages, &name, t, skip);
    }
    Ok(())
}
