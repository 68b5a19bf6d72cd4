//! Scalar definitions shared by the CPU kernels (and mirrored in WGSL): GELU with the
//! exact erf form PyTorch's `nn.GELU()` uses, via an erf with |error| < 1.5e-7.
use crate::backend::{BinaryOp, UnaryOp};

/// Abramowitz & Stegun 7.1.26.
#[inline]
pub fn erf(x: f32) -> f32 {
    let s = x.signum();
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let y = 1.0
        - (((((1.061_405_4 * t - 1.453_152_1) * t) + 1.421_413_8) * t - 0.284_496_74) * t + 0.254_829_6)
            * t
            * (-a * a).exp();
    s * y
}

#[inline]
pub fn unary(op: UnaryOp, x: f32) -> f32 {
    match op {
        UnaryOp::Affine(a, b) => a * x + b,
        UnaryOp::Relu => x.max(0.0),
        UnaryOp::Gelu => 0.5 * x * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2)),
        UnaryOp::Sqrt => x.sqrt(),
        UnaryOp::Exp => x.exp(),
        UnaryOp::Square => x * x,
    }
}

/// d unary(x) / dx.
#[inline]
pub fn unary_grad(op: UnaryOp, x: f32) -> f32 {
    match op {
        UnaryOp::Affine(a, _) => a,
        UnaryOp::Relu => {
            if x > 0.0 {
                1.0
            } else {
                0.0
            }
        }
        UnaryOp::Gelu => {
            let cdf = 0.5 * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2));
            let pdf = (-0.5 * x * x).exp() * 0.398_942_3;
            cdf + x * pdf
        }
        UnaryOp::Sqrt => 0.5 / x.sqrt(),
        UnaryOp::Exp => x.exp(),
        UnaryOp::Square => 2.0 * x,
    }
}

#[inline]
pub fn binary(op: BinaryOp, a: f32, b: f32) -> f32 {
    match op {
        BinaryOp::Add => a + b,
        BinaryOp::Sub => a - b,
        BinaryOp::Mul => a * b,
        BinaryOp::Div => a / b,
    }
}

/// WGSL switch codes; kept next to the definitions they select.
pub fn unary_code(op: UnaryOp) -> (u32, f32, f32) {
    match op {
        UnaryOp::Affine(a, b) => (0, a, b),
        UnaryOp::Relu => (1, 0.0, 0.0),
        UnaryOp::Gelu => (2, 0.0, 0.0),
        UnaryOp::Sqrt => (3, 0.0, 0.0),
        UnaryOp::Exp => (4, 0.0, 0.0),
        UnaryOp::Square => (5, 0.0, 0.0),
    }
}

pub fn binary_code(op: BinaryOp) -> u32 {
    match op {
        BinaryOp::Add => 0,
        BinaryOp::Sub => 1,
        BinaryOp::Mul => 2,
        BinaryOp::Div => 3,
    }
}
