//! `zlik generate`: the datasets of SPEC §2.3 / issue #3 as MCAP shards, trials run in
//! parallel with rayon, byte-identical for a seed.
use super::damage::{draw, Corner, Health};
use super::describe::describe;
use super::trial::{run, TrialSpec};
use super::vehicle::VehicleConfig;
use crate::data::schema::{DamageClass, Trial};
use crate::data::shard::ShardWriter;
use crate::data::RATE_HZ;
use crate::error::{Error, Result};
use crate::rng::SplitMix64;
use rayon::prelude::*;
use std::path::Path;

/// Trials per shard file.
const TRIALS_PER_SHARD: usize = 32;
const TRIAL_SECONDS: f64 = 20.0;

/// What a set's trials carry.
#[derive(Clone, Copy, Debug, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mix {
    /// All six classes, uniform (exact counts, round-robin).
    AllClasses,
    /// The five damaged classes.
    Damaged,
    /// Healthy only (CleanTransformer / AnyCar training).
    Healthy,
    /// RQ4: front-left puncture, rear-left wheel removed, healthy.
    CrossEmbodiment,
}

#[derive(Clone, Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetSpec {
    pub name: String,
    pub vehicle: String,
    pub trials: usize,
    pub mix: Mix,
}

/// `configs/datasets.toml`: the sets at the paper's sizes and how each preset scales them.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct DatasetPresets {
    presets: std::collections::BTreeMap<String, PresetSizes>,
    sets: Vec<SetSpec>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PresetSizes {
    divisor: usize,
    min_trials: usize,
    #[serde(default)]
    trials: std::collections::BTreeMap<String, usize>,
}

/// A dataset size: the sets `preset` simulates and the config `zlik reproduce` trains with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// A 2-core laptop: the paper's training and test sets, the quick config (≤ 45 min).
    Quick,
    /// The paper's sizes and config (a GPU server).
    Paper,
    /// A smoke test: a ninetieth of the trials, the tiny config (widths of 16, 9 steps).
    Tiny,
}

impl Preset {
    pub fn name(self) -> &'static str {
        match self {
            Preset::Quick => "quick",
            Preset::Paper => "paper",
            Preset::Tiny => "tiny",
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The preset's sets (`configs/datasets.toml`, built in): `paper` at SPEC §2.3's sizes,
/// `quick` (a 2-core laptop) with the paper's training and test sets and a 32-trial
/// fine-tune pool, `tiny` a smoke-test size.
pub fn preset(name: &str) -> Result<Vec<SetSpec>> {
    let file: DatasetPresets = toml::from_str(crate::builtin::DATASETS).map_err(|e| Error::ConfigFile {
        file: "configs/datasets.toml (built in)".into(),
        problem: e.to_string(),
    })?;
    let Some(p) = file.presets.get(name) else {
        let names: Vec<&str> = file.presets.keys().map(String::as_str).collect();
        return Err(Error::NotFound(format!("unknown preset `{name}`: use {}", names.join(", "))));
    };
    Ok(file
        .sets
        .into_iter()
        .map(|s| {
            let trials =
                p.trials.get(&s.name).copied().unwrap_or((s.trials / p.divisor.max(1)).max(p.min_trials));
            SetSpec { trials, ..s }
        })
        .collect())
}

fn class_and_health(mix: Mix, i: usize, cfg: &VehicleConfig, rng: &mut SplitMix64) -> (DamageClass, Health) {
    let class = match mix {
        Mix::AllClasses => DamageClass::ALL[i % 6],
        Mix::Damaged => DamageClass::ALL[1 + i % 5],
        Mix::Healthy => DamageClass::None,
        Mix::CrossEmbodiment => match i % 3 {
            0 => DamageClass::TirePuncture,
            1 => DamageClass::BrokenAxle, // a removed wheel: no drive and no tyre there
            _ => DamageClass::None,
        },
    };
    let mut h = Health::default();
    match (mix, class) {
        (Mix::CrossEmbodiment, DamageClass::TirePuncture) => {
            h.wheels[Corner::FrontLeft.index()].puncture = 0.6 + 0.4 * rng.next_f32() as f64;
        }
        (Mix::CrossEmbodiment, DamageClass::BrokenAxle) => h.wheels[Corner::RearLeft.index()].removed = true,
        (Mix::CrossEmbodiment, _) => {}
        _ => h = draw(class, cfg.drivetrain, rng),
    }
    (class, h)
}

/// Seed of trial `i` of set `set`: independent of thread scheduling and of other sets.
fn trial_seed(seed: u64, set: &str, i: usize) -> u64 {
    let mut h = SplitMix64(seed);
    for b in set.bytes() {
        h.0 ^= b as u64;
        h.next_u64();
    }
    h.0 ^= i as u64;
    h.next_u64()
}

/// Generate one set into `dir/<set.name>/`. Returns (trials, logged steps).
pub fn generate_set(
    set: &SetSpec,
    dir: &Path,
    seed: u64,
    progress: &indicatif::ProgressBar,
) -> Result<(usize, usize)> {
    let cfg = VehicleConfig::builtin(&set.vehicle)?;
    let out = dir.join(&set.name);
    std::fs::create_dir_all(&out).map_err(Error::io(&out, "cannot create the dataset folder"))?;
    let trials: Vec<(Trial, Vec<crate::data::schema::Step>)> = (0..set.trials)
        .into_par_iter()
        .map(|i| {
            let s = trial_seed(seed, &set.name, i);
            let mut rng = SplitMix64(s);
            let (class, health) = class_and_health(set.mix, i, &cfg, &mut rng);
            let trial_id = format!("{}-{i:05}", set.name);
            let spec = TrialSpec {
                trial_id: trial_id.clone(),
                health: health.clone(),
                seed: rng.next_u64(),
                duration_s: TRIAL_SECONDS,
            };
            let (steps, _rolled) = run(&cfg, &spec);
            let meta = Trial {
                trial_id,
                rate_hz: RATE_HZ,
                vehicle: cfg.info(),
                damage_class: class,
                health: serde_json::to_value(&health).unwrap_or_default(),
                description: describe(&health, s),
            };
            progress.inc(1);
            (meta, steps)
        })
        .collect();
    let mut steps_total = 0;
    for (k, chunk) in trials.chunks(TRIALS_PER_SHARD).enumerate() {
        let path = out.join(format!("shard-{k:04}.mcap"));
        let tmp = path.with_extension("mcap.tmp");
        let mut w = ShardWriter::create(&tmp)?;
        for (j, (meta, steps)) in chunk.iter().enumerate() {
            // Trials are laid end to end in log time, 30 s apart, from a real epoch.
            let start = crate::data::foxglove::SIM_EPOCH_NS
                + crate::data::foxglove::seed_offset_ns(seed)
                + ((k * TRIALS_PER_SHARD + j) as u64) * 30_000_000_000;
            w.write_trial(meta, steps, start)?;
            steps_total += steps.len();
        }
        w.finish()?;
        // Atomic: a shard is either complete or absent.
        std::fs::rename(&tmp, &path)
            .map_err(Error::io(&path, "cannot move the finished shard into place"))?;
    }
    Ok((trials.len(), steps_total))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The built-in presets keep the sizes the studies were run with (a changed count
    /// would silently invalidate every generated dataset's manifest).
    #[test]
    fn presets_scale_the_paper_sets_and_name_built_in_vehicles() {
        let counts = |p: &str| preset(p).unwrap().iter().map(|s| s.trials).collect::<Vec<_>>();
        assert_eq!(counts("paper"), [900, 900, 90, 90, 150, 90]);
        assert_eq!(counts("quick"), [900, 900, 90, 90, 32, 90]);
        assert_eq!(counts("tiny"), [10, 10, 6, 6, 32, 6]);
        for s in preset("paper").unwrap() {
            VehicleConfig::builtin(&s.vehicle).unwrap();
        }
        let e = preset("huge").unwrap_err().to_string();
        assert!(e.contains("paper") && e.contains("quick") && e.contains("tiny"), "{e}");
    }

    #[test]
    fn same_seed_gives_byte_identical_shards() {
        let base = std::env::temp_dir().join(format!("zlik-gen-{}", std::process::id()));
        let set = SetSpec { name: "s".into(), vehicle: "test_fwd".into(), trials: 7, mix: Mix::AllClasses };
        let bar = indicatif::ProgressBar::hidden();
        let bytes = |d: &str, seed| {
            let dir = base.join(d);
            generate_set(&set, &dir, seed, &bar).unwrap();
            std::fs::read(dir.join("s/shard-0000.mcap")).unwrap()
        };
        let (a, b, c) = (bytes("a", 3), bytes("b", 3), bytes("c", 4));
        assert!(a == b, "same seed, same bytes");
        assert!(a != c, "another seed, other data");
        // The shards read back whole, and `inspect`'s figure draws from them.
        let (trials, problems) = crate::data::shard::read_dir(&base.join("a/s"), RATE_HZ).unwrap();
        assert!(problems.is_empty() && trials.len() == 7, "{problems:?}");
        // SPEC §2.1 on simulated data: integrating a trial's deltas reproduces its poses.
        for t in &trials {
            let back = crate::data::pose::rollout(&t.poses[0], &crate::data::pose::deltas(&t.poses));
            for (p, q) in t.poses.iter().zip(&back) {
                let dpos = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
                let dang =
                    (3..6).map(|i| crate::data::pose::wrap_angle(p[i] - q[i]).abs()).fold(0.0, f64::max);
                assert!(dpos < 1e-4 && dang < 1e-5, "{}: drift {dpos} m, {dang} rad", t.meta.trial_id);
            }
        }
        let stats = crate::data::inspect::class_stats(&trials, RATE_HZ);
        assert_eq!(stats.len(), 6, "all six classes present");
        let png = base.join("inspect.png");
        crate::report::inspect_plot::draw(&png, "test", &trials, &stats).unwrap();
        assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"), "a PNG file");
        let _ = std::fs::remove_dir_all(&base);
    }
}
