//! The damage-representation encoders of docs/method.md step 2, trained together with the VICReg
//! loss (`nn::vicreg`): `h_σ` maps a sentence embedding to z_x, `h_ζ` maps the last
//! H = 200 steps of (delta, command) to z_τ.
use super::config::VicregConfig;
use super::Ctx;
use crate::autograd::Tensor;
use crate::device::Device;
use crate::error::{shape_err, Result};
use crate::nn::{BatchNorm1d, LayerNorm, Linear, Module, MultiHeadAttention, Visitor};
use crate::rng::SplitMix64;

/// h_σ: Linear(dim→256) BN ReLU, Linear(256→256) BN ReLU, Linear(256→out), out = z's
/// width, the config's `[vicreg] out` (the paper: 128; docs/method.md step 2;
/// the authors' `DamageEncoder`, 296,576 parameters for 768-d input). Frozen after
/// pre-training and then run with BatchNorm in eval mode.
pub struct TextHead {
    pub l1: Linear,
    pub bn1: BatchNorm1d,
    pub l2: Linear,
    pub bn2: BatchNorm1d,
    pub l3: Linear,
}

impl TextHead {
    pub fn new(input: usize, out: usize, rng: &mut SplitMix64, dev: &Device) -> Result<Self> {
        Ok(Self {
            l1: Linear::new(input, 256, true, rng, dev)?,
            bn1: BatchNorm1d::new(256, dev)?,
            l2: Linear::new(256, 256, true, rng, dev)?,
            bn2: BatchNorm1d::new(256, dev)?,
            l3: Linear::new(256, out, true, rng, dev)?,
        })
    }
    /// The width of z.
    pub fn out_dim(&self) -> usize {
        self.l3.w.shape()[0]
    }
    /// `[N, dim]` → `[N, out]`.
    pub fn forward(&self, e: &Tensor, training: bool) -> Result<Tensor> {
        let h = self.bn1.forward(&self.l1.forward(e)?, training)?.relu()?;
        let h = self.bn2.forward(&self.l2.forward(&h)?, training)?.relu()?;
        self.l3.forward(&h)
    }
}

impl Module for TextHead {
    fn visit(&self, v: &mut Visitor) {
        v.module("l1", &self.l1);
        v.module("bn1", &self.bn1);
        v.module("l2", &self.l2);
        v.module("bn2", &self.bn2);
        v.module("l3", &self.l3);
    }
}

/// A post-LN Transformer encoder layer as `torch.nn.TransformerEncoderLayer` (ReLU FFN).
pub struct EncoderLayer {
    pub attn: MultiHeadAttention,
    pub norm1: LayerNorm,
    pub ffn1: Linear,
    pub ffn2: Linear,
    pub norm2: LayerNorm,
    pub dropout: f32,
}

impl EncoderLayer {
    pub fn new(
        d: usize,
        heads: usize,
        d_ff: usize,
        dropout: f32,
        rng: &mut SplitMix64,
        dev: &Device,
    ) -> Result<Self> {
        Ok(Self {
            attn: MultiHeadAttention::new(d, heads, dropout, rng, dev)?,
            norm1: LayerNorm::new(d, dev)?,
            ffn1: Linear::new(d, d_ff, true, rng, dev)?,
            ffn2: Linear::new(d_ff, d, true, rng, dev)?,
            norm2: LayerNorm::new(d, dev)?,
            dropout,
        })
    }

    pub fn forward(&self, x: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let p = self.dropout;
        let pr = ctx.dropout(p);
        let a = self.attn.forward(x, x, false, ctx.training, ctx.next_seed())?;
        let x = self.norm1.forward_residual(x, &a, pr, ctx.next_seed())?;
        let f = self.ffn1.forward_relu(&x)?.dropout(p, ctx.next_seed(), ctx.training)?;
        self.norm2.forward_residual(&x, &self.ffn2.forward(&f)?, pr, ctx.next_seed())
    }
}

/// h_ζ: Linear(8→d) + learnable positions + 3 encoder layers + mean pooling + a
/// projection head Linear → BN → ReLU → Linear (the authors' two-layer head).
pub struct TrajectoryEncoder {
    pub input: Linear,
    /// `[1, H, d]`, N(0, 0.02²) as in the authors' code.
    pub pos: Tensor,
    pub layers: Vec<EncoderLayer>,
    pub proj1: Linear,
    pub proj_bn: BatchNorm1d,
    pub proj2: Linear,
    pub dropout: f32,
}

impl TrajectoryEncoder {
    /// h_ζ over `channels` inputs, sized by the config (history H, d_model, heads, d_ff,
    /// layers, out, dropout).
    pub fn new(channels: usize, v: &VicregConfig, rng: &mut SplitMix64, dev: &Device) -> Result<Self> {
        let (history, d, heads, d_ff) = (v.history, v.d_model, v.heads, v.d_ff);
        let (layers, out, dropout) = (v.layers, v.out, v.dropout);
        let pos = Tensor::randn(&[1, history, d], 0.02, rng, dev)?;
        pos.set_requires_grad(true);
        let layers = (0..layers)
            .map(|_| EncoderLayer::new(d, heads, d_ff, dropout, rng, dev))
            .collect::<Result<_>>()?;
        Ok(Self {
            input: Linear::new(channels, d, true, rng, dev)?,
            pos,
            layers,
            proj1: Linear::new(d, d, true, rng, dev)?,
            proj_bn: BatchNorm1d::new(d, dev)?,
            proj2: Linear::new(d, out, true, rng, dev)?,
            dropout,
        })
    }

    /// `[B, H, 8]` → `[B, out]`.
    pub fn forward(&self, tau: &Tensor, ctx: &Ctx) -> Result<Tensor> {
        let (h, d) = (self.pos.shape()[1], self.pos.shape()[2]);
        if tau.shape().len() != 3 || tau.shape()[1] != h {
            return shape_err("trajectory encoder", tau.shape(), &[0, h, 0], "tau is [B, H, channels]");
        }
        let b = tau.shape()[0];
        let mut x =
            self.input.forward(tau)?.add(&self.pos)?.dropout(self.dropout, ctx.next_seed(), ctx.training)?;
        for l in &self.layers {
            x = l.forward(&x, ctx)?;
        }
        let pooled = x.mean(1)?.reshape(&[b, d])?;
        let p = self.proj_bn.forward(&self.proj1.forward(&pooled)?, ctx.training)?.relu()?;
        self.proj2.forward(&p)
    }
}

impl Module for EncoderLayer {
    fn visit(&self, v: &mut Visitor) {
        v.module("attn", &self.attn);
        v.module("norm1", &self.norm1);
        v.module("ffn1", &self.ffn1);
        v.module("ffn2", &self.ffn2);
        v.module("norm2", &self.norm2);
    }
}

impl Module for TrajectoryEncoder {
    fn visit(&self, v: &mut Visitor) {
        v.module("input", &self.input);
        v.param("pos", &self.pos);
        v.list("layers", &self.layers);
        v.module("proj1", &self.proj1);
        v.module("proj_bn", &self.proj_bn);
        v.module("proj2", &self.proj2);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{vicreg, AdamW};

    #[test]
    fn text_head_matches_the_reference_size_and_freezes() {
        let dev = Device::cpu();
        let h = TextHead::new(768, 128, &mut SplitMix64(1), &dev).unwrap();
        assert_eq!(h.num_params(), 296_576);
        let e = Tensor::randn(&[5, 768], 1.0, &mut SplitMix64(2), &dev).unwrap();
        // Eval mode uses running statistics: a single sentence is embeddable.
        assert_eq!(h.forward(&e.narrow(0, 0, 1).unwrap(), false).unwrap().shape(), [1, 128]);
        h.set_trainable(false);
        assert!(h.params().iter().all(|p| !p.requires_grad()));
        // h_ζ at docs/method.md step 2 sizes: H 200, d 128, 8 heads, FFN 512, 3 layers.
        let v = crate::models::config::load_named("paper").unwrap().vicreg;
        assert_eq!((v.history, v.d_model, v.heads, v.d_ff, v.layers, v.out), (200, 128, 8, 512, 3, 128));
        let t = TrajectoryEncoder::new(8, &v, &mut SplitMix64(4), &dev).unwrap();
        assert_eq!(t.num_params(), 654_848);
    }

    #[test]
    fn vicreg_pretraining_pulls_the_two_views_together() {
        // Each "trajectory" carries its "sentence" linearly: VICReg must align them.
        let dev = Device::cpu();
        let rng = &mut SplitMix64(3);
        let text = TextHead::new(16, 128, rng, &dev).unwrap();
        let v = VicregConfig {
            history: 12,
            d_model: 16,
            heads: 2,
            d_ff: 32,
            layers: 1,
            out: 128,
            dropout: 0.0,
            ..crate::models::config::load_named("quick").unwrap().vicreg
        };
        let traj = TrajectoryEncoder::new(8, &v, rng, &dev).unwrap();
        let sent = Tensor::randn(&[32, 16], 1.0, rng, &dev).unwrap();
        let mix = Tensor::randn(&[16, 12 * 8], 0.3, rng, &dev).unwrap();
        let tau = sent.bmm(&mix, false, false).unwrap().reshape(&[32, 12, 8]).unwrap();
        let mut params = text.params();
        params.extend(traj.params());
        let mut opt = AdamW::new(params, 3e-3, 0.0).unwrap();
        let mut inv = vec![];
        for s in 0..60 {
            opt.zero_grad();
            let ctx = Ctx::train(s);
            let terms = vicreg(
                &traj.forward(&tau, &ctx).unwrap(),
                &text.forward(&sent, true).unwrap(),
                Default::default(),
            )
            .unwrap();
            terms.total.backward().unwrap();
            opt.step().unwrap();
            inv.push(terms.invariance.item().unwrap());
        }
        assert!(inv[59] < 0.5 * inv[0], "invariance {} -> {}", inv[0], inv[59]);
    }
}
