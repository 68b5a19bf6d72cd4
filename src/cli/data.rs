//! `zlik data inspect DIR` and `zlik bench data DIR`.
use crate::data::batch::{all_windows, BatchStream};
use crate::data::inspect::{class_stats, print_table};
use crate::data::shard::{read_dir, TrialData};
use crate::data::window::{Normalizer, TrialSeries, WindowSpec};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// `dir` itself if it holds shards, else each sub-directory that does (a generated
/// dataset has one per set).
fn sets(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let has_mcap = |d: &Path| {
        std::fs::read_dir(d)
            .map(|r| r.filter_map(|e| e.ok()).any(|e| e.path().extension().is_some_and(|x| x == "mcap")))
    };
    if has_mcap(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))? {
        return Ok(vec![dir.to_path_buf()]);
    }
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir() && has_mcap(p).unwrap_or(false))
        .collect();
    out.sort();
    if out.is_empty() {
        anyhow::bail!(
            "{}: no .mcap shards here or one level down; create them with `zlik generate`",
            dir.display()
        );
    }
    Ok(out)
}

fn load(dir: &Path, rate: f64) -> anyhow::Result<Vec<TrialData>> {
    let (trials, problems) = read_dir(dir, rate)?;
    for p in &problems {
        eprintln!("skipped: {p}");
    }
    Ok(trials)
}

/// The table for each set, and a PNG beside its shards (`inspect.png`).
pub fn inspect(dir: &Path, rate: f64) -> anyhow::Result<()> {
    for set in sets(dir)? {
        let trials = load(&set, rate)?;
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
