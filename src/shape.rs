//! Shapes, strides and the strided views that reshape/permute/slice/repeat compile to.

/// Row-major strides of a contiguous tensor.
pub fn contiguous_strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * shape[i + 1];
    }
    s
}

pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

/// Most dims a strided view may have; WGSL kernels carry this many extents in their
/// uniform block.
pub const MAX_RANK: usize = 6;

/// `out[i] = src[offset + Σ idx_d · strides_d]` over `shape`, written contiguously.
/// Every data-movement op (permute, slice, broadcast/expand, repeat) is one of these;
/// a stride of 0 repeats an element.
#[derive(Clone, Debug, PartialEq)]
pub struct StridedView {
    pub shape: Vec<usize>,
    pub strides: Vec<usize>,
    pub offset: usize,
}

impl StridedView {
    pub fn contiguous(shape: &[usize]) -> Self {
        Self { shape: shape.to_vec(), strides: contiguous_strides(shape), offset: 0 }
    }

    pub fn numel(&self) -> usize {
        numel(&self.shape)
    }

    /// Source index of the `i`-th output element (the CPU twin of the WGSL `src_index`).
    pub fn src_index(&self, mut i: usize) -> usize {
        let mut at = self.offset;
        for d in (0..self.shape.len()).rev() {
            let e = self.shape[d];
            at += (i % e) * self.strides[d];
            i /= e;
        }
        at
    }

    /// Merge adjacent dims that are contiguous with each other, so most views fit
    /// `MAX_RANK` and kernels do fewer divisions.
    pub fn simplified(&self) -> Self {
        let mut shape: Vec<usize> = Vec::new();
        let mut strides: Vec<usize> = Vec::new();
        for (&e, &s) in self.shape.iter().zip(&self.strides) {
            if e == 1 {
                continue;
            }
            if let (Some(le), Some(ls)) = (shape.last_mut(), strides.last_mut()) {
                if *ls == s * e {
                    *le *= e;
                    *ls = s;
                    continue;
                }
            }
            shape.push(e);
            strides.push(s);
        }
        if shape.is_empty() {
            shape.push(1);
            strides.push(1);
        }
        Self { shape, strides, offset: self.offset }
    }
}

/// Broadcast two shapes (numpy rules). Returns the output shape.
pub fn broadcast_shapes(a: &[usize], b: &[usize]) -> Option<Vec<usize>> {
    let r = a.len().max(b.len());
    let mut out = vec![0; r];
    for i in 0..r {
        let da = if i + a.len() >= r { a[i + a.len() - r] } else { 1 };
        let db = if i + b.len() >= r { b[i + b.len() - r] } else { 1 };
        out[i] = match (da, db) {
            (x, y) if x == y => x,
            (1, y) => y,
            (x, 1) => x,
            _ => return None,
        };
    }
    Some(out)
}

/// View of `shape` broadcast up to `out` (stride 0 on broadcast dims).
pub fn broadcast_view(shape: &[usize], out: &[usize]) -> StridedView {
    let strides_in = contiguous_strides(shape);
    let lead = out.len() - shape.len();
    let strides = (0..out.len())
        .map(|i| if i < lead || shape[i - lead] == 1 { 0 } else { strides_in[i - lead] })
        .collect();
    StridedView { shape: out.to_vec(), strides, offset: 0 }
}

/// Dims of `out` along which `shape` was broadcast, to sum a gradient back.
pub fn reduced_dims(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let lead = out.len() - shape.len();
    (0..out.len()).filter(|&i| i < lead || (shape[i - lead] == 1 && out[i] != 1)).collect()
}

/// `[outer, n, inner]` factorisation of `shape` around `axis`, the layout every
/// axis-reduction kernel takes.
pub fn split_at_axis(shape: &[usize], axis: usize) -> (usize, usize, usize) {
    (shape[..axis].iter().product(), shape[axis], shape[axis + 1..].iter().product())
}
