//! `zlik generate`: the datasets of docs/data.md, "The simulator" as MCAP shards, trials run in
//! parallel with rayon, byte-identical for a seed.
use super::damage::{draw, draw_onset, Corner, Health, Onset};
use super::describe::{describe_in, Wording};
use super::trial::{run, TrialSpec};
use super::vehicle::VehicleConfig;
use crate::choice::Choice;
use crate::data::schema::{DamageClass, OnsetRecord, Trial};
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
    /// Simulate the trials of this other set (its trial seeds, so the same physics,
    /// trial for trial) and only word them differently: a derived set.
    #[serde(default)]
    pub physics_of: Option<String>,
    /// The descriptions' vocabulary (`held_out`: never used for training).
    #[serde(default)]
    pub wording: Wording,
    /// Damage strikes mid-drive, at a seeded t₀ in this range of logged seconds
    /// (docs/data.md, "Damage onset"); healthy trials stay healthy. With `physics_of`,
    /// the source's trials re-simulated with an onset, trial for trial.
    #[serde(default)]
    pub onset_window_s: Option<[f64; 2]>,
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
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    Quick,
    Paper,
    Tiny,
}

impl Choice for Preset {
    const ALL: &'static [Self] = &[Preset::Quick, Preset::Paper, Preset::Tiny];
    fn name(self) -> &'static str {
        match self {
            Preset::Quick => "quick",
            Preset::Paper => "paper",
            Preset::Tiny => "tiny",
        }
    }
    fn help(self) -> &'static str {
        match self {
            Preset::Quick => {
                "A 2-core laptop: the paper's training and test sets, the quick config (≤ 45 min)"
            }
            Preset::Paper => "The paper's sizes and config (a GPU server)",
            Preset::Tiny => {
                "A smoke test: a ninetieth of the trials, the tiny config (widths of 16, 9 steps)"
            }
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The preset's sets (`configs/datasets.toml`, built in): `paper` at the paper's sizes,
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
    let mut sets: Vec<SetSpec> = file
        .sets
        .into_iter()
        .map(|s| {
            let trials =
                p.trials.get(&s.name).copied().unwrap_or((s.trials / p.divisor.max(1)).max(p.min_trials));
            SetSpec { trials, ..s }
        })
        .collect();
    for set in &sets {
        if let Some(w) = set.onset_window_s {
            check_onset_window(w, TRIAL_SECONDS).map_err(|problem| Error::ConfigFile {
                file: "configs/datasets.toml (built in)".into(),
                problem: format!("set {}: onset_window_s {problem}", set.name),
            })?;
        }
    }
    // A derived set has its source's trials, whatever the preset scales.
    for i in 0..sets.len() {
        if let Some(src) = sets[i].physics_of.clone() {
            let Some(n) = sets.iter().find(|s| s.name == src).map(|s| s.trials) else {
                return Err(Error::ConfigFile {
                    file: "configs/datasets.toml (built in)".into(),
                    problem: format!("set {}: physics_of names no set `{src}`", sets[i].name),
                });
            };
            sets[i].trials = n;
        }
    }
    Ok(sets)
}

/// An onset window must lie inside the logged trial, low end first.
pub fn check_onset_window([lo, hi]: [f64; 2], duration_s: f64) -> std::result::Result<(), String> {
    if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi < duration_s) {
        return Err(format!(
            "[{lo}, {hi}] must satisfy 0 ≤ low ≤ high < {duration_s} s (the trial's length)"
        ));
    }
    Ok(())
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

/// The shard's record of an onset: the car was healthy before it, and the monitor said so
/// (a healthy sentence drawn with the trial's seed).
fn onset_record(o: &Onset, seed: u64, wording: Wording) -> OnsetRecord {
    let healthy = Health::default();
    OnsetRecord {
        onset_s: o.onset_s,
        deflate_s: o.deflate_s,
        collapse_s: o.collapse_s,
        health_before: serde_json::to_value(&healthy).unwrap_or_default(),
        description_before: describe_in(&healthy, seed, wording),
    }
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
            let s = trial_seed(seed, set.physics_of.as_deref().unwrap_or(&set.name), i);
            let mut rng = SplitMix64(s);
            let (class, health) = class_and_health(set.mix, i, &cfg, &mut rng);
            let trial_id = format!("{}-{i:05}", set.name);
            // Its own stream: the trial's physics stays its source's, draw for draw.
            let onset = set.onset_window_s.filter(|_| !health.is_healthy()).map(|[lo, hi]| {
                draw_onset(&health, (lo, hi), RATE_HZ, &mut SplitMix64(s ^ 0x0A5E_7000_0000_0001))
            });
            let spec = TrialSpec {
                trial_id: trial_id.clone(),
                health: health.clone(),
                seed: rng.next_u64(),
                duration_s: TRIAL_SECONDS,
                onset,
            };
            let (steps, _rolled) = run(&cfg, &spec);
            let meta = Trial {
                trial_id,
                rate_hz: RATE_HZ,
                vehicle: cfg.info(),
                damage_class: class,
                health: serde_json::to_value(&health).unwrap_or_default(),
                description: describe_in(&health, s, set.wording),
                onset: onset.map(|o| onset_record(&o, s, set.wording)),
            };
            progress.inc(1);
            (meta, steps)
        })
        .collect();
    let mut steps_total = 0;
    for (k, chunk) in trials.chunks(TRIALS_PER_SHARD).enumerate() {
        let path = out.join(format!("shard-{k:04}.mcap"));
        // Removed if anything below fails (a full disk): a shard is complete or absent.
        let tmp = crate::util::TempFile::new(path.with_extension("mcap.tmp"));
        let mut w = if set.onset_window_s.is_some() {
            ShardWriter::create_onset(&tmp.path)?
        } else {
            ShardWriter::create(&tmp.path)?
        };
        for (j, (meta, steps)) in chunk.iter().enumerate() {
            // Trials are laid end to end in log time, 30 s apart, from a real epoch.
            let start = crate::data::foxglove::SIM_EPOCH_NS
                + crate::data::foxglove::seed_offset_ns(seed)
                + ((k * TRIALS_PER_SHARD + j) as u64) * 30_000_000_000;
            w.write_trial(meta, steps, start)?;
            steps_total += steps.len();
        }
        w.finish()?;
        tmp.commit(&path)?;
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
        assert_eq!(counts("paper"), [900, 900, 90, 90, 150, 90, 90, 90, 900]);
        assert_eq!(counts("quick"), [900, 900, 90, 90, 32, 90, 90, 90, 900]);
        assert_eq!(counts("tiny"), [10, 10, 6, 6, 32, 6, 6, 6, 10]);
        for s in preset("paper").unwrap() {
            VehicleConfig::builtin(&s.vehicle).unwrap();
        }
        let e = preset("huge").unwrap_err().to_string();
        assert!(e.contains("paper") && e.contains("quick") && e.contains("tiny"), "{e}");
    }

    #[test]
    fn same_seed_gives_byte_identical_shards() {
        let base = std::env::temp_dir().join(format!("zlik-gen-{}", std::process::id()));
        let set = SetSpec {
            name: "s".into(),
            vehicle: "test_fwd".into(),
            trials: 7,
            mix: Mix::AllClasses,
            physics_of: None,
            wording: Wording::Standard,
            onset_window_s: None,
        };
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
        // docs/data.md, "Conventions" on simulated data: integrating a trial's deltas reproduces its poses.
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

    /// The training vocabulary is frozen: these are the sentences of datasets generated
    /// before the held-out vocabulary existed (quick, seed 0), so old datasets, their
    /// sentence tables and trained runs stay valid.
    #[test]
    fn standard_descriptions_are_those_of_older_datasets() {
        let golden = [
            ("train_4wd_damaged", 2, "Warning: the rear left tyre has totally lost its pressure and its suspension spring has somewhat collapsed."),
            ("train_4wd_damaged", 3, "The left front tire is completely deflated, its suspension is totally damaged, the rear-left tire is badly deflated and its strut is somewhat damaged."),
            ("train_4wd_damaged", 4, "Inspection shows the left front drive shaft has sheared off and the left front wheel is toed out visibly."),
            ("train_4wd_damaged", 6, "Health check passed: nothing is broken."),
            ("test_fwd_test", 1, "The front right tyre has a puncture and is a little deflated; everything else is fine."),
            ("test_fwd_test", 4, "The rear-left half-shaft is snapped and the rear-left wheel is toed out a bit; everything else is fine."),
            ("test_fwd_test", 5, "After a 6 meter drop, the front-left damper has failed and sags a little, the front-left wheel is toed in a bit, the front right wheel is toed in slightly, the rear left tire is partially deflated, the rear right tire is punctured and partially flat, the rear right half-shaft is broken and the rear right wheel is toed out a bit."),
        ];
        for (set, i, want) in golden {
            let vehicle = if set == "test_fwd_test" { "test_fwd" } else { "train_4wd" };
            let cfg = VehicleConfig::builtin(vehicle).unwrap();
            let s = trial_seed(0, set, i);
            let (_, health) = class_and_health(Mix::AllClasses, i, &cfg, &mut SplitMix64(s));
            assert_eq!(describe_in(&health, s, Wording::Standard), want, "{set} trial {i}");
        }
    }

    /// The held-out set is test_fwd_test trial for trial: the same physics, other words.
    #[test]
    fn the_held_out_wording_set_shares_its_sources_physics() {
        let sets = preset("tiny").unwrap();
        let held = sets.iter().find(|s| s.wording == Wording::HeldOut).expect("a held-out set");
        assert_eq!(held.physics_of.as_deref(), Some("test_fwd_test"));
        let src = sets.iter().find(|s| s.name == "test_fwd_test").unwrap();
        let base = std::env::temp_dir().join(format!("zlik-heldout-{}", std::process::id()));
        let bar = indicatif::ProgressBar::hidden();
        generate_set(src, &base, 5, &bar).unwrap();
        generate_set(held, &base, 5, &bar).unwrap();
        let read = |name: &str| crate::data::shard::read_dir(&base.join(name), RATE_HZ).unwrap().0;
        let (a, b) = (read(&src.name), read(&held.name));
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(
                (x.poses.clone(), x.cmds.clone(), x.meta.damage_class),
                (y.poses.clone(), y.cmds.clone(), y.meta.damage_class)
            );
            assert_ne!(x.meta.description, y.meta.description, "{}", x.meta.trial_id);
        }
        let _ = std::fs::remove_dir_all(&base);
    }

    /// The onset set is test_fwd_test trial for trial: the same damage, description and
    /// driver, the damage striking at a seeded t₀ instead of before the start.
    #[test]
    fn the_onset_set_re_simulates_its_sources_trials_with_an_onset() {
        let sets = preset("tiny").unwrap();
        let onset = sets.iter().find(|s| s.onset_window_s.is_some()).expect("an onset set");
        assert_eq!(
            (onset.name.as_str(), onset.physics_of.as_deref()),
            ("test_fwd_onset", Some("test_fwd_test"))
        );
        let src = sets.iter().find(|s| s.name == "test_fwd_test").unwrap();
        let base = std::env::temp_dir().join(format!("zlik-onset-{}", std::process::id()));
        let bar = indicatif::ProgressBar::hidden();
        generate_set(src, &base, 5, &bar).unwrap();
        generate_set(onset, &base, 5, &bar).unwrap();
        let read = |name: &str| crate::data::shard::read_dir(&base.join(name), RATE_HZ).unwrap().0;
        let (a, b) = (read(&src.name), read(&onset.name));
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            let (m, n) = (&x.meta, &y.meta);
            assert_eq!(
                (&m.damage_class, &m.health, &m.description),
                (&n.damage_class, &n.health, &n.description)
            );
            let k = x.cmds.len().min(y.cmds.len());
            assert_eq!(x.cmds[..k], y.cmds[..k], "{}: the same driver", n.trial_id);
            match &n.onset {
                None => assert_eq!(m.damage_class, DamageClass::None, "only healthy trials have no onset"),
                Some(o) => {
                    let [lo, hi] = onset.onset_window_s.unwrap();
                    assert!((lo..=hi).contains(&o.onset_s), "{o:?}");
                    assert_ne!(x.poses[1], y.poses[1], "{}: healthy at first, unlike its source", n.trial_id);
                    assert!(!o.description_before.is_empty() && o.description_before != m.description);
                }
            }
        }
        let _ = std::fs::remove_dir_all(&base);
    }

    #[test]
    fn an_onset_window_outside_the_trial_is_refused() {
        assert!(check_onset_window([4.0, 12.0], 20.0).is_ok());
        for w in [[-1.0, 3.0], [5.0, 20.0], [8.0, 4.0], [f64::NAN, 3.0]] {
            let e = check_onset_window(w, 20.0).unwrap_err();
            assert!(e.contains("0 ≤ low ≤ high < 20"), "{w:?}: {e}");
        }
    }
}
