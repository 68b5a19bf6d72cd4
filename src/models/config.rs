//! Model configurations as data (`configs/*.toml`); each file notes where its numbers
//! come from.
use super::baselines::TokenConfig;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The ZLIK Crossformer (docs/method.md step 3).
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
        let c = Check("zlik");
        use crate::data::window::{CHANNELS, CMD_DIM, POSE_DIM};
        c.equal("channels", self.channels, CHANNELS, "the data's 6 pose deltas + 2 commands (docs/data.md)")?;
        c.equal("out_channels", self.out_channels, POSE_DIM, "the 6 pose deltas")?;
        c.equal("command_dim", self.command_dim, CMD_DIM, "[v, ω]")?;
        for (f, v) in [("history", self.history), ("horizon", self.horizon), ("seg_len", self.seg_len)] {
            c.size(f, v)?;
        }
        if self.history % self.seg_len != 0 {
            return Err(c.fail(
                "history",
                self.history,
                &format!("a multiple of seg_len = {}", self.seg_len),
            ));
        }
        for (f, v) in [("router", self.router), ("d_ff", self.d_ff), ("e_layers", self.e_layers)] {
            c.size(f, v)?;
        }
        c.heads(self.d_model, self.heads)?;
        c.dropout(self.dropout)?;
        c.size("damage_dim", self.damage_dim)
    }
}

/// Range checks of one config section: the error names `[section] field`, the value and
/// what is allowed. Sizes are capped so a typo cannot ask for terabytes. Used by the run
/// configs here and the drive configs (`plan::drive`).
pub struct Check(pub &'static str);

const MAX_SIZE: usize = 1 << 20;

impl Check {
    pub fn fail(&self, field: &str, value: impl std::fmt::Display, allowed: &str) -> Error {
        Error::Config {
            field: format!("[{}] {field}", self.0),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
    pub fn size(&self, field: &str, v: usize) -> Result<()> {
        if (1..=MAX_SIZE).contains(&v) {
            return Ok(());
        }
        Err(self.fail(field, v, &format!("an integer in 1..={MAX_SIZE}")))
    }
    fn equal(&self, field: &str, v: usize, want: usize, why: &str) -> Result<()> {
        if v == want {
            return Ok(());
        }
        Err(self.fail(field, v, &format!("{want}: {why}")))
    }
    fn heads(&self, d_model: usize, heads: usize) -> Result<()> {
        self.size("d_model", d_model)?;
        self.size("heads", heads)?;
        if d_model % heads != 0 {
            return Err(self.fail("heads", heads, &format!("a divisor of d_model = {d_model}")));
        }
        Ok(())
    }
    /// `lo <= v < hi` (or `<= hi` when `hi_closed`), finite.
    pub fn real(&self, field: &str, v: f64, lo: f64, hi: f64, hi_closed: bool) -> Result<()> {
        let ok = v.is_finite() && v >= lo && (v < hi || (hi_closed && v == hi));
        if ok {
            return Ok(());
        }
        let hi_txt = if hi.is_infinite() {
            "∞)".to_string()
        } else {
            format!("{hi}{}", if hi_closed { "]" } else { ")" })
        };
        Err(self.fail(field, v, &format!("a finite number in [{lo}, {hi_txt}")))
    }
    /// Finite and `>= lo`.
    pub fn at_least(&self, field: &str, v: f64, lo: f64) -> Result<()> {
        self.real(field, v, lo, f64::INFINITY, false)
    }
    /// Finite and `> lo`.
    pub fn above(&self, field: &str, v: f64, lo: f64) -> Result<()> {
        if v.is_finite() && v > lo {
            return Ok(());
        }
        Err(self.fail(field, v, &format!("a finite number > {lo}")))
    }
    fn dropout(&self, p: f32) -> Result<()> {
        self.real("dropout", p as f64, 0.0, 1.0, false)
    }
}

impl TokenConfig {
    fn validate(&self, section: &'static str) -> Result<()> {
        let c = Check(section);
        c.heads(self.d_model, self.heads)?;
        c.size("d_ff", self.d_ff)?;
        c.size("dec_layers", self.dec_layers)?;
        if self.enc_layers > 64 {
            return Err(c.fail("enc_layers", self.enc_layers, "an integer in 0..=64"));
        }
        c.dropout(self.dropout)
    }
}

impl VicregConfig {
    fn validate(&self) -> Result<()> {
        let c = Check("vicreg");
        c.size("history", self.history)?;
        c.heads(self.d_model, self.heads)?;
        c.size("d_ff", self.d_ff)?;
        c.size("layers", self.layers)?;
        c.dropout(self.dropout)?;
        c.size("out", self.out)?;
        for (f, v) in
            [("invariance", self.invariance), ("variance", self.variance), ("covariance", self.covariance)]
        {
            c.real(f, v as f64, 0.0, f64::INFINITY, false)?;
        }
        Ok(())
    }
}

impl TrainConfig {
    fn validate(&self, section: &'static str) -> Result<()> {
        let c = Check(section);
        for (f, v) in [
            ("epochs", self.epochs),
            ("batch", self.batch),
            ("stride", self.stride),
            ("checkpoint_every", self.checkpoint_every),
            ("log_every", self.log_every),
        ] {
            c.size(f, v)?;
        }
        c.real("lr", self.lr as f64, f64::MIN_POSITIVE, 1.0, true)?;
        c.real("weight_decay", self.weight_decay as f64, 0.0, f64::INFINITY, false)?;
        if !self.clip.is_finite() {
            return Err(c.fail("clip", self.clip, "a finite number (<= 0 disables clipping)"));
        }
        c.real("val_fraction", self.val_fraction, 0.0, 1.0, false)?;
        match &self.onset_set {
            Some(s) if section != "train" => {
                Err(c.fail("onset_set", format!("{s:?}"), "absent: onset windows join [train] only"))
            }
            Some(s) if s.trim().is_empty() => {
                Err(c.fail("onset_set", "\"\"", "an onset set's folder name, or absent"))
            }
            _ => Ok(()),
        }
    }
}

/// h_ζ and the VICReg pre-training (docs/method.md step 2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VicregConfig {
    /// Trajectory steps fed to h_ζ (the paper: H = 200, 10 s; docs/method.md step 2).
    pub history: usize,
    pub d_model: usize,
    pub heads: usize,
    pub d_ff: usize,
    pub layers: usize,
    pub dropout: f32,
    /// Width of z, the text head's output (the paper: 128); must equal `[zlik] damage_dim`.
    pub out: usize,
    pub invariance: f32,
    pub variance: f32,
    pub covariance: f32,
    /// Windows of one trial averaged into one z_τ per VICReg example (docs/experiments.md: more
    /// driving per sentence; 1 = one window, the paper).
    #[serde(default = "one")]
    pub pool: usize,
}

fn one() -> usize {
    1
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
    /// Paraphrase augmentation: each training trial is told one of its stored
    /// description and this many paraphrases of its health, drawn per epoch (0 = off, the
    /// paper's method). Damage-conditioned stages only.
    #[serde(default)]
    pub paraphrases: usize,
    /// Training for the onset (docs/experiments.md, "Training for the onset"): an onset
    /// copy of the damaged set whose windows straddling t₀ (a healthy history, the
    /// damaged sentence, a damaged future) join the training windows of ZLIK and
    /// Monolithic. Absent: off (the paper). `[train]` only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onset_set: Option<String>,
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

impl RunConfig {
    /// Every section's sizes and ranges. Passing it means every model builds and runs a
    /// forward without panicking (a property test in kernels_tests/hardening.rs).
    pub fn validate(&self) -> Result<()> {
        self.zlik.validate()?;
        self.clean.validate("clean")?;
        self.monolithic.validate("monolithic")?;
        self.monolithic_large.validate("monolithic_large")?;
        self.anycar.validate("anycar")?;
        self.vicreg.validate()?;
        let why = "[vicreg] out, the width of z_x (docs/method.md step 2)";
        Check("zlik").equal("damage_dim", self.zlik.damage_dim, self.vicreg.out, why)?;
        self.train.validate("train")?;
        self.pretrain.validate("pretrain")?;
        self.finetune.validate("finetune")?;
        let d = &self.data;
        for (f, v) in [
            ("damaged_set", &d.damaged_set),
            ("healthy_set", &d.healthy_set),
            ("finetune_set", &d.finetune_set),
        ] {
            if v.trim().is_empty() {
                return Err(Check("data").fail(f, "\"\"", "a set folder name"));
            }
            // A set is a folder inside the dataset: never outside it.
            let p = Path::new(v);
            if p.is_absolute() || p.components().any(|c| c == std::path::Component::ParentDir) {
                return Err(Check("data").fail(
                    f,
                    format!("{v:?}"),
                    "a folder inside the dataset (no `..`, not absolute)",
                ));
            }
        }
        Ok(())
    }
}

fn config_file(file: &str, problem: impl std::fmt::Display) -> Error {
    Error::ConfigFile { file: file.to_string(), problem: problem.to_string() }
}

fn read_config(path: &Path) -> Result<RunConfig> {
    let text = crate::util::read_text(
        path,
        "config",
        "name one of the built-in configs (paper, quick, tiny; `zlik config list`) or a path",
    )?;
    parse(&text, &path.display().to_string())
}

/// A run config's text (`label` names it in errors): parsed, every number finite, every
/// section validated.
pub fn parse(text: &str, label: &str) -> Result<RunConfig> {
    let table: toml::Table = toml::from_str(text).map_err(|e| config_file(label, e))?;
    if let Some(field) = crate::util::non_finite_number(&toml::Value::Table(table.clone())) {
        return Err(config_file(label, format!("{field} is not finite; give a finite number")));
    }
    let f: RunConfig = table.try_into().map_err(|e| config_file(label, e))?;
    f.validate().map_err(|e| config_file(label, e))?;
    Ok(f)
}

pub fn load(path: &Path) -> Result<RunConfig> {
    read_config(path)
}

/// `name` as a path to a TOML file if one exists there, else the built-in config of that
/// name (`paper`, `quick`; `crate::builtin`).
pub fn load_named(name: &str) -> Result<RunConfig> {
    use crate::builtin::{find, names, RUN_CONFIGS};
    let p = Path::new(name);
    if p.exists() {
        return load(p);
    }
    let Some(text) = find(&RUN_CONFIGS, name) else {
        return Err(Error::NotFound(format!(
            "config {name:?}: no such file, and the built-in configs are {}",
            names(&RUN_CONFIGS)
        )));
    };
    parse(text, &format!("configs/{name}.toml (built in)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_out_of_range_value_is_named_with_its_allowed_range() {
        let base = load_named("quick").unwrap();
        base.validate().unwrap();
        type Edit = fn(&mut RunConfig);
        let cases: [(&str, Edit); 14] = [
            ("[pretrain] onset_set = \"train_4wd_onset\"", |c| {
                c.pretrain.onset_set = Some("train_4wd_onset".into())
            }),
            ("[train] onset_set = \"\"", |c| c.train.onset_set = Some(" ".into())),
            ("[zlik] heads = 0", |c| c.zlik.heads = 0),
            ("[zlik] seg_len = 0", |c| c.zlik.seg_len = 0),
            ("[zlik] d_model = 0", |c| c.zlik.d_model = 0),
            ("[zlik] history = 0", |c| c.zlik.history = 0),
            ("[zlik] dropout = 1.5", |c| c.zlik.dropout = 1.5),
            ("[train] val_fraction = 2", |c| c.train.val_fraction = 2.0),
            ("[pretrain] val_fraction = -0.1", |c| c.pretrain.val_fraction = -0.1),
            ("[train] lr = -0.001", |c| c.train.lr = -1e-3),
            ("[finetune] batch = 0", |c| c.finetune.batch = 0),
            ("[train] stride = 0", |c| c.train.stride = 0),
            ("[train] epochs = 0", |c| c.train.epochs = 0),
            ("[anycar] heads = 3", |c| c.anycar.heads = 3),
        ];
        for (want, edit) in cases {
            let mut c = base.clone();
            edit(&mut c);
            let e = c.validate().unwrap_err().to_string();
            assert!(e.starts_with(want) && e.contains("must be"), "{want}: {e}");
        }
        // A file that does not parse names itself and the line.
        let p = std::env::temp_dir().join(format!("zlik-bad-config-{}.toml", std::process::id()));
        std::fs::write(&p, "[zlik]\nheads = \"two\"\n").unwrap();
        let e = load(&p).unwrap_err();
        std::fs::remove_file(&p).ok();
        assert!(matches!(&e, Error::ConfigFile { file, .. } if file.contains("zlik-bad-config")), "{e:?}");
        assert!(e.to_string().contains("heads"), "{e}");
    }

    /// z's width is data: `[vicreg] out` sizes the text head, and `[zlik] damage_dim`
    /// must agree with it.
    #[test]
    fn the_damage_width_is_configurable_and_checked_against_the_model() {
        let mut c = load_named("quick").unwrap();
        (c.vicreg.out, c.zlik.damage_dim) = (64, 64);
        c.validate().unwrap();
        c.zlik.damage_dim = 128;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("damage_dim") && e.contains("64"), "{e}");
        let dev = crate::device::Device::cpu();
        let head =
            crate::models::vicreg::TextHead::new(16, 64, &mut crate::rng::SplitMix64(1), &dev).unwrap();
        let e = crate::autograd::Tensor::randn(&[3, 16], 1.0, &mut crate::rng::SplitMix64(2), &dev).unwrap();
        assert_eq!((head.out_dim(), head.forward(&e, false).unwrap().shape().to_vec()), (64, vec![3, 64]));
    }
}
