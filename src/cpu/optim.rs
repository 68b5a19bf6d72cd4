//! The optimizer's two passes over every parameter: the global gradient norm and AdamW.
//! Both run as ONE parallel loop over fixed-size chunks of all tensors (not one rayon
//! call per tensor: the paper model's ~100 small biases and norms would each pay a
//! fork-join), and each chunk's loop runs under `par::simd` so it vectorises. Chunk
//! boundaries do not depend on the thread count, so results are bit-identical for any
//! `RAYON_NUM_THREADS` (resume and the determinism tests rely on it).
use super::par::{simd, CHUNK};
use super::{read, write};
use crate::backend::{AdamWStep, AdamWTensors, Storage};
use crate::error::Result;
use rayon::prelude::*;

/// Σ x² over all of `xs`, accumulated in f64 per chunk (the norm of 11 M parameters
/// loses digits in f32), chunks then summed in order.
pub(super) fn sumsq(xs: &[&Storage]) -> Result<f64> {
    let guards = xs.iter().map(|x| read(x)).collect::<Result<Vec<_>>>()?;
    let chunks: Vec<&[f32]> = guards.iter().flat_map(|g| g.chunks(CHUNK)).collect();
    let partial: Vec<f64> = chunks
        .par_iter()
        .map(|c| {
            simd(
                #[inline(always)]
                || sumsq_f64(c),
            )
        })
        .collect();
    Ok(partial.iter().sum())
}

/// Eight f64 lanes (one AVX-512 register), folded in a fixed order.
#[inline(always)]
fn sumsq_f64(x: &[f32]) -> f64 {
    let mut acc = [0.0f64; 8];
    let body = x.chunks_exact(8);
    let tail: f64 = body.remainder().iter().map(|&v| (v as f64) * (v as f64)).sum();
    for c in body {
        for l in 0..8 {
            let v = c[l] as f64;
            acc[l] += v * v;
        }
    }
    acc.iter().sum::<f64>() + tail
}

/// One AdamW step (decoupled weight decay) with the gradient scaled by `clip`,
/// in place on every tensor of `ts`.
pub(super) fn adamw(ts: &[AdamWTensors], clip: f32, h: &AdamWStep) -> Result<()> {
    let (bc1, bc2) = h.bias_corrections();
    let k = Scalars { clip, bc1, bc2, decay: 1.0 - h.lr * h.weight_decay, h: *h };
    let mut guards = Vec::with_capacity(ts.len());
    for t in ts {
        guards.push((write(t.param)?, write(t.m)?, write(t.v)?, read(t.grad)?));
    }
    let mut chunks = Vec::new();
    for (p, m, v, g) in guards.iter_mut() {
        let parts =
            p.chunks_mut(CHUNK).zip(m.chunks_mut(CHUNK)).zip(v.chunks_mut(CHUNK)).zip(g.chunks(CHUNK));
        chunks.extend(parts.map(|(((p, m), v), g)| (p, m, v, g)));
    }
    chunks.into_par_iter().for_each(|(p, m, v, g)| {
        simd(
            #[inline(always)]
            || adamw_chunk(p, m, v, g, &k),
        )
    });
    Ok(())
}

/// The per-step constants of one AdamW update, computed once on the host.
struct Scalars {
    clip: f32,
    bc1: f32,
    bc2: f32,
    decay: f32,
    h: AdamWStep,
}

#[inline(always)]
fn adamw_chunk(p: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32], k: &Scalars) {
    // Equal lengths up front, so the loop below has no bounds checks and vectorises.
    let n = p.len().min(m.len()).min(v.len()).min(g.len());
    let (p, m, v, g) = (&mut p[..n], &mut m[..n], &mut v[..n], &g[..n]);
    let h = &k.h;
    for i in 0..n {
        let g = g[i] * k.clip;
        m[i] = h.beta1 * m[i] + (1.0 - h.beta1) * g;
        v[i] = h.beta2 * v[i] + (1.0 - h.beta2) * g * g;
        let step = (m[i] / k.bc1) / ((v[i] / k.bc2).sqrt() + h.eps);
        p[i] = p[i] * k.decay - h.lr * step;
    }
}
