//! VICReg (Bardes et al. 2022) as configured in ZLIK (docs/method.md step 2): invariance = MSE over
//! batch and features; variance = mean over features of relu(1 − sqrt(var + 1e-4)) with
//! the unbiased variance, summed over both branches; covariance = Σ off-diagonal C² / K
//! with C = XᶜᵀXᶜ/(N−1), summed over both branches.
use crate::autograd::Tensor;
use crate::error::{shape_err, Result};

#[derive(Clone, Copy, Debug)]
pub struct VicregWeights {
    pub invariance: f32,
    pub variance: f32,
    pub covariance: f32,
}

impl Default for VicregWeights {
    /// docs/method.md step 2 / the authors' config: 25 / 10 / 0.1.
    fn default() -> Self {
        Self { invariance: 25.0, variance: 10.0, covariance: 0.1 }
    }
}

/// The three terms (each `[1]`) and their weighted sum.
pub struct VicregTerms {
    pub invariance: Tensor,
    pub variance: Tensor,
    pub covariance: Tensor,
    pub total: Tensor,
}

/// Variance hinge of one branch `[N, K]`: mean_k relu(1 − std_k).
pub fn variance_term(z: &Tensor) -> Result<Tensor> {
    let n = z.shape()[0] as f32;
    let centred = z.sub(&z.sum_keepdim(0)?.scale(1.0 / n)?)?;
    let var = centred.square()?.sum(0)?.scale(1.0 / (n - 1.0))?;
    var.affine(1.0, 1e-4)?.sqrt()?.affine(-1.0, 1.0)?.relu()?.mean_all()
}

/// Covariance penalty of one branch `[N, K]`: (Σ C² − Σ diag(C)²) / K.
pub fn covariance_term(z: &Tensor) -> Result<Tensor> {
    let (n, k) = (z.shape()[0] as f32, z.shape()[1] as f32);
    let centred = z.sub(&z.sum_keepdim(0)?.scale(1.0 / n)?)?;
    let cov = centred.bmm(&centred, true, false)?.scale(1.0 / (n - 1.0))?;
    let diag = centred.square()?.sum(0)?.scale(1.0 / (n - 1.0))?;
    cov.square()?.sum_all()?.sub(&diag.square()?.sum_all()?)?.scale(1.0 / k)
}

pub fn vicreg(za: &Tensor, zb: &Tensor, w: VicregWeights) -> Result<VicregTerms> {
    if za.shape() != zb.shape() || za.shape().len() != 2 || za.shape()[0] < 2 {
        return shape_err("vicreg", za.shape(), zb.shape(), "two [N >= 2, K] embeddings");
    }
    let invariance = za.mse(zb)?;
    let variance = variance_term(za)?.add(&variance_term(zb)?)?;
    let covariance = covariance_term(za)?.add(&covariance_term(zb)?)?;
    let total = invariance
        .scale(w.invariance)?
        .add(&variance.scale(w.variance)?)?
        .add(&covariance.scale(w.covariance)?)?;
    Ok(VicregTerms { invariance, variance, covariance, total })
}
