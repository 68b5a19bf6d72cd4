//! `zlik bench model`: one ZLIK training step (forward, backward, clipping, AdamW) and
//! prediction latency, per backend — the SPEC §5 figures.
use crate::autograd::{no_grad, Tensor};
use crate::device::Device;
use crate::error::Result;
use crate::models::{config::ZlikConfig, zlik::Zlik, Ctx};
use crate::nn::{AdamW, Module};
use crate::rng::SplitMix64;
use std::time::Instant;

pub struct ModelTimes {
    pub params: usize,
    pub train_step_s: f64,
    pub dispatches_per_step: u64,
    pub submits_per_step: u64,
    pub predict_s: f64,
}

fn inputs(cfg: &ZlikConfig, b: usize, dev: &Device) -> Result<[Tensor; 4]> {
    let mut r = SplitMix64(9);
    Ok([
        Tensor::randn(&[b, cfg.history, cfg.channels], 1.0, &mut r, dev)?,
        Tensor::randn(&[b, cfg.horizon, cfg.command_dim], 1.0, &mut r, dev)?,
        Tensor::randn(&[b, cfg.damage_dim], 1.0, &mut r, dev)?,
        Tensor::randn(&[b, cfg.horizon, cfg.out_channels], 1.0, &mut r, dev)?,
    ])
}

/// Median-free simple timing: one warm-up, then `reps` timed repetitions (mean).
pub fn time_model(
    cfg: &ZlikConfig,
    dev: &Device,
    batch: usize,
    predict_batch: usize,
    reps: usize,
) -> Result<ModelTimes> {
    let m = Zlik::new(cfg, 0, dev)?;
    let [h, u, z, y] = inputs(cfg, batch, dev)?;
    let mut opt = AdamW::new(m.params(), 5e-4, 0.03)?;
    opt.max_norm = 1.0;
    let mut step = |s: u32| -> Result<()> {
        opt.zero_grad();
        let loss = m.forward(&h, &u, &z, &Ctx::train(s))?.mse(&y)?;
        loss.backward()?;
        opt.step()?;
        dev.flush()
    };
    step(0)?;
    dev.sync()?;
    let before = dev.counters();
    let t0 = Instant::now();
    for s in 1..=reps as u32 {
        step(s)?;
    }
    dev.sync()?;
    let train_step_s = t0.elapsed().as_secs_f64() / reps as f64;
    let d = dev.counters() - before;
    let [ph, pu, pz, _] = inputs(cfg, predict_batch, dev)?;
    let predict = || no_grad(|| m.forward(&ph, &pu, &pz, &Ctx::eval()).and_then(|p| p.to_vec()));
    predict()?;
    let t0 = Instant::now();
    for _ in 0..reps {
        predict()?;
    }
    let predict_s = t0.elapsed().as_secs_f64() / reps as f64;
    Ok(ModelTimes {
        params: m.num_params(),
        train_step_s,
        // The sync after the loop is one extra submit: counted out.
        dispatches_per_step: d.dispatches / reps as u64,
        submits_per_step: d.submits.saturating_sub(1) / reps as u64,
        predict_s,
    })
}

/// One VICReg pre-training step at SPEC §1.2 sizes (H 200, d 128, 8 heads, FFN 512,
/// 3 layers; 768-d sentence vectors), seconds.
pub fn time_vicreg(dev: &Device, batch: usize, reps: usize) -> Result<f64> {
    use crate::models::vicreg::{TextHead, TrajectoryEncoder};
    let rng = &mut SplitMix64(1);
    let text = TextHead::new(768, rng, dev)?;
    let traj = TrajectoryEncoder::new(8, 200, 128, 8, 512, 3, 128, 0.2, rng, dev)?;
    let tau = Tensor::randn(&[batch, 200, 8], 1.0, rng, dev)?;
    let sent = Tensor::randn(&[batch, 768], 1.0, rng, dev)?;
    let mut params = text.params();
    params.extend(traj.params());
    let mut opt = AdamW::new(params, 5e-4, 0.03)?;
    opt.max_norm = 1.0;
    let mut step = |s: u32| -> Result<()> {
        opt.zero_grad();
        let ctx = Ctx::train(s);
        let za = traj.forward(&tau, &ctx)?;
        let zb = text.forward(&sent, true)?;
        crate::nn::vicreg(&za, &zb, Default::default())?.total.backward()?;
        opt.step()?;
        dev.flush()
    };
    step(0)?;
    dev.sync()?;
    let t0 = Instant::now();
    for s in 1..=reps as u32 {
        step(s)?;
    }
    dev.sync()?;
    Ok(t0.elapsed().as_secs_f64() / reps as f64)
}
