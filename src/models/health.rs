//! The simulator's health state as a model input: the `zlik-health` control reads it in
//! place of z_x (docs/experiments.md, "What the description buys"). It bounds what any
//! description could convey: the numbers the simulator applies, not words about them.
use crate::data::window::TrialSeries;
use crate::error::{Error, Result};
use crate::sim::damage::Health;

/// Per wheel (front-left, front-right, rear-left, rear-right): puncture, suspension,
/// snapped half-shaft, toe, wheel removed; then a fall's flag, height and tilt.
pub const HEALTH_DIM: usize = 4 * 5 + 4;

/// Largest |toe| a draw gives (`sim::damage::draw`: 0.03 rad × 1.5 after the highest
/// fall), the drop-height range of a fall (5–15 m) and its largest tilt (0.25 rad): each
/// input lands in [−1, 1].
const TOE_SCALE: f64 = 0.045;
const FALL_HEIGHT: (f64, f64) = (5.0, 10.0);
const TILT_SCALE: f64 = 0.25;

/// `h` as `HEALTH_DIM` inputs in [−1, 1] (all zero: a healthy car).
pub fn health_vector(h: &Health) -> [f32; HEALTH_DIM] {
    let mut v = [0f32; HEALTH_DIM];
    for (i, w) in h.wheels.iter().enumerate() {
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        let x = [w.puncture, w.suspension, flag(w.axle_broken), w.toe_rad / TOE_SCALE, flag(w.removed)];
        for (k, x) in x.into_iter().enumerate() {
            v[i * 5 + k] = x as f32;
        }
    }
    if let Some(height) = h.fall_height_m {
        let tilt = h.fall_tilt_rad.unwrap_or_default();
        v[20] = 1.0;
        v[21] = ((height - FALL_HEIGHT.0) / FALL_HEIGHT.1) as f32;
        v[22] = (tilt[0] / TILT_SCALE) as f32;
        v[23] = (tilt[1] / TILT_SCALE) as f32;
    }
    v
}

/// A trial record's `health` (JSON) as the model input, named by trial on a bad record.
pub fn health_json(trial: &str, field: &str, v: &serde_json::Value) -> Result<[f32; HEALTH_DIM]> {
    let h: Health = serde_json::from_value(v.clone()).map_err(|e| {
        Error::Invalid(format!(
            "trial {trial}: `{field}` is not the simulator's health state ({e}); zlik-health trains and \
             scores on simulated sets only"
        ))
    })?;
    Ok(health_vector(&h))
}

/// The health the monitor's `sentence` stands for on `t`: the trial's own (its
/// description), or the state before its onset (the sentence said before it). Any
/// other sentence (another trial's, "no damage" on a damaged trial) has no true health
/// on this trial, and is refused by name.
pub fn told_health(t: &TrialSeries, sentence: &str) -> Result<[f32; HEALTH_DIM]> {
    if sentence == t.description {
        return health_json(&t.trial_id, "health", &t.health);
    }
    match &t.onset {
        Some(o) if sentence == o.description_before => {
            health_json(&t.trial_id, "onset.health_before", &o.health_before)
        }
        _ => Err(Error::Invalid(format!(
            "trial {}: zlik-health is told the trial's true health, so it cannot be told {sentence:?}, \
             a sentence this trial never had",
            t.trial_id
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::schema::{DamageClass, Drivetrain};
    use crate::rng::SplitMix64;

    /// Healthy is all zero, every draw of every class lands in [−1, 1] and is non-zero,
    /// and a record's JSON gives the same vector as the state it was written from.
    #[test]
    fn every_draw_maps_into_the_unit_box_and_round_trips_through_json() {
        assert_eq!(health_vector(&Health::default()), [0.0; HEALTH_DIM]);
        let mut rng = SplitMix64(5);
        for class in DamageClass::ALL.into_iter().filter(|c| *c != DamageClass::None) {
            for drive in [Drivetrain::Awd, Drivetrain::Fwd] {
                for _ in 0..200 {
                    let h = crate::sim::damage::draw(class, drive, &mut rng);
                    let v = health_vector(&h);
                    assert!(v.iter().all(|x| (-1.0..=1.0).contains(x)), "{class:?}: {v:?}");
                    assert!(v.iter().any(|x| *x != 0.0), "{class:?} looks healthy");
                    let json = serde_json::to_value(&h).unwrap();
                    assert_eq!(health_json("t", "health", &json).unwrap(), v);
                }
            }
        }
        let e = health_json("t-00003", "health", &serde_json::json!({"wheels": 3})).unwrap_err().to_string();
        assert!(e.contains("t-00003") && e.contains("`health`"), "{e}");
    }

    /// The sentence said before an onset gets the state before it, the damaged one the
    /// damaged state, and a sentence the trial never had is refused with the trial named.
    #[test]
    fn the_told_sentence_picks_the_state_it_describes() {
        let mut damaged = Health::default();
        damaged.wheels[2].puncture = 0.8;
        let t = TrialSeries {
            trial_id: "ons-00001".into(),
            class: DamageClass::TirePuncture,
            description: "The rear left tyre is flat.".into(),
            health: serde_json::to_value(&damaged).unwrap(),
            rows: vec![],
            poses: vec![],
            onset: Some(crate::data::window::TrialOnset {
                row: 10,
                description_before: "All fine.".into(),
                health_before: serde_json::to_value(Health::default()).unwrap(),
            }),
        };
        assert_eq!(told_health(&t, "The rear left tyre is flat.").unwrap()[10], 0.8);
        assert_eq!(told_health(&t, "All fine.").unwrap(), [0.0; HEALTH_DIM]);
        let e = told_health(&t, "The car is fine.").unwrap_err().to_string();
        assert!(e.contains("ons-00001") && e.contains("The car is fine."), "{e}");
    }
}
