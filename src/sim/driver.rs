//! The random-walk driver of docs/data.md, "The simulator" and the low-level controller that turns its
//! (v, ω) commands into throttle and steering.
use crate::rng::SplitMix64;

/// Limits of the command random walk (docs/data.md, "The simulator").
#[derive(Clone, Copy, Debug)]
pub struct DriverLimits {
    pub v_max: f64,
    pub omega_max: f64,
    pub accel: (f64, f64),
    /// Mean hold time of a segment, seconds.
    pub hold_mean_s: f64,
}

impl DriverLimits {
    /// docs/data.md, "The simulator" for full-size cars: v in [0, 9] m/s, ω ~ U[−1, 1], a ~ U[−1, 2.5].
    pub fn full_size() -> Self {
        Self { v_max: 9.0, omega_max: 1.0, accel: (-1.0, 2.5), hold_mean_s: 0.625 }
    }
    /// Scaled to a vehicle `scale` times a full-size car's wheelbase (speeds scale with
    /// √length, Froude similarity: our choice for the 1/10 car).
    pub fn scaled(scale: f64) -> Self {
        let s = scale.sqrt();
        let f = Self::full_size();
        Self { v_max: f.v_max * s, accel: (f.accel.0 * s, f.accel.1 * s), omega_max: f.omega_max / s, ..f }
    }
}

/// Piecewise-constant segments: either a constant turn rate or a constant acceleration,
/// each held for an Exp(mean 0.625 s) time, with a little per-step noise.
pub struct RandomWalk {
    lim: DriverLimits,
    rng: SplitMix64,
    v: f64,
    omega: f64,
    accel: f64,
    left_s: f64,
}

impl RandomWalk {
    pub fn new(lim: DriverLimits, rng: SplitMix64) -> Self {
        Self { lim, rng, v: 0.0, omega: 0.0, accel: 0.0, left_s: 0.0 }
    }

    fn u(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.rng.next_f32() as f64
    }

    /// The command for the next `dt` seconds: `[v, omega]`.
    pub fn next(&mut self, dt: f64) -> [f64; 2] {
        if self.left_s <= 0.0 {
            self.left_s = -self.lim.hold_mean_s * (1.0 - self.rng.next_f32() as f64).ln();
            if self.rng.next_f32() < 0.5 {
                self.omega = self.u(-self.lim.omega_max, self.lim.omega_max);
                self.accel = 0.0;
            } else {
                self.accel = self.u(self.lim.accel.0, self.lim.accel.1);
                self.omega = 0.0;
            }
        }
        self.left_s -= dt;
        self.v = (self.v + self.accel * dt + 0.02 * self.rng.normal() as f64 * dt.sqrt())
            .clamp(0.0, self.lim.v_max);
        let omega =
            (self.omega + 0.01 * self.rng.normal() as f64).clamp(-self.lim.omega_max, self.lim.omega_max);
        [self.v, omega]
    }
}

/// Speed PI controller and bicycle-model steering: δ = atan(L·ω / v).
#[derive(Clone)]
pub struct LowLevel {
    pub kp: f64,
    pub ki: f64,
    integral: f64,
    wheelbase: f64,
    max_steer: f64,
}

impl LowLevel {
    pub fn new(wheelbase: f64, max_steer: f64, v_scale: f64) -> Self {
        // Gains in throttle per (m/s): scaled so that small cars are not overdriven.
        Self { kp: 0.6 / v_scale, ki: 0.4 / v_scale, integral: 0.0, wheelbase, max_steer }
    }

    /// (throttle in [−1, 1], steer in rad) for command `cmd` at forward speed `v`.
    pub fn control(&mut self, cmd: [f64; 2], v: f64, dt: f64) -> (f64, f64) {
        let e = cmd[0] - v;
        self.integral = (self.integral + e * dt).clamp(-2.0, 2.0);
        let mut throttle = self.kp * e + self.ki * self.integral;
        if cmd[0] <= 0.01 && v < 0.2 {
            throttle = -0.3; // hold still
            self.integral = 0.0;
        }
        let steer = (self.wheelbase * cmd[1] / v.max(1.0)).atan().clamp(-self.max_steer, self.max_steer);
        (throttle.clamp(-1.0, 1.0), steer)
    }
}
