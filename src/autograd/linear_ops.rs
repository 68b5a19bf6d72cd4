//! Linear layers as autograd ops: `act(x·Wᵀ + b)` with the bias and activation in the
//! matmul's epilogue, and the two-layer MLP `W₂·act(W₁x + b₁) + b₂` as one op whose
//! backward runs the activation's derivative inside the matmul that produces its
//! gradient. Both accumulate their input's gradient inside their dx matmul.
use super::tensor::{grad_enabled, same_device, Tensor};
use crate::backend::{MatmulSpec, UnaryOp};
use crate::error::{shape_err, Result};

impl Tensor {
    /// `x · Wᵀ + b` over the last axis: `x` is `[..., in]`, `w` is `[out, in]` (PyTorch's
    /// Linear layout), `b` is `[out]`. One matmul with the bias fused.
    pub fn linear(&self, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
        self.linear_act(w, b, None)
    }

    /// `gelu(x · Wᵀ + b)`: the activation runs in the matmul's epilogue.
    pub fn linear_gelu(&self, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
        self.linear_act(w, b, Some(UnaryOp::Gelu))
    }

    /// `relu(x · Wᵀ + b)`: the activation runs in the matmul's epilogue.
    pub fn linear_relu(&self, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
        self.linear_act(w, b, Some(UnaryOp::Relu))
    }

    /// Inference only (nothing records): `act(x · wt + b)` with the weight already
    /// transposed to `[in, out]` (see `nn::Linear::forward`).
    pub(crate) fn linear_inference(
        &self,
        wt: &Tensor,
        b: Option<&Tensor>,
        act: Option<UnaryOp>,
    ) -> Result<Tensor> {
        same_device("linear", self, wt)?;
        let (&inp, lead) = self.shape().split_last().unwrap_or((&0, &[]));
        if wt.shape().len() != 2 || wt.shape()[0] != inp {
            return shape_err("linear", self.shape(), wt.shape(), "x is [..., in], wt is [in, out]");
        }
        let out = wt.shape()[1];
        let spec = MatmulSpec::plain(lead.iter().product(), out, inp);
        let bias = b.map(|b| b.data());
        let data = match act {
            None => self.backend().matmul(self.data(), wt.data(), bias, &spec)?,
            Some(op) => self.backend().matmul_act(self.data(), wt.data(), bias, &spec, op, false)?.1,
        };
        let mut shape = lead.to_vec();
        shape.push(out);
        Ok(Tensor::make(self.device(), data, shape, None))
    }

    /// `act(x · Wᵀ + b)`; the tape records a linear node and an activation node, exactly
    /// as if the two ops had run one after the other.
    fn linear_act(&self, w: &Tensor, b: Option<&Tensor>, act: Option<UnaryOp>) -> Result<Tensor> {
        same_device("linear", self, w)?;
        let (&inp, lead) = self.shape().split_last().unwrap_or((&0, &[]));
        if w.shape().len() != 2 || w.shape()[1] != inp {
            return shape_err("linear", self.shape(), w.shape(), "x is [..., in], w is [out, in]");
        }
        let out = w.shape()[0];
        if let Some(b) = b {
            if b.shape() != [out] {
                return shape_err("linear", w.shape(), b.shape(), "bias must be [out]");
            }
        }
        let rows: usize = lead.iter().product();
        let spec = MatmulSpec { trans_b: true, ..MatmulSpec::plain(rows, out, inp) };
        let mut shape = lead.to_vec();
        shape.push(out);
        let mut inputs = vec![self, w];
        if let Some(b) = b {
            inputs.push(b);
        }
        let bias = b.map(|b| b.data());
        let (pre, data) = match act {
            None => (None, self.backend().matmul(self.data(), w.data(), bias, &spec)?),
            Some(op) => {
                let record = grad_enabled() && inputs.iter().any(|t| t.requires_grad());
                self.backend().matmul_act(self.data(), w.data(), bias, &spec, op, record)?
            }
        };
        let (x, wc, has_b) = (self.clone(), w.clone(), b.is_some());
        let backward = move |g: &Tensor, prev: Vec<Option<Tensor>>| {
            let g2 = g.reshape(&[rows, out])?;
            linear_grads(&g2, None, &x, &wc, has_b, prev)
        };
        match (act, pre) {
            (Some(op), Some(pre)) => {
                let pre = Tensor::from_op_accumulating("linear", pre, shape, &inputs, backward)?;
                let name = if op == UnaryOp::Relu { "relu" } else { "gelu" };
                pre.unary_output(op, name, data)
            }
            // Nothing records: the activation's output is all there is.
            (Some(_), None) => Ok(Tensor::make(self.device(), data, shape, None)),
            (None, _) => Tensor::from_op_accumulating("linear", data, shape, &inputs, backward),
        }
    }

    /// `act(x·W₁ᵀ + b₁)·W₂ᵀ + b₂` (`w1` `[hidden, in]`, `w2` `[out, hidden]`) as one
    /// recorded op: same values as two `linear`s around the activation; its backward
    /// fuses the activation's derivative into the matmul giving the hidden gradient.
    pub fn mlp(
        &self,
        w1: &Tensor,
        b1: Option<&Tensor>,
        w2: &Tensor,
        b2: Option<&Tensor>,
        act: UnaryOp,
    ) -> Result<Tensor> {
        same_device("mlp", self, w1)?;
        same_device("mlp", self, w2)?;
        let (&inp, lead) = self.shape().split_last().unwrap_or((&0, &[]));
        let ok = w1.shape().len() == 2
            && w2.shape().len() == 2
            && w1.shape()[1] == inp
            && w2.shape()[1] == w1.shape()[0]
            && b1.is_none_or(|b| b.shape() == [w1.shape()[0]])
            && b2.is_none_or(|b| b.shape() == [w2.shape()[0]]);
        if !ok {
            return shape_err(
                "mlp",
                w1.shape(),
                w2.shape(),
                "x [..., in], w1 [hidden, in], w2 [out, hidden], b [rows of w]",
            );
        }
        let (hidden, out) = (w1.shape()[0], w2.shape()[0]);
        let rows: usize = lead.iter().product();
        let be = self.backend();
        let spec1 = MatmulSpec { trans_b: true, ..MatmulSpec::plain(rows, hidden, inp) };
        let (pre, post) = be.matmul_act(self.data(), w1.data(), b1.map(|b| b.data()), &spec1, act, true)?;
        let spec2 = MatmulSpec { trans_b: true, ..MatmulSpec::plain(rows, out, hidden) };
        let y = be.matmul(&post, w2.data(), b2.map(|b| b.data()), &spec2)?;
        let mut shape = lead.to_vec();
        shape.push(out);
        let dev = self.device().clone();
        let post = Tensor::make(&dev, post, vec![rows, hidden], None);
        let pre = match pre {
            Some(pre) => Tensor::make(&dev, pre, vec![rows, hidden], None),
            None => return Err(crate::Error::Invalid("mlp: backend kept no pre-activation".into())),
        };
        let mut inputs = vec![self, w1, w2];
        inputs.extend(b1);
        inputs.extend(b2);
        let (x, w1c, w2c, has_b1, has_b2) =
            (self.clone(), w1.clone(), w2.clone(), b1.is_some(), b2.is_some());
        Tensor::from_op_accumulating("mlp", y, shape, &inputs, move |g, prev| {
            // prev: gradients so far of [x, w1, w2, b1?, b2?].
            let mut prev = prev.into_iter();
            let (px, pw1, pw2) = (prev.next().flatten(), prev.next().flatten(), prev.next().flatten());
            let pb1 = if has_b1 { prev.next().flatten() } else { None };
            let pb2 = if has_b2 { prev.next().flatten() } else { None };
            let g2 = g.reshape(&[rows, out])?;
            // Layer 2, then the hidden gradient with act' applied in the same matmul.
            let outer = linear_grads(&g2, Some((&pre, act)), &post, &w2c, has_b2, vec![None, pw2, pb2])?;
            let mut outer = outer.into_iter();
            let dpre = outer.next().flatten();
            let (dw2, db2) = (outer.next().flatten(), outer.next().flatten());
            let inner = match dpre {
                Some(dpre) => linear_grads(&dpre, None, &x, &w1c, has_b1, vec![px, pw1, pb1])?,
                None => vec![None, None, None],
            };
            let mut inner = inner.into_iter();
            let (dx, dw1, db1) = (inner.next().flatten(), inner.next().flatten(), inner.next().flatten());
            let mut gs = vec![dx, dw1, dw2];
            if has_b1 {
                gs.push(db1);
            }
            if has_b2 {
                gs.push(db2);
            }
            Ok(gs)
        })
    }
}

/// The gradients `[dx, dW, db]` of `y = x·Wᵀ + b` from `g` = dy `[rows, out]`, each added
/// to `prev` (the gradient accumulated so far; x's inside the dx matmul). With `act_pre =
/// (pre, act)` the input x is `act(pre)` and the first gradient returned is d pre, the
/// activation's derivative applied inside the dx matmul. Gradients of inputs that need
/// none (the data, a frozen layer) are not computed.
fn linear_grads(
    g: &Tensor,
    act_pre: Option<(&Tensor, UnaryOp)>,
    x: &Tensor,
    w: &Tensor,
    has_b: bool,
    prev: Vec<Option<Tensor>>,
) -> Result<Vec<Option<Tensor>>> {
    let (rows, out) = (g.shape()[0], g.shape()[1]);
    let inp = w.shape()[1];
    let dev = g.device();
    let be = g.backend();
    let mut prev = prev.into_iter();
    let dx_spec = MatmulSpec::plain(rows, inp, out);
    let want_dx = act_pre.is_some() || x.requires_grad();
    let dx = match (want_dx, act_pre, prev.next().flatten()) {
        (false, _, _) => None,
        (true, Some((pre, act)), _) => {
            Some(be.matmul_act_backward(g.data(), w.data(), &dx_spec, act, pre.data())?)
        }
        (true, None, None) => Some(be.matmul(g.data(), w.data(), None, &dx_spec)?),
        (true, None, Some(p)) => Some(be.matmul_acc(g.data(), w.data(), &dx_spec, p.data())?),
    };
    let x_shape = if act_pre.is_some() { vec![rows, inp] } else { x.shape().to_vec() };
    let dx = dx.map(|d| Tensor::make(dev, d, x_shape, None));
    let x2 = x.reshape(&[rows, inp])?;
    let plus = |t: Tensor, p: Option<Tensor>| match p {
        Some(p) => p.add(&t),
        None => Ok(t),
    };
    let mut gs = vec![dx];
    let want_params = w.requires_grad() || has_b;
    let (dw, db) = if want_params {
        be.linear_param_grads(g.data(), x2.data(), rows, inp, out, has_b)?
    } else {
        return Ok(vec![gs.remove(0), None, None]);
    };
    let pw = prev.next().flatten();
    gs.push(match w.requires_grad() {
        true => Some(plus(Tensor::make(dev, dw, vec![out, inp], None), pw)?),
        false => None,
    });
    gs.push(match db {
        Some(db) => Some(plus(Tensor::make(dev, db, vec![out], None), prev.next().flatten())?),
        None => None,
    });
    Ok(gs)
}
