//! Model configurations as data (`configs/*.toml`); each file notes where its numbers
//! come from.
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

#[derive(Clone, Debug, Deserialize)]
struct ConfigFile {
    zlik: ZlikConfig,
}

pub fn load_zlik(path: &Path) -> Result<ZlikConfig> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::Invalid(format!("config {}: {e}", path.display())))?;
    let f: ConfigFile =
        toml::from_str(&text).map_err(|e| Error::Invalid(format!("config {}: {e}", path.display())))?;
    f.zlik.validate()?;
    Ok(f.zlik)
}

/// `configs/<name>.toml` of this checkout, or `name` itself as a path.
pub fn resolve(name: &str) -> std::path::PathBuf {
    let p = Path::new(name);
    if p.exists() {
        return p.to_path_buf();
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs").join(format!("{name}.toml"))
}
