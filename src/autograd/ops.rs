//! Arithmetic ops with their backward passes: broadcasting binary ops, pointwise maps,
//! reductions and matmul.
use super::tensor::{same_device, Tensor};
use crate::backend::{BinaryOp, MatmulSpec, UnaryOp};
use crate::error::{shape_err, Result};
use crate::shape::{broadcast_shapes, broadcast_view, reduced_dims, split_at_axis};

impl Tensor {
    fn binary(&self, other: &Tensor, op: BinaryOp, name: &'static str) -> Result<Tensor> {
        same_device(name, self, other)?;
        let Some(out) = broadcast_shapes(self.shape(), other.shape()) else {
            return shape_err(name, self.shape(), other.shape(), "shapes do not broadcast");
        };
        let av = broadcast_view(self.shape(), &out);
        let bv = broadcast_view(other.shape(), &out);
        let data = self.backend().binary(op, self.data(), &av, other.data(), &bv)?;
        let (a, b) = (self.clone(), other.clone());
        Tensor::from_op(name, data, out, &[self, other], move |g| {
            let (ga, gb) = match op {
                BinaryOp::Add => (g.clone(), g.clone()),
                BinaryOp::Sub => (g.clone(), g.scale(-1.0)?),
                BinaryOp::Mul => (g.mul(&b)?, g.mul(&a)?),
                BinaryOp::Div => {
                    let ga = g.div(&b)?;
                    // d(a/b)/db = -a/b²
                    let gb = ga.mul(&a)?.div(&b)?.scale(-1.0)?;
                    (ga, gb)
                }
            };
            Ok(vec![Some(ga.sum_to_shape(a.shape())?), Some(gb.sum_to_shape(b.shape())?)])
        })
    }

    pub fn add(&self, o: &Tensor) -> Result<Tensor> {
        self.binary(o, BinaryOp::Add, "add")
    }
    pub fn sub(&self, o: &Tensor) -> Result<Tensor> {
        self.binary(o, BinaryOp::Sub, "sub")
    }
    pub fn mul(&self, o: &Tensor) -> Result<Tensor> {
        self.binary(o, BinaryOp::Mul, "mul")
    }
    pub fn div(&self, o: &Tensor) -> Result<Tensor> {
        self.binary(o, BinaryOp::Div, "div")
    }

    fn unary(&self, op: UnaryOp, name: &'static str) -> Result<Tensor> {
        let data = self.backend().unary(op, self.data())?;
        self.unary_output(op, name, data)
    }

    /// Wrap `data` = `op(self)`, computed already, with `op`'s backward.
    pub(super) fn unary_output(
        &self,
        op: UnaryOp,
        name: &'static str,
        data: crate::backend::Storage,
    ) -> Result<Tensor> {
        let x = self.clone();
        Tensor::from_op(name, data, self.shape().to_vec(), &[self], move |g| {
            let dx = match op {
                UnaryOp::Affine(a, _) => g.scale(a)?,
                _ => {
                    let d = x.backend().unary_backward(op, x.data(), g.data())?;
                    Tensor::make(x.device(), d, x.shape().to_vec(), None)
                }
            };
            Ok(vec![Some(dx)])
        })
    }

    /// `a·x + b`.
    pub fn affine(&self, a: f32, b: f32) -> Result<Tensor> {
        self.unary(UnaryOp::Affine(a, b), "affine")
    }
    pub fn scale(&self, a: f32) -> Result<Tensor> {
        self.affine(a, 0.0)
    }
    pub fn relu(&self) -> Result<Tensor> {
        self.unary(UnaryOp::Relu, "relu")
    }
    /// Exact (erf) GELU, as `torch.nn.GELU()`.
    pub fn gelu(&self) -> Result<Tensor> {
        self.unary(UnaryOp::Gelu, "gelu")
    }
    pub fn sqrt(&self) -> Result<Tensor> {
        self.unary(UnaryOp::Sqrt, "sqrt")
    }
    pub fn exp(&self) -> Result<Tensor> {
        self.unary(UnaryOp::Exp, "exp")
    }
    pub fn square(&self) -> Result<Tensor> {
        self.unary(UnaryOp::Square, "square")
    }

    /// Sum over `axis`, keeping it as size 1.
    pub fn sum_keepdim(&self, axis: usize) -> Result<Tensor> {
        if axis >= self.shape().len() {
            return shape_err("sum", self.shape(), &[axis], "axis out of range");
        }
        let (outer, n, inner) = split_at_axis(self.shape(), axis);
        let data = self.backend().reduce_sum(self.data(), outer, n, inner)?;
        let mut shape = self.shape().to_vec();
        shape[axis] = 1;
        let in_shape = self.shape().to_vec();
        Tensor::from_op("sum", data, shape, &[self], move |g| Ok(vec![Some(g.expand(&in_shape)?)]))
    }

    /// Sum over `axis`, removing it.
    pub fn sum(&self, axis: usize) -> Result<Tensor> {
        let mut shape = self.shape().to_vec();
        shape.remove(axis);
        self.sum_keepdim(axis)?.reshape(&shape)
    }

    pub fn mean(&self, axis: usize) -> Result<Tensor> {
        let n = self.shape()[axis] as f32;
        self.sum(axis)?.scale(1.0 / n)
    }

    /// Sum of every element, shape `[1]`.
    pub fn sum_all(&self) -> Result<Tensor> {
        self.reshape(&[self.numel()])?.sum_keepdim(0)
    }

    pub fn mean_all(&self) -> Result<Tensor> {
        let n = self.numel() as f32;
        self.sum_all()?.scale(1.0 / n)
    }

    /// Sum a broadcast gradient back down to `shape`.
    pub fn sum_to_shape(&self, shape: &[usize]) -> Result<Tensor> {
        if self.shape() == shape {
            return Ok(self.clone());
        }
        let mut t = self.clone();
        for d in reduced_dims(shape, self.shape()) {
            t = t.sum_keepdim(d)?;
        }
        t.reshape(shape)
    }

    /// Broadcast to `shape` (numpy rules), materialised.
    pub fn expand(&self, shape: &[usize]) -> Result<Tensor> {
        if self.shape() == shape {
            return Ok(self.clone());
        }
        match broadcast_shapes(self.shape(), shape) {
            Some(s) if s == shape => {}
            _ => return shape_err("expand", self.shape(), shape, "cannot broadcast"),
        }
        let view = broadcast_view(self.shape(), shape);
        let data = self.backend().copy_view(self.data(), &view)?;
        let in_shape = self.shape().to_vec();
        Tensor::from_op("expand", data, shape.to_vec(), &[self], move |g| {
            Ok(vec![Some(g.sum_to_shape(&in_shape)?)])
        })
    }

    /// Batched matmul `[B, m, k] · [B, k, n]` (or 2-D), either side transposed in place.
    pub fn bmm(&self, other: &Tensor, trans_a: bool, trans_b: bool) -> Result<Tensor> {
        same_device("bmm", self, other)?;
        let (a, b) = (self.shape(), other.shape());
        let ok = a.len() == b.len() && (a.len() == 2 || (a.len() == 3 && a[0] == b[0]));
        if !ok {
            return shape_err("bmm", a, b, "need [m,k]·[k,n] or [B,m,k]·[B,k,n]");
        }
        let r = a.len();
        let batch = if r == 3 { a[0] } else { 1 };
        let (m, ka) = if trans_a { (a[r - 1], a[r - 2]) } else { (a[r - 2], a[r - 1]) };
        let (kb, n) = if trans_b { (b[r - 1], b[r - 2]) } else { (b[r - 2], b[r - 1]) };
        if ka != kb {
            return shape_err("bmm", a, b, format!("inner dims differ ({ka} vs {kb})"));
        }
        let spec = MatmulSpec {
            batch,
            m,
            n,
            k: ka,
            trans_a,
            trans_b,
            a_batch_stride: m * ka,
            b_batch_stride: ka * n,
        };
        self.matmul_spec(other, spec)
    }

    /// Matmul by explicit spec (used by `linear`, `bmm` and their backward passes).
    pub(crate) fn matmul_spec(&self, other: &Tensor, s: MatmulSpec) -> Result<Tensor> {
        let need_a = (s.batch - 1) * s.a_batch_stride + s.m * s.k;
        let need_b = (s.batch - 1) * s.b_batch_stride + s.k * s.n;
        if self.numel() < need_a || other.numel() < need_b {
            return shape_err("matmul", self.shape(), other.shape(), format!("too small for {s:?}"));
        }
        let data = self.backend().matmul(self.data(), other.data(), None, &s)?;
        let shape =
            if s.batch == 1 && self.shape().len() < 3 { vec![s.m, s.n] } else { vec![s.batch, s.m, s.n] };
        let (a, b) = (self.clone(), other.clone());
        Tensor::from_op("matmul", data, shape, &[self, other], move |g| {
            // C = op(A)·op(B):  d op(A) = dC·op(B)ᵀ,  d op(B) = op(A)ᵀ·dC; undo the op by
            // swapping operand order and transpose flags.
            let da = if !s.trans_a {
                g.matmul_spec(
                    &b,
                    MatmulSpec {
                        trans_a: false,
                        trans_b: !s.trans_b,
                        m: s.m,
                        n: s.k,
                        k: s.n,
                        a_batch_stride: s.m * s.n,
                        b_batch_stride: s.b_batch_stride,
                        ..s
                    },
                )?
            } else {
                b.matmul_spec(
                    g,
                    MatmulSpec {
                        trans_a: s.trans_b,
                        trans_b: true,
                        m: s.k,
                        n: s.m,
                        k: s.n,
                        a_batch_stride: s.b_batch_stride,
                        b_batch_stride: s.m * s.n,
                        ..s
                    },
                )?
            };
            let db = if !s.trans_b {
                a.matmul_spec(
                    g,
                    MatmulSpec {
                        trans_a: !s.trans_a,
                        trans_b: false,
                        m: s.k,
                        n: s.n,
                        k: s.m,
                        a_batch_stride: s.a_batch_stride,
                        b_batch_stride: s.m * s.n,
                        ..s
                    },
                )?
            } else {
                g.matmul_spec(
                    &a,
                    MatmulSpec {
                        trans_a: true,
                        trans_b: s.trans_a,
                        m: s.n,
                        n: s.k,
                        k: s.m,
                        a_batch_stride: s.m * s.n,
                        b_batch_stride: s.a_batch_stride,
                        ..s
                    },
                )?
            };
            Ok(vec![Some(fold_batch(da, &a, s.a_batch_stride)?), Some(fold_batch(db, &b, s.b_batch_stride)?)])
        })
    }
}

/// A batch stride of 0 means one matrix served every batch: sum its per-batch grads.
fn fold_batch(g: Tensor, like: &Tensor, stride: usize) -> Result<Tensor> {
    let g = if stride == 0 && g.shape().len() == 3 { g.sum(0)? } else { g };
    g.reshape(like.shape())
}
