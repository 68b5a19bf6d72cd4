//! The op interface on wgpu: each method records its kernels into the open pass.
//! Parameters are one typed struct per kernel family (`params.rs`), mirrored in WGSL.
use super::fused::{Aux, Epilogue};
use super::params::*;
use super::{groups_for, GpuBackend, Kernel};
use crate::backend::*;
use crate::error::{Error, Result};
use crate::shape::{StridedView, MAX_RANK};

macro_rules! kernels {
    ($($name:ident = $params:ident $([$pre:literal])? $file:literal :: $entry:literal ($ins:literal -> $outs:literal);)*) => {
        $(pub(crate) const $name: Kernel = Kernel {
            file: $file,
            // `[pre] file`: a shared fragment (helpers) prepended to the file.
            src: concat!($(include_str!(concat!("../../shaders/", $pre)), "\n",)? include_str!(concat!("../../shaders/", $file))),
            params: <$params as KernelParams>::WGSL,
            reads: <$params as KernelParams>::READS,
            writes: <$params as KernelParams>::WRITES,
            entry: $entry,
            inputs: $ins,
            outputs: $outs,
            first_output: super::FIRST_OUTPUT,
        };)*
        /// Every kernel of `shaders/`, for the WGSL dump (`super::catalog`).
        pub(crate) const ALL: &[&Kernel] = &[$(&$name),*];
    };
}

kernels! {
    UNARY = ElementwiseParams "elementwise.wgsl" :: "unary" (1 -> 1);
    UNARY_BACKWARD = ElementwiseParams "elementwise.wgsl" :: "unary_backward" (2 -> 1);
    BINARY = ElementwiseParams "elementwise.wgsl" :: "binary" (2 -> 1);
    DROPOUT = ElementwiseParams "elementwise.wgsl" :: "dropout" (1 -> 1);
    FILL = ElementwiseParams "elementwise.wgsl" :: "fill" (0 -> 1);
    COPY_VIEW = ElementwiseParams "elementwise.wgsl" :: "copy_view" (1 -> 1);
    COPY_INTO = ElementwiseParams "elementwise.wgsl" :: "copy_into" (1 -> 1);
    REDUCE_ROWS = ReduceParams "reduce.wgsl" :: "reduce_rows" (1 -> 1);
    REDUCE_COLS = ReduceParams "reduce.wgsl" :: "reduce_cols" (1 -> 1);
    SOFTMAX = NormParams "norm.wgsl" :: "softmax" (1 -> 1);
    SOFTMAX_LANES = NormParams "norm.wgsl" :: "softmax_lanes" (1 -> 1);
    SOFTMAX_BACKWARD_LANES = NormParams "norm.wgsl" :: "softmax_backward_lanes" (2 -> 1);
    SOFTMAX_BACKWARD = NormParams "norm.wgsl" :: "softmax_backward" (2 -> 1);
    LAYERNORM = LayerNormParams "layernorm.wgsl" :: "layernorm_forward" (4 -> 4);
    LAYERNORM_LANES = LayerNormParams "layernorm.wgsl" :: "layernorm_forward_lanes" (4 -> 4);
    LAYERNORM_BACKWARD_DX = LayerNormParams "layernorm.wgsl" :: "layernorm_backward_dx" (5 -> 4);
    LAYERNORM_BACKWARD_DX_LANES = LayerNormParams "layernorm.wgsl" :: "layernorm_backward_dx_lanes" (5 -> 4);
    LAYERNORM_PARAMS_FINISH = LayerNormParams "layernorm.wgsl" :: "layernorm_params_finish" (1 -> 2);
    BATCHNORM_STATS = NormParams "norm.wgsl" :: "batchnorm_stats" (1 -> 4);
    BATCHNORM_APPLY = NormParams "norm.wgsl" :: "batchnorm_apply" (5 -> 1);
    BATCHNORM_BACKWARD_PARAMS = NormParams "norm.wgsl" :: "batchnorm_backward_params" (5 -> 3);
    BATCHNORM_BACKWARD_DX = NormParams "norm.wgsl" :: "batchnorm_backward_dx" (5 -> 3);
    MATMUL_TILED = MatmulParams ["matmul_common.wgsl"] "matmul.wgsl" :: "matmul_tiled" (6 -> 3);
    MATMUL_TILED_128 = MatmulParams ["matmul_common.wgsl"] "matmul.wgsl" :: "matmul_tiled_128" (6 -> 3);
    MATMUL_LANES = MatmulParams ["matmul_common.wgsl"] "matmul.wgsl" :: "matmul_lanes" (6 -> 3);
    MATMUL_LANES_VEC4 = MatmulParams ["matmul_common.wgsl"] "matmul.wgsl" :: "matmul_lanes_vec4" (6 -> 3);
    MATMUL_SUBGROUP = MatmulParams ["matmul_common.wgsl"] "matmul_subgroup.wgsl" :: "matmul_subgroup" (6 -> 3);
    ATTENTION = AttentionParams "attention.wgsl" :: "attention_forward" (3 -> 2);
    ATTENTION_BACKWARD_D = AttentionParams "attention.wgsl" :: "attention_backward_d" (6 -> 1);
    ATTENTION_BACKWARD = AttentionParams "attention.wgsl" :: "attention_backward" (7 -> 3);
}

pub(super) fn u(x: usize) -> u32 {
    x as u32
}

/// Elementwise launch: 256 invocations per workgroup, one element each.
pub(super) fn ew(n: usize) -> [u32; 3] {
    groups_for(n.div_ceil(256))
}

/// Push a strided view as [offset, shape[6], strides[6]] (see `view_index` in WGSL).
/// `xs` as `MAX_RANK` words, `fill` past its end (unit extents, zero strides).
fn ranked(xs: &[usize], fill: u32) -> impl Iterator<Item = u32> + '_ {
    (0..MAX_RANK).map(move |d| xs.get(d).map_or(fill, |&e| u(e)))
}

/// The parameters of a gather/scatter of `n` elements through `v` (rank ≤ `MAX_RANK`).
fn view_params(n: usize, v: &StridedView) -> Result<ElementwiseParams> {
    if v.shape.len() > MAX_RANK {
        return Err(Error::Invalid(format!("view of rank {} exceeds {MAX_RANK}", v.shape.len())));
    }
    Ok(ElementwiseParams {
        n: u(n),
        rank: u(v.shape.len()),
        a_off: u(v.offset),
        shape: lanes(ranked(&v.shape, 1)),
        strides: lanes(ranked(&v.strides, 0)),
        ..Default::default()
    })
}

impl GpuBackend {
    pub(super) fn dummy(&self) -> Result<Storage> {
        self.alloc(1)
    }

    /// Row kernels: a workgroup per row on GPUs, an invocation per row (64 per
    /// workgroup) on software Vulkan.
    pub(super) fn row_kernel<'k>(
        &self,
        gpu: &'k Kernel,
        lanes: &'k Kernel,
        rows: usize,
    ) -> (&'k Kernel, [u32; 3]) {
        if self.design.row_lanes {
            (lanes, groups_for(rows.div_ceil(64)))
        } else {
            (gpu, groups_for(rows))
        }
    }
}

impl Backend for GpuBackend {
    fn name(&self) -> String {
        format!("{} ({}, {})", self.report.name, self.report.backend, self.report.driver_info)
    }
    fn is_gpu(&self) -> bool {
        true
    }
    fn upload(&self, data: &[f32]) -> Result<Storage> {
        self.upload_words(bytemuck::cast_slice(data), data.len())
    }
    fn download(&self, s: &Storage) -> Result<Vec<f32>> {
        match s {
            Storage::Gpu(b) => self.read(b),
            Storage::Cpu(_) => {
                Err(Error::DeviceMismatch { op: "download", a: "wgpu".into(), b: "cpu".into() })
            }
        }
    }
    fn fill(&self, n: usize, value: f32) -> Result<Storage> {
        let y = self.alloc(n)?;
        self.dispatch(
            &FILL,
            &ElementwiseParams { n: u(n), a: value, ..Default::default() },
            &[],
            &[&y],
            ew(n),
        )?;
        Ok(y)
    }

    fn matmul(&self, a: &Storage, b: &Storage, bias: Option<&Storage>, s: &MatmulSpec) -> Result<Storage> {
        Ok(self.matmul_fused(a, b, s, Epilogue { bias, ..Default::default() })?.0)
    }

    fn matmul_acc(&self, a: &Storage, b: &Storage, s: &MatmulSpec, acc: &Storage) -> Result<Storage> {
        Ok(self.matmul_fused(a, b, s, Epilogue { aux: Some(Aux::Add(acc)), ..Default::default() })?.0)
    }

    fn matmul_act_backward(
        &self,
        a: &Storage,
        b: &Storage,
        s: &MatmulSpec,
        act: UnaryOp,
        pre: &Storage,
    ) -> Result<Storage> {
        Ok(self
            .matmul_fused(
                a,
                b,
                s,
                Epilogue { act: Some((act, false)), aux: Some(Aux::ActGrad(pre)), ..Default::default() },
            )?
            .0)
    }

    fn matmul_act(
        &self,
        a: &Storage,
        b: &Storage,
        bias: Option<&Storage>,
        s: &MatmulSpec,
        act: UnaryOp,
        keep_pre: bool,
    ) -> Result<(Option<Storage>, Storage)> {
        let (c, post) =
            self.matmul_fused(a, b, s, Epilogue { bias, act: Some((act, keep_pre)), ..Default::default() })?;
        Ok(match post {
            Some(post) => (Some(c), post),
            None => (None, c),
        })
    }

    fn linear_param_grads(
        &self,
        dy: &Storage,
        x: &Storage,
        rows: usize,
        inp: usize,
        out: usize,
        with_bias: bool,
    ) -> Result<(Storage, Option<Storage>)> {
        let spec = MatmulSpec { trans_a: true, ..MatmulSpec::plain(out, inp, rows) };
        let db = with_bias.then(|| self.alloc(out)).transpose()?;
        let (dw, _) =
            self.matmul_fused(dy, x, &spec, Epilogue { rowsum: db.as_ref(), ..Default::default() })?;
        Ok((dw, db))
    }

    fn binary(
        &self,
        op: BinaryOp,
        a: &Storage,
        av: &StridedView,
        b: &Storage,
        bv: &StridedView,
    ) -> Result<Storage> {
        let n = av.numel();
        let y = self.alloc(n)?;
        let plain = |v: &StridedView| *v == StridedView::contiguous(&v.shape);
        let contiguous = plain(av) && plain(bv);
        if av.shape.len() > MAX_RANK {
            return Err(Error::Invalid(format!("binary op of rank {} exceeds {MAX_RANK}", av.shape.len())));
        }
        let p = ElementwiseParams {
            n: u(n),
            code: binary_code(op),
            rank: u(av.shape.len()),
            contiguous: contiguous as u32,
            a_off: u(av.offset),
            b_off: u(bv.offset),
            shape: lanes(ranked(&av.shape, 1)),
            // A's strides in entries 0..6, B's in 6..12.
            strides: lanes(ranked(&av.strides, 0).chain(ranked(&bv.strides, 0))),
            ..Default::default()
        };
        self.dispatch(&BINARY, &p, &[a, b], &[&y], ew(n))?;
        Ok(y)
    }

    fn unary(&self, op: UnaryOp, x: &Storage) -> Result<Storage> {
        let n = x.len();
        let y = self.alloc(n)?;
        let (code, a, b) = unary_code(op);
        let p = ElementwiseParams { n: u(n), code, a, b, ..Default::default() };
        self.dispatch(&UNARY, &p, &[x], &[&y], ew(n))?;
        Ok(y)
    }

    fn unary_backward(&self, op: UnaryOp, x: &Storage, dy: &Storage) -> Result<Storage> {
        let n = x.len();
        let y = self.alloc(n)?;
        let (code, a, _) = unary_code(op);
        let p = ElementwiseParams { n: u(n), code, a, ..Default::default() };
        self.dispatch(&UNARY_BACKWARD, &p, &[x, dy], &[&y], ew(n))?;
        Ok(y)
    }

    fn copy_view(&self, src: &Storage, view: &StridedView) -> Result<Storage> {
        let view = view.simplified();
        let n = view.numel();
        let y = self.alloc(n)?;
        self.dispatch(&COPY_VIEW, &view_params(n, &view)?, &[src], &[&y], ew(n))?;
        Ok(y)
    }

    fn copy_into(&self, src: &Storage, dst: &Storage, view: &StridedView) -> Result<()> {
        let view = view.simplified();
        let n = view.numel();
        self.dispatch(&COPY_INTO, &view_params(n, &view)?, &[src], &[dst], ew(n))
    }

    fn reduce_sum(&self, x: &Storage, outer: usize, n: usize, inner: usize) -> Result<Storage> {
        let y = self.alloc(outer * inner)?;
        let p = ReduceParams { outer: u(outer), n: u(n), inner: u(inner), pad0: 0 };
        if inner == 1 {
            self.dispatch(&REDUCE_ROWS, &p, &[x], &[&y], groups_for(outer))?;
        } else {
            self.dispatch(&REDUCE_COLS, &p, &[x], &[&y], ew(outer * inner))?;
        }
        Ok(y)
    }

    fn softmax(&self, x: &Storage, rows: usize, cols: usize) -> Result<Storage> {
        let y = self.alloc(rows * cols)?;
        let (k, groups) = self.row_kernel(&SOFTMAX, &SOFTMAX_LANES, rows);
        self.dispatch(
            k,
            &NormParams { rows: u(rows), cols: u(cols), ..Default::default() },
            &[x],
            &[&y],
            groups,
        )?;
        Ok(y)
    }
    fn softmax_backward(&self, y: &Storage, dy: &Storage, rows: usize, cols: usize) -> Result<Storage> {
        let dx = self.alloc(rows * cols)?;
        let (k, groups) = self.row_kernel(&SOFTMAX_BACKWARD, &SOFTMAX_BACKWARD_LANES, rows);
        self.dispatch(
            k,
            &NormParams { rows: u(rows), cols: u(cols), ..Default::default() },
            &[y, dy],
            &[&dx],
            groups,
        )?;
        Ok(dx)
    }

    fn layernorm(&self, x: &Storage, gamma: &Storage, beta: &Storage, s: &NormSpec) -> Result<LayerNormOut> {
        let r = ResidualNormSpec { rows: s.rows, cols: s.cols, eps: s.eps, dropout: 0.0, seed: 0 };
        let (y, mean, rstd, _) = self.layernorm_forward(x, None, gamma, beta, &r)?;
        Ok(LayerNormOut { y, mean, rstd })
    }
    fn layernorm_backward(
        &self,
        saved: &NormSaved,
        gamma: &Storage,
        dy: &Storage,
        s: &NormSpec,
    ) -> Result<NormGrads> {
        let r = ResidualNormSpec { rows: s.rows, cols: s.cols, eps: s.eps, dropout: 0.0, seed: 0 };
        Ok(self.layernorm_backward_fused(saved, gamma, dy, &r)?.0)
    }
    fn residual_layernorm(
        &self,
        x: &Storage,
        a: &Storage,
        gamma: &Storage,
        beta: &Storage,
        r: &ResidualNormSpec,
    ) -> Result<ResidualNormOut> {
        let (y, mean, rstd, s) = self.layernorm_forward(x, Some(a), gamma, beta, r)?;
        Ok(ResidualNormOut { y, s: s.unwrap_or_else(|| x.clone()), mean, rstd })
    }
    fn residual_layernorm_backward(
        &self,
        out: &ResidualNormOut,
        gamma: &Storage,
        dy: &Storage,
        r: &ResidualNormSpec,
    ) -> Result<(NormGrads, Storage)> {
        let (g, da) = self.layernorm_backward_fused(&out.saved(), gamma, dy, r)?;
        let da = da.unwrap_or_else(|| g.dx.clone());
        Ok((g, da))
    }

    fn batchnorm_train(&self, x: &Storage, p: &BatchNormParams, s: &BatchNormSpec) -> Result<LayerNormOut> {
        let BatchNormSpec { n, c, eps, momentum } = *s;
        let (gamma, beta, running_mean, running_var) = (p.gamma, p.beta, p.running_mean, p.running_var);
        let (y, mean, rstd) = (self.alloc(n * c)?, self.alloc(c)?, self.alloc(c)?);
        let np = NormParams { rows: u(n), cols: u(c), eps, momentum, ..Default::default() };
        self.dispatch(&BATCHNORM_STATS, &np, &[x], &[&mean, &rstd, running_mean, running_var], ew(c))?;
        self.dispatch(&BATCHNORM_APPLY, &np, &[x, gamma, beta, &mean, &rstd], &[&y], ew(n * c))?;
        Ok(LayerNormOut { y, mean, rstd })
    }
    fn batchnorm_eval(&self, x: &Storage, p: &BatchNormParams, s: &BatchNormSpec) -> Result<Storage> {
        let (n, c) = (s.n, s.c);
        let y = self.alloc(n * c)?;
        self.dispatch(
            &BATCHNORM_APPLY,
            &NormParams { rows: u(n), cols: u(c), eps: s.eps, eval: 1, ..Default::default() },
            &[x, p.gamma, p.beta, p.running_mean, p.running_var],
            &[&y],
            ew(n * c),
        )?;
        Ok(y)
    }
    fn batchnorm_backward(
        &self,
        saved: &NormSaved,
        gamma: &Storage,
        dy: &Storage,
        s: &BatchNormSpec,
    ) -> Result<NormGrads> {
        let (n, c) = (s.n, s.c);
        let (dx, dgamma, dbeta) = (self.alloc(n * c)?, self.alloc(c)?, self.alloc(c)?);
        let ins = [saved.x, gamma, saved.mean, saved.rstd, dy];
        let outs = [&dx, &dgamma, &dbeta];
        let np = NormParams { rows: u(n), cols: u(c), ..Default::default() };
        self.dispatch(&BATCHNORM_BACKWARD_PARAMS, &np, &ins, &outs, ew(c))?;
        self.dispatch(&BATCHNORM_BACKWARD_DX, &np, &ins, &outs, ew(n * c))?;
        Ok(NormGrads { dx, dgamma, dbeta })
    }

    fn dropout(&self, x: &Storage, p: f32, seed: u32) -> Result<Storage> {
        let n = x.len();
        let y = self.alloc(n)?;
        self.dispatch(
            &DROPOUT,
            &ElementwiseParams { n: u(n), a: p, seed, ..Default::default() },
            &[x],
            &[&y],
            ew(n),
        )?;
        Ok(y)
    }

    fn attention(&self, q: &Storage, k: &Storage, v: &Storage, s: &AttnSpec) -> Result<(Storage, Storage)> {
        check_dh(s)?;
        let o = self.alloc(s.batch * s.lq * s.heads * s.dh)?;
        let lse = self.alloc(s.batch * s.heads * s.lq)?;
        let rows = s.batch * s.heads * s.lq;
        let kernel = with_head_dim(&ATTENTION, s.dh);
        self.dispatch(&kernel, &attn_params(s), &[q, k, v], &[&o, &lse], groups_for(rows.div_ceil(64)))?;
        Ok((o, lse))
    }
    fn attention_backward(
        &self,
        f: &AttnSaved,
        dout: &Storage,
        s: &AttnSpec,
    ) -> Result<(Storage, Storage, Storage)> {
        let AttnSaved { q, k, v, o, lse } = *f;
        check_dh(s)?;
        let dq = self.alloc(q.len())?;
        let dk = self.alloc(k.len())?;
        let dv = self.alloc(v.len())?;
        // (D_i, LSE_i) per row: see attention_backward_d.
        let di = self.alloc(2 * lse.len())?;
        let rows = s.batch * s.heads * s.lq;
        let d_kernel = with_head_dim(&ATTENTION_BACKWARD_D, s.dh);
        let ins = [q, k, v, o, lse, dout];
        self.dispatch(&d_kernel, &attn_params(s), &ins, &[&di], groups_for(rows.div_ceil(64)))?;
        let k_groups = (s.batch * s.heads * s.lk).div_ceil(64);
        let q_groups = (s.q_batch * s.heads * s.lq).div_ceil(64);
        let p = AttentionParams { q_groups: u(q_groups), ..attn_params(s) };
        let kernel = with_head_dim(&ATTENTION_BACKWARD, s.dh);
        let ins = [q, k, v, o, lse, dout, &di];
        self.dispatch(&kernel, &p, &ins, &[&dq, &dk, &dv], groups_for(q_groups + k_groups))?;
        Ok((dq, dk, dv))
    }

    fn sumsq(&self, xs: &[&Storage]) -> Result<Storage> {
        let longest = xs.iter().map(|x| x.len()).max().unwrap_or(0);
        // Chunks of at least 64K elements, at most 64 per tensor.
        let chunk = longest.div_ceil(64).max(1 << 16);
        let chunks = longest.div_ceil(chunk).max(1);
        let slots = self.alloc(xs.len() * chunks)?;
        let g = super::multi::sumsq_group(self.report.max_storage_buffers_per_stage);
        let k = super::multi::sumsq_multi(g);
        let dummy = self.dummy()?;
        for (gi, group) in xs.chunks(g).enumerate() {
            let p = OptimParams {
                chunk: u(chunk),
                slot_base: u(gi * g * chunks),
                chunks: u(chunks),
                lens: lanes(group.iter().map(|x| u(x.len()))),
                ..Default::default()
            };
            let mut ins: Vec<&Storage> = group.to_vec();
            ins.resize(g, &dummy);
            self.dispatch(&k, &p, &ins, &[&slots], [u(chunks), 1, u(group.len())])?;
        }
        self.reduce_sum(&slots, 1, xs.len() * chunks, 1)
    }

    fn adamw(&self, ts: &[AdamWTensors], sumsq: &Storage, h: &AdamWStep) -> Result<()> {
        let (bc1, bc2) = h.bias_corrections();
        let hyper = OptimParams {
            lr: h.lr,
            beta1: h.beta1,
            beta2: h.beta2,
            eps: h.eps,
            weight_decay: h.weight_decay,
            bc1,
            bc2,
            max_norm: h.max_norm,
            ..Default::default()
        };
        let g = super::multi::adamw_group(self.report.max_storage_buffers_per_stage);
        let k = super::multi::adamw_multi(g);
        // Unused slots get placeholders: one read-only, and one per unused read-write
        // slot (WebGPU forbids one buffer bound both ways, or at two writable slots).
        // Only the last group can be short, so these are made once, for it.
        let dummy = self.dummy()?;
        let unused = 3 * (g - ts.len() % g) % (3 * g);
        let dummies_rw = (0..unused).map(|_| self.dummy()).collect::<Result<Vec<_>>>()?;
        for group in ts.chunks(g) {
            let p = OptimParams { lens: lanes(group.iter().map(|t| u(t.param.len()))), ..hyper };
            let mut ins: Vec<&Storage> = group.iter().map(|t| t.grad).collect();
            ins.resize(g, &dummy);
            ins.push(sumsq);
            let mut outs: Vec<&Storage> = group.iter().flat_map(|t| [t.param, t.m, t.v]).collect();
            outs.extend(&dummies_rw[..3 * g - outs.len()]);
            let longest = group.iter().map(|t| t.param.len()).max().unwrap_or(0);
            let [x, y, _] = groups_for(longest.div_ceil(256));
            self.dispatch(&k, &p, &ins, &outs, [x, y, u(group.len())])?;
        }
        Ok(())
    }

    fn flush(&self) -> Result<()> {
        self.submit(|_| {}).map(|_| ())
    }
    fn sync(&self) -> Result<()> {
        let idx = self.submit(|_| {})?;
        self.wait(idx)
    }
    fn counters(&self) -> Counters {
        self.counters_now()
    }
    fn dispatches_by_kernel(&self) -> Vec<(&'static str, u64, f64)> {
        self.by_kernel_now()
    }
}

/// An attention kernel for head dim `dh`: attention.wgsl with its `DH` constant defined.
pub(super) fn with_head_dim(k: &Kernel, dh: usize) -> Kernel {
    let (file, src) = super::generated_source(format!("{}+dh{dh}", k.file), || {
        format!("const DH: u32 = {dh}u;\n{}", k.src)
    });
    Kernel { file, src, ..*k }
}

/// The attention kernels keep dh-long rows in registers (at most 128 floats each).
fn check_dh(s: &AttnSpec) -> Result<()> {
    if s.q_batch == 0 || s.batch % s.q_batch != 0 {
        return Err(Error::Invalid(format!(
            "attention: {} query sets for a batch of {}",
            s.q_batch, s.batch
        )));
    }
    if s.dh > 128 {
        return Err(Error::Invalid(format!("attention head dim {} exceeds 128", s.dh)));
    }
    Ok(())
}

/// `q_groups` is the backward's (set by attention_backward).
fn attn_params(s: &AttnSpec) -> AttentionParams {
    let layout = |l: &RowLayout| [u(l.inner), u(l.outer_stride), u(l.inner_stride), u(l.row_stride)];
    AttentionParams {
        batch: u(s.batch),
        heads: u(s.heads),
        lq: u(s.lq),
        lk: u(s.lk),
        causal: s.causal as u32,
        dropout: s.dropout,
        seed: s.seed,
        scale: s.scale(),
        q_batch: u(s.q_batch),
        q_layout: layout(&s.q_layout),
        o_layout: layout(&s.o_layout),
        kv_layout: layout(&s.kv_layout),
        ..Default::default()
    }
}
