//! Scalar definitions shared by the CPU kernels (and mirrored in WGSL): GELU with the
//! exact erf form PyTorch's `nn.GELU()` uses, via an erf with |error| < 1.5e-7.
//!
//! Everything here is branch-free straight-line code marked `#[inline(always)]`, so a
//! loop over it vectorises (libm's `expf` is an opaque call per element: 7 % of a
//! training step and most of GELU's cost before this).
use crate::backend::{BinaryOp, UnaryOp};

/// e^x in f32: x = n·ln2 + r with |r| ≤ ln2/2, e^r by Cephes' degree-7 polynomial,
/// 2^n through the exponent bits (as 2^(n−1)·2, so n = 128 still fits). Relative error
/// ≤ 2 ulp from −86.6 to 88.7; below −86.6 (e^x < 2.6e−38, the edge of f32's normal
/// range) it returns 0, so e^−∞ = 0; +∞ above 88.72; NaN stays NaN.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so n·LN2_HI is exact for |n| < 2^9 (Cody & Waite).
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Round to nearest by adding 1.5·2^23 (valid for |v| < 2^22; no SSE4.1 needed).
    const ROUND: f32 = 12_582_912.0;
    let xc = x.clamp(-86.6, 88.8);
    let shifted = xc * LOG2E + ROUND;
    let n = shifted - ROUND;
    // n as an integer, read from the mantissa of `shifted` (ROUND's bits + n): a float
    // to int cast (`n as i32`, saturating) kept the whole loop scalar, 2.5 ns per value.
    let n_int = shifted.to_bits() as i32 - ROUND.to_bits() as i32;
    let r = xc - n * LN2_HI - n * LN2_LO;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let y = (p * r * r + r + 1.0) * f32::from_bits(((n_int + 126) as u32) << 23) * 2.0;
    let y = if x < -86.6 { 0.0 } else { y };
    if x > 88.722_83 {
        f32::INFINITY
    } else {
        y
    }
}

/// Abramowitz & Stegun 7.1.26.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let y = 1.0
        - (((((1.061_405_4 * t - 1.453_152_1) * t) + 1.421_413_8) * t - 0.284_496_74) * t + 0.254_829_6)
            * t
            * exp(-a * a);
    y.copysign(x)
}

#[inline(always)]
pub fn unary(op: UnaryOp, x: f32) -> f32 {
    match op {
        UnaryOp::Affine(a, b) => a * x + b,
        UnaryOp::Relu => x.max(0.0),
        UnaryOp::Gelu => 0.5 * x * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2)),
        UnaryOp::Sqrt => x.sqrt(),
        UnaryOp::Exp => exp(x),
        UnaryOp::Square => x * x,
    }
}

/// d unary(x) / dx.
#[inline(always)]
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
            let pdf = exp(-0.5 * x * x) * 0.398_942_3;
            cdf + x * pdf
        }
        UnaryOp::Sqrt => 0.5 / x.sqrt(),
        UnaryOp::Exp => exp(x),
        UnaryOp::Square => 2.0 * x,
    }
}

#[inline(always)]
pub fn binary(op: BinaryOp, a: f32, b: f32) -> f32 {
    match op {
        BinaryOp::Add => a + b,
        BinaryOp::Sub => a - b,
        BinaryOp::Mul => a * b,
        BinaryOp::Div => a / b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Our vectorisable exp against f64's over the whole finite range, and its edges.
    #[test]
    fn exp_is_within_a_few_ulp_and_handles_the_edges() {
        let mut worst = (0.0f64, 0.0f32);
        let mut x = -86.6f32;
        while x < 88.72 {
            let r = (x as f64).exp();
            let e = ((exp(x) as f64 - r) / r).abs();
            if e > worst.0 {
                worst = (e, x);
            }
            x += 0.000_731;
        }
        // 2 ulp of f32 is 2.4e-7 relative.
        assert!(worst.0 < 2.5e-7, "worst relative error {:e} at x = {}", worst.0, worst.1);
        assert_eq!(exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp(-1000.0), 0.0);
        assert_eq!(exp(-86.7), 0.0);
        assert!(exp(88.72).is_finite() && exp(88.73) == f32::INFINITY);
        assert_eq!(exp(f32::INFINITY), f32::INFINITY);
        assert!(exp(f32::NAN).is_nan());
        assert_eq!(exp(0.0), 1.0);
        // erf keeps A&S 7.1.26's bound with it.
        for i in -400..=400 {
            let x = i as f32 * 0.01;
            let r = libm_erf(x as f64);
            assert!((erf(x) as f64 - r).abs() < 3e-7, "erf({x}) = {} vs {r}", erf(x));
        }
    }

    /// erf by its Taylor series (|x| ≤ 4 here, f64 with enough terms).
    fn libm_erf(x: f64) -> f64 {
        let (mut term, mut sum, mut n) = (x, x, 0.0);
        while term.abs() > 1e-17 * sum.abs().max(1e-300) {
            n += 1.0;
            term *= -x * x / n;
            sum += term / (2.0 * n + 1.0);
        }
        sum * 2.0 / std::f64::consts::PI.sqrt()
    }
}
