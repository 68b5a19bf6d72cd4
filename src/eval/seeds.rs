//! Several training seeds of one study: `<runs>` holds seed 0's runs (as a
//! one-seed study always has) and `<runs>/seed<i>` seed i's, each with its own
//! pre-training and z_x table, all on the same data. The seeds score the same windows,
//! so pooling is a window-by-window mean; every headline number also gets its spread
//! over seeds (`stats::seed_ci`).
use super::score::WindowScore;
use super::stats::{seed_ci, SeedCi};
use super::study::{model_runs, Results, Scores, SeedTable, Table};
use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Seed i's folder of runs.
pub fn seed_dir(runs: &Path, i: usize) -> PathBuf {
    if i == 0 {
        runs.to_path_buf()
    } else {
        runs.join(format!("seed{i}"))
    }
}

/// The seeds' run folders: exactly `want` of them, or (None) seed 0 and every
/// consecutive `seed<i>` folder holding runs.
pub fn seed_dirs(runs: &Path, prefix: &str, want: Option<usize>) -> Result<Vec<PathBuf>> {
    let Some(n) = want else {
        let found = (1..).map(|i| seed_dir(runs, i)).take_while(|d| !model_runs(d, prefix).is_empty());
        return Ok(std::iter::once(runs.to_path_buf()).chain(found).collect());
    };
    let dirs: Vec<PathBuf> = (0..n.max(1)).map(|i| seed_dir(runs, i)).collect();
    if let Some((i, d)) = dirs.iter().enumerate().skip(1).find(|(_, d)| model_runs(d, prefix).is_empty()) {
        return Err(Error::NotFound(format!(
            "seed {i}: no trained runs in {}; `zlik reproduce --seeds {n}` trains them",
            d.display()
        )));
    }
    Ok(dirs)
}

fn mean_windows(all: &[&Vec<WindowScore>], what: &str) -> Result<Vec<WindowScore>> {
    let first = all[0];
    if let Some(i) = all.iter().position(|v| {
        v.len() != first.len() || v.iter().zip(first).any(|(a, b)| (a.trial, a.t) != (b.trial, b.t))
    }) {
        return Err(Error::Invalid(format!(
            "{what}: seed {i} scored other windows than seed 0 (another config or --eval-stride?)"
        )));
    }
    let n = all.len() as f64;
    let avg = |f: &dyn Fn(&WindowScore) -> f64, w: usize| all.iter().map(|v| f(&v[w])).sum::<f64>() / n;
    Ok((0..first.len())
        .map(|w| WindowScore {
            mse: avg(&|s| s.mse, w),
            channel_mse: std::array::from_fn(|c| avg(&|s| s.channel_mse[c], w)),
            pos_mean: avg(&|s| s.pos_mean, w),
            pos_end: avg(&|s| s.pos_end, w),
            yaw_mean: avg(&|s| s.yaw_mean, w),
            yaw_end: avg(&|s| s.yaw_end, w),
            ..first[w].clone()
        })
        .collect())
}

/// The window-by-window mean of every seed's scores (models every seed has).
pub fn pool(all: &[Scores]) -> Result<Scores> {
    let Some(first) = all.first() else { return Err(Error::Invalid("no seeds to pool".into())) };
    if all.len() == 1 {
        return Ok(first.clone());
    }
    let mut out = Scores { examples: first.examples.clone(), meta: first.meta.clone(), ..Default::default() };
    out.meta.insert("seeds".into(), all.len().to_string());
    for (set, models) in &first.sets {
        for model in models.keys() {
            let v: Option<Vec<&Vec<WindowScore>>> = all.iter().map(|s| s.sets.get(set)?.get(model)).collect();
            if let Some(v) = v {
                let pooled = mean_windows(&v, &format!("{set}, {model}"))?;
                out.sets.entry(set.clone()).or_default().insert(model.clone(), pooled);
            }
        }
    }
    for (set, by_desc) in &first.rq3 {
        for class in by_desc.keys() {
            let v: Option<Vec<&Vec<WindowScore>>> = all.iter().map(|s| s.rq3.get(set)?.get(class)).collect();
            if let Some(v) = v {
                let pooled = mean_windows(&v, &format!("RQ3 on {set}, {class} descriptions"))?;
                out.rq3.entry(set.clone()).or_default().insert(class.clone(), pooled);
            }
        }
    }
    for (set, o) in &first.onset {
        let mut pooled =
            super::onset::OnsetScores { tau: o.tau.clone(), history: o.history, ..Default::default() };
        for model in o.models.keys() {
            let v: Option<Vec<&Vec<WindowScore>>> =
                all.iter().map(|s| s.onset.get(set)?.models.get(model)).collect();
            if let Some(v) = v {
                pooled.models.insert(model.clone(), mean_windows(&v, &format!("onset on {set}, {model}"))?);
            }
        }
        let shifts: Vec<&Vec<f64>> = all.iter().filter_map(|s| Some(&s.onset.get(set)?.shift)).collect();
        if shifts.len() == all.len() && shifts.iter().all(|v| v.len() == o.shift.len()) {
            let n = shifts.len() as f64;
            pooled.shift = (0..o.shift.len()).map(|i| shifts.iter().map(|v| v[i]).sum::<f64>() / n).collect();
        }
        out.onset.insert(set.clone(), pooled);
    }
    for (set, sep) in &first.rq3_separation {
        let mut m = sep.clone();
        for (a, row) in m.iter_mut() {
            for (b, v) in row.iter_mut() {
                let vals: Vec<f64> =
                    all.iter().filter_map(|s| s.rq3_separation.get(set)?.get(a)?.get(b).copied()).collect();
                *v = vals.iter().sum::<f64>() / vals.len().max(1) as f64;
            }
        }
        out.rq3_separation.insert(set.clone(), m);
    }
    Ok(out)
}

/// experiment → set → class → model → MSE over seeds, from each seed's own tables.
/// One per-class experiment's tables (none when it was not run).
fn tables_of<'a>(r: &'a Results, key: &str) -> &'a BTreeMap<String, Table> {
    static NONE: BTreeMap<String, Table> = BTreeMap::new();
    r.tables.get(key).unwrap_or(&NONE)
}

pub fn seed_tables(per_seed: &[Results]) -> BTreeMap<String, BTreeMap<String, SeedTable>> {
    let mut out = BTreeMap::new();
    let keys =
        super::experiments::EXPERIMENTS.iter().filter(|e| e.scoring == super::experiments::Scoring::Own);
    for name in keys.map(|e| e.key) {
        let mut sets: BTreeMap<String, SeedTable> = BTreeMap::new();
        for (set, table) in tables_of(&per_seed[0], name) {
            for (class, row) in table {
                for model in row.keys() {
                    let v: Option<Vec<f64>> = per_seed
                        .iter()
                        .map(|r| Some(tables_of(r, name).get(set)?.get(class)?.get(model)?.mse))
                        .collect();
                    if let Some(v) = v {
                        let ci: SeedCi = seed_ci(&v);
                        sets.entry(set.clone())
                            .or_default()
                            .entry(class.clone())
                            .or_default()
                            .insert(model.clone(), ci);
                    }
                }
            }
        }
        out.insert(name.to_string(), sets);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::schema::DamageClass;

    fn scores(mse: &[f64]) -> Scores {
        let w: Vec<WindowScore> = mse
            .iter()
            .enumerate()
            .map(|(i, &m)| WindowScore {
                class: DamageClass::Fall,
                trial: i as u32 / 2,
                t: i as u32,
                mse: m,
                channel_mse: [m; 6],
                pos_mean: 2.0 * m,
                pos_end: 0.0,
                yaw_mean: 0.0,
                yaw_end: 0.0,
            })
            .collect();
        let mut s = Scores::default();
        s.sets.entry("set".into()).or_default().insert("zlik".into(), w.clone());
        s.rq3.entry("set".into()).or_default().insert("fall".into(), w);
        s
    }

    #[test]
    fn pooling_is_a_window_by_window_mean_of_the_same_windows() {
        let p = pool(&[scores(&[1.0, 2.0, 3.0, 4.0]), scores(&[3.0, 2.0, 1.0, 0.0])]).unwrap();
        let w = &p.sets["set"]["zlik"];
        assert_eq!(w.iter().map(|s| s.mse).collect::<Vec<_>>(), [2.0; 4]);
        assert_eq!(w[0].pos_mean, 4.0);
        assert_eq!(p.meta["seeds"], "2");
        assert_eq!(p.rq3["set"]["fall"][3].channel_mse, [2.0; 6]);
        let e = pool(&[scores(&[1.0, 2.0]), scores(&[1.0, 2.0, 3.0])]).err().unwrap().to_string();
        assert!(e.contains("seed 1 scored other windows"), "{e}");
    }

    #[test]
    fn seed_folders_are_named_and_missing_ones_are_errors() {
        let root = std::env::temp_dir().join(format!("zlik-seeds-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        for dir in [root.join("zlik"), root.join("seed1/zlik")] {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join(crate::persist::BEST), b"").unwrap();
        }
        assert_eq!(seed_dirs(&root, "", None).unwrap(), [root.clone(), root.join("seed1")]);
        assert_eq!(seed_dirs(&root, "", Some(2)).unwrap().len(), 2);
        let e = seed_dirs(&root, "", Some(3)).unwrap_err().to_string();
        assert!(e.contains("seed 2") && e.contains("--seeds 3"), "{e}");
        std::fs::remove_dir_all(&root).ok();
    }
}
