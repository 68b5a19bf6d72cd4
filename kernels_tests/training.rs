//! Tiny models trained for 50 steps on both backends: the loss curves must agree within
//! 1e-3 relative. Also: one submit per training step on wgpu.
use crate::common::*;
use zlik::nn::{AdamW, LayerNorm, Linear, Module, MultiHeadAttention, Visitor};
use zlik::rng::SplitMix64;
use zlik::{Device, Result, Tensor};

struct Mlp {
    l1: Linear,
    l2: Linear,
}

impl Mlp {
    fn new(dev: &Device) -> Result<Self> {
        let mut rng = SplitMix64(7);
        Ok(Self {
            l1: Linear::new(8, 32, true, &mut rng, dev)?,
            l2: Linear::new(32, 3, true, &mut rng, dev)?,
        })
    }
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.l2.forward(&self.l1.forward(x)?.gelu()?)
    }
}

impl Module for Mlp {
    fn visit(&self, v: &mut Visitor) {
        v.module("l1", &self.l1);
        v.module("l2", &self.l2);
    }
}

struct Block {
    attn: MultiHeadAttention,
    norm: LayerNorm,
    head: Linear,
}

impl Block {
    fn new(dev: &Device) -> Result<Self> {
        let mut rng = SplitMix64(11);
        Ok(Self {
            attn: MultiHeadAttention::new(16, 2, 0.1, &mut rng, dev)?,
            norm: LayerNorm::new(16, dev)?,
            head: Linear::new(16, 2, true, &mut rng, dev)?,
        })
    }
    fn forward(&self, x: &Tensor, step: u32) -> Result<Tensor> {
        let a = self.attn.forward(x, x, false, true, step)?;
        let h = self.norm.forward(&x.add(&a)?)?.dropout(0.1, 1000 + step, true)?;
        self.head.forward(&h)
    }
}

impl Module for Block {
    fn visit(&self, v: &mut Visitor) {
        v.module("attn", &self.attn);
        v.module("norm", &self.norm);
        v.module("head", &self.head);
    }
}

fn mlp_curve(dev: &Device) -> Vec<f32> {
    let m = Mlp::new(dev).unwrap();
    let x = tensor(&randv(64 * 8, 1), &[64, 8], dev);
    let y = tensor(&randv(64 * 3, 2), &[64, 3], dev);
    let mut opt = AdamW::new(m.params(), 1e-2, 0.03).unwrap();
    opt.h.max_norm = 1.0;
    (0..50)
        .map(|_| {
            opt.zero_grad();
            let loss = m.forward(&x).unwrap().mse(&y).unwrap();
            loss.backward().unwrap();
            opt.step().unwrap();
            loss.item().unwrap()
        })
        .collect()
}

fn block_curve(dev: &Device) -> Vec<f32> {
    let m = Block::new(dev).unwrap();
    let x = tensor(&randv(4 * 7 * 16, 3), &[4, 7, 16], dev);
    let y = tensor(&randv(4 * 7 * 2, 4), &[4, 7, 2], dev);
    let mut opt = AdamW::new(m.params(), 3e-3, 0.03).unwrap();
    opt.h.max_norm = 1.0;
    (0..50)
        .map(|s| {
            opt.zero_grad();
            let loss = m.forward(&x, s).unwrap().mse(&y).unwrap();
            loss.backward().unwrap();
            opt.step().unwrap();
            loss.item().unwrap()
        })
        .collect()
}

fn compare_curves(name: &str, f: fn(&Device) -> Vec<f32>) {
    let Some(gpu) = gpu() else { return };
    let c = f(&cpu());
    let g = f(&gpu);
    assert!(c[49] < c[0] * 0.9, "{name}: the CPU run did not learn: {} -> {}", c[0], c[49]);
    assert_close(&format!("{name} loss curve (wgpu vs cpu)"), &g, &c, 0.0, 1e-3);
}

#[test]
fn mlp_trains_identically_on_both_backends() {
    compare_curves("mlp", mlp_curve);
}

#[test]
fn attention_block_trains_identically_on_both_backends() {
    compare_curves("attention block", block_curve);
}

#[test]
fn one_submit_per_training_step() {
    // A private device: the shared one interleaves other tests' work.
    let Some(_) = gpu() else { return };
    let g = zlik::gpu::GpuBackend::new(zlik::gpu::AdapterChoice::Gpu)
        .or_else(|_| zlik::gpu::GpuBackend::new(zlik::gpu::AdapterChoice::Software))
        .unwrap();
    let dev = Device(std::sync::Arc::new(g));
    let m = Block::new(&dev).unwrap();
    let x = tensor(&randv(4 * 7 * 16, 3), &[4, 7, 16], &dev);
    let y = tensor(&randv(4 * 7 * 2, 4), &[4, 7, 2], &dev);
    let mut opt = AdamW::new(m.params(), 3e-3, 0.03).unwrap();
    opt.h.max_norm = 1.0;
    let mut losses = Vec::new();
    for s in 0..3 {
        dev.flush().unwrap();
        let before = dev.counters();
        opt.zero_grad();
        let loss = m.forward(&x, s).unwrap().mse(&y).unwrap();
        loss.backward().unwrap();
        opt.step().unwrap();
        dev.flush().unwrap();
        let d = dev.counters() - before;
        eprintln!("step {s}: {d:?}");
        assert_eq!(d.submits, 1, "one submit per training step");
        assert_eq!(d.bytes_downloaded, 0, "no read-back inside a step");
        assert!(d.dispatches > 20, "the step really ran kernels");
        if s > 0 {
            // Everything is pooled except the scalars this loop keeps alive across steps
            // (the loss it holds, the optimizer's grad-norm accumulator).
            assert!(d.buffers_created <= 2, "steady-state steps reuse pooled buffers: {d:?}");
        }
        losses.push(loss.detach());
    }
    // Scalars are read only when asked: three losses, three read-backs.
    let vals: Vec<f32> = losses.iter().map(|l| l.item().unwrap()).collect();
    assert!(vals.iter().all(|v| v.is_finite()));
}

/// Five training steps of a small ZLIK from one seed: the loss sequence on wgpu matches
/// the CPU backend within 1e-3 relative (at test size).
#[test]
fn zlik_trains_identically_on_both_backends() {
    use zlik::models::{config::ZlikConfig, zlik::Zlik, Ctx};
    let Some(gpu) = gpu() else { return };
    let cfg = ZlikConfig {
        channels: 8,
        out_channels: 6,
        command_dim: 2,
        history: 40,
        horizon: 10,
        seg_len: 4,
        router: 10,
        d_model: 16,
        d_ff: 32,
        heads: 2,
        e_layers: 3,
        dropout: 0.2,
        damage_dim: 8,
    };
    let curve = |dev: &Device| -> Vec<f32> {
        let m = Zlik::new(&cfg, 5, dev).unwrap();
        let h = tensor(&randv(8 * 40 * 8, 1), &[8, 40, 8], dev);
        let u = tensor(&randv(8 * 10 * 2, 2), &[8, 10, 2], dev);
        let z = tensor(&randv(8 * 8, 3), &[8, 8], dev);
        let y = tensor(&randv(8 * 10 * 6, 4), &[8, 10, 6], dev);
        let mut opt = AdamW::new(m.params(), 5e-4, 0.03).unwrap();
        opt.h.max_norm = 1.0;
        let losses: Vec<Tensor> = (0..5)
            .map(|s| {
                opt.zero_grad();
                let loss = m.forward(&h, &u, &z, &Ctx::train(s)).unwrap().mse(&y).unwrap();
                loss.backward().unwrap();
                opt.step().unwrap();
                loss.detach()
            })
            .collect();
        losses.iter().map(|l| l.item().unwrap()).collect()
    };
    let c = curve(&cpu());
    let g = curve(&gpu);
    assert_close("zlik loss curve (wgpu vs cpu)", &g, &c, 0.0, 1e-3);
}

/// AdamW with clipping over many tensors of awkward sizes (more than one group per
/// dispatch on wgpu, tensors longer than one norm chunk, a frozen one): the parameters
/// after three steps match the CPU backend's to 0.1 % of one step (lr 1e-2). Also with
/// the 8 storage buffers per kernel of the most limited adapters (1 tensor per AdamW
/// dispatch, 7 per norm dispatch).
#[test]
fn adamw_over_many_tensors_matches_cpu() {
    let devices: Vec<Device> = [gpu(), gpu_with_binding_limit(8)].into_iter().flatten().collect();
    let sizes: Vec<usize> =
        (0..40).map(|i| [1, 3, 255, 256, 257, 1000, 70_000, 200_001][i % 8] + i).collect();
    let run = |dev: &Device| -> Vec<Vec<f32>> {
        let params: Vec<Tensor> = sizes
            .iter()
            .enumerate()
            .map(|(i, &n)| {
                let p = tensor(&randv(n, 100 + i as u64), &[n], dev);
                p.set_requires_grad(i != 5);
                p
            })
            .collect();
        let weights: Vec<Tensor> =
            sizes.iter().enumerate().map(|(i, &n)| tensor(&randv(n, 200 + i as u64), &[n], dev)).collect();
        let mut opt = AdamW::new(params.clone(), 1e-2, 0.03).unwrap();
        opt.h.max_norm = 1.0;
        for _ in 0..3 {
            opt.zero_grad();
            let mut loss = params[0].mul(&weights[0]).unwrap().square().unwrap().sum_all().unwrap();
            for (p, w) in params.iter().zip(&weights).skip(1) {
                loss = loss.add(&p.mul(w).unwrap().square().unwrap().sum_all().unwrap()).unwrap();
            }
            loss.backward().unwrap();
            opt.step().unwrap();
        }
        params.iter().map(|p| p.to_vec().unwrap()).collect()
    };
    let c = run(&cpu());
    for (d, gpu) in devices.iter().enumerate() {
        for (i, (g, c)) in run(gpu).iter().zip(&c).enumerate() {
            assert_close(&format!("adamw device {d}, tensor {i} ({} elements)", sizes[i]), g, c, 1e-5, 1e-5);
        }
    }
}
