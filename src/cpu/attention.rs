//! Fused multi-head attention, flash-attention style: the forward pass keeps only the
//! per-row log-sum-exp; the backward pass recomputes the probabilities from it, and the
//! dropout mask from the counter-based RNG, so no `[lq, lk]` tensor is ever stored.
use crate::backend::AttnSpec;
use crate::rng::dropout_scale;
use rayon::prelude::*;

/// Flat index of the (b, h, i, j) attention weight: the RNG counter for its dropout mask.
#[inline]
pub fn weight_index(s: &AttnSpec, b: usize, h: usize, i: usize, j: usize) -> u32 {
    ((((b * s.heads + h) * s.lq + i) * s.lk) + j) as u32
}

#[inline]
fn visible(s: &AttnSpec, i: usize, j: usize) -> bool {
    !s.causal || j + s.lq <= i + s.lk
}

#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[inline]
fn keep(s: &AttnSpec, idx: u32) -> f32 {
    if s.dropout > 0.0 {
        dropout_scale(s.seed, idx, s.dropout)
    } else {
        1.0
    }
}

pub fn forward(q: &[f32], k: &[f32], v: &[f32], s: &AttnSpec) -> (Vec<f32>, Vec<f32>) {
    let (hd, dh) = (s.heads * s.dh, s.dh);
    let mut o = vec![0.0f32; s.batch * s.lq * hd];
    let mut lse = vec![0.0f32; s.batch * s.heads * s.lq];
    let scale = s.scale();
    o.par_chunks_mut(s.lq * hd).zip(lse.par_chunks_mut(s.heads * s.lq)).enumerate().for_each(
        |(b, (ob, lb))| {
            let mut p = vec![0.0f32; s.lk];
            for h in 0..s.heads {
                for i in 0..s.lq {
                    let qi = &q[(b * s.lq + i) * hd + h * dh..][..dh];
                    let mut m = f32::NEG_INFINITY;
                    for j in 0..s.lk {
                        p[j] = if visible(s, i, j) {
                            scale * dot(qi, &k[(b * s.lk + j) * hd + h * dh..][..dh])
                        } else {
                            f32::NEG_INFINITY
                        };
                        m = m.max(p[j]);
                    }
                    let oi = &mut ob[i * hd + h * dh..][..dh];
                    oi.fill(0.0);
                    if m == f32::NEG_INFINITY {
                        lb[h * s.lq + i] = 0.0; // a fully masked row attends to nothing
                        continue;
                    }
                    let sum: f32 = p.iter().map(|&x| (x - m).exp()).sum();
                    let l = m + sum.ln();
                    lb[h * s.lq + i] = l;
                    for j in 0..s.lk {
                        let w = (p[j] - l).exp() * keep(s, weight_index(s, b, h, i, j));
                        if w != 0.0 {
                            let vj = &v[(b * s.lk + j) * hd + h * dh..][..dh];
                            oi.iter_mut().zip(vj).for_each(|(o, v)| *o += w * v);
                        }
                    }
                }
            }
        },
    );
    (o, lse)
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
    let (hd, dh) = (s.heads * s.dh, s.dh);
    let scale = s.scale();
    let mut dq = vec![0.0f32; q.len()];
    let mut dk = vec![0.0f32; k.len()];
    let mut dv = vec![0.0f32; v.len()];
    dq.par_chunks_mut(s.lq * hd)
        .zip(dk.par_chunks_mut(s.lk * hd))
        .zip(dv.par_chunks_mut(s.lk * hd))
        .enumerate()
        .for_each(|(b, ((dqb, dkb), dvb))| {
            for h in 0..s.heads {
                for i in 0..s.lq {
                    let at = (b * s.lq + i) * hd + h * dh;
                    let (qi, doi) = (&q[at..][..dh], &dout[at..][..dh]);
                    // D_i = dO_i · O_i equals Σ_j P_ij·M_ij·dP_ij even with dropout.
                    let d_i = dot(doi, &o[at..][..dh]);
                    let l = lse[(b * s.heads + h) * s.lq + i];
                    for j in 0..s.lk {
                        if !visible(s, i, j) {
                            continue;
                        }
                        let kat = (b * s.lk + j) * hd + h * dh;
                        let (kj, vj) = (&k[kat..][..dh], &v[kat..][..dh]);
                        let p = (scale * dot(qi, kj) - l).exp();
                        let mask = keep(s, weight_index(s, b, h, i, j));
                        let dp = mask * dot(doi, vj);
                        let ds = p * (dp - d_i) * scale;
                        let (krow, qrow) = (j * hd + h * dh, i * hd + h * dh);
                        for d in 0..dh {
                            dqb[qrow + d] += ds * kj[d];
                            dkb[krow + d] += ds * qi[d];
                            dvb[krow + d] += p * mask * doi[d];
                        }
                    }
                }
            }
        });
    (dq, dk, dv)
}
