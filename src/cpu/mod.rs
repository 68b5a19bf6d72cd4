//! The native CPU backend: rayon over rows/batches, the `gemm` crate (AVX-512/AVX2/FMA
//! micro-kernels, runtime-detected) for matmul. It is also the reference every WGSL
//! kernel is tested against, so each kernel here is the plain algorithm.
mod attention;
mod matmul;
mod norm;
mod optim;
mod par;
pub mod pointwise;
mod strided;

use crate::backend::*;
use crate::error::{Error, Result};
use crate::shape::StridedView;
use rayon::prelude::*;
use std::sync::{Arc, RwLock, RwLockReadGuard, RwLockWriteGuard};

/// Below this many elements a pointwise op runs on one thread: rayon's fork/join costs
/// more than it saves.
pub(crate) const PAR_MIN: usize = 1 << 15;

#[derive(Default)]
pub struct CpuBackend;

/// Keep large tensor buffers in the malloc heap. glibc serves blocks above its mmap
/// threshold with a fresh mmap and returns them with munmap: every op output then pays
/// page faults and cross-core TLB shootdowns (measured: fused attention backward
/// 14 ms with warm heap vs 80 ms cold, the kernel time in `smp_call_function_many`).
/// One arena: the model runs on rayon workers (`on_pool`), and a worker's own arena
/// is made of 64 MiB heaps that glibc unmaps whenever one empties, whatever the trim
/// threshold; a batch-1024 quick prediction then faulted in 170 MB of fresh pages per
/// call (39k faults; 9k with one arena, one thread 9 % faster). Allocations are per op,
/// not per element; the shared lock cost the small planning call nothing on a quiet VM
/// and up to 12 % on a noisy one (benches/README.md, 2026-12-23).
pub(crate) fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        // SAFETY: mallopt only changes glibc's allocation thresholds.
        ONCE.call_once(|| unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
            libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
            libc::mallopt(libc::M_ARENA_MAX, 1);
        });
    }
}

/// Run `f` on a rayon worker thread. A parallel kernel called from a thread outside the
/// pool is injected into it and the caller sleeps until a worker finishes it: two
/// futex hand-offs per op (measured: ~30 % of a batch-1 prediction in the kernel's
/// scheduler). Called from a worker, the caller runs one half itself. The pool gets
/// 16 MiB stacks, since the caller's whole program now runs on one of them.
pub fn on_pool<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    static INIT: std::sync::Once = std::sync::Once::new();
    INIT.call_once(|| {
        // Before the workers start: a thread's arena is chosen at its first allocation.
        tune_allocator();
        // Fails only when a pool already exists (then it is used as it is).
        let _ = rayon::ThreadPoolBuilder::new().stack_size(16 << 20).build_global();
    });
    if rayon::current_thread_index().is_some() {
        return f();
    }
    rayon::scope(|_| f())
}

pub(crate) fn read(s: &Storage) -> Result<RwLockReadGuard<'_, Vec<f32>>> {
    match s {
        Storage::Cpu(v) => v.read().map_err(|_| Error::Invalid("cpu buffer lock poisoned".into())),
        Storage::Gpu(_) => Err(Error::DeviceMismatch { op: "cpu kernel", a: "cpu".into(), b: "wgpu".into() }),
    }
}

pub(crate) fn write(s: &Storage) -> Result<RwLockWriteGuard<'_, Vec<f32>>> {
    match s {
        Storage::Cpu(v) => v.write().map_err(|_| Error::Invalid("cpu buffer lock poisoned".into())),
        Storage::Gpu(_) => Err(Error::DeviceMismatch { op: "cpu kernel", a: "cpu".into(), b: "wgpu".into() }),
    }
}

pub(crate) fn wrap(v: Vec<f32>) -> Storage {
    Storage::Cpu(Arc::new(RwLock::new(v)))
}

/// `out[i] = f(i)`, in parallel when it pays.
pub(crate) fn generate(n: usize, f: impl Fn(usize) -> f32 + Sync + Send) -> Vec<f32> {
    if n >= PAR_MIN {
        (0..n).into_par_iter().map(f).collect()
    } else {
        (0..n).map(f).collect()
    }
}

impl Backend for CpuBackend {
    fn name(&self) -> String {
        format!("cpu (rayon, {} threads)", rayon::current_num_threads())
    }
    fn is_gpu(&self) -> bool {
        false
    }
    fn upload(&self, data: &[f32]) -> Result<Storage> {
        Ok(wrap(data.to_vec()))
    }
    fn download(&self, s: &Storage) -> Result<Vec<f32>> {
        Ok(read(s)?.clone())
    }
    fn fill(&self, n: usize, value: f32) -> Result<Storage> {
        Ok(wrap(vec![value; n]))
    }

    fn matmul(&self, a: &Storage, b: &Storage, bias: Option<&Storage>, s: &MatmulSpec) -> Result<Storage> {
        Ok(fused_matmul(a, b, bias, s, None, false)?.1)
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
        fused_matmul(a, b, bias, s, Some(act), keep_pre)
    }

    fn binary(
        &self,
        op: BinaryOp,
        a: &Storage,
        av: &StridedView,
        b: &Storage,
        bv: &StridedView,
    ) -> Result<Storage> {
        let (a, b) = (read(a)?, read(b)?);
        Ok(wrap(strided::binary(op, &a, av, &b, bv)))
    }

    fn unary(&self, op: UnaryOp, x: &Storage) -> Result<Storage> {
        let x = read(x)?;
        // One loop per op (the match outside it), so each vectorises on its own.
        Ok(wrap(match op {
            UnaryOp::Gelu => par::map(&x, |v| pointwise::unary(UnaryOp::Gelu, v)),
            UnaryOp::Relu => par::map(&x, |v| pointwise::unary(UnaryOp::Relu, v)),
            UnaryOp::Exp => par::map(&x, |v| pointwise::unary(UnaryOp::Exp, v)),
            op => par::map(&x, |v| pointwise::unary(op, v)),
        }))
    }

    fn unary_backward(&self, op: UnaryOp, x: &Storage, dy: &Storage) -> Result<Storage> {
        let (x, dy) = (read(x)?, read(dy)?);
        Ok(wrap(match op {
            UnaryOp::Gelu => par::zip_map(&x, &dy, |v, g| g * pointwise::unary_grad(UnaryOp::Gelu, v)),
            UnaryOp::Relu => par::zip_map(&x, &dy, |v, g| g * pointwise::unary_grad(UnaryOp::Relu, v)),
            op => par::zip_map(&x, &dy, |v, g| g * pointwise::unary_grad(op, v)),
        }))
    }

    fn copy_view(&self, src: &Storage, view: &StridedView) -> Result<Storage> {
        Ok(wrap(strided::gather(&read(src)?, view)))
    }

    fn copy_into(&self, src: &Storage, dst: &Storage, view: &StridedView) -> Result<()> {
        if let (Storage::Cpu(a), Storage::Cpu(b)) = (src, dst) {
            if Arc::ptr_eq(a, b) {
                // Scattering a buffer into itself: copy the source first.
                let copy = read(src)?.clone();
                strided::scatter(&copy, &mut write(dst)?, view);
                return Ok(());
            }
        }
        strided::scatter(&read(src)?, &mut write(dst)?, view);
        Ok(())
    }

    fn reduce_sum(&self, x: &Storage, outer: usize, n: usize, inner: usize) -> Result<Storage> {
        Ok(wrap(norm::reduce_sum(&read(x)?, outer, n, inner)))
    }

    fn softmax(&self, x: &Storage, rows: usize, cols: usize) -> Result<Storage> {
        Ok(wrap(norm::softmax(&read(x)?, rows, cols)))
    }
    fn softmax_backward(&self, y: &Storage, dy: &Storage, rows: usize, cols: usize) -> Result<Storage> {
        Ok(wrap(norm::softmax_backward(&read(y)?, &read(dy)?, rows, cols)))
    }

    fn layernorm(&self, x: &Storage, gamma: &Storage, beta: &Storage, s: &NormSpec) -> Result<LayerNormOut> {
        let (y, mean, rstd) = norm::layernorm(&read(x)?, &read(gamma)?, &read(beta)?, s.rows, s.cols, s.eps);
        Ok(LayerNormOut { y: wrap(y), mean: wrap(mean), rstd: wrap(rstd) })
    }
    fn layernorm_backward(
        &self,
        saved: &NormSaved,
        gamma: &Storage,
        dy: &Storage,
        s: &NormSpec,
    ) -> Result<NormGrads> {
        let r = ResidualNormSpec { rows: s.rows, cols: s.cols, eps: s.eps, dropout: 0.0, seed: 0 };
        let (dx, dg, db, _) = ln_backward(saved, gamma, dy, &r)?;
        Ok(NormGrads { dx: wrap(dx), dgamma: wrap(dg), dbeta: wrap(db) })
    }

    fn residual_layernorm(
        &self,
        x: &Storage,
        a: &Storage,
        gamma: &Storage,
        beta: &Storage,
        r: &ResidualNormSpec,
    ) -> Result<ResidualNormOut> {
        let (y, s, mean, rstd) =
            norm::residual_layernorm(&read(x)?, &read(a)?, &read(gamma)?, &read(beta)?, r);
        Ok(ResidualNormOut { y: wrap(y), s: wrap(s), mean: wrap(mean), rstd: wrap(rstd) })
    }

    fn residual_layernorm_backward(
        &self,
        out: &ResidualNormOut,
        gamma: &Storage,
        dy: &Storage,
        r: &ResidualNormSpec,
    ) -> Result<(NormGrads, Storage)> {
        let (dx, dg, db, da) = ln_backward(&out.saved(), gamma, dy, r)?;
        let dx = wrap(dx);
        let da = match da {
            Some(da) => wrap(da),
            None => dx.clone(),
        };
        Ok((NormGrads { dx, dgamma: wrap(dg), dbeta: wrap(db) }, da))
    }

    fn batchnorm_train(&self, x: &Storage, p: &BatchNormParams, s: &BatchNormSpec) -> Result<LayerNormOut> {
        let BatchNormSpec { n, c, eps, momentum } = *s;
        let (y, mean, rstd, var) =
            norm::batchnorm_train(&read(x)?, &read(p.gamma)?, &read(p.beta)?, n, c, eps);
        let unbias = if n > 1 { n as f32 / (n as f32 - 1.0) } else { 1.0 };
        let mut rm = write(p.running_mean)?;
        let mut rv = write(p.running_var)?;
        for j in 0..c {
            rm[j] = (1.0 - momentum) * rm[j] + momentum * mean[j];
            rv[j] = (1.0 - momentum) * rv[j] + momentum * var[j] * unbias;
        }
        Ok(LayerNormOut { y: wrap(y), mean: wrap(mean), rstd: wrap(rstd) })
    }
    fn batchnorm_eval(&self, x: &Storage, p: &BatchNormParams, s: &BatchNormSpec) -> Result<Storage> {
        let (n, c, eps) = (s.n, s.c, s.eps);
        let (x, g, b) = (read(x)?, read(p.gamma)?, read(p.beta)?);
        let (rm, rv) = (read(p.running_mean)?, read(p.running_var)?);
        Ok(wrap(generate(n * c, |i| {
            let j = i % c;
            (x[i] - rm[j]) / (rv[j] + eps).sqrt() * g[j] + b[j]
        })))
    }
    fn batchnorm_backward(
        &self,
        saved: &NormSaved,
        gamma: &Storage,
        dy: &Storage,
        s: &BatchNormSpec,
    ) -> Result<NormGrads> {
        let (x, mean, rstd) = (read(saved.x)?, read(saved.mean)?, read(saved.rstd)?);
        let (dx, dg, db) = norm::batchnorm_backward(&x, &read(gamma)?, &mean, &rstd, &read(dy)?, s.n, s.c);
        Ok(NormGrads { dx: wrap(dx), dgamma: wrap(dg), dbeta: wrap(db) })
    }

    fn dropout(&self, x: &Storage, p: f32, seed: u32) -> Result<Storage> {
        let x = read(x)?;
        let keep = 1.0 / (1.0 - p);
        Ok(wrap(par::map_indexed(
            &x,
            |i, v| {
                if crate::rng::uniform(seed, i as u32) >= p {
                    v * keep
                } else {
                    0.0
                }
            },
        )))
    }

    fn attention(&self, q: &Storage, k: &Storage, v: &Storage, s: &AttnSpec) -> Result<(Storage, Storage)> {
        let (o, lse) = attention::forward(&read(q)?, &read(k)?, &read(v)?, s);
        Ok((wrap(o), wrap(lse)))
    }
    fn attention_backward(
        &self,
        f: &AttnSaved,
        dout: &Storage,
        s: &AttnSpec,
    ) -> Result<(Storage, Storage, Storage)> {
        let (q, k, v) = (read(f.q)?, read(f.k)?, read(f.v)?);
        let (dq, dk, dv) = attention::backward(&q, &k, &v, &read(f.o)?, &read(f.lse)?, &read(dout)?, s);
        Ok((wrap(dq), wrap(dk), wrap(dv)))
    }

    fn sumsq(&self, xs: &[&Storage]) -> Result<Storage> {
        self.upload(&[optim::sumsq(xs)? as f32])
    }

    fn adamw(&self, ts: &[AdamWTensors], sumsq: &Storage, h: &AdamWStep) -> Result<()> {
        let clip = clip_factor(read(sumsq)?[0], h.max_norm);
        optim::adamw(ts, clip, h)
    }

    fn flush(&self) -> Result<()> {
        Ok(())
    }
    fn sync(&self) -> Result<()> {
        Ok(())
    }
    fn counters(&self) -> Counters {
        Counters::default()
    }
}

/// `norm::layernorm_backward` on storages (`r.dropout > 0`: also the masked branch's `da`).
type LnGrads = (Vec<f32>, Vec<f32>, Vec<f32>, Option<Vec<f32>>);
fn ln_backward(saved: &NormSaved, gamma: &Storage, dy: &Storage, r: &ResidualNormSpec) -> Result<LnGrads> {
    let (x, mean, rstd) = (read(saved.x)?, read(saved.mean)?, read(saved.rstd)?);
    let s = norm::Saved { x: &x, mean: &mean, rstd: &rstd };
    Ok(norm::layernorm_backward(&s, &read(gamma)?, &read(dy)?, r))
}

/// `matmul::matmul` on storages: `(pre, post)` of `act(A·B + bias)`.
fn fused_matmul(
    a: &Storage,
    b: &Storage,
    bias: Option<&Storage>,
    s: &MatmulSpec,
    act: Option<UnaryOp>,
    keep_pre: bool,
) -> Result<(Option<Storage>, Storage)> {
    let bias = bias.map(read).transpose()?;
    let (pre, post) = matmul::matmul(&read(a)?, &read(b)?, bias.as_deref().map(|v| &v[..]), s, act, keep_pre);
    Ok((pre.map(wrap), wrap(post)))
}

/// `torch.nn.utils.clip_grad_norm_`'s factor: min(1, max_norm / (‖g‖ + 1e-6)).
pub fn clip_factor(sumsq: f32, max_norm: f32) -> f32 {
    if max_norm > 0.0 {
        (max_norm / (sumsq.sqrt() + 1e-6)).min(1.0)
    } else {
        1.0
    }
}
