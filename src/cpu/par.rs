//! Fresh outputs of the elementwise kernels, written once (no zero fill first) by loops
//! that vectorise: each task's loop runs inside pulp's runtime SIMD dispatch (the one
//! `gemm` uses), so it is compiled for AVX-512 or AVX2 where the CPU has them.
use rayon::prelude::*;
use std::mem::MaybeUninit;

/// Elements per parallel task: rayon's cost per task (~1 µs) stays small, and both
/// cores still share a `[5120, 64]` quick-config activation.
pub(crate) const CHUNK: usize = super::PAR_MIN / 2;

/// Run `f` compiled for the best SIMD level of this CPU. Pass `f` as
/// `#[inline(always)] || …`: a closure that is not inlined into pulp's target-feature
/// function is compiled for baseline x86-64 (SSE2) like any other code — measured: no
/// zmm instruction in any of our kernels until the attribute was there, and the quick
/// train step 198 → 165 ms once it was. Everything `f` calls must be
/// `#[inline(always)]` too (see `pointwise`).
#[inline(always)]
pub(crate) fn simd<R>(f: impl FnOnce() -> R) -> R {
    pulp::Arch::new().dispatch(f)
}

/// An `n`-element vector whose chunks `fill(start, chunk)` writes in parallel; `fill`
/// must write every element of its chunk (the callers below zip over it).
fn build(n: usize, fill: impl Fn(usize, &mut [MaybeUninit<f32>]) + Sync) -> Vec<f32> {
    let mut out = Vec::with_capacity(n);
    let spare = &mut out.spare_capacity_mut()[..n];
    if n >= super::PAR_MIN {
        spare.par_chunks_mut(CHUNK).enumerate().for_each(|(i, o)| {
            simd(
                #[inline(always)]
                || fill(i * CHUNK, o),
            )
        });
    } else {
        simd(
            #[inline(always)]
            || fill(0, spare),
        );
    }
    // SAFETY: each caller's `fill` writes every element of the chunk it is given.
    unsafe { out.set_len(n) };
    out
}

/// `out[i] = f(i, x[i])`.
pub(crate) fn map_indexed(x: &[f32], f: impl Fn(usize, f32) -> f32 + Sync) -> Vec<f32> {
    build(
        x.len(),
        #[inline(always)]
        |start, o| {
            for (j, (o, &v)) in o.iter_mut().zip(&x[start..]).enumerate() {
                o.write(f(start + j, v));
            }
        },
    )
}

/// `out[i] = f(x[i])`.
pub(crate) fn map(x: &[f32], f: impl Fn(f32) -> f32 + Sync) -> Vec<f32> {
    build(
        x.len(),
        #[inline(always)]
        |start, o| {
            for (o, &v) in o.iter_mut().zip(&x[start..]) {
                o.write(f(v));
            }
        },
    )
}

/// `out[i] = f(x[i], y[i])` over the shorter of the two.
pub(crate) fn zip_map(x: &[f32], y: &[f32], f: impl Fn(f32, f32) -> f32 + Sync) -> Vec<f32> {
    build(
        x.len().min(y.len()),
        #[inline(always)]
        |start, o| {
            for ((o, &a), &b) in o.iter_mut().zip(&x[start..]).zip(&y[start..]) {
                o.write(f(a, b));
            }
        },
    )
}

/// Sixteen partial sums folded as a tree: the fixed-order reduction that vectorises
/// (a plain `iter().sum()` of f32 is one dependent add per element).
#[inline(always)]
fn fold16(mut acc: [f32; 16]) -> f32 {
    let mut w = 8;
    while w > 0 {
        for l in 0..w {
            acc[l] += acc[l + w];
        }
        w /= 2;
    }
    acc[0]
}

/// Σ f(a_i, b_i) over two equal-length slices, 16 lanes at a time.
#[inline(always)]
pub(crate) fn lane_sum2(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32) -> f32 {
    let mut acc = [0.0f32; 16];
    let (ac, bc) = (a.chunks_exact(16), b.chunks_exact(16));
    let tail: f32 = ac.remainder().iter().zip(bc.remainder()).map(|(&x, &y)| f(x, y)).sum();
    for (x, y) in ac.zip(bc) {
        for l in 0..16 {
            acc[l] += f(x[l], y[l]);
        }
    }
    fold16(acc) + tail
}

/// Σ a_i·b_i.
#[inline(always)]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    lane_sum2(a, b, |x, y| x * y)
}

/// Σ f(a_i).
#[inline(always)]
pub(crate) fn lane_sum(a: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    lane_sum2(a, a, |x, _| f(x))
}

/// Task scratch that owns whole cache lines: its first element starts a 64-byte line
/// and its last line holds nothing else. Two workers' scratch allocated at the same
/// moment otherwise lands side by side in malloc's one arena (`tune_allocator`), and
/// every write to a shared line bounces it between the cores (measured, 12 alternating
/// rounds: the quick planning call 12.64 ms with unlined scratch, 12.23 lined;
/// benches/README.md, 2026-12-23).
pub(crate) struct Lines {
    buf: Vec<f32>,
    start: usize,
    len: usize,
}

impl Lines {
    const LANES: usize = 16; // f32s per 64-byte line

    pub(crate) fn new(len: usize, value: f32) -> Self {
        let padded = len.div_ceil(Self::LANES) * Self::LANES;
        let buf = vec![value; padded + Self::LANES - 1];
        let start = buf.as_ptr().align_offset(64).min(Self::LANES - 1);
        Lines { buf, start, len }
    }
}

impl std::ops::Deref for Lines {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.buf[self.start..][..self.len]
    }
}

impl std::ops::DerefMut for Lines {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.buf[self.start..][..self.len]
    }
}

#[cfg(test)]
mod tests {
    use super::Lines;

    #[test]
    fn lines_start_a_cache_line_and_hold_their_value() {
        for len in [1, 3, 15, 16, 17, 100, 640] {
            let mut l = Lines::new(len, 1.5);
            assert_eq!(l.as_ptr() as usize % 64, 0, "len {len}");
            assert_eq!(l.len(), len);
            assert!(l.iter().all(|&x| x == 1.5));
            // The last line used lies inside the allocation: nothing else shares it.
            let end = l.as_ptr() as usize + len.div_ceil(16) * 64;
            assert!(end <= l.buf.as_ptr() as usize + l.buf.len() * 4, "len {len}");
            l[len - 1] = 2.0;
            assert_eq!(l[len - 1], 2.0);
        }
    }
}
