//! Model-predictive path integral control (Williams et al., "Information theoretic MPC
//! for model-based reinforcement learning", ICRA 2017) over `[v, ω]` commands, with any
//! [`Dynamics`] (the learned model, the simulator, a unicycle) as its rollout model.
//!
//! Each call: K noisy copies of the nominal sequence are rolled out, scored, and the
//! nominal moves to their exp(−cost/λ)-weighted mean; its first command is driven and the
//! sequence shifts one step for the next call.
use super::course::Course;
use super::rollout::Rollouts;
use crate::data::pose::Pose;
use crate::error::{Error, Result};
use crate::models::config::Check;
use crate::rng::SplitMix64;
use serde::{Deserialize, Serialize};

/// `[mppi]` of a drive config (configs/drive.toml; every number's source noted there).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MppiConfig {
    /// K: sampled command sequences per call.
    pub samples: usize,
    /// T: steps of each rollout (at the model's 20 Hz).
    pub horizon: usize,
    /// λ: lower follows the best sample more greedily.
    pub temperature: f64,
    /// Standard deviation of the sampled perturbation of v (m/s) and ω (rad/s).
    pub noise: [f64; 2],
    /// β of the perturbations' AR(1) in time, ε_t = β ε_t−1 + √(1−β²) σ n_t: 0 is white
    /// noise; near 1, smooth sequences (steering chatter stalls a car in the simulator).
    #[serde(default)]
    pub noise_correlation: f64,
    /// Commands are clamped to `[v_min, v_max]` and `|ω| ≤ omega_max`.
    pub v_min: f64,
    pub v_max: f64,
    pub omega_max: f64,
    pub weights: CostWeights,
    /// Roll or pitch beyond this (rad) is rollover risk.
    pub tilt_limit: f64,
    /// γ/λ of the information-theoretic control cost γ·Σ u_nomᵀ Σ⁻¹ ε, i.e. 1 − α
    /// (Williams et al. 2017); 0 leaves only the cost weights.
    pub control_cost: f64,
    pub seed: u64,
}

/// Cost of a rollout: Σ_t of each weight times its term.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CostWeights {
    /// (distance to the reference path, m)².
    pub path: f64,
    /// (speed − the course's speed, m/s)².
    pub speed: f64,
    /// (max(|roll|, |pitch|) − tilt_limit, rad)² where positive.
    pub tilt: f64,
    /// ω² + (Δv)²: steering and throttle effort.
    pub effort: f64,
    /// (Δω)²: steering rate, per step.
    #[serde(default)]
    pub steer_rate: f64,
}

impl MppiConfig {
    /// Every field finite and in its range; the error names `[mppi] field`.
    pub fn validate(&self) -> Result<()> {
        let c = Check("mppi");
        c.size("samples", self.samples)?;
        c.size("horizon", self.horizon)?;
        c.above("temperature", self.temperature, 0.0)?;
        for (i, s) in self.noise.iter().enumerate() {
            c.at_least(["noise[0]", "noise[1]"][i], *s, 0.0)?;
        }
        c.real("noise_correlation", self.noise_correlation, 0.0, 1.0, false)?;
        c.real("v_min", self.v_min, -1e3, 1e3, true)?;
        c.real("v_max", self.v_max, self.v_min, 1e3, true)?;
        c.real("omega_max", self.omega_max, 0.0, 1e3, true)?;
        c.above("tilt_limit", self.tilt_limit, 0.0)?;
        c.at_least("control_cost", self.control_cost, 0.0)?;
        let w = &self.weights;
        let c = Check("mppi.weights");
        for (f, v) in [
            ("path", w.path),
            ("speed", w.speed),
            ("tilt", w.tilt),
            ("effort", w.effort),
            ("steer_rate", w.steer_rate),
        ] {
            c.at_least(f, v, 0.0)?;
        }
        Ok(())
    }
}

/// What a planner rolls commands through: `cmds` `[K, T, 2]` → world poses `[K, T, 6]`.
pub trait Dynamics {
    fn rollouts(&self, cmds: &[f32], k: usize, t: usize) -> Result<Rollouts>;
}

/// The per-sample cost of `r` against `course` from `pose` (`prev_cmd`: the nominal's
/// first command before this update, what would be driven now without replanning, for
/// the first step's effort and steering rate). A non-finite rollout costs +∞.
pub fn rollout_costs(
    r: &Rollouts,
    cmds: &[f32],
    pose: &Pose,
    prev_cmd: [f64; 2],
    course: &Course,
    cfg: &MppiConfig,
    dt: f64,
) -> Vec<f64> {
    let w = &cfg.weights;
    (0..r.k)
        .map(|s| {
            if !r.finite[s] {
                return f64::INFINITY;
            }
            let (mut cost, mut last) = (0.0, [pose[0], pose[1]]);
            let mut u_prev = prev_cmd;
            for step in 0..r.t {
                let q = r.pose(s, step);
                let (x, y) = (q[0] as f64, q[1] as f64);
                let speed = ((x - last[0]).powi(2) + (y - last[1]).powi(2)).sqrt() / dt;
                last = [x, y];
                let tilt = (q[3].abs().max(q[4].abs()) as f64 - cfg.tilt_limit).max(0.0);
                let u = [cmds[(s * r.t + step) * 2] as f64, cmds[(s * r.t + step) * 2 + 1] as f64];
                cost += w.path * course.distance(x, y).powi(2)
                    + w.speed * (speed - course.speed).powi(2)
                    + w.tilt * tilt.powi(2)
                    + w.effort * (u[1].powi(2) + (u[0] - u_prev[0]).powi(2))
                    + w.steer_rate * (u[1] - u_prev[1]).powi(2);
                u_prev = u;
            }
            cost
        })
        .collect()
}

/// One planning call's outcome.
#[derive(Clone, Debug)]
pub struct PlanStep {
    /// The command to drive now.
    pub cmd: [f64; 2],
    /// Lowest sample cost, and how many samples had a non-finite rollout.
    pub best_cost: f64,
    pub void_samples: usize,
    /// The lowest-cost rollout's mean speed (m/s): what the model expects of the plan.
    pub best_speed: f64,
}

pub struct Mppi {
    pub cfg: MppiConfig,
    /// The nominal sequence `[T]` of `[v, ω]`.
    pub nominal: Vec<[f64; 2]>,
    rng: SplitMix64,
}

impl Mppi {
    /// Starting from `cmd` held over the horizon (the command being driven).
    pub fn new(cfg: &MppiConfig, cmd: [f64; 2]) -> Result<Self> {
        cfg.validate()?;
        Ok(Self { cfg: cfg.clone(), nominal: vec![cmd; cfg.horizon], rng: SplitMix64(cfg.seed) })
    }

    fn clamp(&self, u: [f64; 2]) -> [f64; 2] {
        let c = &self.cfg;
        [u[0].clamp(c.v_min, c.v_max), u[1].clamp(-c.omega_max, c.omega_max)]
    }

    /// One MPPI update from `pose` (the current world pose; `dynamics` knows the
    /// history), returning the command to drive; the nominal shifts by one step.
    pub fn plan(
        &mut self,
        dynamics: &dyn Dynamics,
        pose: &Pose,
        course: &Course,
        dt: f64,
    ) -> Result<PlanStep> {
        let (mut step, nominal) = self.plan_ahead(dynamics, pose, course, dt, 0)?;
        self.install(nominal, 0);
        step.cmd = self.next_cmd();
        Ok(step)
    }

    /// The next `delay` commands of the current plan: what the car drives while a plan
    /// that is ready `delay` steps from now is computed.
    pub fn committed(&self, delay: usize) -> Vec<[f64; 2]> {
        let mut plan = self.nominal.clone();
        (0..delay).map(|_| shift(&mut plan)).collect()
    }

    /// One MPPI update for a plan that is ready `delay` steps from now (planning takes
    /// that long; `zlik drive --realtime`). `dynamics` and `pose` are where the car will
    /// be then, after the [`Mppi::committed`] commands. The warm start is the current
    /// plan from that step on (the receding-horizon shift). The current plan is not
    /// changed: [`Mppi::install`] the returned one when it is ready. With `delay` 0 this
    /// is [`Mppi::plan`]'s update.
    pub fn plan_ahead(
        &mut self,
        dynamics: &dyn Dynamics,
        pose: &Pose,
        course: &Course,
        dt: f64,
        delay: usize,
    ) -> Result<(PlanStep, Vec<[f64; 2]>)> {
        let (k, t) = (self.cfg.samples, self.cfg.horizon);
        let mut base = self.nominal.clone();
        for _ in 0..delay {
            shift(&mut base);
        }
        let sigma = self.cfg.noise;
        // Sample 0 is the nominal itself, so a good plan is never lost to noise.
        let mut eps = vec![[0.0f64; 2]; k * t];
        let beta = self.cfg.noise_correlation;
        let fresh = (1.0 - beta * beta).sqrt();
        for s in 1..k {
            for j in 0..t {
                let n = [self.rng.normal() as f64 * sigma[0], self.rng.normal() as f64 * sigma[1]];
                let prev = if j == 0 { n } else { eps[s * t + j - 1] };
                let (a, b) = if j == 0 { (0.0, 1.0) } else { (beta, fresh) };
                eps[s * t + j] = [a * prev[0] + b * n[0], a * prev[1] + b * n[1]];
            }
        }
        let mut cmds = vec![0f32; k * t * 2];
        for s in 0..k {
            for j in 0..t {
                let b = base[j];
                let u = self.clamp([b[0] + eps[s * t + j][0], b[1] + eps[s * t + j][1]]);
                // The perturbation actually applied (after clamping) is what is averaged.
                eps[s * t + j] = [u[0] - b[0], u[1] - b[1]];
                cmds[(s * t + j) * 2] = u[0] as f32;
                cmds[(s * t + j) * 2 + 1] = u[1] as f32;
            }
        }
        let r = dynamics.rollouts(&cmds, k, t)?;
        let mut costs = rollout_costs(&r, &cmds, pose, base[0], course, &self.cfg, dt);
        // The information-theoretic term γ·Σ u_nomᵀ Σ⁻¹ ε (Williams et al. 2017, eq. 19).
        let lambda = self.cfg.temperature;
        let gamma = lambda * self.cfg.control_cost;
        for (s, c) in costs.iter_mut().enumerate() {
            let mut q = 0.0;
            for j in 0..t {
                for ch in 0..2 {
                    if sigma[ch] > 0.0 {
                        q += base[j][ch] * eps[s * t + j][ch] / sigma[ch].powi(2);
                    }
                }
            }
            *c += gamma * q;
        }
        let (arg, best) =
            costs.iter().enumerate().fold((0, f64::INFINITY), |a, (i, &c)| if c < a.1 { (i, c) } else { a });
        let end = r.pose(arg, t - 1);
        let best_speed = (end[0] as f64 - pose[0]).hypot(end[1] as f64 - pose[1]) / (t as f64 * dt);
        let void = r.finite.iter().filter(|f| !**f).count();
        if !best.is_finite() {
            return Err(Error::Invalid(format!(
                "plan: every one of the {k} rollouts was non-finite; the model is far outside its training data here"
            )));
        }
        let weights: Vec<f64> = costs.iter().map(|c| (-(c - best) / lambda).exp()).collect();
        let total: f64 = weights.iter().sum();
        for j in 0..t {
            let mut du = [0.0; 2];
            for (s, w) in weights.iter().enumerate() {
                du[0] += w * eps[s * t + j][0];
                du[1] += w * eps[s * t + j][1];
            }
            let b = base[j];
            base[j] = self.clamp([b[0] + du[0] / total, b[1] + du[1] / total]);
        }
        Ok((PlanStep { cmd: base[0], best_cost: best, void_samples: void, best_speed }, base))
    }

    /// Drive `nominal` from now on, `late` steps into it (a plan that became ready later
    /// than it was planned for starts that far along, as the clock has moved on).
    pub fn install(&mut self, mut nominal: Vec<[f64; 2]>, late: usize) {
        for _ in 0..late {
            shift(&mut nominal);
        }
        self.nominal = nominal;
    }

    /// The nominal's first command, shifting the sequence one step (the new last step
    /// repeats the old last one): what a step between two planning calls drives.
    pub fn next_cmd(&mut self) -> [f64; 2] {
        shift(&mut self.nominal)
    }
}

/// A plan's first command, the plan moved one step on (its new last step repeats the
/// old last one).
fn shift(nominal: &mut [[f64; 2]]) -> [f64; 2] {
    let cmd = nominal[0];
    let t = nominal.len();
    nominal.rotate_left(1);
    if t >= 2 {
        nominal[t - 1] = nominal[t - 2];
    }
    cmd
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact kinematics x' = v cos ψ, y' = v sin ψ, ψ' = ω: MPPI must find the path.
    struct Unicycle {
        pose: Pose,
        dt: f64,
    }

    impl Dynamics for Unicycle {
        fn rollouts(&self, cmds: &[f32], k: usize, t: usize) -> Result<Rollouts> {
            let mut poses = Vec::with_capacity(k * t * 6);
            for s in 0..k {
                let mut q = self.pose;
                for j in 0..t {
                    let (v, w) = (cmds[(s * t + j) * 2] as f64, cmds[(s * t + j) * 2 + 1] as f64);
                    q[0] += v * q[5].cos() * self.dt;
                    q[1] += v * q[5].sin() * self.dt;
                    q[5] += w * self.dt;
                    poses.extend(q.iter().map(|&x| x as f32));
                }
            }
            Ok(Rollouts { k, t, poses, finite: vec![true; k] })
        }
    }

    fn config() -> MppiConfig {
        MppiConfig {
            samples: 128,
            horizon: 20,
            temperature: 1.0,
            noise: [1.0, 0.5],
            noise_correlation: 0.0,
            v_min: 0.0,
            v_max: 12.0,
            omega_max: 1.0,
            weights: CostWeights { path: 5.0, speed: 0.5, tilt: 100.0, effort: 0.1, steer_rate: 0.0 },
            tilt_limit: 0.3,
            control_cost: 0.0,
            seed: 3,
        }
    }

    /// From 2 m beside a straight at rest, the car joins the line and holds the course
    /// speed; the same seed gives the same commands.
    #[test]
    fn mppi_joins_the_path_at_speed_and_is_seeded() {
        let course = Course::builtin("straight", 6.0, 1.0).unwrap();
        let drive = || {
            let mut car = Unicycle { pose: [0.0, 2.0, 0.0, 0.0, 0.0, 0.0], dt: 0.05 };
            let mut mppi = Mppi::new(&config(), [0.0, 0.0]).unwrap();
            let mut trace = vec![];
            for _ in 0..160 {
                let step = mppi.plan(&car, &car.pose.clone(), &course, 0.05).unwrap();
                let u = [step.cmd[0] as f32, step.cmd[1] as f32];
                let next = Unicycle { pose: car.pose, dt: 0.05 }.rollouts(&u, 1, 1).unwrap();
                car.pose = std::array::from_fn(|c| next.poses[c] as f64);
                trace.push((car.pose, step.cmd));
            }
            trace
        };
        let trace = drive();
        // The last 4 s: on the line, at the course speed.
        let late = &trace[80..];
        let worst = late.iter().map(|(q, _)| q[1].abs()).fold(0.0, f64::max);
        assert!(worst < 0.3, "cross-track error up to {worst} m once joined");
        let speed = (late[late.len() - 1].0[0] - late[0].0[0]) / (0.05 * (late.len() - 1) as f64);
        assert!((speed - 6.0).abs() < 0.5, "mean speed {speed} m/s, course 6");
        let cmds: Vec<[f64; 2]> = trace.iter().map(|x| x.1).collect();
        assert_eq!(drive().iter().map(|x| x.1).collect::<Vec<_>>(), cmds, "seeded: the same commands again");
    }

    #[test]
    fn a_void_rollout_costs_infinity_and_bad_configs_are_named() {
        let course = Course::builtin("straight", 6.0, 1.0).unwrap();
        let r = Rollouts {
            k: 2,
            t: 1,
            poses: vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
            finite: vec![true, false],
        };
        let c = rollout_costs(&r, &[1.0, 0.0, 1.0, 0.0], &[0.0; 6], [1.0, 0.0], &course, &config(), 0.05);
        assert!(c[0].is_finite() && c[1] == f64::INFINITY, "{c:?}");
        let mut bad = config();
        bad.temperature = 0.0;
        assert!(Mppi::new(&bad, [0.0, 0.0]).err().unwrap().to_string().contains("[mppi] temperature"));
    }

    /// Records the sampled commands instead of rolling anything out.
    struct Recorder(std::cell::RefCell<Vec<f32>>);

    impl Dynamics for Recorder {
        fn rollouts(&self, cmds: &[f32], k: usize, t: usize) -> Result<Rollouts> {
            *self.0.borrow_mut() = cmds.to_vec();
            Ok(Rollouts { k, t, poses: vec![0.0; k * t * 6], finite: vec![true; k] })
        }
    }

    /// The AR(1) perturbations have lag-1 autocorrelation β and standard deviation σ.
    #[test]
    fn correlated_noise_has_the_configured_correlation_and_spread() {
        let course = Course::builtin("straight", 6.0, 1.0).unwrap();
        for beta in [0.0, 0.8] {
            let mut cfg = config();
            cfg.noise_correlation = beta;
            cfg.omega_max = 100.0; // no clamping: the raw perturbations
            cfg.samples = 2000;
            let mut mppi = Mppi::new(&cfg, [3.0, 0.0]).unwrap();
            let rec = Recorder(Default::default());
            mppi.plan(&rec, &[0.0; 6], &course, 0.05).unwrap();
            let c = rec.0.borrow();
            let t = cfg.horizon;
            let w = |s: usize, j: usize| c[(s * t + j) * 2 + 1] as f64;
            let (mut var, mut lag, mut n) = (0.0, 0.0, 0.0);
            for s in 1..cfg.samples {
                for j in 1..t {
                    var += w(s, j).powi(2);
                    lag += w(s, j) * w(s, j - 1);
                    n += 1.0;
                }
            }
            let (sd, rho) = ((var / n).sqrt(), lag / var);
            assert!((sd - 0.5).abs() < 0.02, "β {beta}: σ of ω {sd}, configured 0.5");
            assert!((rho - beta).abs() < 0.03, "β {beta}: lag-1 correlation {rho}");
        }
        let mut bad = config();
        bad.noise_correlation = 1.0;
        assert!(Mppi::new(&bad, [0.0, 0.0]).err().unwrap().to_string().contains("noise_correlation"));
    }

    /// A plan ready `delay` steps later: the commands driven meanwhile are the current
    /// plan's next ones, the warm start is that plan shifted by `delay`, the current plan
    /// stays in force until the new one is installed, and `delay` 0 is [`Mppi::plan`]'s
    /// update.
    #[test]
    fn a_plan_ready_later_starts_after_the_commands_driven_meanwhile() {
        let course = Course::builtin("straight", 6.0, 1.0).unwrap();
        let cfg = config();
        let (t, delay) = (cfg.horizon, 3);
        let old: Vec<[f64; 2]> = (0..t).map(|j| [3.0 + 0.1 * j as f64, 0.01 * j as f64]).collect();
        let mut m = Mppi::new(&cfg, [0.0, 0.0]).unwrap();
        m.nominal = old.clone();
        assert_eq!(m.committed(delay), old[..delay]);
        let rec = Recorder(Default::default());
        let (_, new) = m.plan_ahead(&rec, &[0.0; 6], &course, 0.05, delay).unwrap();
        assert_eq!(m.nominal, old, "the current plan is still the one driven");
        let c = rec.0.borrow();
        assert_eq!(c.len(), cfg.samples * t * 2);
        // Sample 0 is the warm start itself: the old plan from step `delay` on.
        for j in 0..t {
            let u = old[(j + delay).min(t - 1)];
            assert_eq!([c[j * 2], c[j * 2 + 1]], [u[0] as f32, u[1] as f32], "warm start step {j}");
        }
        assert_eq!(new.len(), t);
        let mut late = Mppi::new(&cfg, [0.0, 0.0]).unwrap();
        late.install(new.clone(), 2);
        assert_eq!(late.next_cmd(), new[2], "installed 2 steps late: 2 steps along");
        // No delay: plan() is plan_ahead + install + the first command.
        let car = Unicycle { pose: [0.0, 1.0, 0.0, 0.0, 0.0, 0.0], dt: 0.05 };
        let (mut a, mut b) = (Mppi::new(&cfg, [2.0, 0.0]).unwrap(), Mppi::new(&cfg, [2.0, 0.0]).unwrap());
        let step = a.plan(&car, &car.pose.clone(), &course, 0.05).unwrap();
        let (_, nominal) = b.plan_ahead(&car, &car.pose.clone(), &course, 0.05, 0).unwrap();
        b.install(nominal, 0);
        assert_eq!((step.cmd, &a.nominal), (b.next_cmd(), &b.nominal));
    }
}
