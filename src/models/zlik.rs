//! The ZLIK kinodynamics model (docs/method.md step 3): a Crossformer encoder-decoder over
//! dimension-segment tokens, conditioned on the damage representation z_x by adding
//! `W_d z_x` to every input token. Layer for layer as the authors' modules, so the
//! paper config has exactly 11,214,096 trainable parameters.
use super::config::ZlikConfig;
use super::tsa::{Mlp, Tsa};
use super::Ctx;
use crate::autograd::{grad_enabled, Tensor};
use crate::device::Device;
use crate::error::{shape_err, Result};
use crate::nn::{LayerNorm, Linear, Module, MultiHeadAttention, Visitor};
use crate::rng::SplitMix64;

/// Merge adjacent segment pairs: concat → LayerNorm(2d) → Linear(2d → d); an odd count
/// is padded by repeating the last segment.
pub struct SegMerge {
    pub norm: LayerNorm,
    pub proj: Linear,
}

impl SegMerge {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let s = x.shape().to_vec();
        let x = if s[2] % 2 == 1 { x.pad_repeat_last(2, 1)? } else { x.clone() };
        let l = x.shape()[2];
        // [B, D, L, d] is contiguous, so segments 2i and 2i+1 are one 2d-long row.
        let pairs = x.reshape(&[s[0], s[1], l / 2, 2 * s[3]])?;
        self.proj.forward(&self.norm.forward(&pairs)?)
    }
}

pub struct DecoderLayer {
    pub tsa: Tsa,
    pub cross: MultiHeadAttention,
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
    /// d → d → d with GELU (the decoder MLP is d_model wide, not d_ff; docs/method.md step 3).
    pub mlp: Mlp,
    pub head: Linear,
}

pub struct Zlik {
    pub cfg: ZlikConfig,
    pub seg_embed: Linear,
    /// `[1, D, L, d]`, N(0, 1).
    pub enc_pos: Tensor,
    pub damage_proj: Linear,
    pub pre_norm: LayerNorm,
    /// Scale block i: merge (none for block 0), then TSA.
    pub blocks: Vec<(Option<SegMerge>, Tsa)>,
    /// `[1, D, L_out, d]`, N(0, 1).
    pub dec_pos: Tensor,
    pub cmd_embed: Linear,
    pub decoder: Vec<DecoderLayer>,
}

fn trainable(t: Tensor) -> Tensor {
    t.set_requires_grad(true);
    t
}

/// Trainable parameters by part; embeddings (segment embedding, positional tensors,
/// `W_d`, `W_u`, the first LayerNorm) are `total - encoder - decoder`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamBreakdown {
    pub total: usize,
    pub encoder: usize,
    pub decoder: usize,
}

impl Zlik {
    /// The breakdown follows the tensor names: `encoder.*`, `decoder.*`, the rest.
    pub fn param_breakdown(&self) -> ParamBreakdown {
        let named = self.named_params();
        let part = |p: &str| -> usize {
            named.iter().filter(|(n, _)| n.starts_with(p)).map(|(_, t)| t.numel()).sum()
        };
        ParamBreakdown { total: self.num_params(), encoder: part("encoder."), decoder: part("decoder.") }
    }

    pub fn new(cfg: &ZlikConfig, seed: u64, dev: &Device) -> Result<Self> {
        cfg.validate()?;
        let rng = &mut SplitMix64(seed);
        let (d, h, p) = (cfg.d_model, cfg.heads, cfg.dropout);
        let mem = cfg.memory_segments();
        let mut blocks = Vec::new();
        for i in 0..cfg.e_layers {
            let merge = if i == 0 {
                None
            } else {
                Some(SegMerge {
                    norm: LayerNorm::new(2 * d, dev)?,
                    proj: Linear::new(2 * d, d, true, rng, dev)?,
                })
            };
            blocks.push((merge, Tsa::new(mem[i + 1], cfg, rng, dev)?));
        }
        let lo = cfg.out_segments();
        let mut decoder = Vec::new();
        for _ in 0..=cfg.e_layers {
            decoder.push(DecoderLayer {
                tsa: Tsa::new(lo, cfg, rng, dev)?,
                cross: MultiHeadAttention::new(d, h, p, rng, dev)?,
                norm1: LayerNorm::new(d, dev)?,
                norm2: LayerNorm::new(d, dev)?,
                mlp: Mlp::new(d, d, rng, dev)?,
                head: Linear::new(d, cfg.seg_len, true, rng, dev)?,
            });
        }
        Ok(Self {
            cfg: cfg.clone(),
            seg_embed: Linear::new(cfg.seg_len, d, true, rng, dev)?,
            enc_pos: trainable(Tensor::randn(&[1, cfg.channels, cfg.segments(), d], 1.0, rng, dev)?),
            damage_proj: Linear::new(cfg.damage_dim, d, true, rng, dev)?,
            pre_norm: LayerNorm::new(d, dev)?,
            blocks,
            dec_pos: trainable(Tensor::randn(&[1, cfg.channels, lo, d], 1.0, rng, dev)?),
            cmd_embed: Linear::new(cfg.seg_len * cfg.command_dim, d, true, rng, dev)?,
            decoder,
        })
    }

    /// `history` `[B, H, D]`, `future_cmds` `[B, P, 2]`, `z` `[B, damage_dim]` (all
    /// normalised) → predicted normalised deltas `[B, P, out_channels]`.
    pub fn forward(&self, history: &Tensor, future_cmds: &Tensor, z: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let b = history.shape()[0];
        self.check_shapes(history, future_cmds, z, b)?;
        let memories = self.encode(history, z, ctx)?;
        self.decode(&memories, future_cmds, ctx)
    }

    /// [`forward`](Self::forward) for K command sequences from one state: `history`
    /// `[1, H, D]` and `z` `[1, damage_dim]` shared by `future_cmds` `[K, P, 2]`. The
    /// encoder and the description's projection run once and their memories are
    /// broadcast to the K decoder queries, which are all that differ (a planning call).
    pub fn forward_shared(
        &self,
        history: &Tensor,
        future_cmds: &Tensor,
        z: &Tensor,
        ctx: &Ctx,
    ) -> Result<Tensor> {
        let k = future_cmds.shape()[0];
        let c = &self.cfg;
        if history.shape() != [1, c.history, c.channels] || z.shape() != [1, c.damage_dim] {
            return shape_err(
                "zlik",
                history.shape(),
                z.shape(),
                "one history [1, H, D] and z [1, damage_dim]",
            );
        }
        let memories = self.encode(history, z, ctx)?;
        if future_cmds.shape() != [k, c.horizon, c.command_dim] {
            return shape_err(
                "zlik",
                future_cmds.shape(),
                &[k, c.horizon, c.command_dim],
                "future_cmds [K, P, 2]",
            );
        }
        if k > 1 && !ctx.training && !grad_enabled() {
            return self.decode_shared(&memories, future_cmds, ctx);
        }
        self.decode(&memories, future_cmds, ctx)
    }

    fn check_shapes(&self, history: &Tensor, future_cmds: &Tensor, z: &Tensor, b: usize) -> Result<()> {
        let c = &self.cfg;
        if history.shape() != [b, c.history, c.channels] {
            return shape_err("zlik", history.shape(), &[b, c.history, c.channels], "history is [B, H, D]");
        }
        if future_cmds.shape() != [b, c.horizon, c.command_dim] || z.shape() != [b, c.damage_dim] {
            return shape_err(
                "zlik",
                future_cmds.shape(),
                z.shape(),
                "future_cmds [B, P, 2], z [B, damage_dim]",
            );
        }
        Ok(())
    }

    /// The encoder's memories `[B, D, L_m, d]`: the embedding and each scale block's output.
    fn encode(&self, history: &Tensor, z: &Tensor, ctx: &Ctx) -> Result<Vec<Tensor>> {
        let c = &self.cfg;
        let b = history.shape()[0];
        let (dims, l, d, sl) = (c.channels, c.segments(), c.d_model, c.seg_len);
        // Dimension-segment embedding: each channel cut into L segments of seg_len.
        let segs = history.permute(&[0, 2, 1])?.reshape(&[b, dims, l, sl])?;
        let tokens = self.seg_embed.forward(&segs)?.add(&self.enc_pos)?;
        let damage = self.damage_proj.forward(z)?.reshape(&[b, 1, 1, d])?;
        let x = self.pre_norm.forward(&tokens.add(&damage)?)?;
        let mut memories = vec![x.clone()];
        let mut h = x;
        for (merge, tsa) in &self.blocks {
            if let Some(m) = merge {
                h = m.forward(&h)?;
            }
            h = tsa.forward(&h, ctx)?;
            memories.push(h.clone());
        }
        Ok(memories)
    }

    /// The decoder over `memories` (batch B, or 1 broadcast to the commands' B).
    fn decode(&self, memories: &[Tensor], future_cmds: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let c = &self.cfg;
        let b = future_cmds.shape()[0];
        let (dims, d, sl) = (c.channels, c.d_model, c.seg_len);
        // Decoder queries: positional tensor + W_u · future-command segments, broadcast
        // over channels (P padded to L_out · seg_len by repeating the last command).
        let lo = c.out_segments();
        let pad = lo * sl - c.horizon;
        let cmds = future_cmds.pad_repeat_last(1, pad)?.reshape(&[b, lo, sl * c.command_dim])?;
        let q = self.dec_pos.add(&self.cmd_embed.forward(&cmds)?.reshape(&[b, 1, lo, d])?)?;
        let mut q = q.expand(&[b, dims, lo, d])?;
        let mut forecast: Option<Tensor> = None;
        for (layer, mem) in self.decoder.iter().zip(memories) {
            q = layer.tsa.forward(&q, ctx)?;
            let lm = mem.shape()[2];
            let qf = q.reshape(&[b * dims, lo, d])?;
            let kv = mem.expand(&[b, dims, lm, d])?.reshape(&[b * dims, lm, d])?;
            let a = layer.cross.forward(&qf, &kv, false, ctx.training, ctx.next_seed())?;
            let y = layer.norm1.forward_residual(&qf, &a, ctx.dropout(c.dropout), ctx.next_seed())?;
            let y = layer.norm2.forward_residual(&y, &layer.mlp.forward(&y)?, 0.0, 0)?;
            let out = layer.head.forward(&y)?; // [B·D, L_out, seg_len]
            forecast = Some(match forecast {
                Some(f) => f.add(&out)?,
                None => out,
            });
            q = y.reshape(&[b, dims, lo, d])?;
        }
        let f = forecast.ok_or_else(|| crate::Error::Invalid("zlik: no decoder layer".into()))?;
        // [B·D, L_out, seg_len] → [B, steps, D] → first P steps, first out_channels.
        let steps = f.reshape(&[b, dims, lo * sl])?.permute(&[0, 2, 1])?;
        steps.narrow(1, 0, c.horizon)?.narrow(2, 0, c.out_channels)
    }

    /// [`decode`](Self::decode) for K command sequences against one memory (inference):
    /// the tokens channel-major, `[D, K, L_out, d]`, so that each channel's K·L_out
    /// queries are one block against that channel's memory
    /// (`MultiHeadAttention::forward_kv_sets`, whose keys and values are projected once).
    fn decode_shared(&self, memories: &[Tensor], future_cmds: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let c = &self.cfg;
        let k = future_cmds.shape()[0];
        let (dims, d, sl, lo) = (c.channels, c.d_model, c.seg_len, c.out_segments());
        let pad = lo * sl - c.horizon;
        let cmds = future_cmds.pad_repeat_last(1, pad)?.reshape(&[k, lo, sl * c.command_dim])?;
        let e = self.cmd_embed.forward(&cmds)?.reshape(&[1, k, lo, d])?;
        let mut q = self.dec_pos.reshape(&[dims, 1, lo, d])?.add(&e)?;
        let mut forecast: Option<Tensor> = None;
        for (layer, mem) in self.decoder.iter().zip(memories) {
            q = layer.tsa.forward_channel_major(&q, ctx)?;
            let lm = mem.shape()[2];
            let a = layer.cross.forward_kv_sets(&q, &mem.reshape(&[dims, lm, d])?)?;
            let y = layer.norm1.forward_residual(&q, &a, 0.0, 0)?;
            let y = layer.norm2.forward_residual(&y, &layer.mlp.forward(&y)?, 0.0, 0)?;
            let out = layer.head.forward(&y)?; // [D, K, L_out, seg_len]
            forecast = Some(match forecast {
                Some(f) => f.add(&out)?,
                None => out,
            });
            q = y;
        }
        let f = forecast.ok_or_else(|| crate::Error::Invalid("zlik: no decoder layer".into()))?;
        // [D, K, L_out·seg_len] → [K, steps, D] → first P steps, first out_channels.
        let steps = f.reshape(&[dims, k, lo * sl])?.permute(&[1, 2, 0])?;
        steps.narrow(1, 0, c.horizon)?.narrow(2, 0, c.out_channels)
    }
}

/// Names as `python/zlik/torch_ref.py`'s `Zlik.state_dict()`; the order is the one
/// format-1 checkpoints (`param.i`) used, so those convert by position.
impl Module for Zlik {
    fn visit(&self, v: &mut Visitor) {
        v.module("seg_embed", &self.seg_embed);
        v.param("enc_pos", &self.enc_pos);
        v.module("damage_proj", &self.damage_proj);
        v.module("pre_norm", &self.pre_norm);
        for (i, (merge, tsa)) in self.blocks.iter().enumerate() {
            if let Some(m) = merge {
                v.module(&format!("encoder.{i}.merge.norm"), &m.norm);
                v.module(&format!("encoder.{i}.merge.proj"), &m.proj);
            }
            v.module(&format!("encoder.{i}.tsa"), tsa);
        }
        v.param("dec_pos", &self.dec_pos);
        v.module("cmd_embed", &self.cmd_embed);
        for (i, l) in self.decoder.iter().enumerate() {
            let at = |part: &str| format!("decoder.{i}.{part}");
            v.module(&at("tsa"), &l.tsa);
            v.module(&at("cross"), &l.cross);
            v.module(&at("norm1"), &l.norm1);
            v.module(&at("norm2"), &l.norm2);
            v.module(&at("mlp"), &l.mlp);
            v.module(&at("head"), &l.head);
        }
    }
}

#[cfg(test)]
#[path = "zlik_tests.rs"]
mod tests;
