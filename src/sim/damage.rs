//! The six damage classes of docs/data.md, "The simulator" as a per-wheel health state, drawn with seeded
//! severities. The health state is what the simulator applies and what `describe`
//! turns into a sentence; it is logged as JSON (`health` in `zlik.Trial`).
use crate::data::schema::{DamageClass, Drivetrain};
use crate::rng::SplitMix64;
use serde::{Deserialize, Serialize};

/// Wheel order everywhere: front-left, front-right, rear-left, rear-right.
pub const CORNERS: [Corner; 4] = [Corner::FrontLeft, Corner::FrontRight, Corner::RearLeft, Corner::RearRight];

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Corner {
    FrontLeft,
    FrontRight,
    RearLeft,
    RearRight,
}

impl Corner {
    pub fn index(self) -> usize {
        self as usize
    }
    pub fn is_front(self) -> bool {
        matches!(self, Corner::FrontLeft | Corner::FrontRight)
    }
    pub fn is_left(self) -> bool {
        matches!(self, Corner::FrontLeft | Corner::RearLeft)
    }
}

/// One wheel's damage; all zero/false is healthy. Severities are in [0, 1].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WheelHealth {
    /// Tyre puncture severity p: radius ×(1−0.25p), grip ×(1−0.45p), side grip ×(1−0.5p).
    pub puncture: f64,
    /// Suspension damage severity s: rest length ×(1−0.35s), stiffness ×(1−0.6s),
    /// damping ×(1−0.8s).
    pub suspension: f64,
    /// Half-shaft snapped: no drive torque (the whole axle, through the open diff).
    pub axle_broken: bool,
    /// Toe offset in radians (bent steering/axle parts).
    pub toe_rad: f64,
    /// Wheel missing entirely (RQ4's "rear-left wheel removed").
    #[serde(default)]
    pub removed: bool,
}

impl WheelHealth {
    pub fn is_healthy(&self) -> bool {
        *self == WheelHealth::default()
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Health {
    pub wheels: [WheelHealth; 4],
    /// Drop height of a fall trial, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fall_height_m: Option<f64>,
    /// Initial tilt of a fall (roll, pitch), radians.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fall_tilt_rad: Option<[f64; 2]>,
}

impl Health {
    pub fn wheel(&self, c: Corner) -> &WheelHealth {
        &self.wheels[c.index()]
    }
    pub fn is_healthy(&self) -> bool {
        self.wheels.iter().all(WheelHealth::is_healthy)
    }
}

/// Damage that strikes mid-drive (docs/data.md, "Damage onset"): the car runs healthy
/// until `onset_s`, then each kind of damage arrives at its own pace. A tyre deflates
/// and a suspension collapses over a short time; a half-shaft snaps, toe bends and a
/// fall's lasting damage lands at once.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Onset {
    /// Logged time at which the damage strikes, seconds from the trial's first step.
    pub onset_s: f64,
    /// Seconds a puncture takes to reach its full severity (0: at once).
    pub deflate_s: f64,
    /// Seconds a damaged suspension takes to collapse fully (0: at once).
    pub collapse_s: f64,
}

impl Onset {
    /// Seconds until every part of the damage has fully arrived.
    pub fn transient_s(&self) -> f64 {
        self.deflate_s.max(self.collapse_s)
    }

    /// Named errors for an onset that cannot be simulated within `duration_s`.
    pub fn check(&self, duration_s: f64) -> Result<(), String> {
        if !(self.onset_s.is_finite() && self.onset_s >= 0.0 && self.onset_s < duration_s) {
            return Err(format!(
                "onset_s = {} lies outside the trial (0 ≤ onset_s < {duration_s} s)",
                self.onset_s
            ));
        }
        for (name, v) in [("deflate_s", self.deflate_s), ("collapse_s", self.collapse_s)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} = {v}: a transition time is a finite number of seconds ≥ 0"));
            }
        }
        Ok(())
    }
}

/// Linear ramp from 0 at onset to 1 after `len` seconds; a zero length is a step.
fn ramp(since_s: f64, len: f64) -> f64 {
    if len <= 0.0 {
        1.0
    } else {
        (since_s / len).clamp(0.0, 1.0)
    }
}

impl Health {
    /// The state `since_s` seconds after the damage `self` began to strike under `o`:
    /// severities ramp, shafts, toe and removed wheels are there at once. A fall's drop
    /// is not re-enacted: the health carries what the fall left.
    pub fn at(&self, since_s: f64, o: &Onset) -> Health {
        let (p, s) = (ramp(since_s, o.deflate_s), ramp(since_s, o.collapse_s));
        let mut h = self.clone();
        for w in &mut h.wheels {
            w.puncture *= p;
            w.suspension *= s;
        }
        h
    }
}

impl Health {
    /// Every puncture and suspension severity below `floor` raised to it (zero stays
    /// zero: an undamaged part stays undamaged), so a drive scenario can ask for damage
    /// strong enough to matter (`[drive] severity_min`).
    pub fn with_severity_floor(&self, floor: f64) -> Health {
        let mut h = self.clone();
        for w in &mut h.wheels {
            for x in [&mut w.puncture, &mut w.suspension] {
                if *x > 0.0 {
                    *x = x.max(floor);
                }
            }
        }
        h
    }
}

/// A seeded onset for a trial of `duration_s` logged seconds: t₀ on a logged step in
/// [`window.0`, `window.1`] s, deflation over 0.3–1 s, collapse over 0.1–0.3 s (our
/// choice), everything at once after a fall (its damage is what the fall left).
pub fn draw_onset(h: &Health, window: (f64, f64), rate_hz: f64, rng: &mut SplitMix64) -> Onset {
    let (lo, hi) = ((window.0 * rate_hz).round() as u64, (window.1 * rate_hz).round() as u64);
    let step = lo + rng.next_u64() % (hi.saturating_sub(lo) + 1);
    Onset { onset_s: step as f64 / rate_hz, ..draw_transition(h, rng) }
}

/// Seeded transition times of damage `h` (onset_s 0): deflation over 0.3–1 s, collapse
/// over 0.1–0.3 s, at once after a fall.
pub fn draw_transition(h: &Health, rng: &mut SplitMix64) -> Onset {
    let deflate = 0.3 + 0.7 * rng.next_f32() as f64;
    let collapse = 0.1 + 0.2 * rng.next_f32() as f64;
    let fall = h.fall_height_m.is_some();
    Onset {
        onset_s: 0.0,
        deflate_s: if fall { 0.0 } else { deflate },
        collapse_s: if fall { 0.0 } else { collapse },
    }
}

fn pick<T: Copy>(rng: &mut SplitMix64, xs: &[T]) -> T {
    xs[(rng.next_u64() % xs.len() as u64) as usize]
}

/// Severity in [0.3, 1]: below ~0.3 a damage leaves no trace in 20 s of driving, and a
/// label without a signature teaches the model nothing (our choice).
fn severity(rng: &mut SplitMix64) -> f64 {
    0.3 + 0.7 * rng.next_f32() as f64
}

fn puncture(w: &mut WheelHealth, p: f64) {
    w.puncture = p;
}

fn broken_suspension(w: &mut WheelHealth, p: f64, s: f64) {
    w.puncture = p;
    w.suspension = s;
}

/// Corners whose half-shaft can break and still leave the car able to move: on a FWD
/// car a broken front shaft leaves nothing driven, so test-set axle damage on FWD cars
/// goes to the rear (drag and toe only; docs/data.md, "The simulator").
fn axle_corners(drive: Drivetrain) -> &'static [Corner] {
    match drive {
        Drivetrain::Awd => &CORNERS,
        Drivetrain::Fwd => &[Corner::RearLeft, Corner::RearRight],
        Drivetrain::Rwd => &[Corner::FrontLeft, Corner::FrontRight],
    }
}

/// Draw the health state of one trial of class `class`.
pub fn draw(class: DamageClass, drive: Drivetrain, rng: &mut SplitMix64) -> Health {
    let mut h = Health::default();
    match class {
        // Unknown is a label of real recordings; nothing of it can be simulated.
        DamageClass::None | DamageClass::Unknown => {}
        DamageClass::TirePuncture => {
            let c = pick(rng, &CORNERS);
            puncture(&mut h.wheels[c.index()], severity(rng));
        }
        DamageClass::TireSuspension => {
            let c = pick(rng, &CORNERS);
            let (p, s) = (severity(rng), severity(rng));
            broken_suspension(&mut h.wheels[c.index()], p, s);
        }
        DamageClass::MultiTireSuspension => {
            // An adjacent pair: the same axle or the same side.
            use Corner::*;
            let pairs = [
                (FrontLeft, FrontRight),
                (RearLeft, RearRight),
                (FrontLeft, RearLeft),
                (FrontRight, RearRight),
            ];
            let (a, b) = pick(rng, &pairs);
            for c in [a, b] {
                let (p, s) = (severity(rng), severity(rng));
                broken_suspension(&mut h.wheels[c.index()], p, s);
            }
        }
        DamageClass::BrokenAxle => {
            let c = pick(rng, axle_corners(drive));
            let w = &mut h.wheels[c.index()];
            w.axle_broken = true;
            w.toe_rad = (0.01 + 0.02 * rng.next_f32() as f64) * if c.is_left() { 1.0 } else { -1.0 };
        }
        DamageClass::Fall => {
            let height = 5.0 + 10.0 * rng.next_f32() as f64;
            let tilt = [(rng.next_f32() as f64 - 0.5) * 0.5, (rng.next_f32() as f64 - 0.5) * 0.5];
            h.fall_height_m = Some(height);
            h.fall_tilt_rad = Some(tilt);
            // Severity grows with height: (h − 5)/10 in [0, 1] scales every draw.
            let g = (height - 5.0) / 10.0;
            let mut any = false;
            let mut axle_done = false;
            for (i, w) in h.wheels.iter_mut().enumerate() {
                let hit = rng.next_f32() as f64;
                if hit < 0.35 + 0.4 * g {
                    w.puncture = (0.3 + 0.7 * g) * (0.6 + 0.4 * rng.next_f32() as f64);
                    any = true;
                }
                if rng.next_f32() as f64 > 0.6 - 0.3 * g {
                    w.suspension = (0.3 + 0.7 * g) * (0.6 + 0.4 * rng.next_f32() as f64);
                    any = true;
                }
                if rng.next_f32() < 0.4 {
                    let sign = if rng.next_f32() < 0.5 { -1.0 } else { 1.0 };
                    w.toe_rad = sign * (0.01 + 0.02 * rng.next_f32() as f64) * (0.5 + g);
                }
                // At most one snapped shaft: two (one per axle) would leave a 4WD car
                // with no drive at all, an immobile trial that teaches nothing.
                let drivable = axle_corners(drive).contains(&CORNERS[i]) && !axle_done;
                if drivable && (rng.next_f32() as f64) < 0.1 + 0.2 * g {
                    w.axle_broken = true;
                    axle_done = true;
                    any = true;
                }
            }
            // A fall always damages something (docs/data.md: a fall damages what the impact breaks).
            if !any {
                let c = pick(rng, &CORNERS);
                h.wheels[c.index()].suspension = 0.3 + 0.7 * g;
            }
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_draw_their_damage() {
        let mut rng = SplitMix64(3);
        for _ in 0..200 {
            assert!(draw(DamageClass::None, Drivetrain::Awd, &mut rng).is_healthy());
            let h = draw(DamageClass::TirePuncture, Drivetrain::Awd, &mut rng);
            assert_eq!(h.wheels.iter().filter(|w| w.puncture > 0.0).count(), 1);
            let h = draw(DamageClass::MultiTireSuspension, Drivetrain::Awd, &mut rng);
            assert_eq!(h.wheels.iter().filter(|w| w.suspension > 0.0).count(), 2);
            let h = draw(DamageClass::Fall, Drivetrain::Fwd, &mut rng);
            assert!(!h.is_healthy() && h.fall_height_m.is_some_and(|x| (5.0..=15.0).contains(&x)));
            let h = draw(DamageClass::BrokenAxle, Drivetrain::Fwd, &mut rng);
            assert!(h.wheels[0].is_healthy() && h.wheels[1].is_healthy(), "FWD axle damage goes to the rear");
        }
    }

    #[test]
    fn a_severity_floor_raises_damaged_parts_only() {
        let mut h = Health::default();
        h.wheels[0].puncture = 0.4;
        h.wheels[1].suspension = 0.9;
        let f = h.with_severity_floor(0.7);
        assert_eq!((f.wheels[0].puncture, f.wheels[1].suspension), (0.7, 0.9));
        assert_eq!((f.wheels[0].suspension, f.wheels[2].puncture), (0.0, 0.0), "healthy parts stay healthy");
        assert_eq!(h.with_severity_floor(0.0), h);
    }

    #[test]
    fn health_round_trips_as_json() {
        let h = draw(DamageClass::Fall, Drivetrain::Awd, &mut SplitMix64(9));
        let v = serde_json::to_value(&h).unwrap();
        assert_eq!(serde_json::from_value::<Health>(v).unwrap(), h);
    }
}
