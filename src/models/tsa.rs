//! Crossformer's Two-Stage Attention layer (docs/method.md step 3:
//! windowed two-stage attention), on tokens `[B, D, L, d]`: a time stage (attention over the L
//! segments of each channel) and a dimension stage where c router vectors per segment
//! gather from the D channel tokens (sender) and are read back by them (receiver).
use super::config::ZlikConfig;
use super::Ctx;
use crate::autograd::{grad_enabled, Tensor};
use crate::device::Device;
use crate::error::Result;
use crate::nn::{Derived, LayerNorm, Linear, Module, MultiHeadAttention, Visitor};
use crate::rng::SplitMix64;
use std::sync::Arc;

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
    /// Inference: the receiver's K and V projections with the sender's O projection
    /// folded in (see `folded_kv`).
    folded: Derived<Arc<(Linear, Linear)>>,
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
            folded: Derived::default(),
        })
    }

    /// `x`: `[B, D, L, d]` → `[B, D, L, d]`.
    pub fn forward(&self, x: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        self.forward_as(x, x.shape(), ctx)
    }

    /// `x` channel-major, `[D, B, L, d]` → `[D, B, L, d]` (a planning call's decoder,
    /// see `Zlik::decode_shared`): the same layer, the dimension stage read as
    /// `[1, D, B·L, d]` (its entry b·L + s is still segment s of sample b).
    pub fn forward_channel_major(&self, x: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let &[dims, b, l, d] = x.shape() else {
            return crate::error::shape_err("tsa", x.shape(), &[], "tokens are [D, B, L, d]");
        };
        self.forward_as(x, &[1, dims, b * l, d], ctx)?.reshape(&[dims, b, l, d])
    }

    /// The layer on tokens `x` `[·, ·, L, d]` whose dimension stage attends along axis 1
    /// of `dim_shape` `[B1, D, B2, d]` (entries b1·B2 + b2 = b·L + s).
    fn forward_as(&self, x: &Tensor, dim_shape: &[usize], ctx: &Ctx) -> Result<Tensor> {
        let &[n0, n1, l, d] = x.shape() else {
            return crate::error::shape_err("tsa", x.shape(), dim_shape, "tokens are 4-D");
        };
        // Time stage: each channel's L segments attend to each other.
        let t = x.reshape(&[n0 * n1, l, d])?;
        let a = self.time_attn.forward(&t, &t, false, ctx.training, ctx.next_seed())?;
        let t = self.norm1.forward_residual(&t, &a, ctx.dropout(self.dropout), ctx.next_seed())?;
        let t = self.norm2.forward_residual(
            &t,
            &self.mlp1.forward(&t)?,
            ctx.dropout(self.dropout),
            ctx.next_seed(),
        )?;
        // Dimension stage, per segment: router ← channels (sender), channels ← router.
        // Attention runs along the channel axis of the tokens themselves (entry b·L + s
        // is segment s of sample b), so neither the input nor the output is permuted.
        let dim_in = t.reshape(dim_shape)?;
        // The router is shared by all samples: project its queries once (saves
        // (B−1)·L·c rows of the sender's Q matmul) and let entry b·L + s use query set s,
        // without materialising the broadcast.
        let q = self.sender.q.forward(&self.router)?;
        let (sender_seed, receiver_seed) = (ctx.next_seed(), ctx.next_seed());
        let recv = if ctx.training || grad_enabled() {
            let buffer = self.sender.forward_projected(&q, &dim_in, false, ctx.training, sender_seed)?;
            self.receiver.forward(&dim_in, &buffer, false, ctx.training, receiver_seed)?
        } else {
            // The router buffer feeds only the receiver's K and V: skip its O projection
            // (B·L·c rows, more than the B·D·L tokens when c > D).
            let a = self.sender.attend_projected(&q, &dim_in, false, false, sender_seed)?;
            let (k, v) = &*self.folded_kv()?;
            self.receiver.forward_with_kv(&dim_in, &k.forward(&a)?, &v.forward(&a)?)?
        };
        let y = self.norm3.forward_residual(&dim_in, &recv, ctx.dropout(self.dropout), ctx.next_seed())?;
        self.norm4.forward_residual(&y, &self.mlp2.forward(&y)?, ctx.dropout(self.dropout), ctx.next_seed())
    }
}

impl Tsa {
    /// `K = (A·Woᵀ + bo)·Wkᵀ + bk = A·(Wk·Wo)ᵀ + (Wk·bo + bk)` for the receiver's K and
    /// V, with `Wo`, `bo` the sender's output projection: exact up to rounding, made once
    /// per parameter change.
    fn folded_kv(&self) -> Result<Arc<(Linear, Linear)>> {
        self.folded.get(|| {
            let o = &self.sender.o;
            let fold = |l: &Linear| -> Result<Linear> {
                let w = l.w.bmm(&o.w, false, false)?;
                let b = match &o.b {
                    Some(bo) => {
                        let n = bo.numel();
                        let out = l.w.shape()[0];
                        Some(bo.reshape(&[1, n])?.linear(&l.w, l.b.as_ref())?.reshape(&[out])?)
                    }
                    None => l.b.clone(),
                };
                Ok(Linear::from_parts(w, b))
            };
            Ok(Arc::new((fold(&self.receiver.k)?, fold(&self.receiver.v)?)))
        })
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
