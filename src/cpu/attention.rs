//! Fused multi-head attention, flash-attention style: the forward pass keeps only the
//! per-row log-sum-exp; the backward pass recomputes the probabilities from it, and the
//! dropout mask from the counter-based RNG, so no `[lq, lk]` tensor outlives a call.
//!
//! Each (batch, head) pair is a handful of small matrix products on a scratch score
//! matrix: `S = QKᵀ·scale`, `O = P̃V` forward; `dP̃ = dO·Vᵀ`, `dV = P̃ᵀdO`, `dQ = dS·K`,
//! `dK = dSᵀQ` backward (P̃ = P with dropout applied). Long sequences (VICReg's 200
//! steps) run them on `gemm`; TSA's 3–10 segments on loops that vectorise over the head
//! width (`mm`), where a gemm call would cost more than the product.
use super::par::{dot, simd, Lines};
use super::pointwise::exp;
use crate::backend::{AttnSpec, RowLayout};
use crate::rng::uniform;
use rayon::prelude::*;

/// Flat index of the (b, h, i, j) attention weight: the RNG counter for its dropout mask.
#[inline]
pub fn weight_index(s: &AttnSpec, b: usize, h: usize, i: usize, j: usize) -> u32 {
    ((((b * s.heads + h) * s.lq + i) * s.lk) + j) as u32
}

#[inline(always)]
fn visible(s: &AttnSpec, i: usize, j: usize) -> bool {
    !s.causal || j + s.lq <= i + s.lk
}

/// m·n·k above which a product goes to gemm.
const GEMM_MIN: usize = 1 << 15;

/// A strided matrix operand: element (r, c) at `off + r·rs + c·cs`.
#[derive(Clone, Copy)]
struct Mat<'a> {
    data: &'a [f32],
    off: usize,
    rs: usize,
    cs: usize,
}

/// `C = scale · A·B` with `(m, n, k)`: `A` m×k, `B` k×n, `C` m×n at `c[off + i·ldc + j]`.
#[inline(always)]
fn mm((m, n, k): (usize, usize, usize), a: Mat, b: Mat, c: &mut [f32], off: usize, ldc: usize, scale: f32) {
    if m * n * k >= GEMM_MIN {
        // SAFETY: every index the strides reach lies inside the slices (the callers build
        // them from the spec's shapes), and `c` is exclusively borrowed.
        unsafe {
            gemm::gemm(
                m,
                n,
                k,
                c.as_mut_ptr().add(off),
                1,
                ldc as isize,
                false,
                a.data.as_ptr().add(a.off),
                a.cs as isize,
                a.rs as isize,
                b.data.as_ptr().add(b.off),
                b.cs as isize,
                b.rs as isize,
                1.0,
                scale,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
        return;
    }
    if b.cs == 1 {
        // Rows of B are contiguous: C_i += Σ_d A_id · B_d (axpy over the row).
        for i in 0..m {
            let ci = &mut c[off + i * ldc..][..n];
            ci.fill(0.0);
            for d in 0..k {
                let w = scale * a.data[a.off + i * a.rs + d * a.cs];
                if w != 0.0 {
                    let bd = &b.data[b.off + d * b.rs..][..n];
                    ci.iter_mut().zip(bd).for_each(|(c, b)| *c += w * b);
                }
            }
        }
    } else {
        // Columns of B contiguous (B = Xᵀ), rows of A contiguous: dot products.
        for i in 0..m {
            let ai = &a.data[a.off + i * a.rs..][..k];
            for j in 0..n {
                let v = scale * dot(ai, &b.data[b.off + j * b.cs..][..k]);
                c[off + i * ldc + j] = v;
            }
        }
    }
}

/// Dropout multipliers of row `i` of head (b, h): `keep[j]` is 0 or 1/(1−p).
#[inline(always)]
fn keep_row(s: &AttnSpec, b: usize, h: usize, i: usize, keep: &mut [f32]) {
    let scale = 1.0 / (1.0 - s.dropout);
    let base = weight_index(s, b, h, i, 0);
    for (j, k) in keep.iter_mut().enumerate() {
        *k = if uniform(s.seed, base + j as u32) >= s.dropout { scale } else { 0.0 };
    }
}

/// Head `h` of entry `b` of an operand laid out by `l` (rows `l.row(b, i)`), as an
/// `len × dh` matrix; its transpose.
fn head<'a>(x: &'a [f32], l: &RowLayout, s: &AttnSpec, b: usize, h: usize) -> Mat<'a> {
    Mat { data: x, off: l.row(b, 0) + h * s.dh, rs: l.row_stride, cs: 1 }
}

fn head_t<'a>(x: &'a [f32], l: &RowLayout, s: &AttnSpec, b: usize, h: usize) -> Mat<'a> {
    let m = head(x, l, s, b, h);
    Mat { rs: 1, cs: m.rs, ..m }
}

/// The output buffer, written through a raw pointer by parallel tasks that each own a
/// disjoint set of its rows (entries' rows interleave in TSA's channel layout, so no
/// `par_chunks_mut` split matches them).
struct RowSink(*mut f32);
// SAFETY: tasks write disjoint rows (`forward` checks the layout is a bijection).
unsafe impl Sync for RowSink {}

impl RowSink {
    /// A method, not a field access: closures then capture the whole (Sync) sink.
    fn at(&self, i: usize) -> *mut f32 {
        self.0.wrapping_add(i)
    }
}

/// Whether `l` puts the `entries·len` rows of width `w` on distinct rows covering
/// `[0, entries·len·w)`: the contiguous layout, or an interleaved one whose inner count
/// divides the entries.
fn covers_once(l: &RowLayout, entries: usize, len: usize, w: usize) -> bool {
    *l == RowLayout::contiguous(len, w)
        || (l.inner > 0 && entries % l.inner == 0 && *l == RowLayout::interleaved(len, l.inner, w))
}

/// Inputs are read where their layouts say. Each entry's output rows are made in task
/// scratch and written once, in parallel, where the output layout puts them: no zero
/// fill and no serial scatter afterwards (that scatter was a whole pass over TSA's
/// `[B·D·L, d]` receiver output on one core).
pub fn forward(q: &[f32], k: &[f32], v: &[f32], s: &AttnSpec) -> (Vec<f32>, Vec<f32>) {
    let (hd, dh, lq, lk) = (s.heads * s.dh, s.dh, s.lq, s.lk);
    let n = s.batch * lq * hd;
    let direct = covers_once(&s.o_layout, s.batch, lq, hd);
    let dest = if direct { s.o_layout } else { RowLayout::contiguous(lq, hd) };
    let mut o: Vec<f32> = Vec::with_capacity(n);
    let sink = RowSink(o.as_mut_ptr());
    let mut lse = vec![0.0f32; s.batch * s.heads * lq];
    let scale = s.scale();
    // Scratch per rayon task, not per entry: an entry of TSA's attention is a few
    // hundred multiply-adds, and its allocations showed in the profile.
    let scratch = || (Lines::new(lq * lk, 0.0), Lines::new(lk, 1.0), Lines::new(lq * hd, 0.0));
    lse.par_chunks_mut(s.heads * lq).enumerate().for_each_init(scratch, |(p, keep, ob), (b, lb)| {
        simd(
            #[inline(always)]
            || {
                for h in 0..s.heads {
                    let qh = head(q, &s.q_layout, s, b % s.q_batch, h);
                    mm((lq, lk, dh), qh, head_t(k, &s.kv_layout, s, b, h), p, 0, lk, scale);
                    for i in 0..lq {
                        let row = &mut p[i * lk..][..lk];
                        if s.causal {
                            row.iter_mut().enumerate().filter(|(j, _)| !visible(s, i, *j)).for_each(
                                |(_, x)| {
                                    *x = f32::NEG_INFINITY;
                                },
                            );
                        }
                        let m = row.iter().fold(f32::NEG_INFINITY, |a, &x| a.max(x));
                        if m == f32::NEG_INFINITY {
                            lb[h * lq + i] = 0.0; // a fully masked row attends to nothing
                            row.fill(0.0);
                            continue;
                        }
                        row.iter_mut().for_each(|x| *x = exp(*x - m));
                        let sum: f32 = row.iter().sum();
                        lb[h * lq + i] = m + sum.ln();
                        let inv = 1.0 / sum;
                        if s.dropout > 0.0 {
                            keep_row(s, b, h, i, keep);
                            row.iter_mut().zip(keep.iter()).for_each(|(x, k)| *x *= inv * k);
                        } else {
                            row.iter_mut().for_each(|x| *x *= inv);
                        }
                    }
                    let pm = Mat { data: p, off: 0, rs: lk, cs: 1 };
                    mm((lq, dh, lk), pm, head(v, &s.kv_layout, s, b, h), ob, h * dh, hd, 1.0);
                }
                for (i, row) in ob.chunks_exact(hd).enumerate() {
                    // SAFETY: `dest` maps (b, i) to distinct rows of `n` elements
                    // (`covers_once`, or the contiguous layout), so the row lies in
                    // the buffer's capacity and no other task writes it.
                    unsafe { std::ptr::copy_nonoverlapping(row.as_ptr(), sink.at(dest.row(b, i)), hd) };
                }
            },
        )
    });
    // SAFETY: every row of the n elements was written above.
    unsafe { o.set_len(n) };
    if direct {
        (o, lse)
    } else {
        (to_layout(o, &s.o_layout, s.batch, lq, hd), lse)
    }
}

pub fn backward(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    o: &[f32],
    lse: &[f32],
    dout: &[f32],
    s: &AttnSpec,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let (hd, dh, lq, lk) = (s.heads * s.dh, s.dh, s.lq, s.lk);
    let scale = s.scale();
    // dQ per batch entry; summed over the entries sharing a query set at the end.
    let mut dq = vec![0.0f32; s.batch * lq * hd];
    let mut dk = vec![0.0f32; k.len()];
    let mut dv = vec![0.0f32; v.len()];
    dq.par_chunks_mut(lq * hd)
        .zip(dk.par_chunks_mut(lk * hd))
        .zip(dv.par_chunks_mut(lk * hd))
        .enumerate()
        .for_each(|(b, ((dqb, dkb), dvb))| {
            simd(
                #[inline(always)]
                || {
                    let mut p = vec![0.0f32; lq * lk];
                    let mut dp = vec![0.0f32; lq * lk];
                    let mut keep = vec![1.0f32; lk];
                    for h in 0..s.heads {
                        let qh = head(q, &s.q_layout, s, b % s.q_batch, h);
                        let kh = head(k, &s.kv_layout, s, b, h);
                        let doh = head(dout, &s.o_layout, s, b, h);
                        // P from the stored log-sum-exp; dP̃ = dO·Vᵀ.
                        mm((lq, lk, dh), qh, head_t(k, &s.kv_layout, s, b, h), &mut p, 0, lk, scale);
                        mm((lq, lk, dh), doh, head_t(v, &s.kv_layout, s, b, h), &mut dp, 0, lk, 1.0);
                        for i in 0..lq {
                            let l = lse[(b * s.heads + h) * lq + i];
                            let at = s.o_layout.row(b, i) + h * dh;
                            // D_i = dO_i · O_i equals Σ_j P_ij·M_ij·dP_ij even with dropout.
                            let d_i = dot(&dout[at..][..dh], &o[at..][..dh]);
                            let (row, drow) = (&mut p[i * lk..][..lk], &mut dp[i * lk..][..lk]);
                            if s.dropout > 0.0 {
                                keep_row(s, b, h, i, &mut keep);
                            }
                            for j in 0..lk {
                                let pij = if visible(s, i, j) { exp(row[j] - l) } else { 0.0 };
                                let mj = if s.dropout > 0.0 { keep[j] } else { 1.0 };
                                // dS (scaled) into dp; P̃ = P·M into p for dV.
                                drow[j] = pij * (mj * drow[j] - d_i) * scale;
                                row[j] = pij * mj;
                            }
                        }
                        let (pm, dsm) = (
                            Mat { data: &p, off: 0, rs: lk, cs: 1 },
                            Mat { data: &dp, off: 0, rs: lk, cs: 1 },
                        );
                        let (pt, dst) = (Mat { rs: 1, cs: lk, ..pm }, Mat { rs: 1, cs: lk, ..dsm });
                        mm((lk, dh, lq), pt, doh, dvb, h * dh, hd, 1.0);
                        mm((lq, dh, lk), dsm, kh, dqb, h * dh, hd, 1.0);
                        mm((lk, dh, lq), dst, qh, dkb, h * dh, hd, 1.0);
                    }
                },
            )
        });
    if s.q_batch < s.batch {
        let set = lq * hd;
        let mut shared = dq[..s.q_batch * set].to_vec();
        for (b, chunk) in dq.chunks(set).enumerate().skip(s.q_batch) {
            let dst = &mut shared[(b % s.q_batch) * set..][..set];
            dst.iter_mut().zip(chunk).for_each(|(d, x)| *d += x);
        }
        dq = shared;
    }
    (
        to_layout(dq, &s.q_layout, s.q_batch, lq, hd),
        to_layout(dk, &s.kv_layout, s.batch, lk, hd),
        to_layout(dv, &s.kv_layout, s.batch, lk, hd),
    )
}

/// `x` as `[entries, len, width]` rows moved to where layout `l` puts them (identity
/// for the contiguous layout), in parallel when `l` covers the buffer once.
fn to_layout(x: Vec<f32>, l: &RowLayout, entries: usize, len: usize, width: usize) -> Vec<f32> {
    if *l == RowLayout::contiguous(len, width) || x.is_empty() {
        return x;
    }
    if !covers_once(l, entries, len, width) {
        let mut out = vec![0.0f32; x.len()];
        for b in 0..entries {
            for i in 0..len {
                out[l.row(b, i)..][..width].copy_from_slice(&x[(b * len + i) * width..][..width]);
            }
        }
        return out;
    }
    let mut out: Vec<f32> = Vec::with_capacity(x.len());
    let sink = RowSink(out.as_mut_ptr());
    x.par_chunks(len * width).enumerate().for_each(|(b, rows)| {
        for (i, row) in rows.chunks_exact(width).enumerate() {
            // SAFETY: `covers_once`: distinct rows inside the buffer, one writer each.
            unsafe { std::ptr::copy_nonoverlapping(row.as_ptr(), sink.at(l.row(b, i)), width) };
        }
    });
    // SAFETY: the layout covers all `x.len()` elements, each written above.
    unsafe { out.set_len(x.len()) };
    out
}
