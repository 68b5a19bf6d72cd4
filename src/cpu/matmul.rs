//! Matmul on the `gemm` crate. Large single products get all rayon threads inside
//! `gemm`; many small batched products (attention-sized) run one per thread instead.
use crate::backend::MatmulSpec;
use gemm::Parallelism;
use rayon::prelude::*;

/// Work (m·n·k) above which one product is split across threads.
const PAR_GEMM_MIN: usize = 1 << 18;

pub fn matmul(a: &[f32], b: &[f32], bias: Option<&[f32]>, s: &MatmulSpec) -> Vec<f32> {
    let mn = s.m * s.n;
    let mut out = vec![0.0f32; s.batch * mn];
    if mn == 0 {
        return out;
    }
    let run = |bi: usize, c: &mut [f32], par: Parallelism| {
        if let Some(bias) = bias {
            for row in c.chunks_mut(s.n) {
                row.copy_from_slice(&bias[..s.n]);
            }
        }
        if s.k == 0 {
            return;
        }
        let a = &a[bi * s.a_batch_stride..];
        let b = &b[bi * s.b_batch_stride..];
        // (row stride, col stride) of each operand as stored.
        let (a_rs, a_cs) = if s.trans_a { (1, s.m) } else { (s.k, 1) };
        let (b_rs, b_cs) = if s.trans_b { (1, s.k) } else { (s.n, 1) };
        // SAFETY: the slices cover every element the strides reach: the caller checked
        // operand lengths against the spec (autograd::ops::matmul).
        unsafe {
            gemm::gemm(
                s.m,
                s.n,
                s.k,
                c.as_mut_ptr(),
                1,
                s.n as isize,
                bias.is_some(),
                a.as_ptr(),
                a_cs as isize,
                a_rs as isize,
                b.as_ptr(),
                b_cs as isize,
                b_rs as isize,
                1.0,
                1.0,
                false,
                false,
                false,
                par,
            );
        }
    };
    let work = s.m * s.n * s.k;
    if s.batch == 1 || work >= PAR_GEMM_MIN {
        let threads = if work >= PAR_GEMM_MIN { rayon::current_num_threads() } else { 1 };
        let par = if threads > 1 { Parallelism::Rayon(threads) } else { Parallelism::None };
        for (bi, c) in out.chunks_mut(mn).enumerate() {
            run(bi, c, par);
        }
    } else {
        out.par_chunks_mut(mn).enumerate().for_each(|(bi, c)| run(bi, c, Parallelism::None));
    }
    out
}
