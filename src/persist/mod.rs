//! A trained run on disk, read back without the trainer: the checkpoint format
//! (`checkpoint`), a kinodynamics model with its config and normaliser, the frozen text
//! head of a pre-training run. Below `train`, `eval` and `deploy`, which all load runs.
pub mod checkpoint;

use crate::data::window::Normalizer;
use crate::device::Device;
use crate::error::{Error, Result};
use crate::models::config::RunConfig;
use crate::models::vicreg::TextHead;
use crate::models::{Model, ModelKind};
use crate::nn::Module;
use crate::rng::SplitMix64;
use checkpoint::Checkpoint;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A run folder's latest checkpoint (resumable training state).
pub const CHECKPOINT: &str = "checkpoint.safetensors";
/// A run folder's best checkpoint (lowest validation loss): what is loaded to predict.
pub const BEST: &str = "best.safetensors";

/// A kinodynamics model loaded from its checkpoint alone.
pub struct Loaded {
    pub kind: ModelKind,
    pub model: Model,
    pub cfg: RunConfig,
    pub norm: Normalizer,
    pub meta: BTreeMap<String, String>,
}

/// The checkpoint file of `path`: a run folder's best.safetensors, or `path` itself.
pub fn model_file(path: &Path) -> PathBuf {
    if path.is_dir() {
        path.join(BEST)
    } else {
        path.to_path_buf()
    }
}

/// `path` is a run folder (its best.safetensors) or a checkpoint file.
pub fn load_model(path: &Path, dev: &Device) -> Result<Loaded> {
    let file = model_file(path);
    model_from(&Checkpoint::load(&file)?, &file, dev)
}

/// [`load_model`] from a checkpoint already read (`file` names it in errors).
pub fn model_from(c: &Checkpoint, file: &Path, dev: &Device) -> Result<Loaded> {
    let file = file.to_path_buf();
    let bad = |k: &str, e: String| Error::checkpoint(&file, format!("metadata `{k}`: {e}"));
    if c.meta("format", &file)? != "zlik-model-1" {
        return Err(Error::checkpoint(&file, "not a kinodynamics checkpoint (a pre-training run?)"));
    }
    let kind: ModelKind = c.meta("kind", &file)?.parse()?;
    let cfg: RunConfig =
        toml::from_str(c.meta("config", &file)?).map_err(|e| bad("config", e.to_string()))?;
    cfg.validate().map_err(|e| bad("config", e.to_string()))?;
    let stored: usize =
        c.tensors.iter().filter(|(k, _)| !k.starts_with("adam.")).map(|(_, (_, v))| v.len()).sum();
    let floor = crate::models::param_floor(kind, &cfg);
    if floor > stored {
        return Err(bad(
            "config",
            format!(
                "asks for at least {floor} parameters but the file holds {stored}; the metadata is corrupt"
            ),
        ));
    }
    let norm: Normalizer =
        serde_json::from_str(c.meta("normalizer", &file)?).map_err(|e| bad("normalizer", e.to_string()))?;
    norm.check().map_err(|e| bad("normalizer", e))?;
    damage_rows(c, &cfg, &file)?;
    let model = Model::build(kind, &cfg, 0, dev)?;
    c.take_named(&crate::nn::named_under(&[("model", &model)]), true, &file)?;
    Ok(Loaded { kind, model, cfg, norm, meta: c.meta.clone() })
}

/// The z_x rows a checkpoint carries (`damage.sentences` and `damage.z`, format 2 on):
/// `(sentences, rows)`, checked to be one row of the config's `damage_dim` per sentence.
/// Checked at load, so every entry point (predict, eval, score, import-torch, Python)
/// refuses the same bad file.
pub fn damage_rows<'c>(
    c: &'c Checkpoint,
    cfg: &RunConfig,
    file: &Path,
) -> Result<Option<(Vec<String>, &'c [f32])>> {
    let Some(names) = c.meta.get("damage.sentences") else { return Ok(None) };
    let bad = |what: String| Error::checkpoint(file, format!("{what}; the checkpoint is corrupt"));
    let sentences: Vec<String> =
        serde_json::from_str(names).map_err(|_| bad("`damage.sentences` unreadable".into()))?;
    let (shape, rows) =
        c.tensors.get("damage.z").ok_or_else(|| bad("tensor `damage.z` is missing".into()))?;
    let want = [sentences.len(), cfg.zlik.damage_dim];
    if shape[..] != want {
        return Err(bad(format!(
            "tensor `damage.z` has shape {shape:?}, one row of damage_dim per sentence is {want:?}"
        )));
    }
    Ok(Some((sentences, rows)))
}

/// The frozen text head of a pre-training run (BatchNorm in eval mode).
pub fn load_text_head(pretrain_dir: &Path, dev: &Device) -> Result<(TextHead, BTreeMap<String, String>)> {
    let path = pretrain_dir.join(BEST);
    let c = Checkpoint::load(&path)?;
    let dim: usize =
        c.meta("text_dim", &path)?.parse().map_err(|_| Error::checkpoint(&path, "bad text_dim"))?;
    // z's width is the run's `[vicreg] out` (runs made before it was configurable: 128).
    let out = c
        .meta
        .get("config")
        .and_then(|t| toml::from_str::<RunConfig>(t).ok())
        .map_or(128, |cfg| cfg.vicreg.out);
    let head = TextHead::new(dim, out, &mut SplitMix64(0), dev)?;
    // Format 1 stored the text head's tensors first, which `take_named` relies on.
    c.take_named(&crate::nn::named_under(&[("text_head", &head)]), false, &path)?;
    head.set_trainable(false);
    Ok((head, c.meta))
}
