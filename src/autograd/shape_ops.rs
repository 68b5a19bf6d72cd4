//! Data movement: reshape, permute, slice, concat, repeat and pad-by-repeat — what the
//! Crossformer segment embedding (cut channels into segments) and segment merging
//! (concatenate neighbours, pad an odd count by repeating the last) need. Each compiles
//! to one strided gather (`copy_view`) or scatter (`copy_into`) kernel.
use super::tensor::Tensor;
use crate::error::{shape_err, Error, Result};
use crate::shape::{contiguous_strides, numel, StridedView};

impl Tensor {
    /// Same data, new shape (tensors are always contiguous, so this is free).
    pub fn reshape(&self, shape: &[usize]) -> Result<Tensor> {
        if numel(shape) != self.numel() {
            return shape_err("reshape", self.shape(), shape, "element counts differ");
        }
        if shape == self.shape() {
            return Ok(self.clone());
        }
        let in_shape = self.shape().to_vec();
        Tensor::from_op("reshape", self.data().clone(), shape.to_vec(), &[self], move |g| {
            Ok(vec![Some(g.reshape(&in_shape)?)])
        })
    }

    /// Reorder axes: output axis `i` is input axis `dims[i]`.
    pub fn permute(&self, dims: &[usize]) -> Result<Tensor> {
        let r = self.shape().len();
        let mut seen = vec![false; r];
        if dims.len() != r || dims.iter().any(|&d| d >= r || std::mem::replace(&mut seen[d], true)) {
            return shape_err("permute", self.shape(), dims, "not a permutation of the axes");
        }
        let strides = contiguous_strides(self.shape());
        let view = StridedView {
            shape: dims.iter().map(|&d| self.shape()[d]).collect(),
            strides: dims.iter().map(|&d| strides[d]).collect(),
            offset: 0,
        };
        let data = self.backend().copy_view(self.data(), &view)?;
        let mut inverse = vec![0; r];
        for (i, &d) in dims.iter().enumerate() {
            inverse[d] = i;
        }
        Tensor::from_op("permute", data, view.shape, &[self], move |g| Ok(vec![Some(g.permute(&inverse)?)]))
    }

    /// Swap two axes.
    pub fn transpose(&self, a: usize, b: usize) -> Result<Tensor> {
        let mut dims: Vec<usize> = (0..self.shape().len()).collect();
        dims.swap(a, b);
        self.permute(&dims)
    }

    /// `len` entries of `axis` starting at `start`.
    pub fn narrow(&self, axis: usize, start: usize, len: usize) -> Result<Tensor> {
        let shape = self.shape().to_vec();
        if axis >= shape.len() || start + len > shape[axis] {
            return shape_err("narrow", &shape, &[axis, start, len], "range outside the axis");
        }
        let strides = contiguous_strides(&shape);
        let mut out = shape.clone();
        out[axis] = len;
        let view =
            StridedView { shape: out.clone(), strides: strides.clone(), offset: start * strides[axis] };
        let data = self.backend().copy_view(self.data(), &view)?;
        let dev = self.device().clone();
        Tensor::from_op("narrow", data, out, &[self], move |g| {
            // Scatter the gradient into zeros of the input's shape.
            let dx = Tensor::zeros(&shape, &dev)?;
            dev.0.copy_into(g.data(), dx.data(), &view)?;
            Ok(vec![Some(dx)])
        })
    }

    /// Join tensors along `axis`.
    pub fn concat(parts: &[&Tensor], axis: usize) -> Result<Tensor> {
        let first = parts.first().ok_or_else(|| Error::Invalid("concat of no tensors".into()))?;
        let mut out = first.shape().to_vec();
        if axis >= out.len() {
            return shape_err("concat", &out, &[axis], "axis out of range");
        }
        out[axis] = 0;
        for p in parts {
            let mut s = p.shape().to_vec();
            if s.len() != first.shape().len() {
                return shape_err("concat", first.shape(), p.shape(), "ranks differ");
            }
            out[axis] += s[axis];
            s[axis] = first.shape()[axis];
            if s != first.shape() {
                return shape_err("concat", first.shape(), p.shape(), "non-concat dims differ");
            }
            super::tensor::same_device("concat", first, p)?;
        }
        let dev = first.device().clone();
        let y = Tensor::zeros(&out, &dev)?;
        let strides = contiguous_strides(&out);
        let mut start = 0;
        let mut spans = Vec::new();
        for p in parts {
            let view = StridedView {
                shape: p.shape().to_vec(),
                strides: strides.clone(),
                offset: start * strides[axis],
            };
            dev.0.copy_into(p.data(), y.data(), &view)?;
            spans.push((start, p.shape()[axis]));
            start += p.shape()[axis];
        }
        Tensor::from_op("concat", y.data().clone(), out, parts, move |g| {
            spans.iter().map(|&(s, l)| g.narrow(axis, s, l).map(Some)).collect()
        })
    }

    /// Tile `axis` `times` times (`torch.Tensor.repeat` along one axis).
    pub fn repeat(&self, axis: usize, times: usize) -> Result<Tensor> {
        let shape = self.shape().to_vec();
        if axis >= shape.len() || times == 0 {
            return shape_err("repeat", &shape, &[axis, times], "bad axis or count");
        }
        let outer: usize = shape[..axis].iter().product();
        let block: usize = shape[axis..].iter().product();
        let view = StridedView { shape: vec![outer, times, block], strides: vec![block, 0, 1], offset: 0 };
        let data = self.backend().copy_view(self.data(), &view)?;
        let mut out = shape.clone();
        out[axis] *= times;
        Tensor::from_op("repeat", data, out, &[self], move |g| {
            let dx = g.reshape(&[outer, times, block])?.sum(1)?.reshape(&shape)?;
            Ok(vec![Some(dx)])
        })
    }

    /// Append `count` copies of the last entry of `axis` (Crossformer's padding of an
    /// odd segment count before merging pairs).
    pub fn pad_repeat_last(&self, axis: usize, count: usize) -> Result<Tensor> {
        if count == 0 {
            return Ok(self.clone());
        }
        let n = self.shape()[axis];
        let last = self.narrow(axis, n - 1, 1)?;
        let pad = last.repeat(axis, count)?;
        Tensor::concat(&[self, &pad], axis)
    }
}
