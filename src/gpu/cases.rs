//! Kernels replayed on a second WebGPU implementation (docs/reliability.md, "GPU"): a
//! few ops (matmul in each design, fused attention forward and backward, LayerNorm and
//! its residual form, forward and backward) run on our backend with every dispatch
//! captured (module, entry point, parameter block, buffers, workgroup counts), and are
//! written with their inputs and the CPU backend's outputs. `scripts/dawn_check.mjs`
//! replays the dispatches on Dawn and compares within `atol + rtol·|ref|`, so a kernel
//! whose numbers depend on how naga and lavapipe read the WGSL shows up.
use super::{lock, Access, AdapterChoice, GpuBackend, MatmulKernel};
use crate::backend::{
    AttnSaved, AttnSpec, Backend, MatmulSpec, NormSpec, ResidualNormSpec, RowLayout, Storage,
};
use crate::error::{Error, Result};
use crate::storage::GpuBuffer;
use serde::Serialize;
use std::sync::Arc;

/// One dispatch as recorded: what another implementation needs to run it again.
pub(crate) struct Captured {
    pub(crate) module: &'static str,
    pub(crate) entry: &'static str,
    pub(crate) params: Vec<u8>,
    pub(crate) bindings: Vec<(u32, Access, Arc<GpuBuffer>)>,
    pub(crate) groups: [u32; 3],
}

#[derive(Serialize)]
struct Buffer {
    len: usize,
    /// Contents before the first dispatch, for buffers read before any dispatch wrote
    /// them (inputs); the others start as zeros.
    init: Option<Vec<f32>>,
}

#[derive(Serialize)]
struct Dispatch {
    /// The module's file in the dump (`catalog::Module::file_name`).
    file: String,
    entry: &'static str,
    params: Vec<u32>,
    /// (binding, buffer index).
    bindings: Vec<(u32, usize)>,
    groups: [u32; 3],
}

#[derive(Serialize)]
struct Output {
    name: &'static str,
    buffer: usize,
    expected: Vec<f32>,
}

#[derive(Serialize)]
struct Case {
    name: String,
    atol: f32,
    rtol: f32,
    buffers: Vec<Buffer>,
    dispatches: Vec<Dispatch>,
    outputs: Vec<Output>,
}

/// An op on any backend: its named outputs from inputs uploaded there.
type Op = fn(&dyn Backend) -> Result<Vec<(&'static str, Storage)>>;

fn data(n: usize, seed: u64) -> Vec<f32> {
    let mut r = crate::rng::SplitMix64(seed);
    (0..n).map(|_| r.next_f32() * 2.0 - 1.0).collect()
}

fn matmul(b: &dyn Backend) -> Result<Vec<(&'static str, Storage)>> {
    let (m, n, k) = (37, 53, 29);
    let (a, w, bias) = (b.upload(&data(m * k, 1))?, b.upload(&data(k * n, 2))?, b.upload(&data(n, 3))?);
    Ok(vec![("c", b.matmul(&a, &w, Some(&bias), &MatmulSpec::plain(m, n, k))?)])
}

fn attention(b: &dyn Backend) -> Result<Vec<(&'static str, Storage)>> {
    let (batch, heads, l, dh) = (2, 2, 7, 16);
    let layout = RowLayout::contiguous(l, heads * dh);
    let s = AttnSpec {
        batch,
        q_batch: batch,
        heads,
        lq: l,
        lk: l,
        dh,
        causal: false,
        dropout: 0.0,
        seed: 0,
        q_layout: layout,
        o_layout: layout,
        kv_layout: layout,
    };
    let n = batch * l * heads * dh;
    let (q, k, v) = (b.upload(&data(n, 4))?, b.upload(&data(n, 5))?, b.upload(&data(n, 6))?);
    let (o, lse) = b.attention(&q, &k, &v, &s)?;
    let dout = b.upload(&data(n, 7))?;
    let (dq, dk, dv) =
        b.attention_backward(&AttnSaved { q: &q, k: &k, v: &v, o: &o, lse: &lse }, &dout, &s)?;
    Ok(vec![("o", o), ("dq", dq), ("dk", dk), ("dv", dv)])
}

fn layernorm(b: &dyn Backend) -> Result<Vec<(&'static str, Storage)>> {
    let s = NormSpec { rows: 5, cols: 37, eps: 1e-5 };
    let x = b.upload(&data(s.rows * s.cols, 8))?;
    let (gamma, beta) = (b.upload(&data(s.cols, 9))?, b.upload(&data(s.cols, 10))?);
    let out = b.layernorm(&x, &gamma, &beta, &s)?;
    let dy = b.upload(&data(s.rows * s.cols, 11))?;
    let saved = crate::backend::NormSaved { x: &x, mean: &out.mean, rstd: &out.rstd };
    let g = b.layernorm_backward(&saved, &gamma, &dy, &s)?;
    Ok(vec![("y", out.y), ("dx", g.dx), ("dgamma", g.dgamma), ("dbeta", g.dbeta)])
}

fn residual_layernorm(b: &dyn Backend) -> Result<Vec<(&'static str, Storage)>> {
    let r = ResidualNormSpec { rows: 6, cols: 33, eps: 1e-5, dropout: 0.1, seed: 12 };
    let (x, a) = (b.upload(&data(r.rows * r.cols, 13))?, b.upload(&data(r.rows * r.cols, 14))?);
    let (gamma, beta) = (b.upload(&data(r.cols, 15))?, b.upload(&data(r.cols, 16))?);
    let out = b.residual_layernorm(&x, &a, &gamma, &beta, &r)?;
    let dy = b.upload(&data(r.rows * r.cols, 17))?;
    let (g, da) = b.residual_layernorm_backward(&out, &gamma, &dy, &r)?;
    Ok(vec![("y", out.y), ("dx", g.dx), ("dgamma", g.dgamma), ("dbeta", g.dbeta), ("da", da)])
}

/// `op` on `gpu` with its dispatches captured, as a case checked against `cpu`.
fn case(name: String, gpu: &GpuBackend, cpu: &dyn Backend, op: Op) -> Result<Case> {
    gpu.flush()?;
    *lock(&gpu.capture) = Some(vec![]);
    let outs = op(gpu);
    let captured = lock(&gpu.capture).take().unwrap_or_default();
    let outs = outs?;
    gpu.flush()?;
    let want = op(cpu)?;
    let mut ids: Vec<Arc<GpuBuffer>> = vec![];
    let mut buffers = vec![];
    let mut dispatches = vec![];
    for c in &captured {
        let mut bindings = vec![];
        for (binding, access, buf) in &c.bindings {
            let i = match ids.iter().position(|b| Arc::ptr_eq(b, buf)) {
                Some(i) => i,
                None => {
                    let init = match access {
                        Access::Read => Some(gpu.download(&Storage::Gpu(buf.clone()))?),
                        _ => None,
                    };
                    ids.push(buf.clone());
                    buffers.push(Buffer { len: buf.len, init });
                    ids.len() - 1
                }
            };
            bindings.push((*binding, i));
        }
        let params = c.params.chunks_exact(4).map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]])).collect();
        let file = format!("{}.wgsl", c.module.replacen(".wgsl", "", 1));
        dispatches.push(Dispatch { file, entry: c.entry, params, bindings, groups: c.groups });
    }
    let mut outputs = vec![];
    for ((name, got), (_, want)) in outs.iter().zip(&want) {
        let Storage::Gpu(g) = got else { return Err(Error::Invalid(format!("{name}: not on the GPU"))) };
        let buffer = ids.iter().position(|b| Arc::ptr_eq(b, g)).ok_or_else(|| {
            Error::Invalid(format!("case {name}: output `{name}` is not written by a captured dispatch"))
        })?;
        outputs.push(Output { name, buffer, expected: cpu.download(want)? });
    }
    Ok(Case { name, atol: 1e-4, rtol: 1e-3, buffers, dispatches, outputs })
}

/// Writes `cases.json` into `dir` (beside the dumped modules): every case on the software
/// adapter in each matmul design it runs (each design comes with its row kernels).
pub fn write(dir: &std::path::Path) -> Result<usize> {
    let cpu = crate::cpu::CpuBackend;
    let mut cases = vec![];
    for design in [MatmulKernel::Tiled, MatmulKernel::Lanes, MatmulKernel::Subgroup] {
        let Some(gpu) = GpuBackend::new(AdapterChoice::Software)?.with_matmul(design) else { continue };
        let ops: [(&str, Op); 3] =
            [("matmul", matmul), ("layernorm", layernorm), ("residual_layernorm", residual_layernorm)];
        for (name, op) in ops {
            cases.push(case(format!("{name} ({design:?} design)"), &gpu, &cpu, op)?);
        }
        if design == MatmulKernel::Tiled {
            cases.push(case("attention forward + backward (dh 16)".into(), &gpu, &cpu, attention)?);
        }
    }
    let text = serde_json::to_string(&cases).map_err(|e| Error::Invalid(format!("cases.json: {e}")))?;
    crate::util::write_atomic(&dir.join("cases.json"), text.as_bytes())?;
    Ok(cases.len())
}
