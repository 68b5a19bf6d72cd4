//! The study as a graph of stages, described once: `zlik reproduce` walks it in order on
//! one machine, `zlik reproduce --stage ID` runs one node, and the Ray driver
//! (`python -m zlik.study`, README "Running a study on a cluster") reads the graph from
//! `zlik reproduce --stages --json` and submits each node as a task. Every node decides
//! from the files alone whether it is done, so any process on any machine that sees the
//! same folders can run it, skip it, or resume it.
use super::pipeline::StudyPlan;
use super::{dataset, StageTime};
use crate::choice::Choice;
use crate::error::{Error, Result};
use crate::eval::experiments::{ModelEntry, Training, MODELS};
use crate::eval::study::Results;
use crate::text::{dataset_descriptions, embed_table, EmbeddingTable, SentenceEncoder};
use crate::train::fit::is_finished;
use crate::train::run;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a stage computes with: `device` stages (training, encoding, scoring, planning)
/// want the accelerator when there is one; `cpu` stages only read and write files or
/// simulate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Needs {
    Cpu,
    Device,
}

#[derive(Clone, Debug)]
enum Step {
    Generate,
    Embed,
    Pretrain(usize),
    EmbedDamage(usize),
    Model(usize, &'static ModelEntry),
    Eval,
    /// (drive config name or path, the study sub-folder it writes)
    Drive(String, String),
}

/// One stage of the study.
#[derive(Clone, Debug, Serialize)]
pub struct Node {
    /// `generate`, `embed`, `seed<i>/pretrain`, `seed<i>/embed-damage`, `seed<i>/<model>`,
    /// `eval`, then each drive's folder name (`drive`, `drive-onset`).
    pub id: String,
    /// The nodes that must be done before this one starts.
    pub after: Vec<String>,
    pub needs: Needs,
    #[serde(skip)]
    step: Step,
}

fn seed_id(i: usize, what: &str) -> String {
    format!("seed{i}/{what}")
}

/// Every stage of `plan`, in the order one machine runs them (each after its `after`).
pub fn graph(plan: &StudyPlan) -> Vec<Node> {
    let node = |id: String, after: Vec<String>, needs, step| Node { id, after, needs, step };
    let mut g = vec![
        node("generate".into(), vec![], Needs::Cpu, Step::Generate),
        node("embed".into(), vec!["generate".into()], Needs::Device, Step::Embed),
    ];
    let mut trained = vec![];
    for i in 0..plan.seeds.max(1) {
        g.push(node(seed_id(i, "pretrain"), vec!["embed".into()], Needs::Device, Step::Pretrain(i)));
        let z = seed_id(i, "embed-damage");
        g.push(node(z.clone(), vec![seed_id(i, "pretrain")], Needs::Cpu, Step::EmbedDamage(i)));
        for m in &MODELS {
            let after = match m.training {
                Training::Kind(_) => z.clone(),
                Training::Finetune { of, .. } => seed_id(i, of),
            };
            g.push(node(seed_id(i, m.label), vec![after], Needs::Device, Step::Model(i, m)));
            trained.push(seed_id(i, m.label));
        }
    }
    g.push(node("eval".into(), trained, Needs::Device, Step::Eval));
    for (config, folder) in &plan.drives {
        let step = Step::Drive(config.clone(), folder.clone());
        g.push(node(folder.clone(), vec!["eval".into()], Needs::Device, step));
    }
    g
}

/// The sentences the study's table must hold: every description of the dataset and the
/// paraphrases training draws (which no shard holds).
fn descriptions(plan: &StudyPlan) -> Result<Vec<String>> {
    let data = plan.data_dir();
    let mut d = dataset_descriptions(&[&data])?;
    let c = &plan.config;
    let k = c.pretrain.paraphrases.max(c.train.paraphrases);
    d.extend(crate::train::data::paraphrase_sentences(&data, &c.data.damaged_set, k)?);
    d.sort();
    d.dedup();
    Ok(d)
}

fn table_path(plan: &StudyPlan) -> PathBuf {
    plan.data_dir().join("sentences.safetensors")
}

fn holds_all(path: &Path, sentences: &[String]) -> bool {
    EmbeddingTable::load(path).is_ok_and(|t| t.lookup(sentences, path).is_ok())
}

impl StudyPlan<'_> {
    /// Whether `node`'s output is there and valid (then running it changes nothing; eval is
    /// the exception: it always rescores, and counts as done once it has written results).
    pub fn is_done(&self, node: &Node) -> Result<bool> {
        let data = self.data_dir();
        Ok(match &node.step {
            Step::Generate => dataset::matches(self.preset.name(), &data, self.seed)?,
            Step::Embed => data.is_dir() && holds_all(&table_path(self), &descriptions(self)?),
            Step::Pretrain(i) => is_finished(&self.seed_dir(*i).join("pretrain")),
            Step::EmbedDamage(i) => {
                let dir = self.seed_dir(*i);
                let z_path = dir.join("z.safetensors");
                // A table built from another pre-training (a rerun, another seed) is stale.
                let head = run::pretrain_content(&dir.join("pretrain"));
                let sentences = descriptions(self)?;
                is_finished(&dir.join("pretrain"))
                    && EmbeddingTable::load(&z_path).is_ok_and(|z| {
                        z.lookup(&sentences, &z_path).is_ok()
                            && head.is_ok_and(|c| z.source.get(run::PRETRAIN_CONTENT) == Some(&c))
                    })
            }
            Step::Model(i, m) => is_finished(&self.seed_dir(*i).join(m.label)),
            Step::Eval => self.study_dir().join("results.json").exists(),
            Step::Drive(_, folder) => self.study_dir().join(folder).join("drive.json").exists(),
        })
    }

    /// Run one node (the nodes of its `after` must be done: `zlik reproduce --stage`
    /// checks). Returns its wall time, and the results when it is `eval`.
    pub fn run_node(&self, node: &Node) -> Result<(StageTime, Option<Results>)> {
        let t = Instant::now();
        let mut results = None;
        let data = self.data_dir();
        let done = !matches!(node.step, Step::Eval) && self.is_done(node)?;
        let mut skipped = done;
        if !matches!(node.step, Step::Generate) {
            run::check_sets(&self.config, &data)?;
        }
        match &node.step {
            Step::Generate => {
                if !done {
                    // No manifest: an interrupted generation of ours (or an empty folder); redo it whole.
                    dataset::generate(self.preset.name(), &data, self.seed, true, self.progress)?;
                }
                let added = dataset::complete_derived(self.preset.name(), &data, self.seed, self.progress)?;
                skipped = done && added.is_empty();
                run::check_sets(&self.config, &data)?;
            }
            Step::Embed if !done => {
                let sentences = descriptions(self)?;
                let model = (self.encoder)()?;
                let enc = SentenceEncoder::load(&model, self.device)?;
                let bar = self.bar(sentences.len() as u64, "embedding");
                let tb = embed_table(&enc, &model, &sentences, 64, &|n| bar.inc(n as u64))?;
                bar.finish_and_clear();
                tb.save(&table_path(self))?;
            }
            Step::Pretrain(i) if !done => {
                let dir = self.seed_dir(*i);
                run::pretrain(&self.stage(&dir, &self.seed_config(*i), "pretrain"), &table_path(self))?;
            }
            Step::EmbedDamage(i) if !done => {
                let dir = self.seed_dir(*i);
                let z_path = dir.join("z.safetensors");
                run::embed_damage(&dir.join("pretrain"), &table_path(self), &z_path, self.device)?;
            }
            Step::Model(i, m) if !done => {
                let dir = self.seed_dir(*i);
                let stage = self.stage(&dir, &self.seed_config(*i), m.label);
                match m.training {
                    Training::Kind(kind) => run::train(&stage, kind, Some(&dir.join("z.safetensors")))?,
                    Training::Finetune { of, seconds } => {
                        run::finetune(&stage, &dir.join(of), seconds, None)?
                    }
                };
            }
            Step::Eval => {
                let study = self.study_dir();
                let eval = crate::eval::EvalArgs {
                    data: &data,
                    runs: &study,
                    prefix: "",
                    damage: &study.join("z.safetensors"),
                    out: &study,
                    stride: self.eval_stride,
                    device: self.device,
                    progress: self.progress,
                    seeds: Some(self.seeds.max(1)),
                };
                results = Some(crate::eval::evaluate(&eval)?);
            }
            Step::Drive(config, folder) if !done => {
                let f = crate::plan::drive::DriveFile::load_named(config)?;
                let encoder = (self.encoder)()?;
                let d = &f.drive;
                let bar = self.bar((d.courses.len() * d.classes.len() * d.draws) as u64, "driving");
                let tick = |done: usize, total: usize| {
                    bar.set_length(total as u64);
                    bar.set_position(done as u64)
                };
                let study = self.study_dir();
                let out = study.join(folder);
                crate::plan::drive_study::drive_study(
                    &study,
                    &f,
                    &out,
                    self.device,
                    Some(&encoder),
                    None,
                    &tick,
                )?;
                bar.finish_and_clear();
            }
            _ => {}
        }
        let seconds = t.elapsed().as_secs_f64();
        let status = if skipped { "up to date, skipped" } else { "done" };
        log::info!("== {}: {status} ({seconds:.1} s)", node.id);
        Ok((StageTime { name: node.id.clone(), seconds, skipped }, results))
    }

    fn bar(&self, len: u64, what: &str) -> indicatif::ProgressBar {
        self.progress.map_or_else(indicatif::ProgressBar::hidden, |make| make(len, what))
    }
}

/// The node named `id`, or an error listing the names there are.
pub fn find<'g>(graph: &'g [Node], id: &str) -> Result<&'g Node> {
    graph.iter().find(|n| n.id == id).ok_or_else(|| {
        let ids: Vec<&str> = graph.iter().map(|n| n.id.as_str()).collect();
        Error::Invalid(format!("no stage `{id}` in this study; its stages are: {}", ids.join(", ")))
    })
}
