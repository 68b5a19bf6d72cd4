//! A study's dataset folder: every set of a preset simulated into it, with a manifest
//! (`dataset.json`, written last) that says the folder is complete and which preset and
//! seed made it, so a later run reuses it or names what differs.
use crate::error::{Error, Result};
use crate::sim::generate::{generate_set, preset, SetSpec};
use crate::util::ProgressBarFn;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The manifest's name inside a dataset folder.
pub const MANIFEST: &str = "dataset.json";

/// What one set of a generated dataset holds.
#[derive(Clone, Debug)]
pub struct SetReport {
    pub name: String,
    pub vehicle: String,
    pub trials: usize,
    pub steps: usize,
    pub bytes: u64,
    pub seconds: f64,
}

impl std::fmt::Display for SetReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:<20} {:>5} trials on {:<11} {:>7} steps  {:>7.1} MiB  {:>6.1} s",
            self.name,
            self.trials,
            self.vehicle,
            self.steps,
            self.bytes as f64 / (1 << 20) as f64,
            self.seconds
        )
    }
}

/// Simulate every set of `preset_name` into `out` (each set in `out/<set>/`), then write
/// the manifest. `force`: a non-empty `out` is cleared of what this writes (the manifest
/// and each set's `shard-*.mcap`) first; without it a non-empty `out` is refused, so
/// stale shards of an older dataset never sit beside new ones. Each finished set is
/// logged as it completes.
pub fn generate(
    preset_name: &str,
    out: &Path,
    seed: u64,
    force: bool,
    progress: Option<ProgressBarFn>,
) -> Result<Vec<SetReport>> {
    let sets = preset(preset_name)?;
    let entries: Vec<PathBuf> = match std::fs::read_dir(out) {
        Ok(r) => r.filter_map(|e| e.ok().map(|e| e.path())).collect(),
        Err(_) => vec![], // created below
    };
    if !entries.is_empty() && !force {
        return Err(Error::Invalid(format!(
            "{} is not empty ({} entries, e.g. {}); pass --force to replace the shards and manifest \
             `zlik generate` wrote there, or choose an empty --out",
            out.display(),
            entries.len(),
            entries[0].display()
        )));
    }
    if force {
        remove_generated(&entries)?;
    }
    let total: usize = sets.iter().map(|s| s.trials).sum();
    let bar = progress.map_or_else(indicatif::ProgressBar::hidden, |make| make(total as u64, "generating"));
    let mut reports = Vec::new();
    for set in &sets {
        reports.push(generate_one(set, out, seed, &bar)?);
    }
    bar.finish_and_clear();
    write_manifest(
        preset_name,
        out,
        seed,
        &sets.iter().zip(&reports).map(|(s, r)| set_entry(s, r)).collect::<Vec<_>>(),
    )?;
    Ok(reports)
}

/// One set simulated into `out/<set>/`, logged.
fn generate_one(set: &SetSpec, out: &Path, seed: u64, bar: &indicatif::ProgressBar) -> Result<SetReport> {
    bar.set_message(set.name.clone());
    let t = Instant::now();
    let (trials, steps) = generate_set(set, out, seed, bar)?;
    let dir = out.join(&set.name);
    let bytes: u64 = std::fs::read_dir(&dir)
        .map_err(Error::io(&dir, "cannot list the set just written"))?
        .filter_map(|e| e.ok()?.metadata().ok().map(|m| m.len()))
        .sum();
    let r = SetReport {
        name: set.name.clone(),
        vehicle: set.vehicle.clone(),
        trials,
        steps,
        bytes,
        seconds: t.elapsed().as_secs_f64(),
    };
    bar.suspend(|| log::info!("{r}"));
    Ok(r)
}

fn set_entry(s: &SetSpec, r: &SetReport) -> serde_json::Value {
    serde_json::json!({"set": s.name, "vehicle": s.vehicle, "trials": r.trials, "steps": r.steps,
        "mix": format!("{:?}", s.mix), "bytes": r.bytes})
}

/// Written last and atomically: its presence means every set it lists is complete.
fn write_manifest(preset_name: &str, out: &Path, seed: u64, sets: &[serde_json::Value]) -> Result<()> {
    let m = serde_json::json!({"preset": preset_name, "seed": seed, "zlik": env!("CARGO_PKG_VERSION"),
        "rate_hz": crate::data::RATE_HZ, "sets": sets});
    let text = serde_json::to_string_pretty(&m).map_err(|e| Error::Invalid(format!("manifest: {e}")))?;
    crate::util::write_atomic(&out.join(MANIFEST), text.as_bytes())
}

/// The upgrade path for a dataset made before a derived set (`physics_of`, e.g. the
/// held-out wording set) existed: simulate just the missing derived sets and add them to
/// the manifest; every other set stays as it is, so runs trained on it stay valid.
pub fn complete_derived(
    preset_name: &str,
    out: &Path,
    seed: u64,
    progress: Option<ProgressBarFn>,
) -> Result<Vec<SetReport>> {
    let path = out.join(MANIFEST);
    let bytes = crate::util::read_file(&path, "the dataset manifest", "delete the folder to regenerate")?;
    let mut m: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| {
        Error::Invalid(format!("{}: unreadable manifest ({e}); delete the folder", path.display()))
    })?;
    let listed = |m: &serde_json::Value, name: &str| {
        m["sets"].as_array().is_some_and(|v| v.iter().any(|s| s["set"] == name))
    };
    let missing: Vec<SetSpec> =
        preset(preset_name)?.into_iter().filter(|s| s.physics_of.is_some() && !listed(&m, &s.name)).collect();
    if missing.is_empty() {
        return Ok(vec![]);
    }
    let total = missing.iter().map(|s| s.trials).sum::<usize>() as u64;
    let bar = progress.map_or_else(indicatif::ProgressBar::hidden, |make| make(total, "generating"));
    let mut reports = vec![];
    let mut sets: Vec<serde_json::Value> = m["sets"].as_array().cloned().unwrap_or_default();
    for set in &missing {
        let r = generate_one(set, out, seed, &bar)?;
        sets.push(set_entry(set, &r));
        reports.push(r);
    }
    bar.finish_and_clear();
    m["sets"] = serde_json::Value::Array(sets);
    let text = serde_json::to_string_pretty(&m).map_err(|e| Error::Invalid(format!("manifest: {e}")))?;
    crate::util::write_atomic(&path, text.as_bytes())?;
    Ok(reports)
}

/// Only generate's own files: `dataset.json` and `<set>/shard-NNNN.mcap[.tmp]`; a set
/// folder left empty goes too. Anything else (a sentence table, notes) stays.
fn remove_generated(entries: &[PathBuf]) -> Result<()> {
    let is_shard = |p: &Path| {
        let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        n.starts_with("shard-") && (n.ends_with(".mcap") || n.ends_with(".mcap.tmp"))
    };
    let rm = |p: &Path| std::fs::remove_file(p).map_err(Error::io(p, "cannot remove a file generate wrote"));
    for e in entries {
        if e.file_name().is_some_and(|n| n == MANIFEST) {
            rm(e)?;
        } else if e.is_dir() {
            let listing = std::fs::read_dir(e).map_err(Error::io(e, "cannot list the set folder"))?;
            for f in listing.filter_map(|f| f.ok().map(|f| f.path())) {
                if is_shard(&f) {
                    rm(&f)?;
                }
            }
            let _ = std::fs::remove_dir(e); // only succeeds when empty
        }
    }
    Ok(())
}

/// Whether `out` holds a complete dataset of `preset_name` with `seed`: its manifest lists
/// the preset's sets with the preset's trial counts. `Err` names what differs.
pub fn matches(preset_name: &str, out: &Path, seed: u64) -> Result<bool> {
    let path = out.join(MANIFEST);
    if !path.exists() {
        return Ok(false);
    }
    let bytes = crate::util::read_file(&path, "the dataset manifest", "delete the folder to regenerate")?;
    let m: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| {
        Error::Invalid(format!("{}: unreadable manifest ({e}); delete the folder", path.display()))
    })?;
    let trials = |set: &str| -> Option<u64> {
        m["sets"].as_array()?.iter().find(|s| s["set"] == set)?["trials"].as_u64()
    };
    let mut diff = Vec::new();
    if m["seed"].as_u64() != Some(seed) {
        diff.push(format!("seed {} (wanted {seed})", m["seed"]));
    }
    for s in preset(preset_name)? {
        match trials(&s.name) {
            Some(n) if n == s.trials as u64 => {}
            // Added by `complete_derived` without touching the rest.
            None if s.physics_of.is_some() => {}
            Some(n) => diff.push(format!("{} has {n} trials (the preset makes {})", s.name, s.trials)),
            None => diff.push(format!("{} is missing", s.name)),
        }
    }
    if diff.is_empty() {
        return Ok(true);
    }
    Err(Error::Invalid(format!(
        "{} was generated by another version of preset `{preset_name}`: {}; delete it (and the \
         study's runs trained on it) to regenerate, or pass another --datasets folder",
        out.display(),
        diff.join(", ")
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dataset_of_another_preset_version_is_named_not_reused() {
        let dir = std::env::temp_dir().join(format!("zlik-manifest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert!(!matches("tiny", &dir, 0).unwrap(), "no manifest: not generated yet");
        let mut sets: Vec<serde_json::Value> = preset("tiny")
            .unwrap()
            .iter()
            .map(|s| serde_json::json!({"set": s.name, "trials": s.trials}))
            .collect();
        let write = |sets: &[serde_json::Value]| {
            let m = serde_json::json!({"preset": "tiny", "seed": 0, "sets": sets});
            std::fs::write(dir.join("dataset.json"), m.to_string()).unwrap();
        };
        write(&sets);
        assert!(matches("tiny", &dir, 0).unwrap());
        // An older manifest without the derived sets (held-out wording, onsets) still
        // matches; only those sets are then simulated and listed.
        let derived = sets.split_off(sets.len() - 3);
        let names = ["test_fwd_heldout_wording", "test_fwd_onset", "train_4wd_onset"];
        assert_eq!(derived.iter().map(|s| s["set"].as_str().unwrap()).collect::<Vec<_>>(), names);
        write(&sets);
        assert!(matches("tiny", &dir, 0).unwrap());
        let added = complete_derived("tiny", &dir, 0, None).unwrap();
        assert_eq!(added.iter().map(|r| r.name.as_str()).collect::<Vec<_>>(), names);
        for set in names {
            assert!(dir.join(set).join("shard-0000.mcap").exists(), "{set}");
        }
        assert!(complete_derived("tiny", &dir, 0, None).unwrap().is_empty(), "listed now");
        sets.extend(derived);
        write(&sets);
        let e = matches("tiny", &dir, 1).unwrap_err().to_string();
        assert!(e.contains("seed"), "{e}");
        sets[2]["trials"] = serde_json::json!(36);
        write(&sets);
        let e = matches("tiny", &dir, 0).unwrap_err().to_string();
        assert!(e.contains("train_4wd_test has 36 trials") && e.contains("delete it"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_non_empty_folder_is_refused_and_force_removes_only_generated_files() {
        let dir = std::env::temp_dir().join(format!("zlik-gen-force-{}", std::process::id()));
        let set = dir.join("old_set");
        std::fs::create_dir_all(&set).unwrap();
        std::fs::write(set.join("shard-0007.mcap"), b"stale").unwrap();
        std::fs::write(dir.join("dataset.json"), b"{}").unwrap();
        std::fs::write(dir.join("notes.txt"), b"mine").unwrap();
        let e = generate("tiny", &dir, 0, false, None).unwrap_err().to_string();
        assert!(e.contains("not empty") && e.contains("--force"), "{e}");
        assert!(set.join("shard-0007.mcap").exists(), "refused: nothing removed");
        remove_generated(&std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect::<Vec<_>>())
            .unwrap();
        assert!(!set.exists() && !dir.join("dataset.json").exists(), "stale shards and manifest gone");
        assert!(dir.join("notes.txt").exists(), "other files stay");
        std::fs::remove_dir_all(&dir).ok();
    }
}
