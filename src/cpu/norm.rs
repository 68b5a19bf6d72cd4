//! Row-wise kernels: axis sums, softmax, LayerNorm (over the last axis) and BatchNorm1d
//! (over the batch axis of `[n, c]`), forward and backward side by side.
use super::par::lane_sum;
use rayon::prelude::*;
use std::mem::MaybeUninit;

/// Below this many `outer` blocks a big sum is split over `n` in fixed chunks. A shape
/// constant, not the thread count: the summation order, and so every bit of the result,
/// is the same on any machine (a study on Ray equals `zlik reproduce`, README "Running a
/// study on a cluster"); it was `outer < threads`, which made ZLIK's quick training
/// differ at 1 and 2 threads from step 200 on.
const SPLIT_BELOW_OUTER: usize = 8;

/// Sum `[outer, n, inner]` over `n`, accumulating in f64 (full-tensor sums — losses,
/// norms — run over ~1e6 terms). Rows of `inner` values are added whole, so memory is
/// read in order; a few big `outer` blocks are each split over `n` in fixed chunks.
pub fn reduce_sum(x: &[f32], outer: usize, n: usize, inner: usize) -> Vec<f32> {
    let add_rows = |acc: &mut [f64], block: &[f32], rows: std::ops::Range<usize>| {
        for r in rows {
            acc.iter_mut().zip(&block[r * inner..(r + 1) * inner]).for_each(|(a, v)| *a += *v as f64);
        }
    };
    let to_f32 = |acc: Vec<f64>| acc.into_iter().map(|v| v as f32).collect::<Vec<f32>>();
    if outer >= SPLIT_BELOW_OUTER || n * inner < super::PAR_MIN {
        let mut out = vec![0.0f32; outer * inner];
        out.par_chunks_mut(inner.max(1))
            .enumerate()
            .with_min_len((super::PAR_MIN / (n * inner).max(1)).max(1))
            .for_each(|(i, o)| {
                let mut acc = vec![0.0f64; inner];
                add_rows(&mut acc, &x[i * n * inner..(i + 1) * n * inner], 0..n);
                o.iter_mut().zip(acc).for_each(|(o, a)| *o = a as f32);
            });
        return out;
    }
    (0..outer)
        .flat_map(|i| {
            let block = &x[i * n * inner..(i + 1) * n * inner];
            let chunk = (super::PAR_MIN / inner.max(1)).max(1);
            // Fixed chunks and an in-order combine: the same sum on every run and any
            // thread count (rayon's fold/reduce tree depends on work stealing).
            let parts: Vec<Vec<f64>> = (0..n.div_ceil(chunk))
                .into_par_iter()
                .map(|c| {
                    let mut acc = vec![0.0f64; inner];
                    add_rows(&mut acc, block, c * chunk..((c + 1) * chunk).min(n));
                    acc
                })
                .collect();
            let mut acc = vec![0.0f64; inner];
            for p in parts {
                acc.iter_mut().zip(p).for_each(|(x, y)| *x += y);
            }
            to_f32(acc)
        })
        .collect()
}

/// Softmax of each row of `cols` values, its maximum subtracted first.
pub fn softmax(x: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut y = vec![0.0; rows * cols];
    let cols = cols.max(1);
    // Blocks of rows (attention-score rows are 3–25 long), each a vectorised loop.
    let rows_per = (super::PAR_MIN / cols).max(1);
    y.par_chunks_mut(rows_per * cols).enumerate().for_each(|(blk, yb)| {
        super::par::simd(
            #[inline(always)]
            || {
                for (r, yr) in yb.chunks_mut(cols).enumerate() {
                    let xr = &x[(blk * rows_per + r) * cols..][..cols];
                    let m = xr.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
                    yr.iter_mut().zip(xr).for_each(|(o, &v)| *o = super::pointwise::exp(v - m));
                    let inv = 1.0 / yr.iter().sum::<f32>();
                    yr.iter_mut().for_each(|o| *o *= inv);
                }
            },
        )
    });
    y
}

/// dx = y ∘ (dy − Σ dy∘y).
pub fn softmax_backward(y: &[f32], dy: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut dx = vec![0.0; rows * cols];
    dx.par_chunks_mut(cols.max(1)).enumerate().for_each(|(r, dxr)| {
        let (yr, dyr) = (&y[r * cols..(r + 1) * cols], &dy[r * cols..(r + 1) * cols]);
        let dot: f32 = yr.iter().zip(dyr).map(|(a, b)| a * b).sum();
        for i in 0..cols {
            dxr[i] = yr[i] * (dyr[i] - dot);
        }
    });
    dx
}

/// LayerNorm of one row `s` into `y` (biased variance, as `torch.nn.LayerNorm`);
/// returns (mean, rstd). The sums run in 16 lanes (`par::lane_sum`).
#[inline(always)]
fn ln_row(s: &[f32], y: &mut [MaybeUninit<f32>], g: &[f32], b: &[f32], eps: f32) -> (f32, f32) {
    let n = s.len() as f32;
    let m = lane_sum(s, |v| v) / n;
    let var = lane_sum(s, |v| (v - m) * (v - m)) / n;
    let rs = 1.0 / (var + eps).sqrt();
    for (((y, &s), &g), &b) in y.iter_mut().zip(s).zip(g).zip(b) {
        y.write((s - m) * rs * g + b);
    }
    (m, rs)
}

/// `n` floats to be written before they are read: LayerNorm outputs skip the zero fill
/// (13 % of a quick planning call was memset of fresh `[B·D·L, d]` outputs).
fn uninit(n: usize) -> Vec<MaybeUninit<f32>> {
    let mut v = Vec::with_capacity(n);
    // SAFETY: MaybeUninit<f32> needs no initialisation.
    unsafe { v.set_len(n) };
    v
}

/// # Safety
/// Every element of `v` has been written.
unsafe fn init(v: Vec<MaybeUninit<f32>>) -> Vec<f32> {
    let mut v = std::mem::ManuallyDrop::new(v);
    // SAFETY: same allocation, length and capacity; MaybeUninit<f32> has f32's layout,
    // and the caller vouches that every element is initialised.
    unsafe { Vec::from_raw_parts(v.as_mut_ptr().cast::<f32>(), v.len(), v.capacity()) }
}

/// A row's LayerNorm statistics and its offset in the flat tensor (the RNG counter base).
#[derive(Clone, Copy)]
struct RowStats {
    mean: f32,
    rstd: f32,
    at: usize,
}

/// A LayerNorm forward's input and per-row statistics, as the backward reads them.
#[derive(Clone, Copy)]
pub struct Saved<'a> {
    pub x: &'a [f32],
    pub mean: &'a [f32],
    pub rstd: &'a [f32],
}

/// Two scratch rows of a row backward: x̂ and dx̂ = dy∘γ.
struct Scratch {
    xhat: Vec<f32>,
    dxhat: Vec<f32>,
}

/// The LayerNorm backward of one row (`dx`), and `da = dx ∘ mask` when `masked` gives
/// the branch's output and `(p, seed)`.
#[inline(always)]
fn ln_row_backward(
    x: &[f32],
    dy: &[f32],
    g: &[f32],
    r: RowStats,
    dx: &mut [f32],
    masked: Option<(&mut [f32], (f32, u32))>,
    scratch: &mut Scratch,
) {
    let Scratch { xhat, dxhat } = scratch;
    let cols = x.len() as f32;
    for (((h, d), &x), (&dy, &g)) in xhat.iter_mut().zip(dxhat.iter_mut()).zip(x).zip(dy.iter().zip(g)) {
        *h = (x - r.mean) * r.rstd;
        *d = dy * g;
    }
    let a = lane_sum(dxhat, |v| v) / cols;
    let bsum = super::par::dot(dxhat, xhat) / cols;
    for ((o, &d), &h) in dx.iter_mut().zip(dxhat.iter()).zip(xhat.iter()) {
        *o = r.rstd * (d - a - h * bsum);
    }
    if let Some((da, (p, seed))) = masked {
        let keep = 1.0 / (1.0 - p);
        for (i, (o, &d)) in da.iter_mut().zip(dx.iter()).enumerate() {
            *o = if crate::rng::uniform(seed, (r.at + i) as u32) >= p { d * keep } else { 0.0 };
        }
    }
}

/// Rows per parallel task for row kernels over `cols`-wide rows.
fn rows_per_task(cols: usize) -> usize {
    (super::PAR_MIN / cols.max(1)).max(1)
}

/// `y = LayerNorm(x)` over rows. Returns (y, mean, rstd).
pub fn layernorm(
    x: &[f32],
    g: &[f32],
    b: &[f32],
    rows: usize,
    cols: usize,
    eps: f32,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let (mut y, mut mean, mut rstd) = (uninit(rows * cols), vec![0.0f32; rows], vec![0.0f32; rows]);
    let per = rows_per_task(cols);
    y.par_chunks_mut(per * cols)
        .zip(mean.par_chunks_mut(per).zip(rstd.par_chunks_mut(per)))
        .enumerate()
        .for_each(|(t, (yb, (mb, rb)))| {
            super::par::simd(
                #[inline(always)]
                || {
                    for (k, yr) in yb.chunks_mut(cols).enumerate() {
                        let at = (t * per + k) * cols;
                        (mb[k], rb[k]) = ln_row(&x[at..at + cols], yr, g, b, eps);
                    }
                },
            )
        });
    // SAFETY: ln_row wrote every row of y.
    (unsafe { init(y) }, mean, rstd)
}

/// `s = x + a·mask`, `y = LayerNorm(s)` row by row (the mask as `Backend::dropout`'s,
/// and `s` rounded as dropout → add computes it). Returns (y, s, mean, rstd).
pub fn residual_layernorm(
    x: &[f32],
    a: &[f32],
    g: &[f32],
    b: &[f32],
    r: &crate::backend::ResidualNormSpec,
) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let (rows, cols) = (r.rows, r.cols);
    let (mut y, mut s) = (uninit(rows * cols), uninit(rows * cols));
    let (mut mean, mut rstd) = (vec![0.0f32; rows], vec![0.0f32; rows]);
    let keep = 1.0 / (1.0 - r.dropout);
    let per = rows_per_task(cols);
    y.par_chunks_mut(per * cols)
        .zip(s.par_chunks_mut(per * cols))
        .zip(mean.par_chunks_mut(per).zip(rstd.par_chunks_mut(per)))
        .enumerate()
        .for_each(|(t, ((yb, sb), (mb, rb)))| {
            super::par::simd(
                #[inline(always)]
                || {
                    for (k, (yr, sr)) in yb.chunks_mut(cols).zip(sb.chunks_mut(cols)).enumerate() {
                        let at = (t * per + k) * cols;
                        let (xr, ar) = (&x[at..at + cols], &a[at..at + cols]);
                        if r.dropout > 0.0 {
                            for (i, ((s, &x), &a)) in sr.iter_mut().zip(xr).zip(ar).enumerate() {
                                let kept = crate::rng::uniform(r.seed, (at + i) as u32) >= r.dropout;
                                s.write(x + if kept { a * keep } else { 0.0 });
                            }
                        } else {
                            sr.iter_mut().zip(xr).zip(ar).for_each(|((s, &x), &a)| {
                                s.write(x + a);
                            });
                        }
                        // SAFETY: the loop above wrote every element of the row.
                        let sr = unsafe { &*(sr as *const [MaybeUninit<f32>] as *const [f32]) };
                        (mb[k], rb[k]) = ln_row(sr, yr, g, b, r.eps);
                    }
                },
            )
        });
    // SAFETY: every row of y and s was written above.
    unsafe { (init(y), init(s), mean, rstd) }
}

/// Per-row: dx = rstd·(dx̂ − mean(dx̂) − x̂·mean(dx̂∘x̂)), dx̂ = dy∘γ; dγ = Σ dy∘x̂, dβ = Σ dy.
/// With `mask = Some((p, seed))` also `da = dx ∘ mask`, the gradient of the dropped-out
/// branch of `LayerNorm(x + dropout(a))`, in the same pass.
pub fn layernorm_backward(
    saved: &Saved,
    g: &[f32],
    dy: &[f32],
    spec: &crate::backend::ResidualNormSpec,
) -> (Vec<f32>, Vec<f32>, Vec<f32>, Option<Vec<f32>>) {
    let Saved { x, mean, rstd } = *saved;
    let (rows, cols) = (spec.rows, spec.cols);
    let mask = (spec.dropout > 0.0).then_some((spec.dropout, spec.seed));
    let mut dx = vec![0.0; rows * cols];
    let mut da = if mask.is_some() { vec![0.0; rows * cols] } else { Vec::new() };
    let per = rows_per_task(cols);
    // The row body is an #[inline(always)] fn called straight from the SIMD closure, so
    // it is compiled for AVX-512 too (a `let` closure between them need not be inlined).
    let task = |t: usize, dxb: &mut [f32], mut dab: Option<&mut [f32]>| {
        super::par::simd(
            #[inline(always)]
            || {
                let mut scratch = Scratch { xhat: vec![0.0f32; cols], dxhat: vec![0.0f32; cols] };
                for (k, dxr) in dxb.chunks_mut(cols).enumerate() {
                    let r = t * per + k;
                    let at = r * cols;
                    let rs = RowStats { mean: mean[r], rstd: rstd[r], at };
                    let dar = dab.as_deref_mut().map(|d| &mut d[k * cols..(k + 1) * cols]);
                    let (xr, dyr) = (&x[at..at + cols], &dy[at..at + cols]);
                    ln_row_backward(xr, dyr, g, rs, dxr, dar.zip(mask), &mut scratch);
                }
            },
        )
    };
    if mask.is_some() {
        dx.par_chunks_mut(per * cols)
            .zip(da.par_chunks_mut(per * cols))
            .enumerate()
            .for_each(|(t, (dxb, dab))| task(t, dxb, Some(dab)));
    } else {
        dx.par_chunks_mut(per * cols).enumerate().for_each(|(t, dxb)| task(t, dxb, None));
    }
    // Parameter gradients: fixed blocks of rows, combined in order (deterministic).
    const BLOCK: usize = 64;
    let parts: Vec<(Vec<f32>, Vec<f32>)> = (0..rows.div_ceil(BLOCK))
        .into_par_iter()
        .map(|blk| {
            super::par::simd(
                #[inline(always)]
                || {
                    let (mut dg, mut db) = (vec![0.0f32; cols], vec![0.0f32; cols]);
                    for r in blk * BLOCK..((blk + 1) * BLOCK).min(rows) {
                        let (m, s, at) = (mean[r], rstd[r], r * cols);
                        for (((dg, db), &x), &dy) in
                            dg.iter_mut().zip(db.iter_mut()).zip(&x[at..at + cols]).zip(&dy[at..at + cols])
                        {
                            *dg += dy * ((x - m) * s);
                            *db += dy;
                        }
                    }
                    (dg, db)
                },
            )
        })
        .collect();
    let (mut dg, mut db) = (vec![0.0f32; cols], vec![0.0f32; cols]);
    for (g, b) in parts {
        dg.iter_mut().zip(g).for_each(|(x, y)| *x += y);
        db.iter_mut().zip(b).for_each(|(x, y)| *x += y);
    }
    (dx, dg, db, mask.is_some().then_some(da))
}

/// BatchNorm1d forward over `[n, c]` with batch statistics.
/// Returns (y, mean, rstd, biased var).
pub fn batchnorm_train(
    x: &[f32],
    g: &[f32],
    b: &[f32],
    n: usize,
    c: usize,
    eps: f32,
) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut mean = vec![0.0f32; c];
    let mut var = vec![0.0f32; c];
    for j in 0..c {
        let m = (0..n).map(|i| x[i * c + j]).sum::<f32>() / n as f32;
        mean[j] = m;
        var[j] = (0..n).map(|i| (x[i * c + j] - m).powi(2)).sum::<f32>() / n as f32;
    }
    let rstd: Vec<f32> = var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect();
    let y = (0..n * c)
        .map(|i| {
            let j = i % c;
            (x[i] - mean[j]) * rstd[j] * g[j] + b[j]
        })
        .collect();
    (y, mean, rstd, var)
}

/// The LayerNorm backward formula with rows and columns swapped.
pub fn batchnorm_backward(
    x: &[f32],
    g: &[f32],
    mean: &[f32],
    rstd: &[f32],
    dy: &[f32],
    n: usize,
    c: usize,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut dg = vec![0.0f32; c];
    let mut db = vec![0.0f32; c];
    for i in 0..n {
        for j in 0..c {
            let xhat = (x[i * c + j] - mean[j]) * rstd[j];
            dg[j] += dy[i * c + j] * xhat;
            db[j] += dy[i * c + j];
        }
    }
    let dx = (0..n * c)
        .map(|i| {
            let j = i % c;
            let xhat = (x[i] - mean[j]) * rstd[j];
            rstd[j] * g[j] * (dy[i] - db[j] / n as f32 - xhat * dg[j] / n as f32)
        })
        .collect();
    (dx, dg, db)
}
