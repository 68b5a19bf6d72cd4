//! `zlik drive`: closed-loop MPPI with each trained model of a study folder as its
//! dynamics, on damaged cars in the simulator (`crate::plan::drive_study`).
use super::choice;
use crate::device::{Device, DeviceKind};
use crate::plan::drive::DriveFile;
use crate::plan::realtime::Latency;
use std::path::PathBuf;

#[derive(clap::Args, Clone)]
pub struct DriveArgs {
    /// The folder of trained runs (`zlik reproduce`'s <runs>/<preset>): zlik, clean, anycar.
    #[arg(long, value_name = "DIR", required_unless_present = "tune")]
    pub runs: Option<PathBuf>,
    /// Instead of driving the models: sweep the config's [tune] grid on the healthy car
    /// with the simulator as MPPI's model, and rank the settings (tune.md in --out).
    #[arg(long)]
    pub tune: bool,
    /// A built-in drive config by name (`zlik config list` names them all, e.g. drive,
    /// drive-paper, drive-onset) or a TOML path.
    #[arg(long, default_value = "drive")]
    pub config: String,
    /// Where drive.md, drive.json and the figures go (default: <runs>/drive; with
    /// --tune, runs/drive-tune).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Sentence-encoder folder (ZLIK embeds each draw's description; they are new sentences).
    #[arg(long = "encoder", env = "ZLIK_ENCODER", value_name = "DIR")]
    pub encoder: Option<PathBuf>,
    /// Backend of the models.
    #[arg(long, env = "ZLIK_DEVICE", default_value = "auto", value_parser = choice::<DeviceKind>())]
    pub device: DeviceKind,
    /// Also drive every planner in real time: simulated time runs on while it plans, the
    /// car driving the previous plan meanwhile. `fixed` (the default): each planner's
    /// latency from the config's [drive.realtime] (deterministic); `measured`: each
    /// call's wall time on this machine.
    #[arg(long, num_args = 0..=1, default_missing_value = "fixed", value_name = "fixed|measured",
          value_parser = ["fixed", "measured"])]
    pub realtime: Option<String>,
}

pub fn drive(a: &DriveArgs) -> anyhow::Result<()> {
    let f = DriveFile::load_named(&a.config)?;
    let Some(runs) = a.runs.as_deref().filter(|_| !a.tune) else { return tune(&f, a) };
    let dev = Device::open(a.device)?;
    let out = a.out.clone().unwrap_or_else(|| runs.join("drive"));
    let d = &f.drive;
    let bar = super::progress((d.courses.len() * d.classes.len() * d.draws) as u64, "driving");
    let t = std::time::Instant::now();
    // The fixed latencies themselves come from the config, per planner.
    let realtime =
        a.realtime.as_deref().map(|m| if m == "measured" { Latency::Measured } else { Latency::Fixed(0.0) });
    let tick = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64)
    };
    let n =
        crate::plan::drive_study::drive_study(runs, &f, &out, &dev, a.encoder.as_deref(), realtime, &tick)?;
    bar.finish_and_clear();
    println!("{n} episodes in {:.1} s -> {}", t.elapsed().as_secs_f64(), out.join("drive.md").display());
    Ok(())
}

fn tune(f: &DriveFile, a: &DriveArgs) -> anyhow::Result<()> {
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("runs/drive-tune"));
    let t = std::time::Instant::now();
    let bar = super::progress(1, "tuning");
    let rows = crate::plan::tune::sweep(f, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64)
    })?;
    bar.finish_and_clear();
    let best = crate::plan::tune::write_tune_report(f, &rows, &out)?;
    println!(
        "{} settings in {:.1} s -> {}\nbest:\n{best}",
        rows.len(),
        t.elapsed().as_secs_f64(),
        out.join("tune.md").display()
    );
    Ok(())
}
