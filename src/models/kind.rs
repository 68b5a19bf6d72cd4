//! Every kinodynamics model behind one type, so the trainer, the evaluator and the
//! Python package treat them alike: `[B, H, 8]` history + `[B, P, 2]` future commands
//! (+ `[B, damage_dim]` z for the damage-conditioned ones) → `[B, P, 6]` deltas.
use super::baselines::{AnyCar, TokenTransformer};
use super::config::RunConfig;
use super::zlik::Zlik;
use super::Ctx;
use crate::autograd::Tensor;
use crate::choice::Choice;
use crate::device::Device;
use crate::error::{Error, Result};
use crate::nn::Module;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    Zlik,
    Clean,
    Monolithic,
    MonolithicLarge,
    Anycar,
    ZlikBlind,
    ZlikHealth,
}

/// What a kind is conditioned on, and so which data it learns from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Conditioning {
    /// Nothing: healthy driving only (docs/method.md step 4).
    Healthy,
    /// The description's z_x.
    Text,
    /// Damaged driving, one constant input for every trial (`zlik-blind`): z = 0, so
    /// `damage_proj`'s bias is a learned null vector. What the history alone tells.
    Blind,
    /// Damaged driving, the simulator's health vector (`models::health`) in place of z_x
    /// (`zlik-health`): the ceiling of what a description could convey.
    Health,
}

impl Choice for ModelKind {
    const ALL: &'static [Self] = &Self::ALL;
    fn name(self) -> &'static str {
        self.name()
    }
    fn help(self) -> &'static str {
        match self {
            ModelKind::Zlik => "ZLIK: two-stage attention conditioned on the damage representation z_x",
            ModelKind::Clean => "A token Transformer trained on healthy driving only (no damage input)",
            ModelKind::Monolithic => "The clean Transformer plus a damage token",
            ModelKind::MonolithicLarge => "Monolithic widened to about ZLIK's parameter count",
            ModelKind::Anycar => "AnyCar: healthy pre-training, then fine-tuning on damaged driving",
            ModelKind::ZlikBlind => {
                "Control: ZLIK on the same data with one constant damage input (what the history alone tells)"
            }
            ModelKind::ZlikHealth => {
                "Control: ZLIK told the simulator's true health vector instead of a sentence (the ceiling)"
            }
        }
    }
}

impl ModelKind {
    pub const ALL: [ModelKind; 7] = [
        ModelKind::Zlik,
        ModelKind::Clean,
        ModelKind::Monolithic,
        ModelKind::MonolithicLarge,
        ModelKind::Anycar,
        ModelKind::ZlikBlind,
        ModelKind::ZlikHealth,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Zlik => "zlik",
            ModelKind::Clean => "clean",
            ModelKind::Monolithic => "monolithic",
            ModelKind::MonolithicLarge => "monolithic-large",
            ModelKind::Anycar => "anycar",
            ModelKind::ZlikBlind => "zlik-blind",
            ModelKind::ZlikHealth => "zlik-health",
        }
    }

    pub fn conditioning(self) -> Conditioning {
        match self {
            ModelKind::Zlik | ModelKind::Monolithic | ModelKind::MonolithicLarge => Conditioning::Text,
            ModelKind::Clean | ModelKind::Anycar => Conditioning::Healthy,
            ModelKind::ZlikBlind => Conditioning::Blind,
            ModelKind::ZlikHealth => Conditioning::Health,
        }
    }

    /// Whether the model reads the description's z_x (so needs a z_x table and a
    /// sentence encoder); which data it learns from is `trains_on_damage`.
    pub fn uses_damage(self) -> bool {
        self.conditioning() == Conditioning::Text
    }

    /// Whether it reads the simulator's health vector (`zlik-health`).
    pub fn reads_health(self) -> bool {
        self.conditioning() == Conditioning::Health
    }

    /// Whether it learns from the damaged set (every kind but the healthy-only ones).
    pub fn trains_on_damage(self) -> bool {
        self.conditioning() != Conditioning::Healthy
    }

    /// Whether it takes a conditioning input at all (z_x or the health vector).
    pub fn takes_condition(self) -> bool {
        matches!(self.conditioning(), Conditioning::Text | Conditioning::Health)
    }

    /// Width of the conditioning input it takes (`None`: none).
    pub fn condition_dim(self, cfg: &RunConfig) -> Option<usize> {
        match self.conditioning() {
            Conditioning::Text => Some(cfg.zlik.damage_dim),
            Conditioning::Health => Some(super::health::HEALTH_DIM),
            Conditioning::Healthy | Conditioning::Blind => None,
        }
    }
}

impl std::str::FromStr for ModelKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Self::from_name(s).ok_or_else(|| {
            Error::Invalid(format!("unknown model {s:?}; choose {}", <Self as Choice>::names()))
        })
    }
}

impl std::fmt::Display for ModelKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

pub enum Model {
    Zlik(Zlik),
    /// ZLIK with z = 0 on every input (`zlik-blind`).
    Blind(Zlik),
    Token(TokenTransformer),
    AnyCar(AnyCar),
}

/// A lower bound on a model's parameter count, from its config alone (positions plus one
/// attention 4·d² and one FFN 2·d·d_ff per layer): a loader compares it with the
/// tensors in a file before building, so a corrupt config cannot ask for terabytes.
pub fn param_floor(kind: ModelKind, cfg: &RunConfig) -> usize {
    let layer = |d: usize, d_ff: usize| {
        d.saturating_mul(d).saturating_mul(4).saturating_add(d.saturating_mul(d_ff).saturating_mul(2))
    };
    let (h, p) = (cfg.zlik.history, cfg.zlik.horizon);
    let tokens = |t: &crate::models::baselines::TokenConfig, layers: usize| {
        layer(t.d_model, t.d_ff)
            .saturating_mul(layers)
            .saturating_add(h.saturating_add(p).saturating_mul(t.d_model))
    };
    match kind {
        ModelKind::Zlik | ModelKind::ZlikBlind | ModelKind::ZlikHealth => {
            let z = &cfg.zlik;
            let segs = z.segments().saturating_add(z.out_segments()).saturating_mul(z.channels);
            let routers = z.segments().saturating_mul(z.router);
            layer(z.d_model, z.d_ff)
                .saturating_mul(z.e_layers)
                .saturating_add(segs.saturating_add(routers).saturating_mul(z.d_model))
        }
        ModelKind::Clean => tokens(&cfg.clean, cfg.clean.enc_layers + cfg.clean.dec_layers),
        ModelKind::Monolithic => {
            tokens(&cfg.monolithic, cfg.monolithic.enc_layers + cfg.monolithic.dec_layers)
        }
        ModelKind::MonolithicLarge => {
            let t = &cfg.monolithic_large;
            tokens(t, t.enc_layers + t.dec_layers)
        }
        ModelKind::Anycar => tokens(&cfg.anycar, cfg.anycar.dec_layers),
    }
}

impl Model {
    pub fn build(kind: ModelKind, cfg: &RunConfig, seed: u64, dev: &Device) -> Result<Self> {
        let (h, p, z) = (cfg.zlik.history, cfg.zlik.horizon, cfg.zlik.damage_dim);
        Ok(match kind {
            ModelKind::Zlik => Model::Zlik(Zlik::new(&cfg.zlik, seed, dev)?),
            ModelKind::Clean => Model::Token(TokenTransformer::new(&cfg.clean, h, p, None, seed, dev)?),
            ModelKind::Monolithic => {
                Model::Token(TokenTransformer::new(&cfg.monolithic, h, p, Some(z), seed, dev)?)
            }
            ModelKind::MonolithicLarge => {
                Model::Token(TokenTransformer::new(&cfg.monolithic_large, h, p, Some(z), seed, dev)?)
            }
            ModelKind::Anycar => Model::AnyCar(AnyCar::new(&cfg.anycar, h, p, seed, dev)?),
            ModelKind::ZlikBlind => Model::Blind(Zlik::new(&cfg.zlik, seed, dev)?),
            ModelKind::ZlikHealth => {
                let c = crate::models::config::ZlikConfig {
                    damage_dim: super::health::HEALTH_DIM,
                    ..cfg.zlik.clone()
                };
                Model::Zlik(Zlik::new(&c, seed, dev)?)
            }
        })
    }

    /// Normalised inputs → normalised predicted deltas `[B, P, 6]`.
    pub fn forward(
        &self,
        history: &Tensor,
        future_cmds: &Tensor,
        z: Option<&Tensor>,
        ctx: &Ctx,
    ) -> Result<Tensor> {
        match self {
            Model::Zlik(m) => {
                let z = z.ok_or_else(|| Error::Invalid("zlik: the damage embedding z is required".into()))?;
                m.forward(history, future_cmds, z, ctx)
            }
            Model::Blind(m) => m.forward(history, future_cmds, &Self::null(m, history)?, ctx),
            Model::Token(m) => m.forward(history, future_cmds, z, ctx),
            Model::AnyCar(m) => m.forward(history, future_cmds, ctx),
        }
    }

    /// `zlik-blind`'s one input, zero for each history row.
    fn null(m: &Zlik, history: &Tensor) -> Result<Tensor> {
        let b = history.shape().first().copied().unwrap_or(0);
        Tensor::from_vec(vec![0.0; b * m.cfg.damage_dim], &[b, m.cfg.damage_dim], history.device())
    }

    /// K command sequences `[K, P, 2]` from one history `[1, H, D]` (and z
    /// `[1, damage_dim]`): what a planning call asks. ZLIK encodes the history once
    /// (`Zlik::forward_shared`); the other kinds run [`forward`](Self::forward) on K copies.
    pub fn forward_shared(
        &self,
        history: &Tensor,
        future_cmds: &Tensor,
        z: Option<&Tensor>,
        ctx: &Ctx,
    ) -> Result<Tensor> {
        let k = future_cmds.shape().first().copied().unwrap_or(0);
        match (self, z) {
            (Model::Zlik(m), Some(z)) => return m.forward_shared(history, future_cmds, z, ctx),
            (Model::Blind(m), _) => {
                return m.forward_shared(history, future_cmds, &Self::null(m, history)?, ctx)
            }
            _ => {}
        }
        let copies = |t: &Tensor| {
            let mut shape = t.shape().to_vec();
            shape[0] = k;
            t.expand(&shape)
        };
        let z = z.map(copies).transpose()?;
        self.forward(&copies(history)?, future_cmds, z.as_ref(), ctx)
    }
}

impl Module for Model {
    fn visit(&self, v: &mut crate::nn::Visitor) {
        match self {
            Model::Zlik(m) | Model::Blind(m) => m.visit(v),
            Model::Token(m) => m.visit(v),
            Model::AnyCar(m) => m.visit(v),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `zlik-blind` answers the same whatever z it is handed (it reads none) and equals
    /// ZLIK told z = 0 with the same weights; `zlik-health` takes the health vector's width.
    #[test]
    fn the_controls_read_what_they_are_built_for() {
        let cfg = crate::models::config::load_named("tiny").unwrap();
        let dev = Device::cpu();
        let (h, p, zd) = (cfg.zlik.history, cfg.zlik.horizon, cfg.zlik.damage_dim);
        let mut rng = crate::rng::SplitMix64(3);
        let hist = Tensor::randn(&[2, h, 8], 1.0, &mut rng, &dev).unwrap();
        let fut = Tensor::randn(&[2, p, 2], 1.0, &mut rng, &dev).unwrap();
        let z = Tensor::randn(&[2, zd], 1.0, &mut rng, &dev).unwrap();
        let blind = Model::build(ModelKind::ZlikBlind, &cfg, 5, &dev).unwrap();
        let run = |m: &Model, z: Option<&Tensor>| {
            m.forward(&hist, &fut, z, &Ctx::eval()).unwrap().to_vec().unwrap()
        };
        assert_eq!(run(&blind, None), run(&blind, Some(&z)));
        let zlik = Model::build(ModelKind::Zlik, &cfg, 5, &dev).unwrap();
        let zero = Tensor::from_vec(vec![0.0; 2 * zd], &[2, zd], &dev).unwrap();
        assert_eq!(run(&blind, None), run(&zlik, Some(&zero)), "same seed, same weights, z = 0");
        let health = Model::build(ModelKind::ZlikHealth, &cfg, 5, &dev).unwrap();
        let hv = Tensor::from_vec(vec![0.5; 2 * super::super::health::HEALTH_DIM], &[2, 24], &dev).unwrap();
        assert_eq!(run(&health, Some(&hv)).len(), 2 * p * 6);
        assert!(health.forward(&hist, &fut, Some(&z), &Ctx::eval()).is_err(), "z_x is not a health vector");
        assert_eq!(ModelKind::ZlikHealth.condition_dim(&cfg), Some(24));
        assert!(ModelKind::ZlikBlind.trains_on_damage() && !ModelKind::ZlikBlind.uses_damage());
    }

    #[test]
    fn parameter_counts_match_the_spec_and_the_capacity_match_holds() {
        let count = |k, c: &RunConfig| Model::build(k, c, 0, &Device::cpu()).unwrap().num_params();
        for name in ["paper", "quick"] {
            let cfg = crate::models::config::load_named(name).unwrap();
            let zlik = count(ModelKind::Zlik, &cfg) as f64;
            let large = count(ModelKind::MonolithicLarge, &cfg) as f64;
            assert!((large / zlik - 1.0).abs() < 0.02, "{name}: monolithic-large {large} vs zlik {zlik}");
            assert!(count(ModelKind::Monolithic, &cfg) > count(ModelKind::Clean, &cfg));
        }
        let paper = crate::models::config::load_named("paper").unwrap();
        assert_eq!(count(ModelKind::Zlik, &paper), 11_214_096);
        assert_eq!(count(ModelKind::ZlikBlind, &paper), 11_214_096, "ZLIK's architecture, tensor for tensor");
        for name in ["paper", "quick"] {
            let cfg = crate::models::config::load_named(name).unwrap();
            for k in ModelKind::ALL {
                let (floor, n) = (param_floor(k, &cfg), count(k, &cfg));
                assert!(floor <= n && floor * 10 > n, "{name} {k}: floor {floor} vs {n} parameters");
            }
        }
    }
}
