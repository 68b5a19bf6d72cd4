//! The six damage classes of SPEC §2.3 as a per-wheel health state, drawn with seeded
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
/// goes to the rear (drag and toe only; SPEC §2.3).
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
            // A fall always damages something (SPEC: "fall trials always carry damage").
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
    fn health_round_trips_as_json() {
        let h = draw(DamageClass::Fall, Drivetrain::Awd, &mut SplitMix64(9));
        let v = serde_json::to_value(&h).unwrap();
        assert_eq!(serde_json::from_value::<Health>(v).unwrap(), h);
    }
}
