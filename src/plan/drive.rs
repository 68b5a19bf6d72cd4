//! Closed-loop driving in the simulator: a damaged car follows a reference
//! course under MPPI whose dynamics is a learned model. Protocol, the same for every
//! model: the first `warmup_s` are driven by a pure-pursuit path follower (it fills
//! the model's H-row history), then MPPI replans at `replan_hz`; simulated time stands
//! still while the planner thinks (so the comparison is about the model, and planning
//! latency is reported beside it), or runs on in real time (`super::realtime`); the
//! episode ends on completion, a rollover, leaving the road (> `off_road_m` from the
//! course) or the time limit.
use super::course::Course;
pub use super::drive_config::{DriveConfig, DriveFile};
use super::drive_onset::Announce;
use super::mppi::{Dynamics, Mppi};
use super::realtime::Latency;
use super::rollout::{history_from_poses, PlanState, Rollouts};
use crate::data::pose::Pose;
use crate::data::schema::DamageClass;
use crate::data::RATE_HZ;
use crate::deploy::Predictor;
use crate::error::{Error, Result};
use crate::sim::car::SimCar;
use crate::sim::damage::Health;
use serde::Serialize;
use std::time::Instant;

/// A learned model as MPPI's dynamics from one state.
pub struct Learned<'a> {
    pub predictor: &'a Predictor,
    pub state: PlanState,
    pub z: Option<&'a [f32]>,
}

impl Dynamics for Learned<'_> {
    fn rollouts(&self, cmds: &[f32], k: usize, t: usize) -> Result<Rollouts> {
        self.predictor.rollouts(&self.state, cmds, k, t, self.z)
    }
}

/// The simulator itself as MPPI's dynamics (the ceiling): each sample drives a copy of
/// the car, damage and controller state included.
pub struct Oracle<'a> {
    pub car: &'a SimCar,
}

impl Dynamics for Oracle<'_> {
    fn rollouts(&self, cmds: &[f32], k: usize, t: usize) -> Result<Rollouts> {
        use rayon::prelude::*;
        let per: Vec<Vec<f32>> = (0..k)
            .into_par_iter()
            .map(|s| {
                let mut car = self.car.clone();
                let mut out = Vec::with_capacity(t * 6);
                for j in 0..t {
                    let i = (s * t + j) * 2;
                    let q = car.step([cmds[i] as f64, cmds[i + 1] as f64]);
                    out.extend(q.iter().map(|&x| x as f32));
                }
                out
            })
            .collect();
        Ok(Rollouts { k, t, poses: per.concat(), finite: vec![true; k] })
    }
}

/// What plans: a learned model (with the z_x it is told, if it reads one, and the one
/// it is told once a mid-course onset is announced), or the simulator.
#[derive(Clone, Copy)]
pub enum Planner<'a> {
    Learned { predictor: &'a Predictor, z: Option<&'a [f32]>, z_announced: Option<&'a [f32]> },
    Oracle,
}

/// How one episode went.
#[derive(Clone, Debug, Serialize)]
pub struct Episode {
    pub model: String,
    pub course: String,
    pub class: DamageClass,
    pub draw: usize,
    pub description: String,
    /// Cross-track error (m) over the MPPI part, mean and max.
    pub mean_cte: f64,
    pub max_cte: f64,
    /// |speed − course speed| (m/s), mean over the MPPI part.
    pub mean_speed_err: f64,
    /// |Δω| between consecutive commands (rad/s per step), mean: steering chatter.
    pub mean_steer_rate: f64,
    pub completed: bool,
    pub rolled_over: bool,
    pub left_road: bool,
    /// Simulated seconds until the episode ended.
    pub time_s: f64,
    /// Wall time of one planning call (ms): mean, median, 99th percentile.
    pub plan_ms: f64,
    pub plan_ms_p50: f64,
    pub plan_ms_p99: f64,
    /// In real time: the latency each planning call took in simulated time (ms; the
    /// fixed one, or the measured mean); absent: time stood still while it planned.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_ms: Option<f64>,
    /// Planning calls that ran past the replanning period (delaying the next one).
    pub late_plans: usize,
    /// When a mid-course onset struck (simulated s), and the cross-track error (m) over
    /// the seconds after it (`[drive.onset] window_s`), mean and max.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub onset_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub post_mean_cte: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub post_max_cte: Option<f64>,
    /// Driven x-y path (for the figure), one point per step.
    #[serde(skip)]
    pub path: Vec<[f32; 2]>,
    /// Every planning call's wall time (ms).
    #[serde(skip)]
    pub plan_ms_all: Vec<f64>,
}

impl Episode {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        model: String,
        course: &str,
        class: DamageClass,
        draw: usize,
        description: Option<String>,
        st: EpisodeStats,
        path: Vec<[f32; 2]>,
        latency: Latency,
    ) -> Self {
        let n = st.n.max(1) as f64;
        let plan_ms = st.plan_ms_all.iter().sum::<f64>() / st.plan_ms_all.len().max(1) as f64;
        Episode {
            model,
            course: course.into(),
            class,
            draw,
            description: description.unwrap_or_default(),
            mean_cte: st.cte_sum / n,
            max_cte: st.cte_max,
            mean_speed_err: st.speed_err_sum / n,
            mean_steer_rate: st.steer_rate_sum / n,
            completed: st.completed,
            rolled_over: st.rolled_over,
            left_road: st.left_road,
            time_s: st.time_s,
            plan_ms,
            plan_ms_p50: super::realtime::quantile(&st.plan_ms_all, 0.5),
            plan_ms_p99: super::realtime::quantile(&st.plan_ms_all, 0.99),
            latency_ms: latency.reported_ms(plan_ms),
            late_plans: st.late_plans,
            onset_s: st.onset_step.map(|k| k as f64 / RATE_HZ),
            post_mean_cte: st.onset_step.map(|_| st.post_cte_sum / st.post_n.max(1) as f64),
            post_max_cte: st.onset_step.map(|_| st.post_cte_max),
            path,
            plan_ms_all: st.plan_ms_all,
        }
    }
}

/// Pure pursuit toward the course point `lookahead` metres ahead of the nearest one.
fn pursuit(course: &Course, pose: &Pose, speed: f64) -> [f64; 2] {
    let (_, at) = course.nearest(pose[0], pose[1]);
    let lookahead = (0.8 * speed).max(4.0);
    let target = course.point_at(at + lookahead);
    let (dx, dy) = (target[0] - pose[0], target[1] - pose[1]);
    let alpha = dy.atan2(dx) - pose[5];
    let alpha = crate::data::pose::wrap_angle(alpha);
    [speed, 2.0 * speed * alpha.sin() / lookahead]
}

/// The model's history and the pose once the car has driven `committed` from the last
/// of `poses`, those steps as the model predicts them (none: the history as driven).
/// A prediction that goes non-finite falls back to planning from now.
fn history_ahead(
    predictor: &Predictor,
    poses: &[Pose],
    cmds: &[[f64; 2]],
    committed: &[[f64; 2]],
    z: Option<&[f32]>,
) -> Result<(Vec<f32>, Pose)> {
    let h = predictor.history();
    let (mut ps, mut cs) = (poses[poses.len() - h - 1..].to_vec(), cmds[cmds.len() - h..].to_vec());
    let now = *ps.last().unwrap_or(&[0.0; 6]);
    if !committed.is_empty() {
        let state = PlanState { history: history_from_poses(&ps, &cs)?, pose: now };
        let flat: Vec<f32> = committed.iter().flat_map(|u| [u[0] as f32, u[1] as f32]).collect();
        let r = predictor.rollouts(&state, &flat, 1, committed.len(), z)?;
        if r.finite[0] {
            ps.extend((0..committed.len()).map(|j| std::array::from_fn(|c| r.pose(0, j)[c] as f64)));
            cs.extend_from_slice(committed);
        } else {
            log::warn!(
                "the prediction of the commands driven while planning went non-finite; planning from now"
            );
        }
    }
    let at = *ps.last().unwrap_or(&now);
    Ok((history_from_poses(&ps[ps.len() - h - 1..], &cs[cs.len() - h..])?, at))
}

/// How far along `course` the warm-up leaves the car: pure pursuit on the healthy car
/// for `warmup_s`, the same for every planner (a mid-course onset must strike later).
pub fn warmup_end_m(d: &DriveConfig, car_cfg: &crate::sim::vehicle::VehicleConfig, course: &Course) -> f64 {
    let mut car = SimCar::new(car_cfg, &Health::default(), 0.0);
    let mut pose = car.pose();
    for _ in 0..(d.warmup_s * RATE_HZ).round() as usize {
        pose = car.step(pursuit(course, &pose, course.speed));
    }
    course.nearest(pose[0], pose[1]).1
}

/// Drive one episode of `course` with `health` under MPPI over `planner`, for at most
/// `limit_s` simulated seconds (warm-up included): completion is reaching the end by then.
/// With `onset` the car starts healthy and `health` strikes mid-course; `latency` says
/// whether simulated time runs on while the planner thinks.
#[allow(clippy::too_many_arguments)]
pub fn episode(
    f: &DriveFile,
    car_cfg: &crate::sim::vehicle::VehicleConfig,
    course: &Course,
    health: &Health,
    planner: Planner,
    limit_s: f64,
    onset: Option<&super::drive_onset::EpisodeOnset>,
    latency: Latency,
) -> Result<(Vec<[f32; 2]>, EpisodeStats)> {
    let d = &f.drive;
    let h = match planner {
        Planner::Learned { predictor, .. } => predictor.history(),
        Planner::Oracle => 0,
    };
    let dt = 1.0 / RATE_HZ;
    let warmup = (d.warmup_s * RATE_HZ).round() as usize;
    if warmup < h {
        return Err(Error::Config {
            field: "[drive] warmup_s".into(),
            value: d.warmup_s.to_string(),
            allowed: format!(">= {} s: the model needs H = {h} rows of history", h as f64 / RATE_HZ),
        });
    }
    let healthy = Health::default();
    let mut car = SimCar::new(car_cfg, if onset.is_some() { &healthy } else { health }, 0.0);
    let cold = d.cold_start;
    let window_steps = onset.map_or(super::drive_onset::COLD_WINDOW_STEPS, |o| o.window_steps);
    let mut progress = 0.0; // arc length reached (m)
    let mut poses = vec![car.pose()];
    let mut cmds: Vec<[f64; 2]> = vec![];
    let mut mppi = Mppi::new(&f.mppi, [course.speed, 0.0])?;
    let every = (RATE_HZ / d.replan_hz).round() as usize;
    let limit = (limit_s * RATE_HZ).round() as usize;
    let mut st = EpisodeStats::default();
    let mut path = vec![];
    // A plan being computed: driven from step `ready`, planned to start at `start`.
    let mut pending: Option<(usize, usize, Vec<[f64; 2]>)> = None;
    let mut next_plan = warmup;
    // Measured latency: each call's prefix assumes the previous call's latency.
    let mut expected = latency.steps(0.0, dt);
    for step in 0..limit {
        let pose = *poses.last().unwrap_or(&[0.0; 6]);
        if let Some(o) = onset.filter(|o| st.onset_step.is_none() && progress >= o.at_m) {
            car.strike(health, &o.transition);
            st.onset_step = Some(step);
        }
        if cold && step == warmup {
            st.onset_step = Some(step); // the event of a cold start: MPPI drives off
        }
        // What the planner is told: the announced sentence once the monitor has spoken
        // (after the strike, or ahead of it at an arc length).
        if let Some(o) = onset.filter(|_| st.announce_step.is_none()) {
            let spoken = match o.announce {
                Announce::After(n) => st.onset_step.is_some_and(|s| step >= s + n),
                Announce::AheadAt(m) => progress >= m,
            };
            if spoken {
                st.announce_step = Some(step);
            }
        }
        let announced = st.announce_step.is_some();
        let cmd = if step < warmup {
            match cold {
                true => [0.0, 0.0],
                false => pursuit(course, &pose, course.speed),
            }
        } else {
            if let Some((_, start, nominal)) = pending.take_if(|p| p.0 <= step) {
                mppi.install(nominal, step - start);
            }
            if step >= next_plan && pending.is_none() {
                let delay = expected;
                let t0 = Instant::now();
                // Planned from where the car will be when the plan is ready: after the
                // commands it drives meanwhile, as the planner's model predicts them.
                let committed = mppi.committed(delay);
                let (planned, nominal) = match planner {
                    Planner::Learned { predictor, z, z_announced } => {
                        let z = if announced { z_announced.or(z) } else { z };
                        let (history, at) = history_ahead(predictor, &poses, &cmds, &committed, z)?;
                        let state = PlanState { history, pose: at };
                        mppi.plan_ahead(&Learned { predictor, state, z }, &at, course, dt, delay)?
                    }
                    Planner::Oracle => {
                        let mut ahead = car.clone();
                        for u in &committed {
                            ahead.step(*u);
                        }
                        mppi.plan_ahead(&Oracle { car: &ahead }, &ahead.pose(), course, dt, delay)?
                    }
                };
                let wall = t0.elapsed().as_secs_f64();
                st.plan_ms_all.push(wall * 1e3);
                let took = latency.steps(wall, dt);
                if latency == Latency::Measured {
                    expected = took;
                }
                st.late_plans += usize::from(took > every);
                log::trace!(
                    "t {:5.2} s  at {:5.1} m  cte {:.2}  speed {:.2}  cmd [{:.2}, {:+.2}]  plan expects {:.2} m/s  cost {:.1}  void {}  ready in {took} steps",
                    step as f64 * dt,
                    course.nearest(pose[0], pose[1]).1,
                    course.distance(pose[0], pose[1]),
                    car.speed(),
                    planned.cmd[0],
                    planned.cmd[1],
                    planned.best_speed,
                    planned.best_cost,
                    planned.void_samples
                );
                // Driven from when it is ready (never before the step it was planned from).
                let ready = step + took.max(delay);
                if ready == step {
                    mppi.install(nominal, 0);
                } else {
                    pending = Some((ready, step + delay, nominal));
                }
                // One planner: the next call starts a period later, or when this one is done.
                next_plan = step + every.max(took);
            }
            mppi.next_cmd()
        };
        let next = car.step(cmd);
        cmds.push(cmd);
        poses.push(next);
        path.push([next[0] as f32, next[1] as f32]);
        let (cte, at) = course.nearest(next[0], next[1]);
        progress = at;
        st.time_s = (step + 1) as f64 * dt;
        if let Some(k) = st.onset_step {
            if step < k + window_steps {
                st.post_cte_sum += cte;
                st.post_cte_max = st.post_cte_max.max(cte);
                st.post_n += 1;
            }
        }
        if step >= warmup {
            st.cte_sum += cte;
            st.cte_max = st.cte_max.max(cte);
            st.speed_err_sum += (car.speed() - course.speed).abs();
            if let [.., a, b] = cmds[..] {
                st.steer_rate_sum += (b[1] - a[1]).abs();
            }
            st.n += 1;
        }
        if car.rolled_over() {
            st.rolled_over = true;
            break;
        }
        if cte > d.off_road_m {
            st.left_road = true;
            break;
        }
        if at >= course.length() - 1.0 {
            st.completed = true;
            break;
        }
    }
    Ok((path, st))
}

#[derive(Clone, Debug, Default)]
pub struct EpisodeStats {
    pub cte_sum: f64,
    pub cte_max: f64,
    pub speed_err_sum: f64,
    /// Σ |Δω| between consecutive commands (rad/s).
    pub steer_rate_sum: f64,
    pub n: usize,
    pub completed: bool,
    pub rolled_over: bool,
    pub left_road: bool,
    pub time_s: f64,
    /// Every planning call's wall time (ms).
    pub plan_ms_all: Vec<f64>,
    /// Calls that ran past the replanning period.
    pub late_plans: usize,
    /// The step at whose start a mid-course onset struck (a cold start: MPPI's first).
    pub onset_step: Option<usize>,
    /// The step from which the planner was told the damaged sentence.
    pub announce_step: Option<usize>,
    pub post_cte_sum: f64,
    pub post_cte_max: f64,
    pub post_n: usize,
}
