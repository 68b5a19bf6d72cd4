//! `zlik data inspect --data DIR` and `zlik bench data --data DIR`.
use crate::data::batch::{all_windows, BatchStream};
use crate::data::inspect::{class_stats, print_table};
use crate::data::shard::{read_dir, TrialData};
use crate::data::window::{Normalizer, TrialSeries, WindowSpec};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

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
