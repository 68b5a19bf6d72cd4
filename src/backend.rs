//! The op interface both backends implement (Burn-style): the autograd layer and every
//! model call these primitives and never know which device runs them.
//!
//! Each primitive writes a fresh output (or updates optimizer state in place) and takes
//! its sizes from a small spec struct, so the CPU reference and the WGSL launcher of a
//! kernel read the same parameters.
use crate::error::Result;
use crate::shape::StridedView;
pub use crate::storage::Storage;

/// `C[b] = op(A[b]) · op(B[b]) (+ bias)`, row-major; `A` is `[m, k]` (or `[k, m]` when
/// `trans_a`), `B` is `[k, n]` (or `[n, k]`). A batch stride of 0 reuses one matrix
/// for every batch (weights).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatmulSpec {
    pub batch: usize,
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub trans_a: bool,
    pub trans_b: bool,
    pub a_batch_stride: usize,
    pub b_batch_stride: usize,
}

impl MatmulSpec {
    pub fn plain(m: usize, n: usize, k: usize) -> Self {
        Self {
            batch: 1,
            m,
            n,
            k,
            trans_a: false,
            trans_b: false,
            a_batch_stride: m * k,
            b_batch_stride: k * n,
        }
    }
    pub fn flops(&self) -> f64 {
        2.0 * (self.batch * self.m * self.n * self.k) as f64
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinaryOp {
    Add,
    Sub,
    Mul,
    Div,
}

/// Pointwise maps. `Affine(a, b)` is `a·x + b` (scale, shift, negate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UnaryOp {
    Affine(f32, f32),
    Relu,
    Gelu,
    Sqrt,
    Exp,
    Square,
}

/// Fused multi-head scaled-dot-product attention over `batch` entries of `lq` query and
/// `lk` key rows, each row `heads·dh` contiguous (the layout a Linear layer produces).
/// Where the rows of entry `b` sit is each operand's `RowLayout`, so a sequence axis
/// inside a larger tensor (TSA's channel axis) needs no permute. Entry `b` uses query
/// set `b % q_batch`: `q_batch < batch` shares queries across the batch without
/// materialising the broadcast (TSA's router), and dQ sums over the entries sharing a
/// set. Dropout acts on the attention weights, with its mask drawn from a counter-based
/// RNG, never stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttnSpec {
    pub batch: usize,
    /// Number of distinct query sets; divides `batch` (= `batch` when nothing is shared).
    pub q_batch: usize,
    pub heads: usize,
    pub lq: usize,
    pub lk: usize,
    pub dh: usize,
    pub causal: bool,
    pub dropout: f32,
    pub seed: u32,
    /// Rows of Q (and dQ), by query set; of O (and dO), by entry; of K and V (dK, dV).
    pub q_layout: RowLayout,
    pub o_layout: RowLayout,
    pub kv_layout: RowLayout,
}

/// Where row `i` of batch entry `b` starts (in elements):
/// `(b / inner)·outer_stride + (b % inner)·inner_stride + i·row_stride`.
/// `[B, L, w]` is `contiguous(L, w)`; `[B1, L, B2, w]` attended along L with entry
/// `b1·B2 + b2` is `interleaved(L, B2, w)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RowLayout {
    pub inner: usize,
    pub outer_stride: usize,
    pub inner_stride: usize,
    pub row_stride: usize,
}

impl RowLayout {
    pub fn contiguous(len: usize, width: usize) -> Self {
        Self { inner: 1, outer_stride: len * width, inner_stride: 0, row_stride: width }
    }
    pub fn interleaved(len: usize, inner: usize, width: usize) -> Self {
        Self { inner, outer_stride: len * inner * width, inner_stride: width, row_stride: inner * width }
    }
    pub fn row(&self, b: usize, i: usize) -> usize {
        (b / self.inner) * self.outer_stride + (b % self.inner) * self.inner_stride + i * self.row_stride
    }
}

impl AttnSpec {
    pub fn scale(&self) -> f32 {
        1.0 / (self.dh as f32).sqrt()
    }
}

/// AdamW hyper-parameters for one step (Loshchilov & Hutter: decoupled weight decay).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamWStep {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
    /// 1-based step count, for bias correction.
    pub t: u32,
    /// Global-norm clip threshold; `<= 0` disables clipping.
    pub max_norm: f32,
}

impl AdamWStep {
    /// (1 - beta1^t, 1 - beta2^t), computed once on the host for both backends.
    pub fn bias_corrections(&self) -> (f32, f32) {
        (1.0 - self.beta1.powi(self.t as i32), 1.0 - self.beta2.powi(self.t as i32))
    }
}

/// The shader op codes of `UnaryOp` (code, a, b) and `BinaryOp`: `unary_op`/`unary_grad`
/// in shaders/common.wgsl and `binary` in shaders/elementwise.wgsl switch on them.
pub fn unary_code(op: UnaryOp) -> (u32, f32, f32) {
    match op {
        UnaryOp::Affine(a, b) => (0, a, b),
        UnaryOp::Relu => (1, 0.0, 0.0),
        UnaryOp::Gelu => (2, 0.0, 0.0),
        UnaryOp::Sqrt => (3, 0.0, 0.0),
        UnaryOp::Exp => (4, 0.0, 0.0),
        UnaryOp::Square => (5, 0.0, 0.0),
    }
}

pub fn binary_code(op: BinaryOp) -> u32 {
    match op {
        BinaryOp::Add => 0,
        BinaryOp::Sub => 1,
        BinaryOp::Mul => 2,
        BinaryOp::Div => 3,
    }
}

/// One parameter's tensors in an optimizer step: `param`, `m` and `v` are updated in place.
pub struct AdamWTensors<'a> {
    pub param: &'a Storage,
    pub grad: &'a Storage,
    pub m: &'a Storage,
    pub v: &'a Storage,
}

/// Counters a test or benchmark reads to prove "one submit per step".
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    pub dispatches: u64,
    pub submits: u64,
    pub bytes_uploaded: u64,
    pub bytes_downloaded: u64,
    pub buffers_created: u64,
}

impl std::ops::Sub for Counters {
    type Output = Counters;
    fn sub(self, o: Counters) -> Counters {
        Counters {
            dispatches: self.dispatches - o.dispatches,
            submits: self.submits - o.submits,
            bytes_uploaded: self.bytes_uploaded - o.bytes_uploaded,
            bytes_downloaded: self.bytes_downloaded - o.bytes_downloaded,
            buffers_created: self.buffers_created - o.buffers_created,
        }
    }
}

pub struct LayerNormOut {
    pub y: Storage,
    pub mean: Storage,
    pub rstd: Storage,
}

/// The post-LN residual sub-layer `y = LayerNorm(x + dropout(a))` over rows of `cols`.
/// `dropout = 0` means no dropout; the mask of element `i` of `a` is
/// `rng::uniform(seed, i) >= dropout`, exactly as `Backend::dropout`'s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResidualNormSpec {
    pub rows: usize,
    pub cols: usize,
    pub eps: f32,
    pub dropout: f32,
    pub seed: u32,
}

impl ResidualNormSpec {
    /// The LayerNorm part.
    pub fn norm(&self) -> NormSpec {
        NormSpec { rows: self.rows, cols: self.cols, eps: self.eps }
    }
}

/// A LayerNorm over `rows` rows of `cols` values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormSpec {
    pub rows: usize,
    pub cols: usize,
    pub eps: f32,
}

/// A BatchNorm1d over `[n, c]` (statistics per channel over `n`), PyTorch's momentum.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatchNormSpec {
    pub n: usize,
    pub c: usize,
    pub eps: f32,
    pub momentum: f32,
}

/// A BatchNorm1d's affine parameters and running statistics (`[c]` each).
pub struct BatchNormParams<'a> {
    pub gamma: &'a Storage,
    pub beta: &'a Storage,
    pub running_mean: &'a Storage,
    pub running_var: &'a Storage,
}

/// What a norm's forward keeps for its backward: the input and its mean and 1/std (per
/// row for LayerNorm, per channel for BatchNorm).
#[derive(Clone, Copy)]
pub struct NormSaved<'a> {
    pub x: &'a Storage,
    pub mean: &'a Storage,
    pub rstd: &'a Storage,
}

/// What the attention forward keeps for its backward: the inputs, the output and the
/// per-row log-sum-exp (the probabilities are recomputed from it).
#[derive(Clone, Copy)]
pub struct AttnSaved<'a> {
    pub q: &'a Storage,
    pub k: &'a Storage,
    pub v: &'a Storage,
    pub o: &'a Storage,
    pub lse: &'a Storage,
}

/// `y`, the LayerNorm input `s = x + dropout(a)` (for the backward) and its statistics.
pub struct ResidualNormOut {
    pub y: Storage,
    pub s: Storage,
    pub mean: Storage,
    pub rstd: Storage,
}

impl ResidualNormOut {
    /// What the LayerNorm backward reads: its input `s` and statistics.
    pub fn saved(&self) -> NormSaved<'_> {
        NormSaved { x: &self.s, mean: &self.mean, rstd: &self.rstd }
    }
}

pub struct NormGrads {
    pub dx: Storage,
    pub dgamma: Storage,
    pub dbeta: Storage,
}

/// The primitives. Row counts/columns are passed explicitly; tensors are contiguous
/// unless a `StridedView` says otherwise.
pub trait Backend: Send + Sync {
    /// Human-readable identity: "cpu (rayon, 2 threads)" or the adapter name.
    fn name(&self) -> String;
    fn is_gpu(&self) -> bool;
    fn upload(&self, data: &[f32]) -> Result<Storage>;
    fn download(&self, s: &Storage) -> Result<Vec<f32>>;
    fn fill(&self, n: usize, value: f32) -> Result<Storage>;

    fn matmul(&self, a: &Storage, b: &Storage, bias: Option<&Storage>, s: &MatmulSpec) -> Result<Storage>;
    /// `act(A·B + bias)`, the activation fused into the matmul where a backend can (one
    /// pass over the output while it is in cache). Returns `(pre, post)`; `pre` (the
    /// activation's input, which its backward needs) only when `keep_pre`.
    fn matmul_act(
        &self,
        a: &Storage,
        b: &Storage,
        bias: Option<&Storage>,
        s: &MatmulSpec,
        act: UnaryOp,
        keep_pre: bool,
    ) -> Result<(Option<Storage>, Storage)> {
        let pre = self.matmul(a, b, bias, s)?;
        let post = self.unary(act, &pre)?;
        Ok((keep_pre.then_some(pre), post))
    }
    /// `A·B + acc` (`acc` shaped like the product): a gradient accumulated in the
    /// matmul's epilogue where a backend can (the default: matmul, then add).
    fn matmul_acc(&self, a: &Storage, b: &Storage, s: &MatmulSpec, acc: &Storage) -> Result<Storage> {
        let c = self.matmul(a, b, None, s)?;
        let view = StridedView::contiguous(&[s.batch * s.m * s.n]);
        self.binary(BinaryOp::Add, &c, &view, acc, &view)
    }
    /// `(A·B) ⊙ act'(pre)`: the backward of `act(pre)` fused into the matmul that
    /// produces its output gradient (the default: matmul, then `unary_backward`).
    fn matmul_act_backward(
        &self,
        a: &Storage,
        b: &Storage,
        s: &MatmulSpec,
        act: UnaryOp,
        pre: &Storage,
    ) -> Result<Storage> {
        let c = self.matmul(a, b, None, s)?;
        self.unary_backward(act, pre, &c)
    }
    /// A Linear's parameter gradients from `dy` `[rows, out]` and `x` `[rows, inp]`:
    /// `dW = dyᵀ·x` `[out, inp]` and, with `with_bias`, `db = Σ_rows dy` `[out]`, in one
    /// pass where a backend can (the default: a matmul and a reduction).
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
        let dw = self.matmul(dy, x, None, &spec)?;
        let db = with_bias.then(|| self.reduce_sum(dy, 1, rows, out)).transpose()?;
        Ok((dw, db))
    }
    /// `out = a ∘ b`, each read through its (broadcast) view of the output shape.
    fn binary(
        &self,
        op: BinaryOp,
        a: &Storage,
        av: &StridedView,
        b: &Storage,
        bv: &StridedView,
    ) -> Result<Storage>;
    fn unary(&self, op: UnaryOp, x: &Storage) -> Result<Storage>;
    /// `dx = dy · f'(x)` for the non-affine unary maps.
    fn unary_backward(&self, op: UnaryOp, x: &Storage, dy: &Storage) -> Result<Storage>;
    /// Gather `src` through `view` into a fresh contiguous buffer.
    fn copy_view(&self, src: &Storage, view: &StridedView) -> Result<Storage>;
    /// Scatter contiguous `src` into `dst` through `view` of `dst` (for concat and the
    /// backward of slicing). `dst` is updated in place.
    fn copy_into(&self, src: &Storage, dst: &Storage, view: &StridedView) -> Result<()>;
    /// Sum `[outer, n, inner]` over `n`.
    fn reduce_sum(&self, x: &Storage, outer: usize, n: usize, inner: usize) -> Result<Storage>;

    fn softmax(&self, x: &Storage, rows: usize, cols: usize) -> Result<Storage>;
    fn softmax_backward(&self, y: &Storage, dy: &Storage, rows: usize, cols: usize) -> Result<Storage>;

    fn layernorm(&self, x: &Storage, gamma: &Storage, beta: &Storage, s: &NormSpec) -> Result<LayerNormOut>;
    fn layernorm_backward(
        &self,
        saved: &NormSaved,
        gamma: &Storage,
        dy: &Storage,
        s: &NormSpec,
    ) -> Result<NormGrads>;

    /// `y = LayerNorm(x + dropout(a))` in one pass where a backend can (the default
    /// composes dropout, add and layernorm).
    fn residual_layernorm(
        &self,
        x: &Storage,
        a: &Storage,
        gamma: &Storage,
        beta: &Storage,
        r: &ResidualNormSpec,
    ) -> Result<ResidualNormOut> {
        let d = if r.dropout > 0.0 { self.dropout(a, r.dropout, r.seed)? } else { a.clone() };
        let view = StridedView::contiguous(&[r.rows, r.cols]);
        let s = self.binary(BinaryOp::Add, x, &view, &d, &view)?;
        let ln = self.layernorm(&s, gamma, beta, &r.norm())?;
        Ok(ResidualNormOut { y: ln.y, s, mean: ln.mean, rstd: ln.rstd })
    }
    /// Its backward: `(d s = dx, dγ, dβ)` and `da = dropout(ds)`.
    fn residual_layernorm_backward(
        &self,
        out: &ResidualNormOut,
        gamma: &Storage,
        dy: &Storage,
        r: &ResidualNormSpec,
    ) -> Result<(NormGrads, Storage)> {
        let g = self.layernorm_backward(&out.saved(), gamma, dy, &r.norm())?;
        let da = if r.dropout > 0.0 { self.dropout(&g.dx, r.dropout, r.seed)? } else { g.dx.clone() };
        Ok((g, da))
    }

    /// BatchNorm1d over `[n, c]`: statistics over `n` per channel. In training it returns
    /// batch mean and rstd and updates `running_mean/var` in place (momentum, unbiased var).
    fn batchnorm_train(&self, x: &Storage, p: &BatchNormParams, s: &BatchNormSpec) -> Result<LayerNormOut>;
    /// With the running statistics (`s.momentum` unused).
    fn batchnorm_eval(&self, x: &Storage, p: &BatchNormParams, s: &BatchNormSpec) -> Result<Storage>;
    fn batchnorm_backward(
        &self,
        saved: &NormSaved,
        gamma: &Storage,
        dy: &Storage,
        s: &BatchNormSpec,
    ) -> Result<NormGrads>;

    /// Inverted dropout with a counter-based mask: element `i` survives when
    /// `hash(seed, i) >= p`; the backward pass calls the same kernel on `dy`.
    fn dropout(&self, x: &Storage, p: f32, seed: u32) -> Result<Storage>;

    /// Returns `(out, lse)`; `lse` is the per-row log-sum-exp the backward pass reuses.
    fn attention(&self, q: &Storage, k: &Storage, v: &Storage, s: &AttnSpec) -> Result<(Storage, Storage)>;
    fn attention_backward(
        &self,
        f: &AttnSaved,
        dout: &Storage,
        s: &AttnSpec,
    ) -> Result<(Storage, Storage, Storage)>;

    /// Σ x² over every element of every tensor, as a 1-element buffer on the device
    /// (the global gradient norm², read by `adamw` without a sync).
    fn sumsq(&self, xs: &[&Storage]) -> Result<Storage>;
    /// One AdamW update of every parameter in `ts`, in place. `sumsq` is a 1-element
    /// buffer holding the global squared gradient norm; the clip factor is computed on
    /// the device from it.
    fn adamw(&self, ts: &[AdamWTensors], sumsq: &Storage, h: &AdamWStep) -> Result<()>;

    /// Submit recorded work (no-op on the CPU backend). Returns after queueing.
    fn flush(&self) -> Result<()>;
    /// Submit and wait until the device is idle (benchmarks, timing).
    fn sync(&self) -> Result<()>;
    fn counters(&self) -> Counters;
    /// Per kernel entry point so far: dispatches and, when profiling
    /// (`ZLIK_GPU_PROFILE=1`), seconds. Empty on backends without kernels.
    fn dispatches_by_kernel(&self) -> Vec<(&'static str, u64, f64)> {
        Vec::new()
    }
}
