pub mod batch;
pub mod foxglove;
pub mod inspect;
mod mcap_guard;
pub mod pose;
pub mod ros2;
pub mod schema;
pub mod sets;
pub mod shard;
pub mod window;

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// Sample rate of every dataset, `dt` = 0.05 s (docs/data.md, conventions): the
/// simulator logs at it, readers require it, windows and fine-tune budgets count in it.
pub const RATE_HZ: f64 = 20.0;

/// `dir` itself if it holds shards, else each sub-directory that does (a generated
/// dataset has one per set), sorted.
pub fn shard_sets(dir: &Path) -> Result<Vec<PathBuf>> {
    let has_mcap = |d: &Path| {
        std::fs::read_dir(d)
            .map(|r| r.filter_map(|e| e.ok()).any(|e| e.path().extension().is_some_and(|x| x == "mcap")))
    };
    let here = has_mcap(dir)
        .map_err(Error::io(dir, "cannot read the dataset folder (make one with `zlik generate`)"))?;
    if here {
        return Ok(vec![dir.to_path_buf()]);
    }
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(Error::io(dir, "cannot list the dataset folder"))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir() && has_mcap(p).unwrap_or(false))
        .collect();
    out.sort();
    if out.is_empty() {
        return Err(Error::data(
            dir,
            "no .mcap shards here or one level down; create them with `zlik generate`",
        ));
    }
    Ok(out)
}

/// Skipped files are never silent: each is printed with its file, trial and field.
pub fn report_problems(problems: &[shard::ShardProblem]) {
    for p in problems {
        log::warn!("skipped: {p}");
    }
}
