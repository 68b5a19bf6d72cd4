//! The training stages behind `zlik pretrain`, `zlik embed-damage`, `zlik train` and
//! `zlik finetune`, and loading a trained model back from its checkpoint alone.
use super::data::{add_onset_windows, load_set, split, text_rows, trial_vectors, Split};
use super::fit::{fit, FitOptions, TrainState};
use super::tasks::{KinoTask, VicregTask};
use crate::autograd::{no_grad, Tensor};
use crate::data::schema::DamageClass;
use crate::data::window::{TrialSeries, WindowSpec};
use crate::device::Device;
use crate::error::{Error, Result};
use crate::models::config::RunConfig;
use crate::models::vicreg::{TextHead, TrajectoryEncoder};
use crate::models::{Conditioning, Model, ModelKind};
pub use crate::persist::{load_model, load_text_head, model_file, model_from, Loaded};
use crate::rng::SplitMix64;
use crate::text::EmbeddingTable;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What every stage needs.
pub struct Stage {
    pub cfg: RunConfig,
    /// A generated dataset (`zlik generate --out`), holding one folder per set.
    pub data: PathBuf,
    pub device: Device,
    pub fit: FitOptions,
}

/// Every set the config names (`[data]`, `[train] onset_set`) present in the dataset
/// `data`: a study checks them all before its first stage, so a typo in a set only a
/// later model reads fails at once, not hours in (docs/reliability.md, "Configs").
pub fn check_sets(cfg: &RunConfig, data: &Path) -> Result<()> {
    let d = &cfg.data;
    let onset = cfg.train.onset_set.as_ref().map(|s| ("[train] onset_set", s));
    let named = [("[data] damaged_set", &d.damaged_set), ("[data] healthy_set", &d.healthy_set)];
    let named = named.into_iter().chain([("[data] finetune_set", &d.finetune_set)]).chain(onset);
    for (key, set) in named {
        super::data::set_dir(data, set).map_err(|e| Error::Invalid(format!("{key} = {set:?}: {e}")))?;
    }
    Ok(())
}

pub fn pretrain(s: &Stage, table_path: &Path) -> Result<TrainState> {
    let cfg = &s.cfg;
    cfg.validate()?;
    let table = EmbeddingTable::load(table_path)?;
    let v = &cfg.vicreg; // v.out = zlik.damage_dim, checked by RunConfig::validate
    let data = split(load_set(&s.data, &cfg.data.damaged_set)?, cfg.pretrain.val_fraction, cfg.pretrain.seed);
    let rng = &mut SplitMix64(cfg.pretrain.seed);
    let dev = &s.device;
    let text = TextHead::new(table.dim, v.out, rng, dev)?;
    let traj = TrajectoryEncoder::new(cfg.zlik.channels, v, rng, dev)?;
    let e_train = text_rows(&data.train, &table, table_path, cfg.pretrain.paraphrases)?;
    let e_val = trial_vectors(&data.val, &table, table_path)?;
    let meta = BTreeMap::from([
        ("encoder".to_string(), table.encoder.clone()),
        ("table".to_string(), table_path.display().to_string()),
    ]);
    let spec = WindowSpec { history: v.history, horizon: 0, stride: cfg.pretrain.stride };
    let mut task = VicregTask {
        text,
        traj,
        cfg: cfg.clone(),
        data,
        spec,
        e_train,
        e_val,
        e_dim: table.dim,
        val_batches: vec![],
        device: dev.clone(),
        meta,
    };
    task.build_val();
    fit(&task, &cfg.pretrain, &s.fit)
}

/// z_x = h_σ(φ(x)) for every sentence of a table (docs/method.md step 2: the separate pass).
/// The damage table's record of the pre-training it came from (`source.pretrain_content`).
pub const PRETRAIN_CONTENT: &str = "pretrain_content";

/// `<bytes> bytes, fnv <hash>` of a pre-training's text head (`best.safetensors`): a
/// damage table built from another pre-training (a rerun, another seed) does not match.
pub fn pretrain_content(pretrain_dir: &Path) -> Result<String> {
    let path = pretrain_dir.join(crate::train::fit::BEST);
    let b = std::fs::read(&path).map_err(Error::io(&path, "cannot read the pre-trained checkpoint"))?;
    Ok(format!("{} bytes, fnv {:016x}", b.len(), crate::util::fnv1a(&b)))
}

pub fn embed_damage(
    pretrain_dir: &Path,
    table_path: &Path,
    out: &Path,
    dev: &Device,
) -> Result<EmbeddingTable> {
    let (head, meta) = load_text_head(pretrain_dir, dev)?;
    let table = EmbeddingTable::load(table_path)?;
    let want = head.l1.w.shape()[1];
    if table.dim != want {
        return Err(Error::checkpoint(
            table_path,
            format!(
                "{}-d sentence vectors, but the text head of {} was pre-trained on {want}-d ones ({}); \
             embed with the same encoder or pre-train again",
                table.dim,
                pretrain_dir.display(),
                meta.get("encoder").map_or("unknown encoder", String::as_str)
            ),
        ));
    }
    let w = head.out_dim();
    let mut z = EmbeddingTable::new(&format!("z_x of {} over {}", pretrain_dir.display(), table.encoder), w);
    z.source.insert("pretrain".into(), crate::util::absolute(pretrain_dir));
    z.source.insert("sentence_table".into(), crate::util::absolute(table_path));
    z.source.insert(PRETRAIN_CONTENT.into(), pretrain_content(pretrain_dir)?);
    // The encoder travels as information with z: its folder and what it is.
    for (from, to) in [("model_path", "encoder_path"), ("model_content", "encoder_content")] {
        if let Some(v) = table.source.get(from) {
            z.source.insert(to.into(), v.clone());
        }
    }
    no_grad(|| -> Result<()> {
        for (chunk, rows) in table.sentences.chunks(256).zip(table.vectors.chunks(256 * table.dim)) {
            let e = Tensor::from_vec(rows.to_vec(), &[chunk.len(), table.dim], dev)?;
            let v = head.forward(&e, false)?.to_vec()?;
            for (i, s) in chunk.iter().enumerate() {
                z.push_raw(s, &v[i * w..(i + 1) * w])?;
            }
        }
        Ok(())
    })?;
    z.save(out)?;
    Ok(z)
}

/// The z_x table a damage-conditioned model trains on, checked against its config.
fn damage_table(path: Option<&Path>, kind: ModelKind, dim: usize) -> Result<(EmbeddingTable, PathBuf)> {
    let Some(p) = path else {
        return Err(Error::Invalid(format!(
            "{kind} reads the damage representation: pass --damage Z (made by `zlik embed-damage`)"
        )));
    };
    let t = EmbeddingTable::load(p)?;
    if t.dim != dim {
        return Err(Error::checkpoint(
            p,
            format!(
                "{}-d vectors, but [zlik] damage_dim is {dim}; pass the z_x table of `zlik embed-damage`, \
             not the sentence table",
                t.dim
            ),
        ));
    }
    Ok((t, p.to_path_buf()))
}

fn kino_task(
    cfg: &RunConfig,
    device: &Device,
    (kind, model): (ModelKind, Model),
    data: Split,
    damage: Option<&Path>,
    train_cfg: &crate::models::config::TrainConfig,
    mut meta: BTreeMap<String, String>,
) -> Result<KinoTask> {
    let mut extra = Vec::new();
    let (z_train, z_val) = match kind.conditioning() {
        Conditioning::Text => {
            let (t, p) = damage_table(damage, kind, cfg.zlik.damage_dim)?;
            meta.insert("encoder".into(), t.encoder.clone());
            meta.insert("damage_table".into(), crate::util::absolute(&p));
            extra = embedded_damage(&t, &p, &data, device, &mut meta)?;
            (
                Some(text_rows(&data.train, &t, &p, train_cfg.paraphrases)?),
                Some(trial_vectors(&data.val, &t, &p)?),
            )
        }
        Conditioning::Health => (Some(health_rows(&data.train)?), Some(health_rows(&data.val)?)),
        Conditioning::Healthy | Conditioning::Blind => (None, None),
    };
    let mut task = KinoTask {
        kind,
        model,
        cfg: cfg.clone(),
        train_cfg: train_cfg.clone(),
        data,
        spec: KinoTask::window_spec(cfg, train_cfg.stride),
        z_train,
        z_val,
        z_dim: kind.condition_dim(cfg).unwrap_or(0),
        val_batches: vec![],
        device: device.clone(),
        meta,
        extra,
    };
    task.build_val();
    Ok(task)
}

/// Row `i` = trial `i`'s health vector (`zlik-health`): the health it has for all of
/// its rows (a straddling onset cut is damaged from its first future step on).
fn health_rows(trials: &[TrialSeries]) -> Result<Vec<f32>> {
    let mut out = Vec::with_capacity(trials.len() * crate::models::health::HEALTH_DIM);
    for t in trials {
        out.extend(crate::models::health::health_json(&t.trial_id, "health", &t.health)?);
    }
    Ok(out)
}

/// What makes a checkpoint predict on its own (format 2): the z_x rows of every
/// training description (`damage.z`, sentences in `damage.sentences`) and the frozen
/// text head that made them (`text_head.*`, from the pre-training run the table names),
/// so only a sentence encoder is needed for a new sentence.
fn embedded_damage(
    t: &EmbeddingTable,
    p: &Path,
    data: &Split,
    dev: &Device,
    meta: &mut BTreeMap<String, String>,
) -> Result<Vec<crate::train::fit::Extra>> {
    let sentences: std::collections::BTreeSet<String> =
        data.train.iter().chain(data.val.iter()).map(|s| s.description.clone()).collect();
    let sentences: Vec<String> = sentences.into_iter().collect();
    let rows = t.lookup(&sentences, p)?;
    meta.insert("damage.sentences".into(), serde_json::to_string(&sentences).unwrap_or_default());
    // Where the encoder for new sentences was, and what it is (z tables older than these
    // keys name it through their sentence table).
    let from_sentence_table = || {
        let table = t.source.get("sentence_table")?;
        EmbeddingTable::read_source(Path::new(table)).ok()?.get("model_path").cloned()
    };
    if let Some(p) = t.source.get("encoder_path").cloned().or_else(from_sentence_table) {
        meta.insert("encoder_path".into(), p);
    }
    if let Some(c) = t.source.get("encoder_content") {
        meta.insert("encoder_content".into(), c.clone());
    }
    let z = Tensor::from_vec(rows, &[sentences.len(), t.dim], &Device::cpu())?;
    let mut out = vec![("damage.z".to_string(), z, crate::nn::Role::Buffer)];
    match t.source.get("pretrain").map(|d| load_text_head(Path::new(d), dev)) {
        // The loaded head's own tensors (a copy is taken at every save).
        Some(Ok((head, _))) => out.extend(crate::nn::named_under(&[("text_head", &head)])),
        Some(Err(e)) => {
            meta.insert("text_head".into(), format!("not embedded: {e}"));
        }
        None => {
            meta.insert("text_head".into(), "not embedded: the z_x table names no pre-training run".into());
        }
    }
    Ok(out)
}

/// `encoder_path_relative`: the encoder folder seen from the run folder, so a run moved
/// together with its encoder (a project folder copied to another machine) finds it.
fn record_relative_encoder(meta: &mut BTreeMap<String, String>, run_dir: &Path) {
    let rel = meta.get("encoder_path").and_then(|p| crate::util::relative_to(Path::new(p), run_dir));
    if let Some(rel) = rel {
        meta.insert("encoder_path_relative".into(), rel.display().to_string());
    }
}

pub fn train(s: &Stage, kind: ModelKind, damage: Option<&Path>) -> Result<TrainState> {
    let cfg = &s.cfg;
    cfg.validate()?;
    // docs/method.md step 4: models without damage input learn from healthy driving only.
    let set = if kind.trains_on_damage() { &cfg.data.damaged_set } else { &cfg.data.healthy_set };
    let mut data = split(load_set(&s.data, set)?, cfg.train.val_fraction, cfg.train.seed);
    let mut meta = BTreeMap::from([("train_set".to_string(), set.clone())]);
    match &cfg.train.onset_set {
        Some(onset) if kind.trains_on_damage() => {
            let spec = KinoTask::window_spec(cfg, cfg.train.stride);
            let dir = super::data::set_dir(&s.data, onset)?;
            let split_by = (cfg.train.val_fraction, cfg.train.seed);
            let n = add_onset_windows(&mut data, load_set(&s.data, onset)?, (onset, &dir), &spec, split_by)?;
            log::info!("[train] onset_set: {n} windows straddling an onset, from {onset}'s training copies");
            meta.insert("onset_windows".into(), n.to_string());
        }
        Some(onset) => log::info!("[train] onset_set = {onset:?}: {kind} reads no description, ignored"),
        None => {}
    }
    let model = Model::build(kind, cfg, cfg.train.seed, &s.device)?;
    let mut task = kino_task(cfg, &s.device, (kind, model), data, damage, &cfg.train, meta)?;
    record_relative_encoder(&mut task.meta, &s.fit.run_dir);
    fit(&task, &cfg.train, &s.fit)
}

/// A trained kinodynamics model, from its checkpoint alone.
/// Whole damaged trials of the pool, in a seeded order, until exactly `budget_s` of
/// driving: the last trial is cut short when a whole one would overshoot.
pub fn select_budget(pool: &[TrialSeries], budget_s: f64, dt: f64, seed: u64) -> Vec<TrialSeries> {
    let mut ids: Vec<usize> = (0..pool.len()).filter(|&i| pool[i].class != DamageClass::None).collect();
    ids.sort_by(|&a, &b| pool[a].trial_id.cmp(&pool[b].trial_id));
    let mut rng = SplitMix64(seed);
    for i in (1..ids.len()).rev() {
        ids.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    let mut left = (budget_s / dt).round() as usize;
    let mut out = Vec::new();
    for i in ids {
        if left == 0 {
            break;
        }
        let mut t = pool[i].clone();
        t.rows.truncate(left);
        left -= t.rows.len();
        out.push(t);
    }
    out
}

pub fn finetune(s: &Stage, from: &Path, budget_s: f64, damage: Option<&Path>) -> Result<TrainState> {
    let cfg = &s.cfg;
    cfg.validate()?;
    let base = load_model(from, &s.device)?;
    let pool = load_set(&s.data, &cfg.data.finetune_set)?;
    let picked = select_budget(&pool, budget_s, 1.0 / crate::data::RATE_HZ, cfg.finetune.seed);
    let got: usize = picked.iter().map(|t| t.rows.len()).sum();
    let secs = got as f64 / crate::data::RATE_HZ;
    if (secs - budget_s).abs() > 0.5 / crate::data::RATE_HZ {
        return Err(Error::Invalid(format!(
            "the fine-tune pool {} holds only {secs:.1} s of damaged driving, less than the {budget_s} s asked",
            cfg.data.finetune_set
        )));
    }
    log::info!(
        "fine-tuning {} on {secs:.1} s of damaged {} driving: {} trials ({})",
        base.kind,
        cfg.data.finetune_set,
        picked.len(),
        picked.iter().map(|t| t.trial_id.as_str()).collect::<Vec<_>>().join(", ")
    );
    // The model keeps its own normalisation statistics.
    let data = Split { train: std::sync::Arc::new(picked.clone()), val: vec![], norm: base.norm.clone() };
    let mut meta = BTreeMap::from([
        ("finetuned_from".to_string(), from.display().to_string()),
        ("finetune_seconds".to_string(), format!("{secs}")),
        (
            "finetune_trials".to_string(),
            picked.iter().map(|t| t.trial_id.clone()).collect::<Vec<_>>().join(","),
        ),
    ]);
    meta.extend(
        base.meta.iter().filter(|(k, _)| k.as_str() == "train_set").map(|(k, v)| (k.clone(), v.clone())),
    );
    let mut task =
        kino_task(&base.cfg, &s.device, (base.kind, base.model), data, damage, &cfg.finetune, meta)?;
    record_relative_encoder(&mut task.meta, &s.fit.run_dir);
    fit(&task, &cfg.finetune, &s.fit)
}
