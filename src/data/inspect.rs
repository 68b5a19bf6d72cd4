//! `zlik data inspect`: per-class counts and the damage signatures a model can learn —
//! speed-tracking error, mean |roll| and |pitch|, and yaw drift when driving straight.
use super::pose::deltas;
use super::schema::DamageClass;
use super::shard::TrialData;
use std::collections::BTreeMap;

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ClassStats {
    pub trials: usize,
    pub seconds: f64,
    /// Mean |v_cmd − v| (m/s), v from the body-frame forward delta.
    pub speed_error: f64,
    pub mean_abs_roll_deg: f64,
    pub mean_abs_pitch_deg: f64,
    /// Mean (yaw rate − ω_cmd) in deg/s while driving straight (|ω| < 0.05 and v > 1 for
    /// the last 0.5 s, so turn transients are excluded), signed (left positive), and its
    /// mean absolute value.
    pub yaw_drift_dps: f64,
    pub abs_yaw_drift_dps: f64,
}

pub fn class_stats(trials: &[TrialData], rate_hz: f64) -> BTreeMap<DamageClass, ClassStats> {
    #[derive(Default)]
    struct Acc {
        trials: usize,
        steps: usize,
        speed: f64,
        roll: f64,
        pitch: f64,
        drift: f64,
        abs_drift: f64,
        straight: usize,
    }
    let mut acc: BTreeMap<DamageClass, Acc> = BTreeMap::new();
    for t in trials {
        let a = acc.entry(t.meta.damage_class).or_default();
        a.trials += 1;
        let mut straight_for = 0usize;
        for (k, d) in deltas(&t.poses).iter().enumerate() {
            let (cmd, pose) = (t.cmds[k], t.poses[k]);
            a.steps += 1;
            a.speed += (cmd[0] - d[0] * rate_hz).abs();
            a.roll += pose[3].abs().to_degrees();
            a.pitch += pose[4].abs().to_degrees();
            straight_for = if cmd[1].abs() < 0.05 && cmd[0] > 1.0 { straight_for + 1 } else { 0 };
            if straight_for as f64 > 0.5 * rate_hz {
                let drift = (d[5] * rate_hz - cmd[1]).to_degrees();
                a.drift += drift;
                a.abs_drift += drift.abs();
                a.straight += 1;
            }
        }
    }
    acc.into_iter()
        .map(|(c, a)| {
            let n = a.steps.max(1) as f64;
            let s = a.straight.max(1) as f64;
            (
                c,
                ClassStats {
                    trials: a.trials,
                    seconds: a.steps as f64 / rate_hz,
                    speed_error: a.speed / n,
                    mean_abs_roll_deg: a.roll / n,
                    mean_abs_pitch_deg: a.pitch / n,
                    yaw_drift_dps: a.drift / s,
                    abs_yaw_drift_dps: a.abs_drift / s,
                },
            )
        })
        .collect()
}

pub fn print_table(name: &str, stats: &BTreeMap<DamageClass, ClassStats>) {
    println!("{name}");
    println!(
        "  {:<22} {:>6} {:>8} {:>10} {:>9} {:>9} {:>11} {:>11}",
        "class", "trials", "minutes", "|v err|", "|roll|°", "|pitch|°", "yaw drift", "|yaw drift|"
    );
    for (c, s) in stats {
        println!(
            "  {:<22} {:>6} {:>8.1} {:>8.3}m/s {:>9.2} {:>9.2} {:>9.2}°/s {:>9.2}°/s",
            c.name(),
            s.trials,
            s.seconds / 60.0,
            s.speed_error,
            s.mean_abs_roll_deg,
            s.mean_abs_pitch_deg,
            s.yaw_drift_dps,
            s.abs_yaw_drift_dps
        );
    }
}
