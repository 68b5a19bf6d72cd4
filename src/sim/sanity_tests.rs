//! Physical sanity under straight-line commands: the damage signatures the
//! model must learn really are in the simulated motion.
use super::damage::{Corner, Health};
use super::driver::LowLevel;
use super::vehicle::{Inputs, Vehicle, VehicleConfig, PHYSICS_DT};

struct Run {
    poses: Vec<[f64; 6]>,
    speeds: Vec<f64>,
}

/// Drive straight at `v` for `secs` (heading 0, from rest), sampling every 50 ms.
fn straight(cfg: &VehicleConfig, h: &Health, v: f64, secs: f64) -> Run {
    let mut car = Vehicle::new(cfg, 0.0, 0.0, 0.0, 0.0, [0.0, 0.0]);
    car.apply_damage(h);
    for _ in 0..100 {
        car.step(Inputs::default()); // settle
    }
    let mut ll = LowLevel::new(cfg.wheelbase_m, cfg.max_steer_rad, 1.0);
    let mut run = Run { poses: vec![], speeds: vec![] };
    for _ in 0..(secs * 20.0) as usize {
        run.poses.push(car.pose());
        run.speeds.push(car.speed() as f64);
        for _ in 0..5 {
            let (th, st) = ll.control([v, 0.0], car.speed() as f64, PHYSICS_DT as f64);
            car.step(Inputs { throttle: th as f32, steer: st as f32 });
        }
    }
    run
}

fn cfg(id: &str) -> VehicleConfig {
    VehicleConfig::builtin(id).unwrap()
}

fn with(c: Corner, f: impl Fn(&mut super::damage::WheelHealth)) -> Health {
    let mut h = Health::default();
    f(&mut h.wheels[c.index()]);
    h
}

#[test]
fn healthy_car_keeps_heading_and_speed() {
    for (id, v) in [("train_4wd", 6.0), ("test_fwd", 6.0), ("scale_10th", 2.0)] {
        let r = straight(&cfg(id), &Health::default(), v, 10.0);
        let last = r.poses.last().unwrap();
        let err: f64 =
            r.speeds[100..].iter().map(|s| (s - v).abs()).sum::<f64>() / (r.speeds.len() - 100) as f64;
        eprintln!("{id}: final pose {last:?}, mean |speed error| after 5 s {err:.3} m/s");
        assert!(last[5].abs() < 0.02, "{id}: heading drifted {:.4} rad", last[5]);
        assert!(last[1].abs() < 0.5, "{id}: lateral drift {:.3} m", last[1]);
        assert!(err < 0.05 * v, "{id}: speed tracking error {err}");
    }
}

#[test]
fn puncture_pulls_toward_and_lowers_its_corner() {
    let c = cfg("train_4wd");
    let healthy = straight(&c, &Health::default(), 6.0, 8.0);
    for corner in [Corner::FrontLeft, Corner::FrontRight, Corner::RearLeft, Corner::RearRight] {
        let r = straight(&c, &with(corner, |w| w.puncture = 1.0), 6.0, 8.0);
        let last = r.poses.last().unwrap();
        let side = if corner.is_left() { 1.0 } else { -1.0 };
        let mid = &r.poses[20];
        eprintln!("{corner:?}: y {:.3} yaw {:.4} roll {:.4} pitch {:.4}", last[1], last[5], mid[3], mid[4]);
        // Drifts toward the flat side: left is +y in the body frame (heading 0).
        assert!(last[1] * side > 0.2, "{corner:?}: lateral drift {:.3} m toward the flat", last[1]);
        // That corner sits lower: a left corner down is negative roll... in ENU with body
        // y left, rolling about +x lifts the left side, so a low left side is roll < 0.
        assert!(mid[3] * side < -0.002, "{corner:?}: roll {:.4}", mid[3]);
        // Front low = nose down = positive pitch (about body y, pointing left).
        let front = if corner.is_front() { 1.0 } else { -1.0 };
        assert!(mid[4] * front > 0.001, "{corner:?}: pitch {:.4}", mid[4]);
        assert!(mid[2] < healthy.poses[20][2], "{corner:?}: the car sits lower");
    }
}

#[test]
fn broken_suspension_lowers_its_corner() {
    let c = cfg("test_fwd");
    let healthy = straight(&c, &Health::default(), 4.0, 3.0);
    let r = straight(&c, &with(Corner::RearRight, |w| w.suspension = 1.0), 4.0, 3.0);
    let (p, q) = (&r.poses[30], &healthy.poses[30]);
    eprintln!("broken RR suspension: z {:.4} vs {:.4}, roll {:.4}, pitch {:.4}", p[2], q[2], p[3], p[4]);
    assert!(p[2] < q[2] - 0.01, "sits lower");
    assert!(p[3] > 0.003, "right side low = positive roll: {:.4}", p[3]);
    assert!(p[4] < -0.001, "rear low = nose up = negative pitch: {:.4}", p[4]);
}

#[test]
fn broken_axle_on_4wd_reduces_acceleration() {
    let c = cfg("train_4wd");
    let healthy = straight(&c, &Health::default(), 9.0, 3.0);
    let broken = straight(&c, &with(Corner::FrontLeft, |w| w.axle_broken = true), 9.0, 3.0);
    let (a, b) = (healthy.speeds[30], broken.speeds[30]);
    eprintln!("speed after 1.5 s at full demand: healthy {a:.2} m/s, broken axle {b:.2} m/s");
    assert!(b < 0.8 * a, "broken axle accelerates less: {b} vs {a}");
}

/// Roll gradient of the healthy 4WD car in a steady turn (docs/data.md, "The simulator"): the
/// roll-torque fix must bring rapier's ~0.8 deg/g up to a car-like figure.
#[test]
fn steady_turn_roll_gradient_is_car_like() {
    let c = cfg("train_4wd");
    let mut car = Vehicle::new(&c, 0.0, 0.0, 0.0, 0.0, [0.0, 0.0]);
    let mut ll = LowLevel::new(c.wheelbase_m, c.max_steer_rad, 1.0);
    let (v, omega) = (8.0, 0.4);
    let mut samples = Vec::new();
    for k in 0..1500 {
        let (th, st) = ll.control([v, omega], car.speed() as f64, PHYSICS_DT as f64);
        car.step(Inputs { throttle: th as f32, steer: st as f32 });
        if k > 1000 {
            let t = car.twist();
            let lat_g = t[0] * t[5] / 9.81; // v · yaw rate
            samples.push((car.pose()[3].to_degrees(), lat_g));
        }
    }
    let roll = samples.iter().map(|s| s.0).sum::<f64>() / samples.len() as f64;
    let g = samples.iter().map(|s| s.1).sum::<f64>() / samples.len() as f64;
    let gradient = roll.abs() / g.abs();
    eprintln!("steady turn: {g:.3} g lateral, roll {roll:.2} deg -> {gradient:.1} deg/g");
    assert!(g > 0.2, "the car really turned: {g} g");
    // A left turn rolls the body to the right (outward): positive roll about +x.
    assert!(roll > 0.0, "roll outward: {roll}");
    assert!((3.0..15.0).contains(&gradient), "roll gradient {gradient} deg/g");
}

#[test]
fn watchdog_sees_a_car_on_its_side() {
    let c = cfg("train_4wd");
    let upright = Vehicle::new(&c, 0.0, 0.0, 0.3, 0.0, [0.0, 0.0]);
    assert!(!upright.rolled_over());
    let mut on_side = Vehicle::new(&c, 0.0, 0.0, 0.3, 1.0, [1.5, 0.0]);
    for _ in 0..300 {
        on_side.step(Inputs::default());
    }
    assert!(on_side.rolled_over(), "pose {:?}", on_side.pose());
}
