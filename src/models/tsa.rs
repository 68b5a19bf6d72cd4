//! Crossformer's Two-Stage Attention layer (docs/method.md step 3:
//! windowed two-stage attention), on tokens `[B, D, L, d]`: a time stage (attention over the L
//! segments of each channel) and a dimension stage where c router vectors per segment
//! gather from the D channel tokens (sender) and are read back by them (receiver).
use super::config::ZlikConfig;
use super::Ctx;
use crate::autograd::Tensor;
use crate::device::Device;
use crate::error::Result;
use crate::nn::{LayerNorm, Linear, Module, MultiHeadAttention, Visitor};
use crate::rng::SplitMix64;

/// Linear → GELU → Linear.
pub struct Mlp {
    pub l1: Linear,
    pub l2: Linear,
}

impl Mlp {
    pub fn new(d: usize, hidden: usize, rng: &mut SplitMix64, dev: &Device) -> Result<Self> {
        Ok(Self { l1: Linear::new(d, hidden, true, rng, dev)?, l2: Linear::new(hidden, d, true, rng, dev)? })
    }
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (l1, l2) = (&self.l1, &self.l2);
        if crate::autograd::grad_enabled() {
            // One recorded op: the GELU's backward runs inside the hidden-gradient matmul.
            return x.mlp(&l1.w, l1.b.as_ref(), &l2.w, l2.b.as_ref(), crate::backend::UnaryOp::Gelu);
        }
        l2.forward(&l1.forward_gelu(x)?)
    }
}

impl Module for Mlp {
    fn visit(&self, v: &mut Visitor) {
        v.module("l1", &self.l1);
        v.module("l2", &self.l2);
    }
}

pub struct Tsa {
    pub time_attn: MultiHeadAttention,
    pub sender: MultiHeadAttention,
    pub receiver: MultiHeadAttention,
    /// `[L, c, d]`, N(0, 1).
    pub router: Tensor,
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
    pub norm3: LayerNorm,
    pub norm4: LayerNorm,
    pub mlp1: Mlp,
    pub mlp2: Mlp,
    pub dropout: f32,
}

impl Tsa {
    /// A TSA layer over `segments` segments, sized by the config (d_model, d_ff, heads,
    /// router vectors c, dropout).
    pub fn new(segments: usize, cfg: &ZlikConfig, rng: &mut SplitMix64, dev: &Device) -> Result<Self> {
        let (router, d, d_ff, heads, dropout) = (cfg.router, cfg.d_model, cfg.d_ff, cfg.heads, cfg.dropout);
        let r = Tensor::randn(&[segments, router, d], 1.0, rng, dev)?;
        r.set_requires_grad(true);
        Ok(Self {
            time_attn: MultiHeadAttention::new(d, heads, dropout, rng, dev)?,
            sender: MultiHeadAttention::new(d, heads, dropout, rng, dev)?,
            receiver: MultiHeadAttention::new(d, heads, dropout, rng, dev)?,
            router: r,
            norm1: LayerNorm::new(d, dev)?,
            norm2: LayerNorm::new(d, dev)?,
            norm3: LayerNorm::new(d, dev)?,
            norm4: LayerNorm::new(d, dev)?,
            mlp1: Mlp::new(d, d_ff, rng, dev)?,
            mlp2: Mlp::new(d, d_ff, rng, dev)?,
            dropout,
        })
    }

    /// `x`: `[B, D, L, d]` → `[B, D, L, d]`.
    pub fn forward(&self, x: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let s = x.shape().to_vec();
        let (b, dims, l, d) = (s[0], s[1], s[2], s[3]);
        // Time stage: each channel's L segments attend to each other.
        let t = x.reshape(&[b * dims, l, d])?;
        let a = self.time_attn.forward(&t, &t, false, ctx.training, ctx.next_seed())?;
        let t = self.norm1.forward_residual(&t, &a, ctx.dropout(self.dropout), ctx.next_seed())?;
        let t = self.norm2.forward_residual(
            &t,
            &self.mlp1.forward(&t)?,
            ctx.dropout(self.dropout),
            ctx.next_seed(),
        )?;
        // Dimension stage, per segment: router ← channels (sender), channels ← router.
        // Attention runs along the channel axis of [B, D, L, d] itself (entry b·L + s is
        // segment s of sample b), so neither the input nor the output is permuted.
        let dim_in = t.reshape(&[b, dims, l, d])?;
        // The router is shared by all samples: project its queries once (saves
        // (B−1)·L·c rows of the sender's Q matmul) and let entry b·L + s use query set s,
        // without materialising the broadcast.
        let q = self.sender.q.forward(&self.router)?;
        let buffer = self.sender.forward_projected(&q, &dim_in, false, ctx.training, ctx.next_seed())?;
        let recv = self.receiver.forward(&dim_in, &buffer, false, ctx.training, ctx.next_seed())?;
        let y = self.norm3.forward_residual(&dim_in, &recv, ctx.dropout(self.dropout), ctx.next_seed())?;
        self.norm4.forward_residual(&y, &self.mlp2.forward(&y)?, ctx.dropout(self.dropout), ctx.next_seed())
    }
}

impl Module for Tsa {
    fn visit(&self, v: &mut Visitor) {
        v.param("router", &self.router);
        for (name, m) in
            [("time_attn", &self.time_attn), ("sender", &self.sender), ("receiver", &self.receiver)]
        {
            v.module(name, m);
        }
        for (name, n) in
            [("norm1", &self.norm1), ("norm2", &self.norm2), ("norm3", &self.norm3), ("norm4", &self.norm4)]
        {
            v.module(name, n);
        }
        v.module("mlp1", &self.mlp1);
        v.module("mlp2", &self.mlp2);
    }
}
