//! Functional neural-network ops with fused kernels: softmax, LayerNorm, BatchNorm1d,
//! dropout, multi-head attention and MSE.
use super::tensor::{grad_enabled, same_device, Tensor};
use crate::backend::{
    AttnSaved, AttnSpec, BatchNormParams, BatchNormSpec, NormSaved, NormSpec, ResidualNormSpec, RowLayout,
};
use crate::error::{shape_err, Result};

/// A BatchNorm1d's tensors: affine `[c]` parameters and running statistics.
#[derive(Clone, Copy)]
pub struct BatchNormTensors<'a> {
    pub gamma: &'a Tensor,
    pub beta: &'a Tensor,
    pub running_mean: &'a Tensor,
    pub running_var: &'a Tensor,
}

impl Tensor {
    fn rows_cols(&self) -> (usize, usize) {
        let cols = *self.shape().last().unwrap_or(&1);
        (self.numel() / cols.max(1), cols)
    }

    /// Softmax over the last axis.
    pub fn softmax(&self) -> Result<Tensor> {
        let (rows, cols) = self.rows_cols();
        let y = self.backend().softmax(self.data(), rows, cols)?;
        let yt = Tensor::make(self.device(), y.clone(), self.shape().to_vec(), None);
        Tensor::from_op("softmax", y, self.shape().to_vec(), &[self], move |g| {
            let dx = yt.backend().softmax_backward(yt.data(), g.data(), rows, cols)?;
            Ok(vec![Some(Tensor::make(yt.device(), dx, yt.shape().to_vec(), None))])
        })
    }

    /// LayerNorm over the last axis with affine `gamma`, `beta` of shape `[cols]`.
    pub fn layernorm(&self, gamma: &Tensor, beta: &Tensor, eps: f32) -> Result<Tensor> {
        let (rows, cols) = self.rows_cols();
        if gamma.shape() != [cols] || beta.shape() != [cols] {
            return shape_err("layernorm", self.shape(), gamma.shape(), "gamma/beta must be [last dim]");
        }
        let spec = NormSpec { rows, cols, eps };
        let out = self.backend().layernorm(self.data(), gamma.data(), beta.data(), &spec)?;
        let (x, g0) = (self.clone(), gamma.clone());
        let (mean, rstd) = (out.mean, out.rstd);
        Tensor::from_op("layernorm", out.y, self.shape().to_vec(), &[self, gamma, beta], move |g| {
            let saved = NormSaved { x: x.data(), mean: &mean, rstd: &rstd };
            let r = x.backend().layernorm_backward(&saved, g0.data(), g.data(), &spec)?;
            let dev = x.device();
            Ok(vec![
                Some(Tensor::make(dev, r.dx, x.shape().to_vec(), None)),
                Some(Tensor::make(dev, r.dgamma, vec![cols], None)),
                Some(Tensor::make(dev, r.dbeta, vec![cols], None)),
            ])
        })
    }

    /// `LayerNorm(self + dropout(a))` over the last axis, the post-LN residual sub-layer
    /// as one op (`dropout = 0`: none). Same values and masks as the three ops it fuses.
    pub fn residual_layernorm(
        &self,
        a: &Tensor,
        gamma: &Tensor,
        beta: &Tensor,
        eps: f32,
        dropout: f32,
        seed: u32,
    ) -> Result<Tensor> {
        same_device("residual_layernorm", self, a)?;
        let (rows, cols) = self.rows_cols();
        if a.shape() != self.shape() || gamma.shape() != [cols] || beta.shape() != [cols] {
            return shape_err(
                "residual_layernorm",
                self.shape(),
                a.shape(),
                "x and a alike, gamma/beta [last dim]",
            );
        }
        let r = ResidualNormSpec { rows, cols, eps, dropout, seed };
        let out = self.backend().residual_layernorm(self.data(), a.data(), gamma.data(), beta.data(), &r)?;
        let y = out.y.clone();
        let (g0, dev, shape) = (gamma.clone(), self.device().clone(), self.shape().to_vec());
        Tensor::from_op("residual_layernorm", y, shape.clone(), &[self, a, gamma, beta], move |g| {
            let (n, da) = dev.0.residual_layernorm_backward(&out, g0.data(), g.data(), &r)?;
            Ok(vec![
                Some(Tensor::make(&dev, n.dx, shape.clone(), None)),
                Some(Tensor::make(&dev, da, shape.clone(), None)),
                Some(Tensor::make(&dev, n.dgamma, vec![cols], None)),
                Some(Tensor::make(&dev, n.dbeta, vec![cols], None)),
            ])
        })
    }

    /// BatchNorm1d on `[n, c]`. Training: batch statistics, running statistics updated in
    /// place (momentum as in PyTorch). Eval: running statistics; the backward pass is
    /// then the affine map it is.
    pub fn batchnorm1d(
        &self,
        p: &BatchNormTensors,
        training: bool,
        eps: f32,
        momentum: f32,
    ) -> Result<Tensor> {
        let BatchNormTensors { gamma, beta, running_mean, running_var } = *p;
        let s = self.shape();
        if s.len() != 2 || gamma.shape() != [s[1]] || beta.shape() != [s[1]] {
            return shape_err("batchnorm1d", s, gamma.shape(), "x is [n, c]; gamma/beta are [c]");
        }
        let (n, c) = (s[0], s[1]);
        let spec = BatchNormSpec { n, c, eps, momentum };
        let params = BatchNormParams {
            gamma: gamma.data(),
            beta: beta.data(),
            running_mean: running_mean.data(),
            running_var: running_var.data(),
        };
        if !training {
            let y = self.backend().batchnorm_eval(self.data(), &params, &spec)?;
            let (g0, rv) = (gamma.clone(), running_var.clone());
            let (x, rm) = (self.clone(), running_mean.clone());
            return Tensor::from_op("batchnorm1d(eval)", y, s.to_vec(), &[self, gamma, beta], move |g| {
                // y = (x - rm) * k + beta with k = gamma / sqrt(rv + eps).
                let std = rv.affine(1.0, eps)?.sqrt()?;
                let k = g0.div(&std)?;
                let xhat = x.sub(&rm)?.div(&std)?;
                Ok(vec![Some(g.mul(&k)?), Some(g.mul(&xhat)?.sum(0)?), Some(g.sum(0)?)])
            });
        }
        let out = self.backend().batchnorm_train(self.data(), &params, &spec)?;
        let (x, g0) = (self.clone(), gamma.clone());
        let (mean, rstd) = (out.mean, out.rstd);
        Tensor::from_op("batchnorm1d", out.y, s.to_vec(), &[self, gamma, beta], move |g| {
            let saved = NormSaved { x: x.data(), mean: &mean, rstd: &rstd };
            let r = x.backend().batchnorm_backward(&saved, g0.data(), g.data(), &spec)?;
            let dev = x.device();
            Ok(vec![
                Some(Tensor::make(dev, r.dx, vec![n, c], None)),
                Some(Tensor::make(dev, r.dgamma, vec![c], None)),
                Some(Tensor::make(dev, r.dbeta, vec![c], None)),
            ])
        })
    }

    /// Inverted dropout; the mask is a hash of `(seed, index)`, recomputed backward.
    pub fn dropout(&self, p: f32, seed: u32, training: bool) -> Result<Tensor> {
        if !training || p <= 0.0 {
            return Ok(self.clone());
        }
        let data = self.backend().dropout(self.data(), p, seed)?;
        Tensor::from_op("dropout", data, self.shape().to_vec(), &[self], move |g| {
            let dx = g.backend().dropout(g.data(), p, seed)?;
            Ok(vec![Some(Tensor::make(g.device(), dx, g.shape().to_vec(), None))])
        })
    }

    /// Fused multi-head attention along axis 1. Each of `q`, `k`, `v` is `[B, L, NH·dh]`
    /// or `[B1, L, B2, NH·dh]` (entry `b1·B2 + b2`: attention along an inner axis with no
    /// permute); `k` and `v` alike. `q` may hold fewer entries than `k` (Bq dividing B,
    /// 3-D): entry b attends with query set b % Bq, queries shared without materialising
    /// them. Returns `q`'s shape (`[B, Lq, NH·dh]` when shared). `dropout` acts on the
    /// weights.
    pub fn attention(
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        heads: usize,
        causal: bool,
        dropout: f32,
        seed: u32,
    ) -> Result<Tensor> {
        same_device("attention", q, k)?;
        same_device("attention", q, v)?;
        let (qs, ks) = (q.shape(), k.shape());
        // (entries, rows, layout) of a 3-D or 4-D operand.
        let rows_of = |s: &[usize]| match *s {
            [b, l, w] => Some((b, l, w, RowLayout::contiguous(l, w))),
            [b1, l, b2, w] => Some((b1 * b2, l, w, RowLayout::interleaved(l, b2, w))),
            _ => None,
        };
        let (Some((bq, lq, wq, q_layout)), Some((b, lk, wk, kv_layout))) = (rows_of(qs), rows_of(ks)) else {
            return shape_err("attention", qs, ks, "q, k and v are [B, L, NH*dh] or [B1, L, B2, NH*dh]");
        };
        let shared = bq < b;
        let ok = k.shape() == v.shape()
            && bq > 0
            && b % bq == 0
            && (!shared || qs.len() == 3)
            && wq == wk
            && heads > 0
            && wq % heads == 0;
        if !ok {
            return shape_err(
                "attention",
                qs,
                ks,
                format!("q [Bq,Lq,NH*dh] (Bq dividing B when shared) or as k, k/v alike, NH={heads}"),
            );
        }
        let (o_shape, o_layout) =
            if shared { (vec![b, lq, wq], RowLayout::contiguous(lq, wq)) } else { (qs.to_vec(), q_layout) };
        let spec = AttnSpec {
            batch: b,
            q_batch: bq,
            heads,
            lq,
            lk,
            dh: wq / heads,
            causal,
            dropout,
            seed,
            q_layout,
            o_layout,
            kv_layout,
        };
        let (o, lse) = q.backend().attention(q.data(), k.data(), v.data(), &spec)?;
        let ot = Tensor::make(q.device(), o.clone(), o_shape.clone(), None);
        let (qc, kc, vc) = (q.clone(), k.clone(), v.clone());
        Tensor::from_op("attention", o, o_shape, &[q, k, v], move |g| {
            let saved = AttnSaved { q: qc.data(), k: kc.data(), v: vc.data(), o: ot.data(), lse: &lse };
            let (dq, dk, dv) = qc.backend().attention_backward(&saved, g.data(), &spec)?;
            let dev = qc.device();
            Ok(vec![
                Some(Tensor::make(dev, dq, qc.shape().to_vec(), None)),
                Some(Tensor::make(dev, dk, kc.shape().to_vec(), None)),
                Some(Tensor::make(dev, dv, vc.shape().to_vec(), None)),
            ])
        })
    }

    /// Inference-only attention of B query entries `q` `[B, Lq, NH·dh]` against G key/value
    /// sets `k`, `v` `[G, Lk, NH·dh]` (G dividing B): entries are grouped by set, entry b
    /// attending set b / (B/G), read in place through a stride-0 layout, so G sets are
    /// never copied B/G times (K planning samples' decoder queries against one encoder
    /// memory per channel). No backward: refused while an input records gradients.
    pub fn attention_kv_sets(q: &Tensor, k: &Tensor, v: &Tensor, heads: usize) -> Result<Tensor> {
        same_device("attention", q, k)?;
        same_device("attention", q, v)?;
        let (qs, ks) = (q.shape(), k.shape());
        let (&[b, lq, w], &[g, lk, wk]) = (qs, ks) else {
            return shape_err("attention_kv_sets", qs, ks, "q is [B, Lq, NH*dh], k and v [G, Lk, NH*dh]");
        };
        if k.shape() != v.shape() || w != wk || g == 0 || b % g != 0 || heads == 0 || w % heads != 0 {
            return shape_err(
                "attention_kv_sets",
                qs,
                ks,
                format!("G dividing B, k and v alike, widths equal and divisible by NH={heads}"),
            );
        }
        if grad_enabled() && [q, k, v].iter().any(|t| t.requires_grad()) {
            return Err(crate::Error::Invalid(
                "attention_kv_sets has no backward: call it under no_grad (inference)".into(),
            ));
        }
        let kv_layout = RowLayout { inner: b / g, outer_stride: lk * w, inner_stride: 0, row_stride: w };
        let spec = AttnSpec {
            batch: b,
            q_batch: b,
            heads,
            lq,
            lk,
            dh: w / heads,
            causal: false,
            dropout: 0.0,
            seed: 0,
            q_layout: RowLayout::contiguous(lq, w),
            o_layout: RowLayout::contiguous(lq, w),
            kv_layout,
        };
        let (o, _) = q.backend().attention(q.data(), k.data(), v.data(), &spec)?;
        Ok(Tensor::make(q.device(), o, vec![b, lq, w], None))
    }

    /// Mean squared error over all elements, shape `[1]`.
    pub fn mse(&self, target: &Tensor) -> Result<Tensor> {
        if self.shape() != target.shape() {
            return shape_err("mse", self.shape(), target.shape(), "prediction and target differ");
        }
        self.sub(target)?.square()?.mean_all()
    }
}

#[cfg(test)]
mod tests {
    use crate::autograd::Tensor;
    use crate::device::Device;
    use crate::rng::SplitMix64;

    /// The fused residual sub-layer equals dropout → add → layernorm: values and the
    /// gradients of x, a, γ and β, with and without dropout (same masks).
    #[test]
    fn residual_layernorm_equals_the_three_ops_it_fuses() {
        let dev = Device::cpu();
        let r = &mut SplitMix64(11);
        for (shape, p) in [(vec![3usize, 7, 20], 0.3f32), (vec![130, 64], 0.0), (vec![600, 64], 0.2)] {
            let leaf = |r: &mut SplitMix64| {
                let t = Tensor::randn(&shape, 1.0, r, &dev).unwrap();
                t.set_requires_grad(true);
                t
            };
            let (x, a) = (leaf(r), leaf(r));
            let d = *shape.last().unwrap();
            let (g, b) =
                (Tensor::randn(&[d], 1.0, r, &dev).unwrap(), Tensor::randn(&[d], 1.0, r, &dev).unwrap());
            g.set_requires_grad(true);
            b.set_requires_grad(true);
            let w = Tensor::randn(&shape, 1.0, r, &dev).unwrap();
            let run = |fused: bool| {
                for t in [&x, &a, &g, &b] {
                    t.zero_grad();
                }
                let y = if fused {
                    x.residual_layernorm(&a, &g, &b, 1e-5, p, 7).unwrap()
                } else {
                    x.add(&a.dropout(p, 7, true).unwrap()).unwrap().layernorm(&g, &b, 1e-5).unwrap()
                };
                y.mul(&w).unwrap().sum_all().unwrap().backward().unwrap();
                let mut v = vec![y.to_vec().unwrap()];
                v.extend([&x, &a, &g, &b].iter().map(|t| t.grad().unwrap().to_vec().unwrap()));
                v
            };
            let (fused, plain) = (run(true), run(false));
            for (k, (f, q)) in fused.iter().zip(&plain).enumerate() {
                let worst = f.iter().zip(q).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
                assert!(worst <= 1e-5, "{shape:?} p={p}: output {k} differs by {worst}");
            }
        }
    }
}
