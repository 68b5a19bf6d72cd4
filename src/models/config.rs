//! Model configurations as data (`configs/*.toml`); each file notes where its numbers
//! come from.
use super::baselines::TokenConfig;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The ZLIK Crossformer (SPEC §1.3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZlikConfig {
    /// D: input channels (6 pose deltas + 2 commands).
    pub channels: usize,
    /// Pose-delta channels predicted (the first `out_channels` of D).
    pub out_channels: usize,
    pub command_dim: usize,
    /// H: history steps.
    pub history: usize,
    /// P: predicted steps.
    pub horizon: usize,
    /// Segment length (C).
    pub seg_len: usize,
    /// Router vectors per segment (c).
    pub router: usize,
    pub d_model: usize,
    pub d_ff: usize,
    pub heads: usize,
    /// Encoder scale blocks.
    pub e_layers: usize,
    pub dropout: f32,
    /// Width of the damage representation z_x.
    pub damage_dim: usize,
}

impl ZlikConfig {
    /// Input segments per channel, L = H / seg_len.
    pub fn segments(&self) -> usize {
        self.history / self.seg_len
    }
    /// Output segments: P padded up to a multiple of seg_len.
    pub fn out_segments(&self) -> usize {
        self.horizon.div_ceil(self.seg_len)
    }
    /// Segments per encoder memory: L, then L, then halving (odd counts padded).
    pub fn memory_segments(&self) -> Vec<usize> {
        let mut v = vec![self.segments(), self.segments()];
        for _ in 1..self.e_layers {
            let last = *v.last().unwrap_or(&1);
            v.push(last.div_ceil(2));
        }
        v
    }
    pub fn validate(&self) -> Result<()> {
        let bad = |why: String| Err(Error::Invalid(format!("zlik config: {why}")));
        if self.history % self.seg_len != 0 {
            return bad(format!("history {} is not a multiple of seg_len {}", self.history, self.seg_len));
        }
        if self.d_model % self.heads != 0 {
            return bad(format!("d_model {} is not divisible by heads {}", self.d_model, self.heads));
        }
        if self.out_channels > self.channels || self.e_layers == 0 {
            return bad("out_channels > channels or no encoder layer".into());
        }
        Ok(())
    }
}

/// h_ζ and the VICReg pre-training (SPEC §1.2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VicregConfig {
    /// Trajectory steps fed to h_ζ (SPEC: H = 200, 10 s).
    pub history: usize,
    pub d_model: usize,
    pub heads: usize,
    pub d_ff: usize,
    pub layers: usize,
    pub dropout: f32,
    /// Width of z (SPEC: 128; the text head's output).
    pub out: usize,
    pub invariance: f32,
    pub variance: f32,
    pub covariance: f32,
}

/// Optimisation and bookkeeping of one training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub epochs: usize,
    pub batch: usize,
    pub lr: f32,
    pub weight_decay: f32,
    /// Global gradient-norm clip (`<= 0` disables).
    pub clip: f32,
    /// Stop after this many epochs without a better validation loss (0 = never).
    pub patience: usize,
    /// Window start stride within a trial (1 = every step).
    pub stride: usize,
    /// Fraction of training trials held out for validation (split by trial).
    pub val_fraction: f64,
    /// Cap on optimiser steps (0 = epochs decide).
    #[serde(default)]
    pub max_steps: usize,
    /// Cap on validation windows per evaluation (0 = all).
    #[serde(default)]
    pub max_val_windows: usize,
    pub checkpoint_every: usize,
    pub log_every: usize,
    pub seed: u64,
}

/// Which sets of a generated dataset each stage reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// Damage-conditioned models (ZLIK, Monolithic) and pre-training.
    pub damaged_set: String,
    /// Models without damage input (CleanTransformer, AnyCar).
    pub healthy_set: String,
    /// The fine-tuning pool (damaged test-vehicle data).
    pub finetune_set: String,
}

/// A whole config file: every model and stage (configs/paper.toml, configs/quick.toml).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub zlik: ZlikConfig,
    pub clean: TokenConfig,
    pub monolithic: TokenConfig,
    pub monolithic_large: TokenConfig,
    pub anycar: TokenConfig,
    pub vicreg: VicregConfig,
    pub data: DataConfig,
    pub train: TrainConfig,
    pub pretrain: TrainConfig,
    pub finetune: TrainConfig,
}

fn read_config(path: &Path) -> Result<RunConfig> {
    let text = crate::util::read_text(path, "config", "name one of configs/*.toml (paper, quick) or a path")?;
    let f: RunConfig =
        toml::from_str(&text).map_err(|e| Error::Invalid(format!("config {}: {e}", path.display())))?;
    f.zlik.validate()?;
    Ok(f)
}

pub fn load_zlik(path: &Path) -> Result<ZlikConfig> {
    Ok(read_config(path)?.zlik)
}

pub fn load(path: &Path) -> Result<RunConfig> {
    read_config(path)
}

/// `configs/<name>.toml` of this checkout, or `name` itself as a path.
pub fn resolve(name: &str) -> std::path::PathBuf {
    let p = Path::new(name);
    if p.exists() {
        return p.to_path_buf();
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs").join(format!("{name}.toml"))
}
