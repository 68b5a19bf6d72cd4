//! Row-wise kernels: axis sums, softmax, LayerNorm (over the last axis) and BatchNorm1d
//! (over the batch axis of `[n, c]`), forward and backward side by side.
use rayon::prelude::*;

/// Sum `[outer, n, inner]` over `n`, accumulating in f64 (full-tensor sums — losses,
/// norms — run over ~1e6 terms). Rows of `inner` values are added whole, so memory is
/// read in order; a single `outer` block is split over `n` with per-thread partials.
pub fn reduce_sum(x: &[f32], outer: usize, n: usize, inner: usize) -> Vec<f32> {
    let add_rows = |acc: &mut [f64], block: &[f32], rows: std::ops::Range<usize>| {
        for r in rows {
            acc.iter_mut().zip(&block[r * inner..(r + 1) * inner]).for_each(|(a, v)| *a += *v as f64);
        }
    };
    let to_f32 = |acc: Vec<f64>| acc.into_iter().map(|v| v as f32).collect::<Vec<f32>>();
    if outer >= rayon::current_num_threads() || n * inner < super::PAR_MIN {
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

pub fn softmax(x: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut y = vec![0.0; rows * cols];
    y.par_chunks_mut(cols.max(1)).enumerate().for_each(|(r, yr)| {
        let xr = &x[r * cols..(r + 1) * cols];
        let m = xr.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
        let mut sum = 0.0;
        for (o, &v) in yr.iter_mut().zip(xr) {
            *o = (v - m).exp();
            sum += *o;
        }
        yr.iter_mut().for_each(|o| *o /= sum);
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

/// Returns (y, mean, rstd); biased variance as in `torch.nn.LayerNorm`.
pub fn layernorm(
    x: &[f32],
    g: &[f32],
    b: &[f32],
    rows: usize,
    cols: usize,
    eps: f32,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let stats: Vec<(f32, f32)> = (0..rows)
        .into_par_iter()
        .map(|r| {
            let xr = &x[r * cols..(r + 1) * cols];
            let mean = xr.iter().sum::<f32>() / cols as f32;
            let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / cols as f32;
            (mean, 1.0 / (var + eps).sqrt())
        })
        .collect();
    let mut y = vec![0.0; rows * cols];
    y.par_chunks_mut(cols.max(1)).enumerate().for_each(|(r, yr)| {
        let (mean, rstd) = stats[r];
        for i in 0..cols {
            yr[i] = (x[r * cols + i] - mean) * rstd * g[i] + b[i];
        }
    });
    let (mean, rstd) = stats.into_iter().unzip();
    (y, mean, rstd)
}

/// Per-row: dx = rstd·(dx̂ − mean(dx̂) − x̂·mean(dx̂∘x̂)), dx̂ = dy∘γ; dγ = Σ dy∘x̂, dβ = Σ dy.
pub fn layernorm_backward(
    x: &[f32],
    g: &[f32],
    mean: &[f32],
    rstd: &[f32],
    dy: &[f32],
    rows: usize,
    cols: usize,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut dx = vec![0.0; rows * cols];
    dx.par_chunks_mut(cols.max(1)).enumerate().for_each(|(r, dxr)| {
        let (m, s) = (mean[r], rstd[r]);
        let (mut a, mut bsum) = (0.0f32, 0.0f32);
        for i in 0..cols {
            let xhat = (x[r * cols + i] - m) * s;
            let dxhat = dy[r * cols + i] * g[i];
            a += dxhat;
            bsum += dxhat * xhat;
        }
        let (a, bsum) = (a / cols as f32, bsum / cols as f32);
        for i in 0..cols {
            let xhat = (x[r * cols + i] - m) * s;
            dxr[i] = s * (dy[r * cols + i] * g[i] - a - xhat * bsum);
        }
    });
    // Parameter gradients: fixed blocks of rows, combined in order (deterministic).
    const BLOCK: usize = 64;
    let parts: Vec<(Vec<f32>, Vec<f32>)> = (0..rows.div_ceil(BLOCK))
        .into_par_iter()
        .map(|blk| {
            let (mut dg, mut db) = (vec![0.0f32; cols], vec![0.0f32; cols]);
            for r in blk * BLOCK..((blk + 1) * BLOCK).min(rows) {
                for i in 0..cols {
                    let xhat = (x[r * cols + i] - mean[r]) * rstd[r];
                    dg[i] += dy[r * cols + i] * xhat;
                    db[i] += dy[r * cols + i];
                }
            }
            (dg, db)
        })
        .collect();
    let (mut dg, mut db) = (vec![0.0f32; cols], vec![0.0f32; cols]);
    for (g, b) in parts {
        dg.iter_mut().zip(g).for_each(|(x, y)| *x += y);
        db.iter_mut().zip(b).for_each(|(x, y)| *x += y);
    }
    (dx, dg, db)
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
