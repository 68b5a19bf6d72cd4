//! A simulated car driven one 20 Hz command at a time, for closed-loop control: the
//! trial generator's vehicle, low-level controller and substeps (docs/data.md, "The simulator"), with a
//! damage state applied after a settle second, as in a logged trial.
use super::damage::Health;
use super::driver::{DriverLimits, LowLevel};
use super::vehicle::{Inputs, Vehicle, VehicleConfig, PHYSICS_DT};
use crate::data::pose::Pose;

/// Physics substeps per 50 ms command (as the trial generator).
const SUBSTEPS: usize = 5;
/// Steps of standing still after the damage is applied, so the car rests on its wheels.
const SETTLE_STEPS: usize = 20;

/// Clones step exactly as the original (the oracle planner's rollouts).
#[derive(Clone)]
pub struct SimCar {
    car: Vehicle,
    low: LowLevel,
    pub limits: DriverLimits,
}

impl SimCar {
    /// `cfg` at the origin heading `yaw`, with `health` applied and settled. A fall's
    /// drop is not re-enacted here: its lasting damage (bent parts) is in `health`.
    pub fn new(cfg: &VehicleConfig, health: &Health, yaw: f64) -> Self {
        let mut car = Vehicle::new(cfg, 0.0, 0.0, yaw as f32, 0.0, [0.0, 0.0]);
        car.apply_damage(health);
        let scale = cfg.wheelbase_m / 2.9;
        let limits = if scale < 0.5 { DriverLimits::scaled(scale) } else { DriverLimits::full_size() };
        let low = LowLevel::new(cfg.wheelbase_m, cfg.max_steer_rad, limits.v_max / 9.0);
        let mut s = Self { car, low, limits };
        for _ in 0..SETTLE_STEPS {
            s.step([0.0, 0.0]);
        }
        s
    }

    /// Drive `cmd` = `[v, ω]` for one 50 ms step; the pose at its end.
    pub fn step(&mut self, cmd: [f64; 2]) -> Pose {
        for _ in 0..SUBSTEPS {
            let (throttle, steer) = self.low.control(cmd, self.car.speed() as f64, PHYSICS_DT as f64);
            self.car.step(Inputs { throttle: throttle as f32, steer: steer as f32 });
        }
        self.car.pose()
    }

    /// A car of `vehicle` (a built-in id) with a seeded draw of damage `class` (a
    /// `DamageClass` name); also the description a health monitor would give.
    pub fn with_damage(vehicle: &str, class: &str, seed: u64) -> crate::error::Result<(Self, String)> {
        let cfg = VehicleConfig::builtin(vehicle)?;
        let c: crate::data::schema::DamageClass = serde_json::from_value(serde_json::Value::from(class))
            .map_err(|_| crate::error::Error::Input {
                op: "sim",
                problem: format!(
                    "damage {class:?}: one of none, tire_puncture, tire_suspension, multi_tire_suspension, broken_axle, fall"
                ),
            })?;
        let health = super::damage::draw(c, cfg.drivetrain, &mut crate::rng::SplitMix64(seed));
        let text = super::describe::describe(&health, seed);
        Ok((Self::new(&cfg, &health, 0.0), text))
    }

    /// Damage `health` begins to strike now (mid-drive), arriving over `onset`'s
    /// transition times (`Vehicle::strike`).
    pub fn strike(&mut self, health: &Health, onset: &super::damage::Onset) {
        self.car.strike(health, onset);
    }

    pub fn pose(&self) -> Pose {
        self.car.pose()
    }

    pub fn speed(&self) -> f64 {
        self.car.speed() as f64
    }

    pub fn rolled_over(&self) -> bool {
        self.car.rolled_over()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clone_drives_bit_identically_and_independently() {
        let cfg = VehicleConfig::builtin("test_fwd").unwrap();
        let mut a = SimCar::new(&cfg, &Health::default(), 0.3);
        for k in 0..30 {
            a.step([5.0, 0.2 * (k as f64 * 0.3).sin()]);
        }
        let mut b = a.clone();
        for k in 0..40 {
            let cmd = [6.0, 0.4 * (k as f64 * 0.2).cos()];
            assert_eq!(a.step(cmd), b.step(cmd), "step {k}");
        }
        let before = a.pose();
        b.step([0.0, 0.0]);
        assert_eq!(a.pose(), before, "stepping the clone leaves the original alone");
    }
}
