//! Natural-language damage reports (docs/data.md, "The simulator"): any health state becomes
//! a sentence with varied wording — several templates per class, synonyms for tyre,
//! suspension and axle, all four corners in several word orders, severity words, the
//! drop height of a fall — deterministic for a seed. Class labels never appear.
//!
//! Two disjoint vocabularies: `Standard`, which every training set uses, and
//! `HeldOut`, never used for training, whose templates, synonyms, corner phrases and
//! severity words share no phrase with it: the wording-robustness test set says the
//! same damage in words the text head never saw.
use super::damage::{Corner, Health, WheelHealth, CORNERS};
use crate::rng::SplitMix64;
use serde::Deserialize;

/// Which vocabulary a description is drawn from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Wording {
    #[default]
    Standard,
    HeldOut,
}

type List = &'static [&'static str];

/// One vocabulary. Templates hold `{at}` (a corner phrase), `{how}` (a severity word)
/// and `{m}` (a drop height in m) where they apply.
struct Vocab {
    /// Corner phrases from ("front"|"rear", "left"|"right") as `{fb}` and `{lr}`.
    corner: List,
    tire: List,
    spring: List,
    shaft: List,
    how: [List; 3],
    flat: List,
    broken: List,
    snapped: List,
    gone: List,
    toe: List,
    healthy: List,
    fall: List,
    nothing_broke: &'static str,
    /// Report wrappers around the clauses (`{body}`, or `{Body}` capitalised). `{one}`
    /// marks the slot of `only_one` (one damaged wheel; else the last wrapper).
    report: List,
    only_one: &'static str,
}

const STANDARD: Vocab = Vocab {
    corner: &["{fb} {lr}", "{lr} {fb}", "{fb}-{lr}"],
    tire: &["tire", "tyre", "tire", "wheel"],
    spring: &["suspension", "spring", "shock absorber", "strut", "suspension spring", "damper"],
    shaft: &["half-shaft", "drive shaft", "axle shaft", "CV axle", "halfshaft"],
    how: [
        &["slightly", "partially", "somewhat", "a little"],
        &["badly", "noticeably", "significantly", "quite"],
        &["completely", "totally", "severely", "entirely"],
    ],
    flat: &[
        "is {how} flat",
        "is {how} deflated",
        "has a puncture and is {how} deflated",
        "is punctured and {how} flat",
        "has {how} lost its pressure",
    ],
    broken: &[
        "is {how} broken",
        "has {how} collapsed",
        "is {how} damaged",
        "has failed and sags {how}",
        "is {how} crushed",
    ],
    snapped: &["is snapped", "is broken", "has sheared off", "has failed", "no longer transmits torque"],
    gone: &["is missing", "has been removed", "came off", "is gone"],
    toe: &["is toed {dir} slightly", "is toed {dir} visibly", "is toed {dir} a bit"],
    healthy: &[
        "No damage.",
        "The vehicle is in perfect condition.",
        "All wheels, tires and suspension are intact.",
        "No faults detected; the robot is healthy.",
        "Everything is working normally.",
        "The car is undamaged.",
        "Health check passed: nothing is broken.",
    ],
    fall: &[
        "The vehicle was dropped from {m} m; {what}.",
        "After a {m} meter drop, {what}.",
        "It came down hard from a height of {m} metres: {what}.",
        "Dropped from about {m} m onto the ground, {what}.",
        "Impact damage after landing from {m} m: {what}.",
    ],
    nothing_broke: "nothing visible broke",
    report: &[
        "{Body}.",
        "Damage report: {body}.",
        "Warning: {body}.",
        "{one}",
        "The health monitor reports that {body}.",
        "Inspection shows {body}.",
    ],
    only_one: "{Body}; everything else is fine.",
};

const HELD_OUT: Vocab = Vocab {
    corner: &["{lr}-hand {fb}", "{lr}-side {fb}"],
    tire: &["pneumatic", "rubber", "tread"],
    spring: &["coilover", "coil-over unit", "wishbone", "control arm"],
    shaft: &["CV joint", "constant-velocity joint", "wheel drive coupling"],
    how: [
        &["mildly", "marginally", "lightly"],
        &["considerably", "heavily", "seriously"],
        &["fully", "utterly", "wholly"],
    ],
    flat: &[
        "has {how} run out of air",
        "is leaking and {how} soft",
        "is {how} low on air",
        "is {how} without air",
    ],
    broken: &["has {how} given way", "is {how} bent", "has {how} buckled", "is {how} cracked"],
    snapped: &["has split in two", "is severed", "has cracked through", "spins without driving anything"],
    gone: &["was knocked off", "has detached", "is no longer attached", "was torn off"],
    toe: &["points {dir}ward out of alignment", "is knocked out of line, pointing {dir}ward"],
    healthy: &[
        "All systems nominal.",
        "The robot is fully operational.",
        "Nothing wrong was found.",
        "Condition: good, no defects.",
        "The platform is sound and fault-free.",
    ],
    fall: &[
        "It tumbled {m} m off a ledge; {what}.",
        "Following a {m} m plunge, {what}.",
        "Knocked off a {m} m platform, {what}.",
        "Hit the floor after {m} m of free flight: {what}.",
    ],
    nothing_broke: "no part seems harmed",
    report: &[
        "Maintenance log: {body}.",
        "Fault found: {body}.",
        "The technician notes that {body}.",
        "Alert, {body}.",
        "{one}",
        "Status update: {body}.",
    ],
    only_one: "Only one problem: {body}.",
};

struct Words<'r> {
    rng: &'r mut SplitMix64,
    v: &'static Vocab,
}

impl Words<'_> {
    fn pick(&mut self, xs: List) -> &'static str {
        xs[(self.rng.next_u64() % xs.len() as u64) as usize]
    }

    fn corner(&mut self, c: Corner) -> String {
        let (fb, lr) =
            (if c.is_front() { "front" } else { "rear" }, if c.is_left() { "left" } else { "right" });
        self.pick(self.v.corner).replace("{fb}", fb).replace("{lr}", lr)
    }

    /// A severity word for s in [0, 1].
    fn how(&mut self, s: f64) -> &'static str {
        let band = if s < 0.5 {
            0
        } else if s < 0.8 {
            1
        } else {
            2
        };
        self.pick(self.v.how[band])
    }

    fn with_how(&mut self, xs: List, s: f64) -> String {
        let how = self.how(s);
        self.pick(xs).replace("{how}", how)
    }
}

/// The clauses describing one damaged wheel, e.g. "the front left tire is flat".
fn wheel_clauses(w: &mut Words<'_>, c: Corner, h: &WheelHealth) -> Vec<String> {
    let mut out = Vec::new();
    let at = w.corner(c);
    if h.removed {
        let gone = w.pick(w.v.gone);
        out.push(format!("the {at} wheel {gone}"));
        return out;
    }
    if h.puncture > 0.0 {
        let (t, f) = (w.pick(w.v.tire), w.with_how(w.v.flat, h.puncture));
        out.push(format!("the {at} {t} {f}"));
    }
    if h.suspension > 0.0 {
        let (s, b) = (w.pick(w.v.spring), w.with_how(w.v.broken, h.suspension));
        let whose = if out.is_empty() { format!("the {at} {s}") } else { format!("its {s}") };
        out.push(format!("{whose} {b}"));
    }
    if h.axle_broken {
        let (s, b) = (w.pick(w.v.shaft), w.pick(w.v.snapped));
        out.push(format!("the {at} {s} {b}"));
    }
    if h.toe_rad.abs() > 0.004 {
        let dir = if (h.toe_rad > 0.0) == c.is_left() { "out" } else { "in" };
        out.push(format!("the {at} wheel {}", w.pick(w.v.toe).replace("{dir}", dir)));
    }
    out
}

fn join(parts: &[String]) -> String {
    match parts {
        [] => String::new(),
        [a] => a.clone(),
        [a, b] => format!("{a} and {b}"),
        _ => format!("{} and {}", parts[..parts.len() - 1].join(", "), parts[parts.len() - 1]),
    }
}

fn sentence(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_uppercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

/// The description of `h` in the training vocabulary, deterministic in `seed`.
pub fn describe(h: &Health, seed: u64) -> String {
    describe_in(h, seed, Wording::Standard)
}

/// The description of `h` in `wording`'s vocabulary, deterministic in `seed`.
pub fn describe_in(h: &Health, seed: u64, wording: Wording) -> String {
    let mut rng = SplitMix64(seed ^ 0xD15C_0BAD);
    let v = match wording {
        Wording::Standard => &STANDARD,
        Wording::HeldOut => &HELD_OUT,
    };
    let mut w = Words { rng: &mut rng, v };
    let damaged: Vec<Corner> = CORNERS.iter().copied().filter(|c| !h.wheel(*c).is_healthy()).collect();
    let parts: Vec<String> = damaged.iter().flat_map(|&c| wheel_clauses(&mut w, c, h.wheel(c))).collect();
    if let Some(height) = h.fall_height_m {
        let what = if parts.is_empty() { v.nothing_broke.to_string() } else { join(&parts) };
        return w.pick(v.fall).replace("{m}", &format!("{height:.0}")).replace("{what}", &what);
    }
    if damaged.is_empty() {
        return w.pick(v.healthy).to_string();
    }
    let body = join(&parts);
    let template = match w.pick(v.report) {
        "{one}" if damaged.len() == 1 => v.only_one,
        "{one}" => v.report[v.report.len() - 1],
        t => t,
    };
    template.replace("{Body}", &sentence(&body)).replace("{body}", &body)
}

/// `k` more descriptions of `h` in the training vocabulary, for paraphrase augmentation
///: deterministic in the trial's id, so every stage and the embed step that
/// tables them agree without storing them.
pub fn paraphrases(h: &Health, trial_id: &str, k: usize) -> Vec<String> {
    // FNV-1a of the id, then one SplitMix64 draw per paraphrase.
    let key =
        trial_id.bytes().fold(0xCBF2_9CE4_8422_2325u64, |a, b| (a ^ b as u64).wrapping_mul(0x100_0000_01B3));
    let mut rng = SplitMix64(key ^ 0x9A2A_9F2A_5E5D_0001);
    (0..k).map(|_| describe(h, rng.next_u64())).collect()
}

/// A trial's descriptions under paraphrase augmentation: its own, then `k` paraphrases
/// of its `health` (the shard field). A health that is not ours (an imported recording)
/// repeats its own, so every trial has `k + 1`.
pub fn with_paraphrases(own: &str, health: &serde_json::Value, trial_id: &str, k: usize) -> Vec<String> {
    let mut out = vec![own.to_string()];
    match Health::deserialize(health) {
        Ok(h) if k > 0 => out.extend(paraphrases(&h, trial_id, k)),
        _ => out.resize(k + 1, own.to_string()),
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::schema::{DamageClass, Drivetrain};
    use crate::sim::damage::draw;

    fn corner_words(c: Corner) -> (&'static str, &'static str) {
        (if c.is_front() { "front" } else { "rear" }, if c.is_left() { "left" } else { "right" })
    }

    #[test]
    fn every_class_and_corner_is_described_without_its_label() {
        let mut rng = SplitMix64(1);
        for (class, wording) in
            DamageClass::ALL.iter().flat_map(|c| [(*c, Wording::Standard), (*c, Wording::HeldOut)])
        {
            let mut texts = std::collections::HashSet::new();
            for seed in 0..300 {
                let h = draw(class, Drivetrain::Awd, &mut rng);
                let d = describe_in(&h, seed, wording);
                let lower = d.to_lowercase();
                assert!(!lower.contains(class.name()), "label `{}` in: {d}", class.name());
                assert!(!lower.contains("fall") && !lower.contains("none"), "{d}");
                for c in CORNERS {
                    if !h.wheel(c).is_healthy() {
                        let (fb, lr) = corner_words(c);
                        assert!(lower.contains(fb) && lower.contains(lr), "corner {c:?} missing: {d}");
                    }
                }
                if let Some(m) = h.fall_height_m {
                    assert!(d.contains(&format!("{m:.0}")), "drop height missing: {d}");
                }
                texts.insert(d);
            }
            assert!(texts.len() >= 5, "{class:?}: only {} distinct sentences", texts.len());
        }
    }

    /// The held-out vocabulary shares no phrase with the training one: no noun, verb,
    /// corner phrase, severity word or template of it appears in a held-out sentence.
    #[test]
    fn the_held_out_vocabulary_is_disjoint_from_the_training_one() {
        const STANDARD_ONLY: &[&str] = &[
            "tire",
            "tyre",
            "suspension",
            "spring",
            "strut",
            "damper",
            "shock",
            "shaft",
            "axle",
            "flat",
            "deflated",
            "punct",
            "pressure",
            "broken",
            "collapsed",
            "damaged",
            "sags",
            "crushed",
            "snapped",
            "sheared",
            "failed",
            "torque",
            "missing",
            "removed",
            "came off",
            "gone",
            "toed",
            "front left",
            "left front",
            "front-left",
            "front right",
            "right front",
            "front-right",
            "rear left",
            "left rear",
            "rear-left",
            "rear right",
            "right rear",
            "rear-right",
            "slightly",
            "partially",
            "somewhat",
            "a little",
            "badly",
            "noticeably",
            "significantly",
            "quite",
            "completely",
            "totally",
            "severely",
            "entirely",
            "damage report",
            "warning",
            "health monitor",
            "inspection",
            "everything else",
            "dropped",
            "drop,",
            "came down",
            "impact",
            "landing",
            "metres",
            "meter",
            "no damage",
            "perfect condition",
            "intact",
            "no faults",
            "working normally",
            "undamaged",
            "health check",
            "nothing is broken",
            "nothing visible",
            "visibly",
            "a bit",
        ];
        let mut rng = SplitMix64(2);
        let mut standard = std::collections::HashSet::new();
        let mut held = vec![];
        for class in DamageClass::ALL {
            for seed in 0..300 {
                let h = draw(class, Drivetrain::Awd, &mut rng);
                standard.insert(describe_in(&h, seed, Wording::Standard));
                held.push(describe_in(&h, seed, Wording::HeldOut));
            }
        }
        for (seed, c) in CORNERS.iter().cycle().take(40).enumerate() {
            let mut h = Health::default(); // RQ4's removed wheel, which no draw makes
            h.wheels[c.index()].removed = true;
            let unharmed_fall = Health { fall_height_m: Some(2.0), ..Health::default() };
            for h in [h, unharmed_fall] {
                standard.insert(describe_in(&h, seed as u64, Wording::Standard));
                held.push(describe_in(&h, seed as u64, Wording::HeldOut));
            }
        }
        for d in &held {
            let lower = d.to_lowercase();
            assert!(!standard.contains(d), "a held-out sentence is also a training one: {d}");
            if let Some(w) = STANDARD_ONLY.iter().find(|w| lower.contains(*w)) {
                panic!("training phrase {w:?} in a held-out sentence: {d}");
            }
        }
        // The list is the training vocabulary: each phrase occurs in training sentences.
        let all = standard.iter().map(|s| s.to_lowercase()).collect::<Vec<_>>().join(" | ");
        for w in STANDARD_ONLY {
            assert!(all.contains(w), "{w:?} is no training phrase");
        }
    }

    #[test]
    fn deterministic_per_seed() {
        let h = draw(DamageClass::MultiTireSuspension, Drivetrain::Awd, &mut SplitMix64(5));
        assert_eq!(describe(&h, 42), describe(&h, 42));
        let all: std::collections::HashSet<String> = (0..50).map(|s| describe(&h, s)).collect();
        assert!(all.len() > 10, "wording varies with the seed");
    }

    /// Paraphrases say the same damage (its corners, its drop height) in other words,
    /// and are the same wherever they are made.
    #[test]
    fn paraphrases_vary_the_words_not_the_damage() {
        let mut rng = SplitMix64(7);
        for class in DamageClass::ALL.iter().filter(|c| **c != DamageClass::None) {
            let h = draw(*class, Drivetrain::Awd, &mut rng);
            let p = paraphrases(&h, "train_4wd_damaged-0042", 6);
            assert_eq!(p, paraphrases(&h, "train_4wd_damaged-0042", 6), "deterministic");
            assert_ne!(p, paraphrases(&h, "train_4wd_damaged-0043", 6), "seeded by the trial");
            let distinct: std::collections::HashSet<&String> = p.iter().collect();
            assert!(distinct.len() >= 3, "{class:?}: {p:?}");
            for d in &p {
                let lower = d.to_lowercase();
                for c in CORNERS.iter().filter(|c| !h.wheel(**c).is_healthy()) {
                    let (fb, lr) = corner_words(*c);
                    assert!(lower.contains(fb) && lower.contains(lr), "corner {c:?} missing: {d}");
                }
                if let Some(m) = h.fall_height_m {
                    assert!(d.contains(&format!("{m:.0}")), "drop height missing: {d}");
                }
            }
        }
        assert!(paraphrases(&Health::default(), "x", 0).is_empty());
    }

    #[test]
    fn removed_wheel() {
        let mut h = Health::default();
        h.wheels[Corner::RearLeft.index()].removed = true;
        let d = describe(&h, 3).to_lowercase();
        assert!(d.contains("rear") && d.contains("left") && d.contains("wheel"), "{d}");
    }
}
