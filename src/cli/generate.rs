//! `zlik generate`: every set of a preset, with a progress bar and a manifest.
use crate::sim::generate::{generate_set, preset};
use std::path::Path;
use std::time::Instant;

pub fn run(preset_name: &str, out: &Path, seed: u64) -> anyhow::Result<()> {
    let sets = preset(preset_name)?;
    let total: usize = sets.iter().map(|s| s.trials).sum();
    let bar = indicatif::ProgressBar::new(total as u64).with_style(indicatif::ProgressStyle::with_template(
        "{bar:40} {pos}/{len} trials  {elapsed} (eta {eta})  {msg}",
    )?);
    let t0 = Instant::now();
    let mut manifest = Vec::new();
    for set in &sets {
        bar.set_message(set.name);
        let t = Instant::now();
        let (n, steps) = generate_set(set, out, seed, &bar)?;
        let bytes: u64 = std::fs::read_dir(out.join(set.name))?
            .filter_map(|e| e.ok()?.metadata().ok().map(|m| m.len()))
            .sum();
        let line = format!(
            "{:<20} {:>5} trials on {:<11} {:>7} steps  {:>7.1} MiB  {:>6.1} s",
            set.name,
            n,
            set.vehicle,
            steps,
            bytes as f64 / (1 << 20) as f64,
            t.elapsed().as_secs_f64()
        );
        bar.suspend(|| println!("{line}"));
        manifest
            .push(serde_json::json!({"set": set.name, "vehicle": set.vehicle, "trials": n, "steps": steps,
            "mix": format!("{:?}", set.mix), "bytes": bytes}));
    }
    bar.finish_and_clear();
    let m = serde_json::json!({"preset": preset_name, "seed": seed, "zlik": env!("CARGO_PKG_VERSION"),
        "rate_hz": crate::sim::trial::RATE_HZ, "sets": manifest});
    // Written last and atomically: its presence means every set is complete.
    crate::util::write_atomic(&out.join("dataset.json"), serde_json::to_string_pretty(&m)?.as_bytes())?;
    println!("generated {total} trials in {:.1} s -> {}", t0.elapsed().as_secs_f64(), out.display());
    Ok(())
}
