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
        }
    }
}

impl ModelKind {
    pub const ALL: [ModelKind; 5] = [
        ModelKind::Zlik,
        ModelKind::Clean,
        ModelKind::Monolithic,
        ModelKind::MonolithicLarge,
        ModelKind::Anycar,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Zlik => "zlik",
            ModelKind::Clean => "clean",
            ModelKind::Monolithic => "monolithic",
            ModelKind::MonolithicLarge => "monolithic-large",
            ModelKind::Anycar => "anycar",
        }
    }

    /// Whether the model reads the damage representation z_x (docs/method.md step 4: the
    /// CleanTransformer and AnyCar do not, and train on healthy data).
    pub fn uses_damage(self) -> bool {
        matches!(self, ModelKind::Zlik | ModelKind::Monolithic | ModelKind::MonolithicLarge)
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
        ModelKind::Zlik => {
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
            Model::Token(m) => m.forward(history, future_cmds, z, ctx),
            Model::AnyCar(m) => m.forward(history, future_cmds, ctx),
        }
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
        if let (Model::Zlik(m), Some(z)) = (self, z) {
            return m.forward_shared(history, future_cmds, z, ctx);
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
            Model::Zlik(m) => m.visit(v),
            Model::Token(m) => m.visit(v),
            Model::AnyCar(m) => m.visit(v),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        for name in ["paper", "quick"] {
            let cfg = crate::models::config::load_named(name).unwrap();
            for k in ModelKind::ALL {
                let (floor, n) = (param_floor(k, &cfg), count(k, &cfg));
                assert!(floor <= n && floor * 10 > n, "{name} {k}: floor {floor} vs {n} parameters");
            }
        }
    }
}
