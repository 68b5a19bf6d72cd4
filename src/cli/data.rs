//! `zlik data inspect|import-ros2|export-foxglove` and `zlik bench data --data DIR`.
use super::choice;
use crate::data::batch::{all_windows, BatchStream};
use crate::data::inspect::{class_stats, print_table};
use crate::data::shard::{read_dir, TrialData};
use crate::data::window::{Normalizer, TrialSeries, WindowSpec};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

#[derive(clap::Subcommand)]
pub enum DataWhat {
    /// Per-class trial counts and damage signatures of a dataset (or each of its sets).
    Inspect {
        #[command(flatten)]
        data: super::DataArg,
        /// Sample rate of the shards' messages.
        #[arg(long, default_value_t = crate::data::RATE_HZ, value_parser = super::positive)]
        rate_hz: f64,
    },
    /// A real robot's ROS 2 bag (MCAP storage) → shards: odometry and commands at 20 Hz.
    ImportRos2(ImportRos2Args),
    /// Add Foxglove's /tf and /zlik/pose channels to shards written before they existed.
    ExportFoxglove {
        #[command(flatten)]
        data: super::DataArg,
    },
}

pub fn run(what: DataWhat) -> anyhow::Result<()> {
    match what {
        DataWhat::Inspect { data, rate_hz } => inspect(data.path(), rate_hz),
        DataWhat::ImportRos2(a) => import_ros2(&a),
        DataWhat::ExportFoxglove { data } => export_foxglove(data.path()),
    }
}

fn sets(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    Ok(crate::data::shard_sets(dir)?)
}

fn load(dir: &Path, rate: f64) -> anyhow::Result<Vec<TrialData>> {
    let (trials, problems) = read_dir(dir, rate)?;
    crate::data::report_problems(&problems);
    Ok(trials)
}

/// The table for each set, and a PNG beside its shards (`inspect.png`).
pub fn inspect(dir: &Path, rate: f64) -> anyhow::Result<()> {
    for set in sets(dir)? {
        let trials = load(&set, rate)?;
        if trials.is_empty() {
            anyhow::bail!("{}: every shard was skipped (reasons above); nothing to inspect", set.display());
        }
        let stats = class_stats(&trials, rate);
        print_table(&set.display().to_string(), &stats);
        let png = set.join("inspect.png");
        let title = set.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        match crate::report::inspect_plot::draw(&png, &title, &trials, &stats) {
            Ok(()) => println!("  figure: {}", png.display()),
            Err(e) => eprintln!("  figure skipped: {e}"),
        }
    }
    Ok(())
}

/// Windows per second the batch scheduler delivers (H 40, P 10, batch 64).
pub fn bench(dir: &Path, rate: f64) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let mut series = Vec::new();
    for set in sets(dir)? {
        series.extend(load(&set, rate)?.iter().map(TrialSeries::from_trial));
    }
    let decode = t0.elapsed().as_secs_f64();
    let spec = WindowSpec { history: 40, horizon: 10, stride: 1 };
    let norm = Normalizer::fit(&series.iter().collect::<Vec<_>>());
    let n = all_windows(&series, &spec).len();
    let series = Arc::new(series);
    let t = Instant::now();
    let got: usize = BatchStream::spawn(series.clone(), spec, norm, 64, 1, 0, 8).map(|b| b.size).sum();
    let secs = t.elapsed().as_secs_f64();
    println!("decoded {} trials in {decode:.2} s; {got} of {n} windows in {secs:.2} s = {:.0} windows/s (batch 64, H 40, P 10)",
        series.len(), got as f64 / secs);
    Ok(())
}

/// Every shard of every set of `dir` gains `/tf` and `/zlik/pose` (if it lacks them).
pub fn export_foxglove(dir: &Path) -> anyhow::Result<()> {
    let (mut done, mut had) = (0, 0);
    for set in sets(dir)? {
        let mut files: Vec<PathBuf> = std::fs::read_dir(&set)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect();
        files.sort();
        for f in files {
            if crate::data::foxglove::add_to_shard(&f)? {
                done += 1;
            } else {
                had += 1;
            }
        }
    }
    println!("{done} shards gained /tf and /zlik/pose; {had} had them already");
    Ok(())
}

/// `zlik data import-ros2`.
#[derive(clap::Args, Clone)]
pub struct ImportRos2Args {
    /// A rosbag2 recording: its folder (metadata.yaml + .mcap files) or one .mcap file.
    #[arg(value_name = "BAG")]
    pub bag: PathBuf,
    /// The dataset folder to write (one shard named after the bag).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Pose topic: nav_msgs/msg/Odometry, geometry_msgs/msg/PoseStamped or /tf.
    #[arg(long, default_value = "/odom")]
    pub odom: String,
    /// With --odom /tf: the robot's frame (REP 105).
    #[arg(long, default_value = "base_link")]
    pub child_frame: String,
    /// Command topic: Twist, TwistStamped or AckermannDriveStamped.
    #[arg(long, default_value = "/cmd_vel")]
    pub cmd: String,
    /// The clock that places each message.
    #[arg(long, default_value = "header", value_parser = choice::<crate::data::ros2::Stamps>())]
    pub stamps: crate::data::ros2::Stamps,
    /// A pose gap longer than this many seconds starts a new trial.
    #[arg(long, default_value_t = 0.5, value_parser = super::positive)]
    pub gap_s: f64,
    /// Shorter stretches are left out (and reported): 2.5 s = H + P steps at 20 Hz.
    #[arg(long, default_value_t = 2.5, value_parser = super::non_negative)]
    pub min_trial_s: f64,
    /// Longer stretches are cut into trials of this many seconds (bounds memory).
    #[arg(long, default_value_t = 600.0, value_parser = super::positive)]
    pub max_trial_s: f64,
    /// The robot: a built-in vehicle id (`zlik config list`) or a vehicle TOML.
    #[arg(long, default_value = "scale_10th")]
    pub vehicle: String,
    /// What a health monitor says about the robot (the model's damage input).
    #[arg(long, default_value = "Everything is working normally.")]
    pub description: String,
    /// The evaluation label of every imported trial (`unknown`: nobody labelled it).
    #[arg(long, default_value = "unknown")]
    pub damage_class: String,
    /// Health by time range instead: a TOML file of `[[range]]` tables (`from_s`, `to_s`
    /// from the first pose, `description`, optional `damage_class`); trials split where
    /// it changes.
    #[arg(long, value_name = "FILE")]
    pub descriptions: Option<PathBuf>,
}

pub fn import_ros2(a: &ImportRos2Args) -> anyhow::Result<()> {
    use crate::sim::vehicle::VehicleConfig;
    let vehicle = if Path::new(&a.vehicle).exists() {
        VehicleConfig::load(Path::new(&a.vehicle))?
    } else {
        VehicleConfig::builtin(&a.vehicle)?
    };
    if !(a.max_trial_s >= a.min_trial_s && a.min_trial_s >= 0.0) {
        anyhow::bail!(
            "--max-trial-s {} must be at least --min-trial-s {} (and both non-negative)",
            a.max_trial_s,
            a.min_trial_s
        );
    }
    let damage_class = serde_json::from_value(serde_json::Value::from(a.damage_class.as_str())).map_err(|_| {
        anyhow::anyhow!(
            "--damage-class {:?}: one of unknown, none, tire_puncture, tire_suspension, multi_tire_suspension, broken_axle, fall",
            a.damage_class
        )
    })?;
    let o = crate::data::ros2::ImportOptions {
        odom: a.odom.clone(),
        child_frame: a.child_frame.clone(),
        cmd: a.cmd.clone(),
        stamps: a.stamps,
        gap_s: a.gap_s,
        min_trial_s: a.min_trial_s,
        max_trial_s: a.max_trial_s,
        vehicle: vehicle.info(),
        description: a.description.clone(),
        damage_class,
        ranges: match &a.descriptions {
            Some(f) => crate::data::ros2::read_ranges(f)?,
            None => vec![],
        },
    };
    let total: u64 = crate::data::ros2::bag::mcap_files(&a.bag)?
        .iter()
        .map(|f| std::fs::metadata(f).map(|m| m.len()).unwrap_or(0))
        .sum();
    let bar = super::progress(total, "importing");
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} {bar:30} {bytes}/{total_bytes} {bytes_per_sec}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let t = Instant::now();
    let rep = crate::data::ros2::import(&a.bag, &a.out, &o, &mut |n| bar.inc(n))?;
    bar.finish_and_clear();
    let secs = t.elapsed().as_secs_f64();
    println!(
        "{} file(s), {:.1} MB, read in {:.2} s ({:.0} MB/s of bag): {} poses, {} commands -> {} trials in {}",
        rep.files.len(),
        total as f64 / 1e6,
        secs,
        total as f64 / 1e6 / secs.max(1e-9),
        rep.poses,
        rep.commands,
        rep.trials.len(),
        a.out.display()
    );
    println!("  resampling held at most {} samples at once", rep.peak_held);
    for (id, n) in &rep.trials {
        println!("  {id}: {n} steps ({:.2} s)", *n as f64 / crate::data::RATE_HZ);
    }
    if rep.bad_poses > 0 {
        println!(
            "  skipped {} pose messages with a non-finite or zero quaternion or position",
            rep.bad_poses
        );
    }
    if rep.repeated_stamps > 0 {
        println!(
            "  dropped {} pose messages stamped like the one before them, the first kept ({} of them \
             said another pose: two sources on one topic?)",
            rep.repeated_stamps, rep.repeated_differing
        );
    }
    for (start, len) in &rep.undescribed {
        println!("  left out: {len:.2} s from {start:.2} s (no --descriptions range covers it)");
    }
    for (start, len) in &rep.too_short {
        println!("  left out: {len:.2} s from {start:.2} s (shorter than --min-trial-s {})", a.min_trial_s);
    }
    Ok(())
}
