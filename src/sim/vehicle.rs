//! A ground vehicle on rapier3d's `DynamicRayCastVehicleController`, with what it lacks
//! for car-like behaviour (docs/data.md, "The simulator"): the roll torque that its fixed roll_influence of
//! 0.1 removes is added back, bump stops stiffen the last part of the travel, rolling
//! drag is applied as negative engine force (rapier skips rolling friction whenever an
//! engine force is set), tyre grip is car-like, FWD/RWD/4WD with open differentials,
//! Ackermann steering. Damage from `damage::Health` edits the wheel parameters.
//! World frame ENU (z up), body x forward, y left.
use super::damage::{Health, Onset, CORNERS};
use crate::data::schema::{Drivetrain, VehicleInfo};
use crate::error::{Error, Result};
use rapier3d::control::{DynamicRayCastVehicleController, WheelTuning};
use rapier3d::prelude::*;
use serde::Deserialize;
use std::path::Path;

/// Physics step: 10 ms (docs/data.md, "The simulator"), 5 per logged 20 Hz sample.
pub const PHYSICS_DT: f32 = 0.01;
const G: f32 = 9.81;

/// A vehicle's parameters (`configs/vehicles/*.toml`).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    pub id: String,
    pub mass_kg: f64,
    pub drivetrain: Drivetrain,
    pub wheelbase_m: f64,
    pub track_m: f64,
    pub wheel_radius_m: f64,
    pub body_height_m: f64,
    pub hardpoint_below_cg_m: f64,
    pub suspension_rest_m: f64,
    pub suspension_travel_m: f64,
    pub suspension_stiffness: f64,
    pub damping_compression: f64,
    pub damping_relaxation: f64,
    pub friction_slip: f64,
    pub side_friction_stiffness: f64,
    pub rolling_drag: f64,
    pub max_steer_rad: f64,
    pub max_accel_mps2: f64,
    pub max_brake_mps2: f64,
    pub roll_torque_fix: f64,
}

impl VehicleConfig {
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(Error::io(path, "cannot read the vehicle file"))?;
        toml::from_str(&text)
            .map_err(|e| Error::ConfigFile { file: path.display().to_string(), problem: e.to_string() })
    }

    /// `configs/vehicles/<id>.toml`, compiled in (the binary works outside the checkout).
    pub fn builtin(id: &str) -> Result<Self> {
        use crate::builtin::{find, names, VEHICLES};
        let Some(text) = find(&VEHICLES, id) else {
            return Err(Error::NotFound(format!("vehicle {id:?}: built in are {}", names(&VEHICLES))));
        };
        toml::from_str(text).map_err(|e| Error::ConfigFile {
            file: format!("configs/vehicles/{id}.toml"),
            problem: e.to_string(),
        })
    }

    pub fn info(&self) -> VehicleInfo {
        VehicleInfo {
            id: self.id.clone(),
            mass_kg: self.mass_kg,
            drivetrain: self.drivetrain,
            wheelbase_m: self.wheelbase_m,
            track_m: self.track_m,
        }
    }

    /// Static height of the centre of mass above flat ground.
    fn cg_height(&self) -> f64 {
        let sag = G as f64 / (4.0 * self.suspension_stiffness);
        self.hardpoint_below_cg_m + self.suspension_rest_m - sag + self.wheel_radius_m
    }
}

/// Share of the drive force a healthy wheel gets (open differentials).
fn drive_share(drive: Drivetrain, front: bool) -> f32 {
    match (drive, front) {
        (Drivetrain::Awd, _) => 0.25,
        (Drivetrain::Fwd, true) | (Drivetrain::Rwd, false) => 0.5,
        _ => 0.0,
    }
}

/// Per-wheel parameters after damage, and the drive share of each wheel.
#[derive(Clone, Copy, Debug)]
struct WheelState {
    drive_share: f32,
    rolling_drag: f32,
    toe: f32,
    bump_zone: f32,
}

/// Driver inputs: throttle in [-1, 1] (negative brakes), front-wheel steer angle (rad,
/// positive = left), as the low-level controller computes them.
#[derive(Clone, Copy, Debug, Default)]
pub struct Inputs {
    pub throttle: f32,
    pub steer: f32,
}

pub struct Vehicle {
    pub cfg: VehicleConfig,
    world: PhysicsWorld,
    ctl: DynamicRayCastVehicleController,
    chassis: RigidBodyHandle,
    wheels: [WheelState; 4],
    /// Steering pull toward a flat tyre (rad, added to both front wheels).
    pull: f32,
    /// Damage on its way in: (final health, its onset, physics steps since it struck).
    striking: Option<(Health, Onset, u32)>,
    pub last: Inputs,
}

/// A copy that steps exactly as the original (an oracle planner rolls candidate
/// commands out on copies). rapier's `PhysicsWorld` is not `Clone` as a whole: its
/// state is (bodies, colliders, islands, broad and narrow phase with their contact
/// caches, joints); its pipelines and CCD solver are per-step workspaces, made fresh.
impl Clone for Vehicle {
    fn clone(&self) -> Self {
        let w = &self.world;
        let world = PhysicsWorld {
            gravity: w.gravity,
            integration_parameters: w.integration_parameters,
            islands: w.islands.clone(),
            broad_phase: w.broad_phase.clone(),
            narrow_phase: w.narrow_phase.clone(),
            bodies: w.bodies.clone(),
            colliders: w.colliders.clone(),
            impulse_joints: w.impulse_joints.clone(),
            multibody_joints: w.multibody_joints.clone(),
            soft_bodies: w.soft_bodies.clone(),
            ..PhysicsWorld::default()
        };
        Self {
            cfg: self.cfg.clone(),
            world,
            ctl: self.ctl.clone(),
            chassis: self.chassis,
            wheels: self.wheels,
            pull: self.pull,
            striking: self.striking.clone(),
            last: self.last,
        }
    }
}

impl Vehicle {
    /// A healthy vehicle resting at `(x, y)` with heading `yaw`, `drop` metres above its
    /// ride height with an initial (roll, pitch) tilt.
    pub fn new(cfg: &VehicleConfig, x: f32, y: f32, yaw: f32, drop: f32, tilt: [f32; 2]) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -G);
        world.integration_parameters.dt = PHYSICS_DT;
        let ground = ColliderBuilder::cuboid(5000.0, 5000.0, 1.0).translation(Vector::new(0.0, 0.0, -1.0));
        world.insert_collider(ground, None);

        let (l, t, h) = (cfg.wheelbase_m as f32, cfg.track_m as f32, cfg.body_height_m as f32);
        let rot = glam::Quat::from_euler(glam::EulerRot::ZYX, yaw, tilt[1], tilt[0]);
        let body = RigidBodyBuilder::dynamic()
            .translation(Vector::new(x, y, cfg.cg_height() as f32 + drop))
            .rotation(rot.to_scaled_axis())
            .can_sleep(false);
        // A box of the car's footprint: its inertia is a car's (roll ~ m(w²+h²)/12 …).
        let collider = ColliderBuilder::cuboid((l + 1.0) / 2.0, (t + 0.2) / 2.0, h / 2.0)
            .mass(cfg.mass_kg as f32)
            .friction(0.8);
        let (chassis, _) = world.insert(body, collider);

        let tuning = WheelTuning {
            suspension_stiffness: cfg.suspension_stiffness as f32,
            suspension_compression: cfg.damping_compression as f32,
            suspension_damping: cfg.damping_relaxation as f32,
            max_suspension_travel: cfg.suspension_travel_m as f32,
            side_friction_stiffness: cfg.side_friction_stiffness as f32,
            friction_slip: cfg.friction_slip as f32,
            max_suspension_force: (cfg.mass_kg * 4.0 * G as f64) as f32,
        };
        let mut ctl = DynamicRayCastVehicleController::new(chassis);
        ctl.index_up_axis = 2;
        ctl.index_forward_axis = 0;
        let z = -(cfg.hardpoint_below_cg_m as f32);
        for c in CORNERS {
            let px = if c.is_front() { l / 2.0 } else { -l / 2.0 };
            let py = if c.is_left() { t / 2.0 } else { -t / 2.0 };
            // Axle −y: rapier rolls along normal × axle, which is then +x (forward).
            ctl.add_wheel(
                Vector::new(px, py, z),
                -Vector::Z,
                -Vector::Y,
                cfg.suspension_rest_m as f32,
                cfg.wheel_radius_m as f32,
                &tuning,
            );
        }
        let bump_zone = (0.05f32).min(0.25 * cfg.suspension_travel_m as f32);
        let wheels = CORNERS.map(|c| WheelState {
            drive_share: drive_share(cfg.drivetrain, c.is_front()),
            rolling_drag: cfg.rolling_drag as f32,
            toe: 0.0,
            bump_zone,
        });
        Self {
            cfg: cfg.clone(),
            world,
            ctl,
            chassis,
            wheels,
            pull: 0.0,
            striking: None,
            last: Inputs::default(),
        }
    }

    /// Set the wheels to health `h` (docs/data.md, "Damage classes"), from the healthy
    /// parameters each time: applying a state twice, or a ramp of states, is exact.
    pub fn apply_damage(&mut self, h: &Health) {
        let cfg = &self.cfg;
        self.pull = 0.0;
        for (i, c) in CORNERS.iter().enumerate() {
            self.wheels[i].drive_share = drive_share(cfg.drivetrain, c.is_front());
        }
        for (i, c) in CORNERS.iter().enumerate() {
            let d = h.wheel(*c);
            let (p, s) = (d.puncture as f32, d.suspension as f32);
            let w = &mut self.ctl.wheels_mut()[i];
            let st = &mut self.wheels[i];
            w.radius = cfg.wheel_radius_m as f32 * (1.0 - 0.25 * p);
            w.friction_slip = cfg.friction_slip as f32 * (1.0 - 0.45 * p);
            w.side_friction_stiffness = cfg.side_friction_stiffness as f32 * (1.0 - 0.5 * p);
            // A flat tyre is also a softer spring, and it drags.
            let soft = 1.0 - 0.3 * p;
            w.suspension_rest_length = cfg.suspension_rest_m as f32 * (1.0 - 0.35 * s);
            w.suspension_stiffness = cfg.suspension_stiffness as f32 * (1.0 - 0.6 * s) * soft;
            w.damping_compression = cfg.damping_compression as f32 * (1.0 - 0.8 * s);
            w.damping_relaxation = cfg.damping_relaxation as f32 * (1.0 - 0.8 * s);
            st.rolling_drag = cfg.rolling_drag as f32 + 0.12 * p;
            st.toe = d.toe_rad as f32;
            if d.removed {
                // The hub scrapes along the ground: small radius, poor grip, heavy drag.
                w.radius = cfg.wheel_radius_m as f32 * 0.3;
                w.friction_slip = cfg.friction_slip as f32 * 0.5;
                w.side_friction_stiffness = cfg.side_friction_stiffness as f32 * 0.5;
                st.rolling_drag = 0.5;
            }
            if d.axle_broken || d.removed {
                // Open differential: a free-spinning side takes all the torque away from
                // its partner too, so the whole axle loses drive.
                let partner = i ^ 1;
                self.wheels[i].drive_share = 0.0;
                self.wheels[partner].drive_share = 0.0;
            }
            // Pull toward a flat tyre's side (docs/data.md, "The simulator"): positive steer is left.
            let side = if c.is_left() { 1.0 } else { -1.0 };
            self.pull += 0.012 * p * side;
        }
    }

    /// Damage `h` begins to strike now and arrives over `o`'s transition times, one
    /// physics step at a time (the car keeps its momentum: only wheel parameters change).
    pub fn strike(&mut self, h: &Health, o: &Onset) {
        self.striking = Some((h.clone(), *o, 0));
    }

    /// One 10 ms physics step under `inp`.
    pub fn step(&mut self, inp: Inputs) {
        self.last = inp;
        if let Some((h, o, n)) = self.striking.take() {
            // The state at the end of this step: a zero-length transition lands at once.
            let since = (n + 1) as f64 * PHYSICS_DT as f64;
            self.apply_damage(&h.at(since, &o));
            if since < o.transient_s() {
                self.striking = Some((h, o, n + 1));
            }
        }
        let (mass, v_fwd, up, com) = {
            let b = &self.world.bodies[self.chassis];
            let fwd = b.position().rotation * Vector::X;
            (b.mass(), fwd.dot(b.linvel()), b.position().rotation * Vector::Z, b.center_of_mass())
        };
        let cfg = &self.cfg;
        // Ackermann: the inner front wheel steers more, both about one turn centre.
        let (l, t) = (cfg.wheelbase_m as f32, cfg.track_m as f32);
        let delta = (inp.steer + self.pull).clamp(-cfg.max_steer_rad as f32, cfg.max_steer_rad as f32);
        let (dl, dr) = if delta.abs() < 1e-4 {
            (delta, delta)
        } else {
            let r = l / delta.tan();
            ((l / (r - t / 2.0)).atan(), (l / (r + t / 2.0)).atan())
        };
        let drive = inp.throttle.max(0.0) * mass * cfg.max_accel_mps2 as f32;
        let braking = (-inp.throttle).max(0.0) * mass * cfg.max_brake_mps2 as f32;
        for (i, c) in CORNERS.iter().enumerate() {
            let st = self.wheels[i];
            let w = &mut self.ctl.wheels_mut()[i];
            let steer = if c.is_front() {
                if c.is_left() {
                    dl
                } else {
                    dr
                }
            } else {
                0.0
            };
            w.steering = steer + st.toe;
            let normal = w.wheel_suspension_force;
            let drag = st.rolling_drag * normal * v_fwd.signum() * (v_fwd.abs() / 0.3).min(1.0);
            let brake = braking / 4.0 * v_fwd.signum() * (v_fwd.abs() / 0.3).min(1.0);
            w.engine_force = drive * st.drive_share - drag - brake;
            // At a standstill, hold with rapier's brake instead of pushing backwards.
            w.brake = if v_fwd.abs() < 0.05 && drive == 0.0 { 0.5 * mass * PHYSICS_DT } else { 0.0 };
            if w.brake > 0.0 {
                w.engine_force = 0.0;
            }
        }
        let q = self.world.broad_phase.as_query_pipeline_mut(
            self.world.narrow_phase.query_dispatcher(),
            &mut self.world.bodies,
            &mut self.world.colliders,
            QueryFilter::exclude_dynamic().exclude_rigid_body(self.chassis),
        );
        self.ctl.update_vehicle(PHYSICS_DT, q);
        self.fix_roll_and_bump(mass, up, com);
        self.world.step();
    }

    /// Add back the roll torque rapier's roll_influence (0.1) removed from each side
    /// impulse, and the bump-stop force in the last part of the travel.
    fn fix_roll_and_bump(&mut self, mass: f32, up: Vector, com: Vector) {
        let fix = self.cfg.roll_torque_fix as f32;
        let travel = self.cfg.suspension_travel_m as f32;
        let mut torque = Vector::ZERO;
        let mut impulses = Vec::new();
        for (i, w) in self.ctl.wheels().iter().enumerate() {
            let info = w.raycast_info();
            if !info.is_in_contact {
                continue;
            }
            let n = info.contact_normal_ws;
            if w.side_impulse != 0.0 {
                let axle = w.axle();
                let a = (axle - n * axle.dot(n)).normalize_or_zero();
                let h = up.dot(info.contact_point_ws - com);
                torque += (up * (h * fix)).cross(a * w.side_impulse);
            }
            let compression = w.suspension_rest_length - info.suspension_length;
            let into_stop = compression - (travel - self.wheels[i].bump_zone);
            if into_stop > 0.0 {
                // Stiff enough to carry twice a corner's static load at full travel.
                let k = 2.0 * G / 4.0 / self.wheels[i].bump_zone;
                impulses.push((n * (k * into_stop * mass * PHYSICS_DT), info.contact_point_ws));
            }
        }
        let b = &mut self.world.bodies[self.chassis];
        b.apply_torque_impulse(torque, true);
        for (j, p) in impulses {
            b.apply_impulse_at_point(j, p, true);
        }
    }

    /// `[x, y, z, roll, pitch, yaw]` of the centre of mass.
    pub fn pose(&self) -> [f64; 6] {
        let b = &self.world.bodies[self.chassis];
        let p = b.center_of_mass();
        let q = b.position().rotation;
        let r =
            glam::DMat3::from_quat(glam::DQuat::from_xyzw(q.x as f64, q.y as f64, q.z as f64, q.w as f64));
        let (roll, pitch, yaw) = crate::data::pose::euler(&r);
        [p.x as f64, p.y as f64, p.z as f64, roll, pitch, yaw]
    }

    /// Body-frame `[vx, vy, vz, wx, wy, wz]`.
    pub fn twist(&self) -> [f64; 6] {
        let b = &self.world.bodies[self.chassis];
        let inv = b.position().rotation.inverse();
        let (v, w) = (inv * b.linvel(), inv * b.angvel());
        [v.x, v.y, v.z, w.x, w.y, w.z].map(|x| x as f64)
    }

    /// Forward speed (m/s, negative when reversing).
    pub fn speed(&self) -> f32 {
        let b = &self.world.bodies[self.chassis];
        (b.position().rotation * Vector::X).dot(b.linvel())
    }

    /// True once the car is on its side or roof (the rollover watchdog).
    pub fn rolled_over(&self) -> bool {
        let b = &self.world.bodies[self.chassis];
        (b.position().rotation * Vector::Z).z < 0.5 // tilted past 60°
    }
}
