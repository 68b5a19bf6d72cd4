//! The named sets of a dataset folder (`train_4wd`, `test_fwd_test`, …), as the configs'
//! `[data]` section names them.
use super::shard::read_dir;
use super::window::TrialSeries;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// `root/set`, which must exist: a missing set is an error naming it and the sets there
/// (never a silent fall-back to whatever `root` holds). A flat folder of shards is the
/// set `.`.
pub fn set_dir(root: &Path, set: &str) -> Result<PathBuf> {
    let p = root.join(set);
    if p.is_dir() {
        return Ok(p);
    }
    let have: Vec<String> = super::shard_sets(root)
        .unwrap_or_default()
        .iter()
        .map(|d| {
            if d == root {
                ".".to_string()
            } else {
                d.file_name().unwrap_or_default().to_string_lossy().into()
            }
        })
        .collect();
    Err(Error::NotFound(format!(
        "dataset {}: no set `{set}` (a folder {}); sets here: {}; pass the dataset folder that \
         holds it, or name another set in the config's [data] section (`.` for a flat folder of shards)",
        root.display(),
        p.display(),
        if have.is_empty() { "none".to_string() } else { have.join(", ") }
    )))
}

pub fn load_set(root: &Path, set: &str) -> Result<Vec<TrialSeries>> {
    let dir = set_dir(root, set)?;
    let (trials, problems) = read_dir(&dir, super::RATE_HZ)?;
    super::report_problems(&problems);
    if trials.is_empty() {
        return Err(Error::data(&dir, "no readable trials"));
    }
    Ok(trials.iter().map(TrialSeries::from_trial).collect())
}
