//! Damage that strikes mid-drive (docs/data.md, "Damage onset"): nothing changes before
//! t₀, and once the transient is over the car drives as the always-damaged car.
use super::damage::{draw, draw_onset, Health, Onset};
use super::driver::LowLevel;
use super::trial::{run, TrialSpec};
use super::vehicle::{Inputs, Vehicle, VehicleConfig, PHYSICS_DT};
use crate::data::schema::DamageClass;
use crate::rng::SplitMix64;

const DAMAGED: [DamageClass; 5] = [
    DamageClass::TirePuncture,
    DamageClass::TireSuspension,
    DamageClass::MultiTireSuspension,
    DamageClass::BrokenAxle,
    DamageClass::Fall,
];

fn spec(health: Health, onset: Option<Onset>) -> TrialSpec {
    TrialSpec { trial_id: "t".into(), health, seed: 41, duration_s: 12.0, onset }
}

#[test]
fn before_the_onset_a_trial_is_the_healthy_cars_bit_for_bit() {
    let cfg = VehicleConfig::builtin("test_fwd").unwrap();
    let (healthy, _) = run(&cfg, &spec(Health::default(), None));
    let mut rng = SplitMix64(5);
    for class in DAMAGED {
        let h = draw(class, cfg.drivetrain, &mut rng);
        let o = draw_onset(&h, (4.0, 6.0), 20.0, &mut rng);
        let (steps, _) = run(&cfg, &spec(h.clone(), Some(o)));
        let k0 = (o.onset_s * 20.0).round() as usize;
        // Pose k0 is sampled before the damage strikes; the step after it is damaged.
        for k in 0..=k0 {
            assert_eq!(steps[k].pose, healthy[k].pose, "{class:?}: step {k} of {k0}");
            assert_eq!(steps[k].twist, healthy[k].twist, "{class:?}: step {k}");
        }
        let cmds = |s: &[crate::data::schema::Step]| s.iter().map(|s| s.cmd).collect::<Vec<_>>();
        let n = steps.len().min(healthy.len());
        assert_eq!(cmds(&steps[..n]), cmds(&healthy[..n]), "{class:?}: the driver's commands");
        let after = (k0 + 1..n).any(|k| steps[k].pose != healthy[k].pose);
        assert!(after, "{class:?}: the damage changes the motion after t₀");
    }
}

/// (speed m/s, yaw rate rad/s, height of the centre of mass m), means over the last
/// 2 s of a steady turn held for `secs`, with damage `from_start` before it begins or
/// struck at 3 s.
fn steady(cfg: &VehicleConfig, from_start: &Health, strike: Option<(&Health, Onset)>, secs: f64) -> [f64; 3] {
    let mut car = Vehicle::new(cfg, 0.0, 0.0, 0.0, 0.0, [0.0, 0.0]);
    car.apply_damage(from_start);
    for _ in 0..100 {
        car.step(Inputs::default()); // settle on the wheels
    }
    let mut ll = LowLevel::new(cfg.wheelbase_m, cfg.max_steer_rad, 1.0);
    let n = (secs / PHYSICS_DT as f64) as usize;
    let mut sum = [0.0; 3];
    let mut count = 0.0;
    for k in 0..n {
        if k == 300 {
            if let Some((h, o)) = strike {
                car.strike(h, &o);
            }
        }
        let (th, st) = ll.control([6.0, 0.25], car.speed() as f64, PHYSICS_DT as f64);
        car.step(Inputs { throttle: th as f32, steer: st as f32 });
        if k >= n - 200 {
            let (pose, tw) = (car.pose(), car.twist());
            for (s, x) in sum.iter_mut().zip([car.speed() as f64, tw[5], pose[2]]) {
                *s += x;
            }
            count += 1.0;
        }
    }
    sum.map(|s| s / count)
}

#[test]
fn after_the_transient_the_car_drives_as_the_always_damaged_car() {
    let cfg = VehicleConfig::builtin("test_fwd").unwrap();
    let healthy = steady(&cfg, &Health::default(), None, 12.0);
    let mut rng = SplitMix64(12);
    for class in DAMAGED {
        let h = draw(class, cfg.drivetrain, &mut rng);
        let o = Onset { onset_s: 3.0, deflate_s: 1.0, collapse_s: 0.3 };
        let always = steady(&cfg, &h, None, 12.0);
        let struck = steady(&cfg, &Health::default(), Some((&h, o)), 12.0);
        eprintln!(
            "{class:?}: healthy {healthy:.4?}, always damaged {always:.4?}, struck at 3 s {struck:.4?}"
        );
        assert!((struck[0] - always[0]).abs() < 0.01 * always[0], "{class:?}: steady speed");
        assert!((struck[1] - always[1]).abs() < 0.02 * always[1].abs() + 1e-3, "{class:?}: yaw rate");
        assert!((struck[2] - always[2]).abs() < 2e-3, "{class:?}: ride height");
        // The damage shows: the car sits lower, or turns differently, than a healthy one.
        let lower = healthy[2] - struck[2];
        let turn = (healthy[1] - struck[1]).abs();
        assert!(lower > 5e-3 || turn > 5e-3, "{class:?}: no physical effect (dz {lower:.4}, dyaw {turn:.4})");
    }
}

#[test]
fn a_puncture_deflates_over_its_time_and_a_shaft_snaps_at_once() {
    let mut h = Health::default();
    h.wheels[0].puncture = 0.8;
    h.wheels[1].suspension = 0.6;
    h.wheels[2].axle_broken = true;
    h.wheels[2].toe_rad = 0.02;
    let o = Onset { onset_s: 5.0, deflate_s: 0.5, collapse_s: 0.2 };
    let mid = h.at(0.25, &o);
    assert!((mid.wheels[0].puncture - 0.4).abs() < 1e-12, "half deflated half-way");
    assert_eq!(mid.wheels[1].suspension, 0.6, "collapsed after 0.2 s");
    assert!(mid.wheels[2].axle_broken && mid.wheels[2].toe_rad == 0.02, "a snap is instant");
    assert_eq!(h.at(0.5, &o), h);
    assert!(o.check(20.0).is_ok());
    assert!(Onset { onset_s: 21.0, ..o }.check(20.0).unwrap_err().contains("outside the trial"));
    assert!(Onset { deflate_s: -0.1, ..o }.check(20.0).unwrap_err().contains("deflate_s"));
    // After a fall everything lands at once.
    let fall = draw(DamageClass::Fall, crate::data::schema::Drivetrain::Fwd, &mut SplitMix64(3));
    let f = draw_onset(&fall, (4.0, 12.0), 20.0, &mut SplitMix64(9));
    assert_eq!((f.deflate_s, f.collapse_s), (0.0, 0.0));
    assert!((4.0..=12.0).contains(&f.onset_s) && (f.onset_s * 20.0).fract() == 0.0, "{f:?}");
}
