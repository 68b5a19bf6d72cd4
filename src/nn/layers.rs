//! Linear, LayerNorm, BatchNorm1d and multi-head attention with PyTorch's layouts and
//! default initialisations, so weights copied from the reference code give identical
//! outputs.
use super::derived::Derived;
use super::{Module, Visitor};
use crate::autograd::{grad_enabled, Tensor};
use crate::backend::UnaryOp;
use crate::device::Device;
use crate::error::Result;
use crate::rng::SplitMix64;

fn param(t: Tensor) -> Tensor {
    t.set_requires_grad(true);
    t
}

pub struct Linear {
    pub w: Tensor,
    pub b: Option<Tensor>,
    /// `Wᵀ` (`[in, out]`) for inference on the CPU. gemm packs its right operand on
    /// every call; `W` (`[out, in]`) needs a strided, scalar gather for that, `Wᵀ` a
    /// contiguous copy (perf, paper config at batch 1: packing 45–59 % of the prediction
    /// time).
    wt: Derived<Tensor>,
}

impl Linear {
    /// `torch.nn.Linear` init: U(±1/√in) for weight and bias.
    pub fn new(inp: usize, out: usize, bias: bool, rng: &mut SplitMix64, dev: &Device) -> Result<Self> {
        let bound = 1.0 / (inp as f32).sqrt();
        let w = param(Tensor::uniform(&[out, inp], bound, rng, dev)?);
        let b = if bias { Some(param(Tensor::uniform(&[out], bound, rng, dev)?)) } else { None };
        Ok(Self::from_parts(w, b))
    }
    /// A layer around existing tensors (`w` is `[out, in]`).
    pub fn from_parts(w: Tensor, b: Option<Tensor>) -> Self {
        Self { w, b, wt: Derived::default() }
    }
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_act(x, None)
    }
    /// `gelu(forward(x))`, the GELU fused into the matmul.
    pub fn forward_gelu(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_act(x, Some(UnaryOp::Gelu))
    }
    /// `relu(forward(x))`, the ReLU fused into the matmul.
    pub fn forward_relu(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_act(x, Some(UnaryOp::Relu))
    }

    fn forward_act(&self, x: &Tensor, act: Option<UnaryOp>) -> Result<Tensor> {
        if !grad_enabled() && !x.device().is_gpu() {
            return x.linear_inference(&self.transposed()?, self.b.as_ref(), act);
        }
        match act {
            None => x.linear(&self.w, self.b.as_ref()),
            Some(UnaryOp::Gelu) => x.linear_gelu(&self.w, self.b.as_ref()),
            Some(_) => x.linear_relu(&self.w, self.b.as_ref()),
        }
    }

    /// The cached `Wᵀ`.
    fn transposed(&self) -> Result<Tensor> {
        self.wt.get(|| self.w.transpose(0, 1))
    }
}

impl Module for Linear {
    fn visit(&self, v: &mut Visitor) {
        v.param("weight", &self.w);
        if let Some(b) = &self.b {
            v.param("bias", b);
        }
    }
}

pub struct LayerNorm {
    pub gamma: Tensor,
    pub beta: Tensor,
    pub eps: f32,
}

impl LayerNorm {
    pub fn new(d: usize, dev: &Device) -> Result<Self> {
        Ok(Self {
            gamma: param(Tensor::full(&[d], 1.0, dev)?),
            beta: param(Tensor::zeros(&[d], dev)?),
            eps: 1e-5,
        })
    }
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        x.layernorm(&self.gamma, &self.beta, self.eps)
    }
    /// `forward(x + dropout(a))` as one fused op; `dropout` is 0 outside training.
    pub fn forward_residual(&self, x: &Tensor, a: &Tensor, dropout: f32, seed: u32) -> Result<Tensor> {
        x.residual_layernorm(a, &self.gamma, &self.beta, self.eps, dropout, seed)
    }
}

impl Module for LayerNorm {
    fn visit(&self, v: &mut Visitor) {
        v.param("weight", &self.gamma);
        v.param("bias", &self.beta);
    }
}

/// BatchNorm1d over `[n, c]` (momentum 0.1, eps 1e-5 as in PyTorch).
pub struct BatchNorm1d {
    pub gamma: Tensor,
    pub beta: Tensor,
    pub running_mean: Tensor,
    pub running_var: Tensor,
    /// Training-mode forward passes so far (PyTorch's `num_batches_tracked`; with a
    /// fixed momentum it only travels with the weights). On the host: bumped per batch.
    pub num_batches_tracked: Tensor,
    pub eps: f32,
    pub momentum: f32,
}

impl BatchNorm1d {
    pub fn new(c: usize, dev: &Device) -> Result<Self> {
        Ok(Self {
            gamma: param(Tensor::full(&[c], 1.0, dev)?),
            beta: param(Tensor::zeros(&[c], dev)?),
            running_mean: Tensor::zeros(&[c], dev)?,
            running_var: Tensor::full(&[c], 1.0, dev)?,
            num_batches_tracked: Tensor::zeros(&[], &Device::cpu())?,
            eps: 1e-5,
            momentum: 0.1,
        })
    }
    pub fn forward(&self, x: &Tensor, training: bool) -> Result<Tensor> {
        let p = crate::autograd::BatchNormTensors {
            gamma: &self.gamma,
            beta: &self.beta,
            running_mean: &self.running_mean,
            running_var: &self.running_var,
        };
        let y = x.batchnorm1d(&p, training, self.eps, self.momentum)?;
        if training {
            let n = self.num_batches_tracked.to_vec()?[0];
            self.num_batches_tracked.assign(&[n + 1.0])?;
        }
        Ok(y)
    }
}

impl Module for BatchNorm1d {
    fn visit(&self, v: &mut Visitor) {
        v.param("weight", &self.gamma);
        v.param("bias", &self.beta);
        v.buffer("running_mean", &self.running_mean);
        v.buffer("running_var", &self.running_var);
        v.counter("num_batches_tracked", &self.num_batches_tracked);
    }
}

/// Separate Q, K, V, O projections (docs/method.md step 3: "separate Q, K, V, O Linear(d→d)") around
/// the fused attention kernel; inputs are `[B, L, d]`.
pub struct MultiHeadAttention {
    pub q: Linear,
    pub k: Linear,
    pub v: Linear,
    pub o: Linear,
    pub heads: usize,
    pub dropout: f32,
}

impl MultiHeadAttention {
    pub fn new(d: usize, heads: usize, dropout: f32, rng: &mut SplitMix64, dev: &Device) -> Result<Self> {
        Ok(Self {
            q: Linear::new(d, d, true, rng, dev)?,
            k: Linear::new(d, d, true, rng, dev)?,
            v: Linear::new(d, d, true, rng, dev)?,
            o: Linear::new(d, d, true, rng, dev)?,
            heads,
            dropout,
        })
    }

    /// `seed` drives the attention-weight dropout mask (ignored when not training).
    pub fn forward(
        &self,
        xq: &Tensor,
        xkv: &Tensor,
        causal: bool,
        training: bool,
        seed: u32,
    ) -> Result<Tensor> {
        self.forward_projected(&self.q.forward(xq)?, xkv, causal, training, seed)
    }

    /// As `forward`, with the queries already projected by `self.q` (a query set shared
    /// by every sample, such as TSA's router, is projected once instead of per sample).
    pub fn forward_projected(
        &self,
        q: &Tensor,
        xkv: &Tensor,
        causal: bool,
        training: bool,
        seed: u32,
    ) -> Result<Tensor> {
        self.o.forward(&self.attend_projected(q, xkv, causal, training, seed)?)
    }

    /// As `forward_projected` without the O projection: the heads' outputs, concatenated.
    pub fn attend_projected(
        &self,
        q: &Tensor,
        xkv: &Tensor,
        causal: bool,
        training: bool,
        seed: u32,
    ) -> Result<Tensor> {
        let p = if training { self.dropout } else { 0.0 };
        Tensor::attention(q, &self.k.forward(xkv)?, &self.v.forward(xkv)?, self.heads, causal, p, seed)
    }

    /// Inference: queries `xq` against keys and values already projected (by weights
    /// folded from another layer's, see `models::tsa`).
    pub fn forward_with_kv(&self, xq: &Tensor, k: &Tensor, v: &Tensor) -> Result<Tensor> {
        let a = Tensor::attention(&self.q.forward(xq)?, k, v, self.heads, false, 0.0, 0)?;
        self.o.forward(&a)
    }

    /// Inference only: G groups of query entries `xq` `[G, E, Lq, d]` against G
    /// key/value inputs `xkv` `[G, Lk, d]`, group g against input g, each input projected
    /// once rather than per entry (a planning call's decoder: per channel, K samples'
    /// queries against the one encoder memory). When the keys are few (H·Lk < d), the
    /// Q and O projections fold into them (`forward_folded_sets`).
    pub fn forward_kv_sets(&self, xq: &Tensor, xkv: &Tensor) -> Result<Tensor> {
        let (&[g, e, lq, d], &[gk, lk, dk]) = (xq.shape(), xkv.shape()) else {
            return crate::error::shape_err(
                "forward_kv_sets",
                xq.shape(),
                xkv.shape(),
                "[G, E, Lq, d], [G, Lk, d]",
            );
        };
        if g != gk || d != dk {
            return crate::error::shape_err(
                "forward_kv_sets",
                xq.shape(),
                xkv.shape(),
                "one key/value input per group",
            );
        }
        // Multiply-adds: Q and O projections plus QKᵀ and PV, against the folds' per-set
        // setup and the two [rows, H·Lk] products.
        let rows = g * e * lq;
        let plain = rows * (2 * d * d + 2 * lk * d);
        let folded = rows * 2 * self.heads * lk * d + g * 2 * lk * d * d;
        if folded < plain {
            return self.forward_folded_sets(xq, xkv);
        }
        let q = self.q.forward(&xq.reshape(&[g * e, lq, d])?)?;
        let a = Tensor::attention_kv_sets(&q, &self.k.forward(xkv)?, &self.v.forward(xkv)?, self.heads)?;
        self.o.forward(&a)?.reshape(&[g, e, lq, d])
    }

    /// `forward_kv_sets` with the projections folded into each set's keys and values:
    /// per head h, scores `scale·(xq·Wq_hᵀ + bq_h)·K_hᵀ = xq·(scale·K_h·Wq_h)ᵀ +
    /// scale·K_h·bq_h`, and the output `Σ_h P_h·(V_h·Wo_hᵀ) + bo` (Wo_h: the columns of
    /// head h). A group's queries become one `[rows, d]·[d, H·Lk]` product and the
    /// output one `[rows, H·Lk]·[H·Lk, d]`, instead of four d-wide products.
    fn forward_folded_sets(&self, xq: &Tensor, xkv: &Tensor) -> Result<Tensor> {
        let (g, n, d) = (xq.shape()[0], xq.shape()[1] * xq.shape()[2], xq.shape()[3]);
        let lk = xkv.shape()[1];
        let h = self.heads;
        let dh = d / h;
        // [G, Lk, d] → per (set, head) `[Lk, dh]` blocks.
        let per_head =
            |x: &Tensor| x.reshape(&[g, lk, h, dh])?.permute(&[0, 2, 1, 3])?.reshape(&[g * h, lk, dh]);
        let per_set =
            |w: &Tensor| w.reshape(&[1, h, dh, d])?.expand(&[g, h, dh, d])?.reshape(&[g * h, dh, d]);
        let kh = per_head(&self.k.forward(xkv)?)?;
        let vh = per_head(&self.v.forward(xkv)?)?;
        let scale = 1.0 / (dh as f32).sqrt();
        let keys = kh.bmm(&per_set(&self.q.w)?, false, false)?.scale(scale)?.reshape(&[g, h * lk, d])?;
        let values = vh.bmm(&per_set(&self.o.w.transpose(0, 1)?)?, false, false)?.reshape(&[g, h * lk, d])?;
        let mut scores = xq.reshape(&[g, n, d])?.bmm(&keys, false, true)?;
        if let Some(bq) = &self.q.b {
            let bq = bq.reshape(&[1, h, dh, 1])?.expand(&[g, h, dh, 1])?.reshape(&[g * h, dh, 1])?;
            scores = scores.add(&kh.bmm(&bq, false, false)?.scale(scale)?.reshape(&[g, 1, h * lk])?)?;
        }
        let p = scores.reshape(&[g, n, h, lk])?.softmax()?.reshape(&[g, n, h * lk])?;
        let mut out = p.bmm(&values, false, false)?;
        if let Some(bo) = &self.o.b {
            out = out.add(bo)?;
        }
        out.reshape(xq.shape())
    }
}

impl Module for MultiHeadAttention {
    fn visit(&self, v: &mut Visitor) {
        for (name, l) in [("q", &self.q), ("k", &self.k), ("v", &self.v), ("o", &self.o)] {
            v.module(name, l);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Grouped K/V sets, folded (few keys) or not (many), equal attention against the
    /// broadcast copies within rounding.
    #[test]
    fn kv_sets_equal_attention_over_copies() {
        let dev = Device::cpu();
        let rng = &mut SplitMix64(9);
        let mha = MultiHeadAttention::new(8, 2, 0.0, rng, &dev).unwrap();
        let (g, e, lq) = (3, 5, 2);
        for lk in [2, 6] {
            let xq = Tensor::randn(&[g, e, lq, 8], 1.0, rng, &dev).unwrap();
            let xkv = Tensor::randn(&[g, lk, 8], 1.0, rng, &dev).unwrap();
            let got = crate::autograd::no_grad(|| mha.forward_kv_sets(&xq, &xkv)).unwrap();
            assert_eq!(got.shape(), [g, e, lq, 8]);
            let copies = xkv.reshape(&[g, 1, lk, 8]).unwrap().expand(&[g, e, lk, 8]).unwrap();
            let want = mha
                .forward(
                    &xq.reshape(&[g * e, lq, 8]).unwrap(),
                    &copies.reshape(&[g * e, lk, 8]).unwrap(),
                    false,
                    false,
                    0,
                )
                .unwrap();
            let worst = got
                .to_vec()
                .unwrap()
                .iter()
                .zip(want.to_vec().unwrap())
                .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-5, "Lk {lk}: worst relative error {worst}");
        }
    }

    /// PyTorch counts training-mode batches only; the count is saved by name, as an int.
    #[test]
    fn batchnorm_counts_training_batches_like_pytorch() {
        let dev = Device::cpu();
        let bn = BatchNorm1d::new(3, &dev).unwrap();
        let x = Tensor::randn(&[4, 3], 1.0, &mut SplitMix64(5), &dev).unwrap();
        for _ in 0..3 {
            bn.forward(&x, true).unwrap();
        }
        bn.forward(&x, false).unwrap();
        assert_eq!(bn.num_batches_tracked.to_vec().unwrap(), vec![3.0]);
        let names: Vec<(String, super::super::Role)> =
            bn.named_tensors().into_iter().map(|(n, _, r)| (n, r)).collect();
        assert!(names.contains(&("num_batches_tracked".into(), super::super::Role::Counter)), "{names:?}");
    }
}
