//! One trial (docs/data.md, "The simulator"): damage applied before logging, a settle second whose 20 steps
//! are not logged, then 20 s of driving logged at 20 Hz, ended early by the rollover
//! watchdog. A fall trial first drops the car from its height and lets it land. A trial
//! with an onset (docs/data.md, "Damage onset") instead drives healthy and takes its
//! damage at t₀, mid-drive.
use super::damage::{Health, Onset};
use super::driver::{DriverLimits, LowLevel, RandomWalk};
use super::vehicle::{Inputs, Vehicle, VehicleConfig, PHYSICS_DT};
use crate::data::schema::{Actuation, Step};
use crate::rng::SplitMix64;

pub use crate::data::RATE_HZ;
const SUBSTEPS: usize = 5; // 5 x 10 ms physics per 50 ms sample
const UNLOGGED: usize = 20;

#[derive(Clone, Debug)]
pub struct TrialSpec {
    pub trial_id: String,
    pub health: Health,
    pub seed: u64,
    /// Logged duration, seconds.
    pub duration_s: f64,
    /// Damage that strikes mid-drive instead of before the trial (a fall's drop is then
    /// not enacted: its damage lands at t₀).
    pub onset: Option<Onset>,
}

/// The logged steps; fewer than `duration · 20` when the watchdog ended the trial.
pub fn run(cfg: &VehicleConfig, spec: &TrialSpec) -> (Vec<Step>, bool) {
    let mut rng = SplitMix64(spec.seed);
    let yaw = (rng.next_f32() * 2.0 - 1.0) * std::f32::consts::PI;
    let (drop, tilt) = match (spec.health.fall_height_m, spec.health.fall_tilt_rad, spec.onset) {
        (Some(h), Some(t), None) => (h as f32, [t[0] as f32, t[1] as f32]),
        _ => (0.0, [0.0, 0.0]),
    };
    let mut car = Vehicle::new(cfg, 0.0, 0.0, yaw, drop, tilt);
    if drop > 0.0 {
        // Free fall plus two seconds to land and settle.
        let fall_s = (2.0 * drop / 9.81).sqrt() + 2.0;
        for _ in 0..(fall_s / PHYSICS_DT) as usize {
            car.step(Inputs::default());
        }
    }
    if spec.onset.is_none() {
        car.apply_damage(&spec.health);
    }
    // The logged step at whose start the damage strikes (t₀ on the 20 Hz grid).
    let strike_at = spec.onset.map(|o| UNLOGGED + (o.onset_s * RATE_HZ).round() as usize);
    let scale = cfg.wheelbase_m / 2.9;
    let lim = if scale < 0.5 { DriverLimits::scaled(scale) } else { DriverLimits::full_size() };
    let mut driver = RandomWalk::new(lim, SplitMix64(rng.next_u64()));
    let mut ll = LowLevel::new(cfg.wheelbase_m, cfg.max_steer_rad, lim.v_max / 9.0);
    let dt = 1.0 / RATE_HZ;
    let total = UNLOGGED + (spec.duration_s * RATE_HZ).round() as usize;
    let mut steps = Vec::with_capacity(total);
    let mut rolled = false;
    for k in 0..total {
        // The settle second drives nothing: the car comes to rest on its (damaged) wheels.
        let cmd = if k < UNLOGGED { [0.0, 0.0] } else { driver.next(dt) };
        if let (Some(at), Some(o)) = (strike_at, &spec.onset) {
            if k == at {
                car.strike(&spec.health, o);
            }
        }
        let (pose, twist) = (car.pose(), car.twist());
        let mut act = Actuation { throttle: 0.0, steer: 0.0, brake: 0.0 };
        for _ in 0..SUBSTEPS {
            let (throttle, steer) = ll.control(cmd, car.speed() as f64, PHYSICS_DT as f64);
            car.step(Inputs { throttle: throttle as f32, steer: steer as f32 });
            act = Actuation { throttle: throttle.max(0.0), steer, brake: (-throttle).max(0.0) };
        }
        if k >= UNLOGGED {
            let n = (k - UNLOGGED) as u64;
            steps.push(Step {
                trial_id: spec.trial_id.clone(),
                step: n,
                t: n as f64 * dt,
                pose,
                cmd,
                twist: Some(twist),
                actuation: Some(act),
            });
        }
        if car.rolled_over() {
            rolled = true;
            break;
        }
    }
    (steps, rolled)
}
