//! Matmul on the `gemm` crate. A single product (a Linear layer) is cut into blocks of
//! rows, one task each; every block's bias and activation are applied right after its
//! gemm, while the block is still in L2 (the quick config's activations are 20–40 MB at
//! batch 1024, so a separate bias or GELU pass is a trip to memory). Outputs are written
//! once: no zero fill, no bias copy read back by gemm. Many small batched products
//! (attention-sized) run one per task.
use super::par::simd;
use super::pointwise::unary;
use crate::backend::{MatmulSpec, UnaryOp};
use gemm::Parallelism;
use rayon::prelude::*;
use std::mem::MaybeUninit;

/// Work (m·n·k) above which one product is split across threads.
const PAR_GEMM_MIN: usize = 1 << 18;
/// Output elements per row block: 128 KiB, half of L2 per core.
const BLOCK_ELEMS: usize = 1 << 15;
/// Row blocks of a product without epilogue, whatever the thread count (see `matmul`).
const ROW_BLOCKS: usize = 8;
const MIN_ROWS_PER_BLOCK: usize = 16;
/// Fewest rows per block (see `matmul`).
const MIN_BLOCK_ROWS: usize = 256;

/// `C = op(A)·op(B)` for batch entry `bi`, rows `r0..r0 + c.len() / n`, written to `c`
/// (read_dst = false: gemm stores every element).
fn gemm_rows(
    a: &[f32],
    b: &[f32],
    s: &MatmulSpec,
    bi: usize,
    r0: usize,
    c: &mut [MaybeUninit<f32>],
    par: Parallelism,
) {
    let rows = c.len() / s.n.max(1);
    if s.k == 0 {
        c.iter_mut().for_each(|v| {
            v.write(0.0);
        });
        return;
    }
    let a = &a[bi * s.a_batch_stride..];
    let b = &b[bi * s.b_batch_stride..];
    // (row stride, col stride) of each operand as stored.
    let (a_rs, a_cs) = if s.trans_a { (1, s.m) } else { (s.k, 1) };
    let (b_rs, b_cs) = if s.trans_b { (1, s.k) } else { (s.n, 1) };
    // SAFETY: the slices cover every element the strides reach (the caller checked
    // operand lengths against the spec: autograd::ops::matmul_spec); `c` holds exactly
    // rows·n elements and gemm writes each of them (read_dst = false).
    unsafe {
        gemm::gemm(
            rows,
            s.n,
            s.k,
            c.as_mut_ptr() as *mut f32,
            1,
            s.n as isize,
            false,
            a.as_ptr().add(r0 * a_rs),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

/// `bias` added to every row of `c`, then `act` (the epilogue).
fn epilogue(c: &mut [f32], n: usize, bias: Option<&[f32]>, act: Option<UnaryOp>) {
    simd(
        #[inline(always)]
        || match (bias, act) {
            (Some(b), Some(UnaryOp::Gelu)) => c
                .chunks_mut(n)
                .for_each(|row| row.iter_mut().zip(b).for_each(|(v, b)| *v = unary(UnaryOp::Gelu, *v + b))),
            (Some(b), Some(op)) => c
                .chunks_mut(n)
                .for_each(|row| row.iter_mut().zip(b).for_each(|(v, b)| *v = unary(op, *v + b))),
            (Some(b), None) => {
                c.chunks_mut(n).for_each(|row| row.iter_mut().zip(b).for_each(|(v, b)| *v += b))
            }
            (None, Some(op)) => c.iter_mut().for_each(|v| *v = unary(op, *v)),
            (None, None) => {}
        },
    )
}

/// `act(A·B + bias)`. Returns `(pre, post)`: `pre` is `A·B + bias` (kept only when
/// `keep_pre`, for the activation's backward); without `act`, `post` is `A·B + bias`.
pub fn matmul(
    a: &[f32],
    b: &[f32],
    bias: Option<&[f32]>,
    s: &MatmulSpec,
    act: Option<UnaryOp>,
    keep_pre: bool,
) -> (Option<Vec<f32>>, Vec<f32>) {
    let (mn, len) = (s.m * s.n, s.batch * s.m * s.n);
    let keep_pre = keep_pre && act.is_some();
    let mut post: Vec<f32> = Vec::with_capacity(len);
    let mut pre: Vec<f32> = Vec::with_capacity(if keep_pre { len } else { 0 });
    let work = s.m * s.n * s.k;
    // One block of rows: gemm into `dst` (pre when kept, else post), then the epilogue.
    let block =
        |bi: usize, r0: usize, out: &mut [MaybeUninit<f32>], pre: Option<&mut [MaybeUninit<f32>]>, par| {
            match pre {
                Some(p) => {
                    gemm_rows(a, b, s, bi, r0, p, par);
                    // SAFETY: gemm_rows wrote every element of `p`.
                    let p = unsafe { assume_init(p) };
                    epilogue(p, s.n, bias, None);
                    act_into(p, out, act.unwrap_or(UnaryOp::Affine(1.0, 0.0)));
                }
                None => {
                    gemm_rows(a, b, s, bi, r0, out, par);
                    // SAFETY: as above.
                    epilogue(unsafe { assume_init(out) }, s.n, bias, act);
                }
            }
        };
    if len > 0 {
        let out = &mut post.spare_capacity_mut()[..len];
        let mut pre_slice = keep_pre.then(|| &mut pre.spare_capacity_mut()[..len]);
        let epilogue = bias.is_some() || act.is_some();
        if s.batch == 1 && epilogue {
            // Row blocks, one task each; a product too small to split runs on this thread.
            // Each block's gemm packs all of B (k·n values) again: MIN_BLOCK_ROWS rows
            // spread that over enough work.
            let rows_per = (BLOCK_ELEMS / s.n.max(1)).max(MIN_BLOCK_ROWS).clamp(1, s.m.max(1));
            let rows_per = if work >= PAR_GEMM_MIN { rows_per.min(s.m.div_ceil(2)) } else { s.m };
            let chunk = rows_per * s.n;
            match pre_slice.take() {
                Some(p) => out
                    .par_chunks_mut(chunk)
                    .zip(p.par_chunks_mut(chunk))
                    .enumerate()
                    .for_each(|(i, (o, p))| block(0, i * rows_per, o, Some(p), Parallelism::None)),
                None => out
                    .par_chunks_mut(chunk)
                    .enumerate()
                    .for_each(|(i, o)| block(0, i * rows_per, o, None, Parallelism::None)),
            }
        } else if s.batch == 1 && work >= PAR_GEMM_MIN {
            // No epilogue (the backward's dX and dW, k up to B·D·L): ROW_BLOCKS blocks of
            // rows, each its own single-threaded gemm (on the paper model's dW shapes,
            // 256×256×5120 and 256×512×1536, one block per thread gave 1.2–1.4× the
            // GFLOP/s of one gemm call with gemm's own threads). The split depends on the
            // shape only: gemm's blocking depends on a block's rows, so a split by thread
            // count (or gemm's threads) changed the bits with the machine, and ZLIK's
            // training differed at 1 and 2 threads (kernels_tests/threads.rs).
            let rows_per = s.m.div_ceil(ROW_BLOCKS).max(MIN_ROWS_PER_BLOCK);
            out.par_chunks_mut(rows_per * s.n)
                .enumerate()
                .for_each(|(i, o)| block(0, i * rows_per, o, None, Parallelism::None));
        } else if s.batch == 1 {
            block(0, 0, out, pre_slice.take(), Parallelism::None);
        } else {
            match pre_slice.take() {
                Some(p) => out
                    .par_chunks_mut(mn)
                    .zip(p.par_chunks_mut(mn))
                    .enumerate()
                    .for_each(|(bi, (o, p))| block(bi, 0, o, Some(p), Parallelism::None)),
                None => out
                    .par_chunks_mut(mn)
                    .enumerate()
                    .for_each(|(bi, o)| block(bi, 0, o, None, Parallelism::None)),
            }
        }
    }
    // SAFETY: every block above wrote all elements of its rows (gemm_rows + epilogue),
    // and the blocks tile the whole output.
    unsafe {
        post.set_len(len);
        if keep_pre {
            pre.set_len(len);
        }
    }
    (keep_pre.then_some(pre), post)
}

/// # Safety
/// Every element of `x` must have been written.
unsafe fn assume_init(x: &mut [MaybeUninit<f32>]) -> &mut [f32] {
    // SAFETY: MaybeUninit<f32> has f32's layout; the caller vouches for initialisation.
    unsafe { &mut *(x as *mut [MaybeUninit<f32>] as *mut [f32]) }
}

/// `out = act(pre)`: the activation's output beside its kept input.
fn act_into(pre: &[f32], out: &mut [MaybeUninit<f32>], op: UnaryOp) {
    simd(
        #[inline(always)]
        || match op {
            UnaryOp::Gelu => out.iter_mut().zip(pre).for_each(|(o, &v)| {
                o.write(unary(UnaryOp::Gelu, v));
            }),
            op => out.iter_mut().zip(pre).for_each(|(o, &v)| {
                o.write(unary(op, v));
            }),
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fused epilogue gives what the unfused ops give, bit for bit, on shapes that
    /// split into uneven row blocks; and `C = A·Bᵀ + bias` matches a plain triple loop.
    #[test]
    fn fused_bias_and_gelu_equal_the_separate_ops() {
        let mut rng = crate::rng::SplitMix64(5);
        for (m, n, k) in [(1, 3, 2), (7, 5, 0), (13, 40, 70), (100, 256, 256), (700, 64, 48), (1031, 130, 33)]
        {
            let a: Vec<f32> = (0..m * k).map(|_| rng.normal()).collect();
            let w: Vec<f32> = (0..n * k).map(|_| rng.normal()).collect();
            let bias: Vec<f32> = (0..n).map(|_| rng.normal()).collect();
            let s = MatmulSpec { trans_b: true, ..MatmulSpec::plain(m, n, k) };
            let (none, plain) = matmul(&a, &w, Some(&bias), &s, None, true);
            assert!(none.is_none());
            let (pre, post) = matmul(&a, &w, Some(&bias), &s, Some(UnaryOp::Gelu), true);
            let pre = pre.expect("pre kept");
            assert_eq!(pre, plain, "{m}x{n}x{k}: pre-activation differs from the plain matmul");
            let gelu: Vec<f32> = plain.iter().map(|&v| unary(UnaryOp::Gelu, v)).collect();
            assert_eq!(post, gelu, "{m}x{n}x{k}: fused GELU differs");
            let (_, post_only) = matmul(&a, &w, Some(&bias), &s, Some(UnaryOp::Gelu), false);
            assert_eq!(post_only, gelu, "{m}x{n}x{k}: in-place epilogue differs");
            let mut worst = 0.0f32;
            for i in 0..m {
                for j in 0..n {
                    let r: f64 = (0..k).map(|d| a[i * k + d] as f64 * w[j * k + d] as f64).sum::<f64>()
                        + bias[j] as f64;
                    worst = worst.max(((plain[i * n + j] as f64 - r).abs() / (1e-4 + 1e-5 * r.abs())) as f32);
                }
            }
            assert!(worst <= 1.0, "{m}x{n}x{k}: |C - ref| / (atol + rtol|ref|) = {worst}");
        }
    }
}
