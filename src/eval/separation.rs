//! RQ3's diagnosis: how far apart the damage representation z_x puts the classes. For
//! classes a, b: the distance between their z_x centroids (over a set's trials) divided
//! by the mean distance of a trial's z_x to its own class centroid. Near or below 1, the
//! text says too little for the dynamics model to tell a from b, whatever it learned;
//! the usual cause is a pre-training too short for h_ζ to see that damage's signature.
use crate::data::schema::DamageClass;
use crate::data::window::TrialSeries;
use crate::error::Result;
use crate::text::EmbeddingTable;
use std::collections::BTreeMap;
use std::path::Path;

/// class a → class b → separation; the diagonal holds a's spread (mean distance to its
/// centroid) instead. Classes without trials in the set are left out.
pub type Separation = BTreeMap<String, BTreeMap<String, f64>>;

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

pub fn class_separation(
    z: &EmbeddingTable,
    z_path: &Path,
    trials: &[TrialSeries],
    classes: &[DamageClass],
) -> Result<Separation> {
    let mut centroid: Vec<(DamageClass, Vec<f64>, f64)> = Vec::new();
    for &c in classes {
        let descs: Vec<String> =
            trials.iter().filter(|t| t.class == c).map(|t| t.description.clone()).collect();
        if descs.is_empty() {
            continue;
        }
        let rows: Vec<Vec<f64>> =
            z.lookup(&descs, z_path)?.chunks(z.dim).map(|r| r.iter().map(|&x| x as f64).collect()).collect();
        let n = rows.len() as f64;
        let mean: Vec<f64> = (0..z.dim).map(|j| rows.iter().map(|r| r[j]).sum::<f64>() / n).collect();
        let spread = rows.iter().map(|r| distance(r, &mean)).sum::<f64>() / n;
        centroid.push((c, mean, spread));
    }
    let mut out = Separation::new();
    for (a, ma, sa) in &centroid {
        let row = out.entry(a.name().to_string()).or_default();
        for (b, mb, sb) in &centroid {
            let v = if a == b { *sa } else { distance(ma, mb) / (0.5 * (sa + sb)).max(1e-12) };
            row.insert(b.name().to_string(), v);
        }
    }
    Ok(out)
}

/// The separation of every class over the pre-training run's own validation trials (its
/// config's damaged set, split and seed): how a pre-training change is screened
/// (docs/experiments.md), on no test set. `z` holds z_x of those trials' descriptions.
pub fn validation_separation(
    pretrain_dir: &Path,
    z: &EmbeddingTable,
    z_path: &Path,
    data: &Path,
) -> Result<Separation> {
    let best = pretrain_dir.join(crate::persist::BEST);
    let c = crate::persist::checkpoint::Checkpoint::load(&best)?;
    let cfg: crate::models::config::RunConfig = toml::from_str(c.meta("config", &best)?)
        .map_err(|e| crate::error::Error::checkpoint(&best, format!("its config does not parse: {e}")))?;
    let p = &cfg.pretrain;
    let trials = crate::train::data::load_set(data, &cfg.data.damaged_set)?;
    let val = crate::train::data::split(trials, p.val_fraction, p.seed).val;
    class_separation(z, z_path, &val, &DamageClass::ALL)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(class: DamageClass, description: &str) -> TrialSeries {
        TrialSeries {
            trial_id: description.into(),
            class,
            description: description.into(),
            health: serde_json::Value::Null,
            rows: Vec::new(),
            poses: Vec::new(),
            onset: None,
        }
    }

    #[test]
    fn separated_clusters_score_high_and_merged_ones_low() {
        let mut z = EmbeddingTable::new("test", 2);
        // none around (0, 0), axle on top of it, fall far away; spread 1 everywhere.
        for (s, v) in [
            ("n1", [1.0, 0.0]),
            ("n2", [-1.0, 0.0]),
            ("a1", [0.0, 1.0]),
            ("a2", [0.0, -1.0]),
            ("f1", [10.0, 1.0]),
            ("f2", [10.0, -1.0]),
        ] {
            z.push_raw(s, &v).unwrap();
        }
        use DamageClass::*;
        let trials = [
            trial(None, "n1"),
            trial(None, "n2"),
            trial(BrokenAxle, "a1"),
            trial(BrokenAxle, "a2"),
            trial(Fall, "f1"),
            trial(Fall, "f2"),
        ];
        let s =
            class_separation(&z, Path::new("z"), &trials, &[None, BrokenAxle, Fall, TirePuncture]).unwrap();
        assert!((s["none"]["none"] - 1.0).abs() < 1e-12, "spread on the diagonal");
        assert!(s["none"]["broken_axle"] < 1e-12);
        assert!((s["none"]["fall"] - 10.0).abs() < 1e-12 && (s["fall"]["none"] - 10.0).abs() < 1e-12);
        assert!(!s.contains_key("tire_puncture"), "classes without trials are left out");
    }
}
