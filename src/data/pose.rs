//! Pose conventions of docs/data.md, "Conventions", in f64 (positions reach hundreds of metres; f32 would
//! lose the millimetres a 50 ms delta is made of). World frame ENU, body frame x forward,
//! y left, z up; Euler angles ZYX (yaw, then pitch, then roll), wrapped to (-π, π].
use glam::{DMat3, DVec3, EulerRot};
use std::f64::consts::PI;

/// `[x, y, z, roll, pitch, yaw]`.
pub type Pose = [f64; 6];
/// `[dx, dy, dz, droll, dpitch, dyaw]`: the motion from one pose to the next in the
/// body frame of the first.
pub type Delta = [f64; 6];

pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

/// R = Rz(yaw) · Ry(pitch) · Rx(roll).
pub fn rotation(roll: f64, pitch: f64, yaw: f64) -> DMat3 {
    DMat3::from_euler(EulerRot::ZYX, yaw, pitch, roll)
}

/// (roll, pitch, yaw) of R, each wrapped.
pub fn euler(r: &DMat3) -> (f64, f64, f64) {
    let (yaw, pitch, roll) = r.to_euler(EulerRot::ZYX);
    (wrap_angle(roll), wrap_angle(pitch), wrap_angle(yaw))
}

fn parts(p: &Pose) -> (DVec3, DMat3) {
    (DVec3::new(p[0], p[1], p[2]), rotation(p[3], p[4], p[5]))
}

/// delta_k = (R_kᵀ (p_k+1 − p_k), ZYX Euler of R_kᵀ R_k+1).
pub fn delta(from: &Pose, to: &Pose) -> Delta {
    let (p0, r0) = parts(from);
    let (p1, r1) = parts(to);
    let t = r0.transpose() * (p1 - p0);
    let (dr, dp, dy) = euler(&(r0.transpose() * r1));
    [t.x, t.y, t.z, dr, dp, dy]
}

/// The inverse of `delta`: the pose reached from `from` by `d`.
pub fn integrate(from: &Pose, d: &Delta) -> Pose {
    let (p0, r0) = parts(from);
    let p1 = p0 + r0 * DVec3::new(d[0], d[1], d[2]);
    let (roll, pitch, yaw) = euler(&(r0 * rotation(d[3], d[4], d[5])));
    [p1.x, p1.y, p1.z, roll, pitch, yaw]
}

/// Deltas between consecutive poses of a trajectory (one fewer than poses).
pub fn deltas(poses: &[Pose]) -> Vec<Delta> {
    poses.windows(2).map(|w| delta(&w[0], &w[1])).collect()
}

/// Poses reached from `start` by applying `ds` in order (`ds.len() + 1` poses).
pub fn rollout(start: &Pose, ds: &[Delta]) -> Vec<Pose> {
    let mut out = Vec::with_capacity(ds.len() + 1);
    out.push(*start);
    for d in ds {
        let next = integrate(out.last().unwrap_or(start), d);
        out.push(next);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_turns_body_x_to_world_y() {
        let r = rotation(0.0, 0.0, PI / 2.0);
        let v = r * DVec3::X;
        assert!((v - DVec3::Y).length() < 1e-12, "{v:?}");
        // Positive pitch turns about body y (pointing left): the nose goes down.
        let v = rotation(0.0, 0.3, 0.0) * DVec3::X;
        assert!(v.z < 0.0, "{v:?}");
    }

    #[test]
    fn wrap_is_half_open() {
        assert!((wrap_angle(PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn forward_motion_in_body_frame() {
        let a = [10.0, 5.0, 0.0, 0.0, 0.0, PI / 2.0];
        let b = [10.0, 6.0, 0.0, 0.0, 0.0, PI / 2.0 + 0.1];
        let d = delta(&a, &b);
        assert!((d[0] - 1.0).abs() < 1e-12 && d[1].abs() < 1e-12 && (d[5] - 0.1).abs() < 1e-12, "{d:?}");
    }

    #[test]
    fn integrating_deltas_reproduces_a_trajectory() {
        // A wobbly 3-D path over 20 s at 20 Hz, crossing the ±π yaw seam several times.
        let poses: Vec<Pose> = (0..400)
            .map(|k| {
                let t = k as f64 * 0.05;
                [
                    30.0 * (0.3 * t).cos() + 0.5 * t,
                    30.0 * (0.3 * t).sin(),
                    0.05 * (2.0 * t).sin(),
                    0.05 * (1.3 * t).sin(),
                    0.04 * (0.7 * t).cos(),
                    wrap_angle(0.3 * t + PI / 2.0 + 0.1 * (t).sin()),
                ]
            })
            .collect();
        let back = rollout(&poses[0], &deltas(&poses));
        for (p, q) in poses.iter().zip(&back) {
            let dpos = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            assert!(dpos < 1e-4, "position drift {dpos}");
            for i in 3..6 {
                let da = wrap_angle(p[i] - q[i]).abs();
                assert!(da < 1e-5, "angle {i} drift {da}");
            }
        }
    }
}
