//! Launchers of the fused kernels several ops share: the matmul with its epilogue
//! (bias, activation, accumulated gradient, activation derivative, row sums) and
//! LayerNorm (plain or residual, forward and backward).
use super::kernels::*;
use super::params::{LayerNormParams, MatmulParams};
use super::{groups_for, GpuBackend};
use crate::backend::{unary_code, MatmulSpec, NormGrads, NormSaved, ResidualNormSpec, Storage, UnaryOp};
use crate::error::{Error, Result};

/// A tensor the matmul epilogue reads beside the product (`aux` in matmul_common.wgsl).
#[derive(Clone, Copy)]
pub(super) enum Aux<'a> {
    /// Added to the product: a gradient accumulated in place.
    Add(&'a Storage),
    /// The product is multiplied by act'(this): the activation's backward.
    ActGrad(&'a Storage),
}

/// What a matmul dispatch does besides the product (all optional, `Default` = nothing).
#[derive(Clone, Copy, Default)]
pub(super) struct Epilogue<'a> {
    /// Added to every row.
    pub bias: Option<&'a Storage>,
    /// Applied last; `(op, true)` also returns the activation's input.
    pub act: Option<(UnaryOp, bool)>,
    /// One extra column of workgroups writes the row sums of op(A) here.
    pub rowsum: Option<&'a Storage>,
    /// A tensor added to the product, or act'(it) multiplied in (see `Aux`).
    pub aux: Option<Aux<'a>>,
}

impl GpuBackend {
    /// `act(op(A)·op(B) + bias)` in one dispatch of the device's matmul design, with the
    /// rest of `e` (see `Epilogue`). Returns the product (the activation's input when it
    /// is kept) and, second, the kept activation's output.
    pub(super) fn matmul_fused(
        &self,
        a: &Storage,
        b: &Storage,
        s: &MatmulSpec,
        e: Epilogue,
    ) -> Result<(Storage, Option<Storage>)> {
        let Epilogue { bias, act, rowsum, aux } = e;
        if s.batch > 65_535 {
            return Err(Error::Invalid(format!("matmul batch {} exceeds 65535", s.batch)));
        }
        let c = self.alloc(s.batch * s.m * s.n)?;
        let keep_pre = act.is_some_and(|(_, keep)| keep);
        let post = keep_pre.then(|| self.alloc(s.batch * s.m * s.n)).transpose()?;
        // Placeholders: one per writable slot (WebGPU forbids one buffer at two of them).
        let (dummy_in, dummy_rowsum, dummy_post) = (self.dummy()?, self.dummy()?, self.dummy()?);
        let (act_code, act_a, act_b) = act.map_or((0, 0.0, 0.0), |(op, _)| {
            let (code, a, b) = unary_code(op);
            (code + 1, a, b)
        });
        let p = MatmulParams {
            m: u(s.m),
            n: u(s.n),
            k: u(s.k),
            trans_a: s.trans_a as u32,
            trans_b: s.trans_b as u32,
            a_batch_stride: u(s.a_batch_stride),
            b_batch_stride: u(s.b_batch_stride),
            has_bias: bias.is_some() as u32,
            act: act_code,
            act_a,
            act_b,
            rowsum: rowsum.is_some() as u32,
            keep_pre: keep_pre as u32,
            aux: match aux {
                None => 0,
                Some(Aux::Add(_)) => 1,
                Some(Aux::ActGrad(_)) => 2,
            },
            ..Default::default()
        };
        let bias = bias.unwrap_or(&dummy_in);
        let acc = match aux {
            Some(Aux::Add(t) | Aux::ActGrad(t)) => t,
            None => &dummy_in,
        };
        let outs = [&c, rowsum.unwrap_or(&dummy_rowsum), post.as_ref().unwrap_or(&dummy_post)];
        let extra = rowsum.is_some() as u32;
        // Workgroup grid per design: (column tiles [+1 for row sums], row tiles, batch).
        let grid = |tn: usize, tm: usize| [u(s.n.div_ceil(tn)) + extra, u(s.m.div_ceil(tm)), u(s.batch)];
        let aligned = !s.trans_a
            && s.k % 4 == 0
            && (s.trans_b || s.n % 4 == 0)
            && s.a_batch_stride % 4 == 0
            && s.b_batch_stride % 4 == 0;
        // I4/I5 are A and B again, read as vec4 by matmul_lanes_vec4.
        let ins = [a, b, bias, a, b, acc];
        let (kernel, dims) = match self.design.matmul {
            super::MatmulKernel::Subgroup => (&MATMUL_SUBGROUP, grid(64, 32)),
            super::MatmulKernel::Lanes if aligned => (&MATMUL_LANES_VEC4, grid(32, 64)),
            super::MatmulKernel::Lanes => (&MATMUL_LANES, grid(32, 64)),
            super::MatmulKernel::Tiled if self.design.large_tiles && s.m >= 128 && s.n >= 128 => {
                (&MATMUL_TILED_128, grid(128, 128))
            }
            super::MatmulKernel::Tiled => (&MATMUL_TILED, grid(64, 64)),
        };
        self.dispatch(kernel, &p, &ins, &outs, dims)?;
        Ok((c, post))
    }

    /// LayerNorm of `x` (or of `x + dropout(a)`, then also returning that sum):
    /// one dispatch of `layernorm.wgsl`.
    pub(super) fn layernorm_forward(
        &self,
        x: &Storage,
        a: Option<&Storage>,
        gamma: &Storage,
        beta: &Storage,
        r: &ResidualNormSpec,
    ) -> Result<(Storage, Storage, Storage, Option<Storage>)> {
        let (rows, cols) = (r.rows, r.cols);
        // The statistics as (mean, rstd) pairs in one buffer, which `mean` and `rstd` both
        // hold: the backward then fits 8 storage buffers (shaders/layernorm.wgsl).
        let (y, stats) = (self.alloc(rows * cols)?, self.alloc(2 * rows)?);
        let s = a.map(|_| self.alloc(rows * cols)).transpose()?;
        let (dummy_in, dummy_out) = (self.dummy()?, self.dummy()?);
        let p = LayerNormParams {
            rows: u(rows),
            cols: u(cols),
            eps: r.eps,
            residual: a.is_some() as u32,
            dropout: r.dropout,
            seed: r.seed,
            ..Default::default()
        };
        let (k, groups) = self.row_kernel(&LAYERNORM, &LAYERNORM_LANES, rows);
        let ins = [x, a.unwrap_or(&dummy_in), gamma, beta];
        let unused = self.dummy()?; // O3: the pairs in O2 replaced it
        self.dispatch(k, &p, &ins, &[&y, &stats, &unused, s.as_ref().unwrap_or(&dummy_out)], groups)?;
        Ok((y, stats.clone(), stats, s))
    }

    /// LayerNorm backward: row workgroups for dx, then workgroups for dγ/dβ in the same
    /// dispatch (on GPUs split over row chunks and finished by a second dispatch); with
    /// `r.dropout > 0` it also returns `dropout(dx)`, the gradient of a residual branch.
    pub(super) fn layernorm_backward_fused(
        &self,
        saved: &NormSaved,
        gamma: &Storage,
        dy: &Storage,
        r: &ResidualNormSpec,
    ) -> Result<(NormGrads, Option<Storage>)> {
        let NormSaved { x, mean, rstd } = *saved;
        let (rows, cols) = (r.rows, r.cols);
        let (dx, dgamma, dbeta) = (self.alloc(rows * cols)?, self.alloc(cols)?, self.alloc(cols)?);
        let da = (r.dropout > 0.0).then(|| self.alloc(rows * cols)).transpose()?;
        let (dummy, dummy_da) = (self.dummy()?, self.dummy()?);
        let ins = [x, gamma, mean, rstd, dy];
        let outs = [&dx, &dgamma, &dbeta, da.as_ref().unwrap_or(&dummy_da)];
        let base = LayerNormParams {
            rows: u(rows),
            cols: u(cols),
            dropout: r.dropout,
            seed: r.seed,
            ..Default::default()
        };
        if self.design.row_lanes {
            // Software Vulkan: 64 rows per workgroup, then one serial loop per column.
            let row_groups = rows.div_ceil(64);
            let p = LayerNormParams { param_group0: u(row_groups), chunk_rows: 0, ..base };
            let groups = groups_for(row_groups + cols.div_ceil(64));
            self.dispatch(&LAYERNORM_BACKWARD_DX_LANES, &p, &ins, &outs, groups)?;
        } else {
            // GPUs: a workgroup per row; each column's rows split into chunks whose
            // partial sums a second dispatch adds (a serial loop over thousands of rows
            // would idle the GPU for milliseconds).
            const CHUNK_ROWS: usize = 256;
            let chunks = rows.div_ceil(CHUNK_ROWS).max(1);
            let partials = self.alloc(chunks * 2 * cols)?;
            let outs = [&dx, &partials, &dummy, da.as_ref().unwrap_or(&dummy_da)];
            let p = LayerNormParams { param_group0: u(rows), chunk_rows: u(CHUNK_ROWS), ..base };
            let groups = groups_for(rows + cols.div_ceil(256) * chunks);
            self.dispatch(&LAYERNORM_BACKWARD_DX, &p, &ins, &outs, groups)?;
            self.dispatch(
                &LAYERNORM_PARAMS_FINISH,
                &LayerNormParams { chunks: u(chunks), cols: u(cols), ..Default::default() },
                &[&partials],
                &[&dgamma, &dbeta],
                ew(cols),
            )?;
        }
        Ok((NormGrads { dx, dgamma, dbeta }, da))
    }
}
