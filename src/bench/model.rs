//! `zlik bench model` / `zlik bench figure`: one ZLIK training step (forward, backward,
//! clipping, AdamW), prediction latency and one VICReg step, per backend — the
//! figures of benches/README.md. `python/zlik/torch_ref.py bench FIGURE` is the PyTorch twin of
//! `bench figure`; `scripts/bench_vs_torch.sh` alternates the two.
use crate::autograd::{no_grad, Tensor};
use crate::device::Device;
use crate::error::Result;
use crate::models::{config::ZlikConfig, zlik::Zlik, Ctx};
use crate::nn::{AdamW, Module};
use crate::rng::SplitMix64;
use serde::Serialize;
use std::time::Instant;

pub struct ModelTimes {
    pub params: usize,
    pub train_step_s: f64,
    /// Process CPU seconds per step, all threads (`process_cpu_seconds`); robust to VM
    /// steal, so A/B comparisons on a shared machine use it.
    pub train_step_cpu_s: Option<f64>,
    pub dispatches_per_step: u64,
    pub submits_per_step: u64,
    /// Per step by kernel entry point: dispatches and profiled seconds, costliest first.
    pub kernels_per_step: Vec<(&'static str, u64, f64)>,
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

/// One training step of `m` (AdamW lr 5e-4, wd 0.03, clip 1.0: docs/method.md step 3) as a closure
/// over the step index, which seeds dropout; it returns the step's loss (on the device).
fn train_step<'a>(
    m: &'a Zlik,
    batch: usize,
    dev: &'a Device,
) -> Result<impl FnMut(u32) -> Result<Tensor> + 'a> {
    let [h, u, z, y] = inputs(&m.cfg, batch, dev)?;
    let mut opt = AdamW::new(m.params(), 5e-4, 0.03)?;
    opt.h.max_norm = 1.0;
    Ok(move |s: u32| -> Result<Tensor> {
        opt.zero_grad();
        let loss = m.forward(&h, &u, &z, &Ctx::train(s))?.mse(&y)?;
        loss.backward()?;
        opt.step()?;
        dev.flush()?;
        Ok(loss.detach())
    })
}

/// `zlik bench curve`: the loss curves of the same steps on `dev` and on the CPU backend.
#[derive(Serialize)]
pub struct CurveComparison {
    pub config_params: usize,
    pub device: String,
    pub steps: usize,
    pub batch: usize,
    pub device_losses: Vec<f32>,
    pub cpu_losses: Vec<f32>,
    /// max over steps of |device − cpu| / |cpu|.
    pub max_relative_gap: f32,
    pub device_step_s: f64,
    pub cpu_step_s: f64,
}

pub fn compare_curves(cfg: &ZlikConfig, dev: &Device, batch: usize, steps: usize) -> Result<CurveComparison> {
    let curve = |d: &Device| -> Result<(Vec<f32>, f64, usize)> {
        let m = Zlik::new(cfg, 0, d)?;
        let mut step = train_step(&m, batch, d)?;
        // Losses stay on the device until the end: one submit per step, no read-back.
        let t0 = Instant::now();
        let losses: Vec<Tensor> = (0..steps as u32).map(&mut step).collect::<Result<_>>()?;
        d.sync()?;
        let per_step = t0.elapsed().as_secs_f64() / steps.max(1) as f64;
        let values = losses.iter().map(|l| l.item()).collect::<Result<Vec<f32>>>()?;
        Ok((values, per_step, m.num_params()))
    };
    let (device_losses, device_step_s, config_params) = curve(dev)?;
    let (cpu_losses, cpu_step_s, _) = curve(&Device::cpu())?;
    let max_relative_gap = device_losses
        .iter()
        .zip(&cpu_losses)
        .map(|(g, c)| (g - c).abs() / c.abs().max(1e-12))
        .fold(0.0f32, f32::max);
    Ok(CurveComparison {
        config_params,
        device: dev.name(),
        steps,
        batch,
        device_losses,
        cpu_losses,
        max_relative_gap,
        device_step_s,
        cpu_step_s,
    })
}

/// One prediction (eval mode, no tape) read back to the host, as a planner would.
fn predict_call<'a>(m: &'a Zlik, batch: usize, dev: &Device) -> Result<impl FnMut() -> Result<()> + 'a> {
    let [h, u, z, _] = inputs(&m.cfg, batch, dev)?;
    Ok(move || no_grad(|| m.forward(&h, &u, &z, &Ctx::eval()).and_then(|p| p.to_vec()).map(|_| ())))
}

/// Simple timing: one warm-up, then `reps` timed repetitions (mean).
pub fn time_model(
    cfg: &ZlikConfig,
    dev: &Device,
    batch: usize,
    predict_batch: usize,
    reps: usize,
) -> Result<ModelTimes> {
    let m = Zlik::new(cfg, 0, dev)?;
    let mut step = train_step(&m, batch, dev)?;
    step(0)?;
    dev.sync()?;
    let before = dev.counters();
    let by_kernel_before = dev.dispatches_by_kernel();
    let (t0, cpu0) = (Instant::now(), super::process_cpu_seconds());
    for s in 1..=reps as u32 {
        step(s)?;
    }
    dev.sync()?;
    let train_step_s = t0.elapsed().as_secs_f64() / reps as f64;
    let train_step_cpu_s = cpu0.zip(super::process_cpu_seconds()).map(|(a, b)| (b - a) / reps as f64);
    let d = dev.counters() - before;
    let mut kernels_per_step: Vec<(&'static str, u64, f64)> = dev
        .dispatches_by_kernel()
        .into_iter()
        .map(|(k, n, t)| {
            let (n0, t0) = by_kernel_before.iter().find(|b| b.0 == k).map_or((0, 0.0), |b| (b.1, b.2));
            (k, (n - n0) / reps as u64, (t - t0) / reps as f64)
        })
        .filter(|e| e.1 > 0)
        .collect();
    kernels_per_step.sort_by(|a, b| b.2.total_cmp(&a.2).then(b.1.cmp(&a.1)).then(a.0.cmp(b.0)));
    let mut predict = predict_call(&m, predict_batch, dev)?;
    predict()?;
    let t0 = Instant::now();
    for _ in 0..reps {
        predict()?;
    }
    let predict_s = t0.elapsed().as_secs_f64() / reps as f64;
    Ok(ModelTimes {
        params: m.num_params(),
        train_step_s,
        train_step_cpu_s,
        // The sync after the loop is one extra submit: counted out.
        dispatches_per_step: d.dispatches / reps as u64,
        submits_per_step: d.submits.saturating_sub(1) / reps as u64,
        kernels_per_step,
        predict_s,
    })
}

/// One VICReg pre-training step at docs/method.md step 2 sizes (H 200, d 128, 8 heads, FFN 512,
/// 3 layers; 768-d sentence vectors) as a closure over the step index.
fn vicreg_step(dev: &Device, batch: usize) -> Result<impl FnMut(u32) -> Result<()> + '_> {
    use crate::models::vicreg::{TextHead, TrajectoryEncoder};
    let rng = &mut SplitMix64(1);
    let text = TextHead::new(768, 128, rng, dev)?;
    let v = crate::models::config::load_named("paper")?.vicreg;
    let traj = TrajectoryEncoder::new(crate::data::window::CHANNELS, &v, rng, dev)?;
    let tau = Tensor::randn(&[batch, 200, 8], 1.0, rng, dev)?;
    let sent = Tensor::randn(&[batch, 768], 1.0, rng, dev)?;
    let mut params = text.params();
    params.extend(traj.params());
    let mut opt = AdamW::new(params, 5e-4, 0.03)?;
    opt.h.max_norm = 1.0;
    Ok(move |s: u32| -> Result<()> {
        opt.zero_grad();
        let ctx = Ctx::train(s);
        let za = traj.forward(&tau, &ctx)?;
        let zb = text.forward(&sent, true)?;
        crate::nn::vicreg(&za, &zb, Default::default())?.total.backward()?;
        opt.step()?;
        dev.flush()
    })
}

/// Seconds per VICReg step (mean of `reps` after one warm-up).
pub fn time_vicreg(dev: &Device, batch: usize, reps: usize) -> Result<f64> {
    let mut step = vicreg_step(dev, batch)?;
    step(0)?;
    dev.sync()?;
    let t0 = Instant::now();
    for s in 1..=reps as u32 {
        step(s)?;
    }
    dev.sync()?;
    Ok(t0.elapsed().as_secs_f64() / reps as f64)
}

/// The figures of benches/README.md, each measured in a process of its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Figure {
    QuickTrain,
    PaperTrain,
    Vicreg,
    QuickPredict,
    PaperPredict,
}

impl crate::choice::Choice for Figure {
    const ALL: &'static [Self] =
        &[Figure::QuickTrain, Figure::PaperTrain, Figure::Vicreg, Figure::QuickPredict, Figure::PaperPredict];
    fn name(self) -> &'static str {
        match self {
            Figure::QuickTrain => "quick-train",
            Figure::PaperTrain => "paper-train",
            Figure::Vicreg => "vicreg",
            Figure::QuickPredict => "quick-predict",
            Figure::PaperPredict => "paper-predict",
        }
    }
    fn help(self) -> &'static str {
        match self {
            Figure::QuickTrain => "Quick-config ZLIK training step, batch 64",
            Figure::PaperTrain => "Paper-config ZLIK training step, batch 64",
            Figure::Vicreg => "VICReg step (H 200, d 128), batch 64",
            Figure::QuickPredict => "Quick-config prediction at batch 1024 (an MPPI batch)",
            Figure::PaperPredict => "Paper-config prediction at batch 1",
        }
    }
}

#[derive(Serialize)]
pub struct FigureTimes {
    pub figure: String,
    #[serde(rename = "impl")]
    pub implementation: String,
    pub median_s: f64,
    pub min_s: f64,
    pub times_s: Vec<f64>,
    /// Peak resident set of this process (Linux `VmHWM`), kB; 0 where unknown.
    pub vmhwm_kb: u64,
}

/// Time `reps` calls of one figure after `warmup` calls, each call synchronised.
pub fn time_figure(fig: Figure, dev: &Device, reps: usize, warmup: usize) -> Result<FigureTimes> {
    let cfg = |name: &str| crate::models::config::load_named(name).map(|c| c.zlik);
    // Declared first so the model outlives the closure that borrows it.
    let model;
    let mut call: Box<dyn FnMut(u32) -> Result<()> + '_>;
    match fig {
        Figure::Vicreg => call = Box::new(vicreg_step(dev, 64)?),
        Figure::QuickTrain | Figure::PaperTrain => {
            model = Zlik::new(&cfg(if fig == Figure::QuickTrain { "quick" } else { "paper" })?, 0, dev)?;
            let mut step = train_step(&model, 64, dev)?;
            call = Box::new(move |s| step(s).map(|_| ()));
        }
        Figure::QuickPredict | Figure::PaperPredict => {
            let (name, b) = if fig == Figure::QuickPredict { ("quick", 1024) } else { ("paper", 1) };
            model = Zlik::new(&cfg(name)?, 0, dev)?;
            let mut p = predict_call(&model, b, dev)?;
            call = Box::new(move |_| p());
        }
    }
    let mut times = Vec::with_capacity(reps);
    for i in 0..warmup + reps {
        let t0 = Instant::now();
        call(i as u32)?;
        dev.sync()?;
        if i >= warmup {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    let median = match sorted.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => sorted[n / 2],
        n => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
    };
    Ok(FigureTimes {
        figure: crate::choice::Choice::name(fig).to_string(),
        implementation: format!("zlik-rs {}", dev.name()),
        median_s: median,
        min_s: sorted.first().copied().unwrap_or(f64::NAN),
        times_s: times,
        vmhwm_kb: vmhwm_kb(),
    })
}

fn vmhwm_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}
