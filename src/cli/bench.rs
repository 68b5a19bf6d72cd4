//! `zlik bench …`: the benchmarks' command line and how their results print (the
//! measuring is in the library's `bench` module; a baseline is measured in the same run).
use super::{choice, DataArg};
use crate::bench::{plan::PlanTime, Measurement};
use crate::device::{Device, DeviceKind};
use crate::models::ModelKind;
use clap::Subcommand;

#[derive(Subcommand)]
pub enum BenchWhat {
    /// One VICReg pre-training step at the paper's sizes (docs/method.md step 2).
    Vicreg {
        /// Backend.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
        device: DeviceKind,
        /// Sentences per step.
        #[arg(long, default_value_t = 64, value_parser = super::count())]
        batch: usize,
        /// Timed steps.
        #[arg(long, default_value_t = 3, value_parser = super::count())]
        reps: usize,
    },
    /// ZLIK training-step time and prediction latency (benches/README.md).
    Model {
        /// A built-in config (paper, quick, tiny; `zlik config list`) or a path.
        #[arg(long, default_value = "quick")]
        config: String,
        /// Backend.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
        device: DeviceKind,
        /// Training batch.
        #[arg(long, default_value_t = 64, value_parser = super::count())]
        batch: usize,
        /// Prediction batch (1024 = an MPPI planner's batch).
        #[arg(long, default_value_t = 1024, value_parser = super::count())]
        predict_batch: usize,
        /// Timed steps.
        #[arg(long, default_value_t = 5, value_parser = super::count())]
        reps: usize,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// One planning call's rollouts (K sequences from one state, horizon T) with an
    /// untrained ZLIK of a config's sizes: median ms per (K, T).
    Plan {
        /// A built-in config (paper, quick, tiny; `zlik config list`) or a path.
        #[arg(long, default_value = "quick")]
        config: String,
        /// The model kind that plans.
        #[arg(long, default_value = "zlik", value_parser = choice::<ModelKind>())]
        model: ModelKind,
        /// Backend.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
        device: DeviceKind,
        /// Sample counts K, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "128,256,1024", value_parser = super::count())]
        samples: Vec<usize>,
        /// Horizons T (steps at 20 Hz), comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "10,20", value_parser = super::count())]
        horizons: Vec<usize>,
        /// Timed calls per (K, T), after one untimed.
        #[arg(long, default_value_t = 3, value_parser = super::count())]
        reps: usize,
        /// Print JSON Lines (one object per measurement) instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// One benchmark figure timed in this process, as one JSON line (the Rust side of
    /// scripts/bench_vs_torch.sh; python/zlik/torch_ref.py is the PyTorch side).
    Figure {
        /// Which figure.
        #[arg(value_parser = choice::<crate::bench::model::Figure>())]
        figure: crate::bench::model::Figure,
        /// Backend: cpu, gpu, lavapipe, or auto (a hardware GPU if present, else cpu).
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
        device: DeviceKind,
        /// Timed calls (after the warm-up).
        #[arg(long, default_value_t = 10, value_parser = super::count())]
        reps: usize,
        /// Untimed calls first (pipeline compilation, allocator warm-up).
        #[arg(long, default_value_t = 2)]
        warmup: usize,
    },
    /// The same training steps (same init, data and dropout seeds) on a device and on the
    /// CPU backend: both loss curves, their largest relative gap and the step times, as
    /// one JSON line (the GPU check, scripts/gpu_check.sh).
    Curve {
        /// A built-in config (paper, quick, tiny; `zlik config list`) or a path.
        #[arg(long, default_value = "paper")]
        config: String,
        /// Backend held against the CPU: gpu, lavapipe, or auto.
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
        device: DeviceKind,
        /// Training steps (AdamW lr 5e-4, clip 1.0, one fixed batch).
        #[arg(long, default_value_t = 200, value_parser = super::count())]
        steps: usize,
        /// Training batch.
        #[arg(long, default_value_t = 64, value_parser = super::count())]
        batch: usize,
    },
    /// Sentences/s of the native sentence encoder, batch 1 and batch 64, on a device and
    /// (as the baseline) on the CPU backend.
    Embed {
        /// A sentence-transformers BERT folder.
        #[arg(long, alias = "model", env = "ZLIK_ENCODER", value_name = "DIR")]
        encoder: std::path::PathBuf,
        /// Backend measured beside the CPU backend (auto: a hardware GPU if present).
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
        device: DeviceKind,
    },
    /// Windows/s of the batch scheduler over a dataset.
    Data {
        #[command(flatten)]
        data: DataArg,
        /// Sample rate of the shards' messages.
        #[arg(long, default_value_t = crate::data::RATE_HZ, value_parser = super::positive)]
        rate_hz: f64,
    },
    /// Matmul GFLOP/s, fused attention, LayerNorm GB/s and dispatch/submit overhead,
    /// per backend, with numpy/OpenBLAS as the CPU baseline.
    Kernels {
        /// Print JSON Lines (one object per measurement) instead of a table.
        #[arg(long)]
        json: bool,
        /// Backend measured beside the CPU backend and numpy (auto: a hardware GPU if present).
        #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
        device: DeviceKind,
        /// Fewer sizes and repetitions (CI smoke run).
        #[arg(long)]
        quick: bool,
        /// Only sections starting with this: matmul, attention, layernorm, overhead.
        #[arg(long)]
        only: Option<String>,
        /// Also matmul at 4096³ (for a GPU's fraction of peak).
        #[arg(long)]
        large: bool,
        /// Measure nothing: write every WGSL module the backend builds, exactly as it is
        /// compiled (one file each, named by its cache key), and manifest.json with each
        /// entry point's bindings, to --out (for Dawn: `node scripts/dawn_check.mjs DIR`).
        #[arg(long, requires = "out")]
        dump_wgsl: bool,
        /// The folder --dump-wgsl writes.
        #[arg(long, value_name = "DIR")]
        out: Option<std::path::PathBuf>,
    },
}

pub fn run(what: BenchWhat) -> anyhow::Result<()> {
    match what {
        BenchWhat::Embed { encoder, device } => {
            for r in crate::bench::embed(&encoder, device)? {
                println!(
                    "embed {:<5} batch {:>2}: {:>7.1} sentences/s ({:.1} ms per sentence) on {}",
                    r.backend,
                    r.batch,
                    r.sentences_per_s,
                    1e3 / r.sentences_per_s,
                    r.adapter
                );
            }
            Ok(())
        }
        BenchWhat::Data { data, rate_hz } => super::data::bench(data.path(), rate_hz),
        BenchWhat::Vicreg { device, batch, reps } => {
            let dev = crate::device::Device::open(device)?;
            let t = crate::bench::model::time_vicreg(&dev, batch, reps)?;
            println!("vicreg step (batch {batch}, H 200, d 128) on {}: {t:.3} s", dev.name());
            Ok(())
        }
        BenchWhat::Model { config, device, batch, predict_batch, reps, json } => {
            let cfg = crate::models::config::load_named(&config).map(|c| c.zlik)?;
            let dev = crate::device::Device::open(device)?;
            let t = crate::bench::model::time_model(&cfg, &dev, batch, predict_batch, reps)?;
            if json {
                let kernels: Vec<_> = t
                    .kernels_per_step
                    .iter()
                    .map(|(k, n, s)| serde_json::json!({"kernel": k, "dispatches": n, "seconds": s}))
                    .collect();
                let j = serde_json::json!({
                    "config": config, "device": dev.name(), "params": t.params, "batch": batch,
                    "train_step_s": t.train_step_s, "train_step_cpu_s": t.train_step_cpu_s, "dispatches_per_step": t.dispatches_per_step,
                    "submits_per_step": t.submits_per_step, "predict_batch": predict_batch,
                    "predict_s": t.predict_s, "kernels_per_step": kernels,
                });
                println!("{j}");
                return Ok(());
            }
            println!(
            "zlik {config} ({} params) on {}: train step (batch {batch}) {:.3} s{}, {} dispatches and {} \
             submits per step; predict (batch {predict_batch}) {:.1} ms",
            t.params,
            dev.name(),
            t.train_step_s,
            t.train_step_cpu_s.map(|c| format!(" ({c:.3} CPU s)")).unwrap_or_default(),
            t.dispatches_per_step,
            t.submits_per_step,
            t.predict_s * 1e3
        );
            if !t.kernels_per_step.is_empty() {
                let profiled = t.kernels_per_step.iter().any(|e| e.2 > 0.0);
                let parts: Vec<String> =
                    t.kernels_per_step
                        .iter()
                        .map(|(k, n, s)| {
                            if profiled {
                                format!("{k} {n} ({:.1} ms)", s * 1e3)
                            } else {
                                format!("{k} {n}")
                            }
                        })
                        .collect();
                println!("dispatches per step by kernel: {}", parts.join(", "));
            }
            Ok(())
        }
        BenchWhat::Plan { config, model, device, samples, horizons, reps, json } => {
            let cfg = crate::models::config::load_named(&config)?;
            let dev = crate::device::Device::open(device)?;
            let times = crate::bench::plan::time_plans(model, &cfg, &dev, &samples, &horizons, reps)?;
            print_plan(model, &config, &dev, &times, json);
            Ok(())
        }
        BenchWhat::Curve { config, device, steps, batch } => {
            let cfg = crate::models::config::load_named(&config).map(|c| c.zlik)?;
            let dev = crate::device::Device::open(device)?;
            let c = crate::bench::model::compare_curves(&cfg, &dev, batch, steps)?;
            println!("{}", serde_json::to_string(&c).map_err(|e| crate::Error::Invalid(e.to_string()))?);
            Ok(())
        }
        BenchWhat::Figure { figure, device, reps, warmup } => {
            let dev = crate::device::Device::open(device)?;
            let t = crate::bench::model::time_figure(figure, &dev, reps, warmup)?;
            println!("{}", serde_json::to_string(&t).map_err(|e| crate::Error::Invalid(e.to_string()))?);
            Ok(())
        }
        BenchWhat::Kernels { dump_wgsl: true, out: Some(dir), .. } => {
            let modules = crate::gpu::catalog::dump(&dir)?;
            let entries: usize = modules.iter().map(|m| m.entries.len()).sum();
            println!(
                "{} WGSL modules ({entries} entry points) and manifest.json -> {}",
                modules.len(),
                dir.display()
            );
            // The kernels Dawn replays need the software adapter to capture them on.
            match crate::gpu::cases::write(&dir) {
                Ok(n) => println!("{n} kernel cases (inputs, dispatches, CPU outputs) -> cases.json"),
                Err(crate::Error::NoAdapter(e)) => println!("no kernel cases: {e}"),
                Err(e) => return Err(e.into()),
            }
            Ok(())
        }
        BenchWhat::Kernels { json, device, quick, only, large, .. } => {
            let out = crate::bench::kernels(device, &crate::bench::BenchOptions { quick, only, large })?;
            if json {
                for m in &out {
                    println!("{}", serde_json::to_string(m)?);
                }
            } else {
                print_kernel_table(&out);
            }
            Ok(())
        }
    }
}

/// One line per (K, T): a table row, or a JSON object (`--json`).
fn print_plan(model: ModelKind, config: &str, dev: &Device, times: &[PlanTime], json: bool) {
    for r in times {
        if json {
            let j = serde_json::json!({"model": model.name(), "config": config, "device": dev.name(), "k": r.k, "t": r.t,
                "model_calls": r.model_calls, "ms": r.ms, "per_sample_ms": r.per_sample_ms});
            println!("{j}");
        } else {
            println!(
                "{} {config} on {}: K {:>5}  T {:>3}  ({} model calls)  {:>8.1} ms per planning call \
                 ({:.1} ms encoding per sample)",
                model.name(),
                dev.name(),
                r.k,
                r.t,
                r.model_calls,
                r.ms,
                r.per_sample_ms
            );
        }
    }
}

/// The kernel measurements as a table, matmul rows with their share of numpy's GFLOP/s.
fn print_kernel_table(out: &[Measurement]) {
    let numpy_at = |shape: &[usize]| {
        out.iter().find(|m| m.backend == "numpy" && m.shape == shape).and_then(|m| m.gflops)
    };
    println!("{:<24} {:<6} {:<22} {:>14}  {:<44}", "bench", "backend", "shape", "value", "adapter");
    for m in out {
        let value = match (m.gflops, m.gbps, m.us) {
            (Some(g), _, _) => format!("{g:.1} GFLOP/s"),
            (_, Some(g), _) => format!("{g:.1} GB/s"),
            (_, _, Some(u)) => format!("{u:.1} µs"),
            _ => "-".into(),
        };
        let vs = match (m.backend.as_str(), m.gflops, numpy_at(&m.shape)) {
            ("numpy", _, _) | (_, None, _) | (_, _, None) => String::new(),
            (_, Some(g), Some(np)) => format!(" ({:.0}% of numpy)", 100.0 * g / np),
        };
        let adapter: String = m.adapter.chars().take(44).collect();
        println!(
            "{:<24} {:<6} {:<22} {:>14}  {adapter}{vs}",
            m.bench,
            m.backend,
            format!("{:?}", m.shape),
            value
        );
    }
}
