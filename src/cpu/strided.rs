//! Strided gathers and broadcasting binary ops without a division per element: views
//! are simplified (adjacent dims merged), then the work runs row by row over the last
//! dim, each row's start found once and its inner loop a plain (often unit-stride,
//! vectorisable) walk.
use crate::backend::BinaryOp;
use crate::shape::StridedView;
use rayon::prelude::*;

/// Source offset of the start of output row `r` (rows = all but the last dim).
fn row_start(shape: &[usize], strides: &[usize], offset: usize, mut r: usize) -> usize {
    let mut at = offset;
    for d in (0..shape.len() - 1).rev() {
        at += (r % shape[d]) * strides[d];
        r /= shape[d];
    }
    at
}

/// Merge dims that are contiguous in *every* view (all views share one shape).
fn simplify(shape: &[usize], views: &[&[usize]]) -> (Vec<usize>, Vec<Vec<usize>>) {
    let mut s: Vec<usize> = Vec::new();
    let mut st: Vec<Vec<usize>> = vec![Vec::new(); views.len()];
    for d in 0..shape.len() {
        if shape[d] == 1 {
            continue;
        }
        let mergeable = !s.is_empty()
            && views.iter().enumerate().all(|(v, strides)| st[v][st[v].len() - 1] == strides[d] * shape[d]);
        if mergeable {
            let last = s.len() - 1;
            s[last] *= shape[d];
            for (v, strides) in views.iter().enumerate() {
                let l = st[v].len() - 1;
                st[v][l] = strides[d];
            }
        } else {
            s.push(shape[d]);
            for (v, strides) in views.iter().enumerate() {
                st[v].push(strides[d]);
            }
        }
    }
    if s.is_empty() {
        s.push(1);
        st.iter_mut().for_each(|x| x.push(1));
    }
    (s, st)
}

/// Rows shorter than this are batched so rayon's per-task cost stays small.
const MIN_PAR: usize = 1 << 14;

pub fn gather(src: &[f32], view: &StridedView) -> Vec<f32> {
    let (shape, st) = simplify(&view.shape, &[&view.strides]);
    let strides = &st[0];
    let n = *shape.last().unwrap_or(&1);
    let ls = *strides.last().unwrap_or(&1);
    let mut out = vec![0.0f32; view.numel()];
    let fill = |r: usize, row: &mut [f32]| {
        let base = row_start(&shape, strides, view.offset, r);
        match ls {
            1 => row.copy_from_slice(&src[base..base + n]),
            0 => row.fill(src[base]),
            s => row.iter_mut().enumerate().for_each(|(j, o)| *o = src[base + j * s]),
        }
    };
    if out.len() >= MIN_PAR {
        out.par_chunks_mut(n)
            .enumerate()
            .with_min_len((MIN_PAR / n).max(1))
            .for_each(|(r, row)| fill(r, row));
    } else {
        out.chunks_mut(n).enumerate().for_each(|(r, row)| fill(r, row));
    }
    out
}

/// `(base, stride)` of one operand's row.
type Run = (usize, usize);

fn row_op(op: BinaryOp, a: &[f32], b: &[f32], ra: Run, rb: Run, out: &mut [f32]) {
    // One match per row; the closures inline into tight loops.
    fn run(f: impl Fn(f32, f32) -> f32, a: &[f32], b: &[f32], (ba, sa): Run, (bb, sb): Run, out: &mut [f32]) {
        let n = out.len();
        match (sa, sb) {
            (1, 1) => {
                out.iter_mut().zip(&a[ba..ba + n]).zip(&b[bb..bb + n]).for_each(|((o, x), y)| *o = f(*x, *y))
            }
            (1, 0) => out.iter_mut().zip(&a[ba..ba + n]).for_each(|(o, x)| *o = f(*x, b[bb])),
            (0, 1) => out.iter_mut().zip(&b[bb..bb + n]).for_each(|(o, y)| *o = f(a[ba], *y)),
            _ => out.iter_mut().enumerate().for_each(|(j, o)| *o = f(a[ba + j * sa], b[bb + j * sb])),
        }
    }
    match op {
        BinaryOp::Add => run(|x, y| x + y, a, b, ra, rb, out),
        BinaryOp::Sub => run(|x, y| x - y, a, b, ra, rb, out),
        BinaryOp::Mul => run(|x, y| x * y, a, b, ra, rb, out),
        BinaryOp::Div => run(|x, y| x / y, a, b, ra, rb, out),
    }
}

pub fn binary(op: BinaryOp, a: &[f32], av: &StridedView, b: &[f32], bv: &StridedView) -> Vec<f32> {
    let (shape, st) = simplify(&av.shape, &[&av.strides, &bv.strides]);
    let n = *shape.last().unwrap_or(&1);
    let (la, lb) = (*st[0].last().unwrap_or(&1), *st[1].last().unwrap_or(&1));
    let mut out = vec![0.0f32; av.numel()];
    let fill = |r: usize, row: &mut [f32]| {
        let ba = row_start(&shape, &st[0], av.offset, r);
        let bb = row_start(&shape, &st[1], bv.offset, r);
        row_op(op, a, b, (ba, la), (bb, lb), row);
    };
    if out.len() >= MIN_PAR {
        out.par_chunks_mut(n)
            .enumerate()
            .with_min_len((MIN_PAR / n).max(1))
            .for_each(|(r, row)| fill(r, row));
    } else {
        out.chunks_mut(n).enumerate().for_each(|(r, row)| fill(r, row));
    }
    out
}

/// `dst[view(i)] = src[i]` for contiguous `src` (concat, the backward of slicing).
pub fn scatter(src: &[f32], dst: &mut [f32], view: &StridedView) {
    let (shape, st) = simplify(&view.shape, &[&view.strides]);
    let strides = &st[0];
    let n = *shape.last().unwrap_or(&1);
    let ls = *strides.last().unwrap_or(&1);
    for (r, row) in src[..view.numel()].chunks(n).enumerate() {
        let base = row_start(&shape, strides, view.offset, r);
        if ls == 1 {
            dst[base..base + n].copy_from_slice(row);
        } else {
            row.iter().enumerate().for_each(|(j, v)| dst[base + j * ls] = *v);
        }
    }
}
