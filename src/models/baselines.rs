//! The baselines of docs/method.md step 4, token-per-timestep Transformers:
//! - CleanTransformer: encoder over the H history rows, decoder queries from the P future
//!   commands, no damage input (trained on healthy data).
//! - Monolithic: the same, plus `W z_x` as one extra encoder token that every history
//!   token and every query can attend to (the authors' code masked it out; we do not).
//! - AnyCar: a decoder only, whose memory interleaves a state token and a command token
//!   per history step (the authors fed the oldest command into every slot; we do not).
//!
//! Layers are post-LN as `torch.nn.Transformer*Layer` (ReLU FFN, dropout after
//! attention and FFN).
use super::vicreg::EncoderLayer;
use super::Ctx;
use crate::autograd::Tensor;
use crate::data::window::{CHANNELS, CMD_DIM, POSE_DIM};
use crate::device::Device;
use crate::error::{shape_err, Result};
use crate::nn::{LayerNorm, Linear, Module, MultiHeadAttention, Visitor};
use crate::rng::SplitMix64;
use serde::{Deserialize, Serialize};

/// Sizes of a token-per-timestep baseline (configs/*.toml).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TokenConfig {
    pub d_model: usize,
    pub heads: usize,
    pub d_ff: usize,
    pub enc_layers: usize,
    pub dec_layers: usize,
    pub dropout: f32,
}

/// `torch.nn.TransformerDecoderLayer`: self-attention, cross-attention, FFN.
pub struct DecoderLayer {
    pub self_attn: MultiHeadAttention,
    pub cross: MultiHeadAttention,
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
    pub norm3: LayerNorm,
    pub ffn1: Linear,
    pub ffn2: Linear,
    pub dropout: f32,
}

impl DecoderLayer {
    pub fn new(
        d: usize,
        heads: usize,
        d_ff: usize,
        p: f32,
        rng: &mut SplitMix64,
        dev: &Device,
    ) -> Result<Self> {
        Ok(Self {
            self_attn: MultiHeadAttention::new(d, heads, p, rng, dev)?,
            cross: MultiHeadAttention::new(d, heads, p, rng, dev)?,
            norm1: LayerNorm::new(d, dev)?,
            norm2: LayerNorm::new(d, dev)?,
            norm3: LayerNorm::new(d, dev)?,
            ffn1: Linear::new(d, d_ff, true, rng, dev)?,
            ffn2: Linear::new(d_ff, d, true, rng, dev)?,
            dropout: p,
        })
    }

    pub fn forward(&self, x: &Tensor, mem: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let (p, t) = (self.dropout, ctx.training);
        let pr = ctx.dropout(p);
        let a = self.self_attn.forward(x, x, false, t, ctx.next_seed())?;
        let x = self.norm1.forward_residual(x, &a, pr, ctx.next_seed())?;
        let c = self.cross.forward(&x, mem, false, t, ctx.next_seed())?;
        let x = self.norm2.forward_residual(&x, &c, pr, ctx.next_seed())?;
        let f = self.ffn1.forward_relu(&x)?.dropout(p, ctx.next_seed(), t)?;
        self.norm3.forward_residual(&x, &self.ffn2.forward(&f)?, pr, ctx.next_seed())
    }
}

impl Module for DecoderLayer {
    fn visit(&self, v: &mut Visitor) {
        v.module("self_attn", &self.self_attn);
        v.module("cross", &self.cross);
        v.module("norm1", &self.norm1);
        v.module("norm2", &self.norm2);
        v.module("norm3", &self.norm3);
        v.module("ffn1", &self.ffn1);
        v.module("ffn2", &self.ffn2);
    }
}

fn positions(n: usize, d: usize, rng: &mut SplitMix64, dev: &Device) -> Result<Tensor> {
    let t = Tensor::randn(&[1, n, d], 0.02, rng, dev)?;
    t.set_requires_grad(true);
    Ok(t)
}

fn check_inputs(history: &Tensor, future_cmds: &Tensor, h: usize, p: usize) -> Result<usize> {
    let b = history.shape()[0];
    if history.shape() != [b, h, 8] || future_cmds.shape() != [b, p, 2] {
        return shape_err(
            "baseline",
            history.shape(),
            future_cmds.shape(),
            "history [B, H, 8], future_cmds [B, P, 2]",
        );
    }
    Ok(b)
}

/// CleanTransformer (`damage_dim = None`) or Monolithic (`Some(dim)`).
pub struct TokenTransformer {
    pub cfg: TokenConfig,
    pub history: usize,
    pub horizon: usize,
    pub state_in: Linear,
    pub enc_pos: Tensor,
    pub damage_in: Option<Linear>,
    pub encoder: Vec<EncoderLayer>,
    pub cmd_in: Linear,
    pub dec_pos: Tensor,
    pub decoder: Vec<DecoderLayer>,
    pub head: Linear,
}

impl TokenTransformer {
    pub fn new(
        cfg: &TokenConfig,
        history: usize,
        horizon: usize,
        damage_dim: Option<usize>,
        seed: u64,
        dev: &Device,
    ) -> Result<Self> {
        let rng = &mut SplitMix64(seed);
        let (d, h, ff, p) = (cfg.d_model, cfg.heads, cfg.d_ff, cfg.dropout);
        let extra = usize::from(damage_dim.is_some());
        Ok(Self {
            cfg: cfg.clone(),
            history,
            horizon,
            state_in: Linear::new(CHANNELS, d, true, rng, dev)?,
            enc_pos: positions(history + extra, d, rng, dev)?,
            damage_in: damage_dim.map(|z| Linear::new(z, d, true, rng, dev)).transpose()?,
            encoder: (0..cfg.enc_layers)
                .map(|_| EncoderLayer::new(d, h, ff, p, rng, dev))
                .collect::<Result<_>>()?,
            cmd_in: Linear::new(CMD_DIM, d, true, rng, dev)?,
            dec_pos: positions(horizon, d, rng, dev)?,
            decoder: (0..cfg.dec_layers)
                .map(|_| DecoderLayer::new(d, h, ff, p, rng, dev))
                .collect::<Result<_>>()?,
            head: Linear::new(d, POSE_DIM, true, rng, dev)?,
        })
    }

    pub fn forward(
        &self,
        history: &Tensor,
        future_cmds: &Tensor,
        z: Option<&Tensor>,
        ctx: &Ctx,
    ) -> Result<Tensor> {
        let b = check_inputs(history, future_cmds, self.history, self.horizon)?;
        let d = self.cfg.d_model;
        let mut x = self.state_in.forward(history)?;
        if let (Some(w), Some(z)) = (&self.damage_in, z) {
            // The damage token goes first; positions cover it too.
            x = Tensor::concat(&[&w.forward(z)?.reshape(&[b, 1, d])?, &x], 1)?;
        } else if self.damage_in.is_some() {
            return Err(crate::Error::Invalid("monolithic: the damage embedding z is required".into()));
        }
        let mut mem = x.add(&self.enc_pos)?.dropout(self.cfg.dropout, ctx.next_seed(), ctx.training)?;
        for l in &self.encoder {
            mem = l.forward(&mem, ctx)?;
        }
        let mut q = self.cmd_in.forward(future_cmds)?.add(&self.dec_pos)?;
        for l in &self.decoder {
            q = l.forward(&q, &mem, ctx)?;
        }
        self.head.forward(&q)
    }
}

impl Module for TokenTransformer {
    fn visit(&self, v: &mut Visitor) {
        v.module("state_in", &self.state_in);
        v.param("enc_pos", &self.enc_pos);
        if let Some(d) = &self.damage_in {
            v.module("damage_in", d);
        }
        v.list("encoder", &self.encoder);
        v.module("cmd_in", &self.cmd_in);
        v.param("dec_pos", &self.dec_pos);
        v.list("decoder", &self.decoder);
        v.module("head", &self.head);
    }
}

/// AnyCar: memory = [s_{t−H}, u_{t−H}, s_{t−H+1}, u_{t−H+1}, …] (2H tokens, each row's
/// own command), queries = the P future commands; `dec_layers` decoder layers.
pub struct AnyCar {
    pub cfg: TokenConfig,
    pub history: usize,
    pub horizon: usize,
    pub state_in: Linear,
    pub cmd_mem_in: Linear,
    pub mem_pos: Tensor,
    pub cmd_in: Linear,
    pub dec_pos: Tensor,
    pub decoder: Vec<DecoderLayer>,
    pub head: Linear,
}

impl AnyCar {
    pub fn new(cfg: &TokenConfig, history: usize, horizon: usize, seed: u64, dev: &Device) -> Result<Self> {
        let rng = &mut SplitMix64(seed);
        let (d, h, ff, p) = (cfg.d_model, cfg.heads, cfg.d_ff, cfg.dropout);
        Ok(Self {
            cfg: cfg.clone(),
            history,
            horizon,
            state_in: Linear::new(POSE_DIM, d, true, rng, dev)?,
            cmd_mem_in: Linear::new(CMD_DIM, d, true, rng, dev)?,
            mem_pos: positions(2 * history, d, rng, dev)?,
            cmd_in: Linear::new(CMD_DIM, d, true, rng, dev)?,
            dec_pos: positions(horizon, d, rng, dev)?,
            decoder: (0..cfg.dec_layers)
                .map(|_| DecoderLayer::new(d, h, ff, p, rng, dev))
                .collect::<Result<_>>()?,
            head: Linear::new(d, POSE_DIM, true, rng, dev)?,
        })
    }

    pub fn forward(&self, history: &Tensor, future_cmds: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let b = check_inputs(history, future_cmds, self.history, self.horizon)?;
        let (h, d) = (self.history, self.cfg.d_model);
        let s = self.state_in.forward(&history.narrow(2, 0, POSE_DIM)?)?.reshape(&[b, h, 1, d])?;
        let u = self.cmd_mem_in.forward(&history.narrow(2, POSE_DIM, CMD_DIM)?)?.reshape(&[b, h, 1, d])?;
        // [B, H, 2, d] → [B, 2H, d]: state then command of each step, interleaved.
        let mem = Tensor::concat(&[&s, &u], 2)?.reshape(&[b, 2 * h, d])?.add(&self.mem_pos)?;
        let mem = mem.dropout(self.cfg.dropout, ctx.next_seed(), ctx.training)?;
        let mut q = self.cmd_in.forward(future_cmds)?.add(&self.dec_pos)?;
        for l in &self.decoder {
            q = l.forward(&q, &mem, ctx)?;
        }
        self.head.forward(&q)
    }
}

impl Module for AnyCar {
    fn visit(&self, v: &mut Visitor) {
        v.module("state_in", &self.state_in);
        v.module("cmd_mem_in", &self.cmd_mem_in);
        v.param("mem_pos", &self.mem_pos);
        v.module("cmd_in", &self.cmd_in);
        v.param("dec_pos", &self.dec_pos);
        v.list("decoder", &self.decoder);
        v.module("head", &self.head);
    }
}
