//! Natural-language damage reports (SPEC §2.3 "Descriptions"): any health state becomes
//! a sentence with varied wording — several templates per class, synonyms for tyre,
//! suspension and axle, all four corners in several word orders, severity words, the
//! drop height of a fall — deterministic for a seed. Class labels never appear.
use super::damage::{Corner, Health, WheelHealth, CORNERS};
use crate::rng::SplitMix64;

struct Words<'r> {
    rng: &'r mut SplitMix64,
}

impl Words<'_> {
    fn pick<'a>(&mut self, xs: &[&'a str]) -> &'a str {
        xs[(self.rng.next_u64() % xs.len() as u64) as usize]
    }

    fn corner(&mut self, c: Corner) -> String {
        let (fb, lr) =
            (if c.is_front() { "front" } else { "rear" }, if c.is_left() { "left" } else { "right" });
        match self.rng.next_u64() % 3 {
            0 => format!("{fb} {lr}"),
            1 => format!("{lr} {fb}"),
            _ => format!("{fb}-{lr}"),
        }
    }

    fn tire(&mut self) -> &'static str {
        self.pick(&["tire", "tyre", "tire", "wheel"])
    }
    fn spring(&mut self) -> &'static str {
        self.pick(&["suspension", "spring", "shock absorber", "strut", "suspension spring", "damper"])
    }
    fn shaft(&mut self) -> &'static str {
        self.pick(&["half-shaft", "drive shaft", "axle shaft", "CV axle", "halfshaft"])
    }

    /// An adverb for a severity in [0, 1].
    fn how(&mut self, s: f64) -> &'static str {
        if s < 0.5 {
            self.pick(&["slightly", "partially", "somewhat", "a little"])
        } else if s < 0.8 {
            self.pick(&["badly", "noticeably", "significantly", "quite"])
        } else {
            self.pick(&["completely", "totally", "severely", "entirely"])
        }
    }

    fn flat(&mut self, p: f64) -> String {
        let how = self.how(p);
        match self.rng.next_u64() % 5 {
            0 => format!("is {how} flat"),
            1 => format!("is {how} deflated"),
            2 => format!("has a puncture and is {how} deflated"),
            3 => format!("is punctured and {how} flat"),
            _ => format!("has {how} lost its pressure"),
        }
    }

    fn broken(&mut self, s: f64) -> String {
        let how = self.how(s);
        match self.rng.next_u64() % 5 {
            0 => format!("is {how} broken"),
            1 => format!("has {how} collapsed"),
            2 => format!("is {how} damaged"),
            3 => format!("has failed and sags {how}"),
            _ => format!("is {how} crushed"),
        }
    }

    fn snapped(&mut self) -> &'static str {
        self.pick(&["is snapped", "is broken", "has sheared off", "has failed", "no longer transmits torque"])
    }
}

/// The clauses describing one damaged wheel, e.g. "the front left tire is flat".
fn wheel_clauses(w: &mut Words<'_>, c: Corner, h: &WheelHealth) -> Vec<String> {
    let mut out = Vec::new();
    let at = w.corner(c);
    if h.removed {
        let gone = w.pick(&["is missing", "has been removed", "came off", "is gone"]);
        out.push(format!("the {at} wheel {gone}"));
        return out;
    }
    if h.puncture > 0.0 {
        let (t, f) = (w.tire(), w.flat(h.puncture));
        out.push(format!("the {at} {t} {f}"));
    }
    if h.suspension > 0.0 {
        let (s, b) = (w.spring(), w.broken(h.suspension));
        let whose = if out.is_empty() { format!("the {at} {s}") } else { format!("its {s}") };
        out.push(format!("{whose} {b}"));
    }
    if h.axle_broken {
        let (s, b) = (w.shaft(), w.snapped());
        out.push(format!("the {at} {s} {b}"));
    }
    if h.toe_rad.abs() > 0.004 {
        let dir = if (h.toe_rad > 0.0) == c.is_left() { "out" } else { "in" };
        let how = w.pick(&["slightly", "visibly", "a bit"]);
        out.push(format!("the {at} wheel is toed {dir} {how}"));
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

const HEALTHY: [&str; 7] = [
    "No damage.",
    "The vehicle is in perfect condition.",
    "All wheels, tires and suspension are intact.",
    "No faults detected; the robot is healthy.",
    "Everything is working normally.",
    "The car is undamaged.",
    "Health check passed: nothing is broken.",
];

/// The description of `h`, deterministic in `seed`.
pub fn describe(h: &Health, seed: u64) -> String {
    let mut rng = SplitMix64(seed ^ 0xD15C_0BAD);
    let mut w = Words { rng: &mut rng };
    let damaged: Vec<Corner> = CORNERS.iter().copied().filter(|c| !h.wheel(*c).is_healthy()).collect();
    if let Some(height) = h.fall_height_m {
        let parts: Vec<String> = damaged.iter().flat_map(|&c| wheel_clauses(&mut w, c, h.wheel(c))).collect();
        let what = if parts.is_empty() { "nothing visible broke".to_string() } else { join(&parts) };
        let m = format!("{height:.0}");
        return match w.rng.next_u64() % 5 {
            0 => format!("The vehicle was dropped from {m} m; {what}."),
            1 => format!("After a {m} meter drop, {what}."),
            2 => format!("It came down hard from a height of {m} metres: {what}."),
            3 => format!("Dropped from about {m} m onto the ground, {what}."),
            _ => format!("Impact damage after landing from {m} m: {what}."),
        };
    }
    if damaged.is_empty() {
        return w.pick(&HEALTHY).to_string();
    }
    let parts: Vec<String> = damaged.iter().flat_map(|&c| wheel_clauses(&mut w, c, h.wheel(c))).collect();
    let body = join(&parts);
    let only_one = damaged.len() == 1;
    match w.rng.next_u64() % 6 {
        0 => format!("{}.", sentence(&body)),
        1 => format!("Damage report: {body}."),
        2 => format!("Warning: {body}."),
        3 if only_one => format!("{}; everything else is fine.", sentence(&body)),
        4 => format!("The health monitor reports that {body}."),
        _ => format!("Inspection shows {body}."),
    }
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
        for class in DamageClass::ALL {
            let mut texts = std::collections::HashSet::new();
            for seed in 0..300 {
                let h = draw(class, Drivetrain::Awd, &mut rng);
                let d = describe(&h, seed);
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

    #[test]
    fn deterministic_per_seed() {
        let h = draw(DamageClass::MultiTireSuspension, Drivetrain::Awd, &mut SplitMix64(5));
        assert_eq!(describe(&h, 42), describe(&h, 42));
        let all: std::collections::HashSet<String> = (0..50).map(|s| describe(&h, s)).collect();
        assert!(all.len() > 10, "wording varies with the seed");
    }

    #[test]
    fn removed_wheel() {
        let mut h = Health::default();
        h.wheels[Corner::RearLeft.index()].removed = true;
        let d = describe(&h, 3).to_lowercase();
        assert!(d.contains("rear") && d.contains("left") && d.contains("wheel"), "{d}");
    }
}
