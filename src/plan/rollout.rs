//! The learned model as a planner's dynamics: K command sequences from one state,
//! chained to any horizon T by sliding the model's window P steps per call (one batched
//! model call per P steps, whatever K is).
use crate::data::pose::{delta, integrate, Pose};
use crate::data::window::{CHANNELS, CMD_DIM, POSE_DIM};
use crate::deploy::Predictor;
use crate::error::{Error, Result};

/// Where a planning call starts: the model's history window `[H, 8]` (raw units,
/// docs/data.md, "Conventions": row k = (delta_k, u_k), the last row ending at the current pose) and the
/// current world pose.
#[derive(Clone, Debug)]
pub struct PlanState {
    pub history: Vec<f32>,
    pub pose: Pose,
}

/// World poses `[K, T, 6]` of K rollouts (f32: a planner's cost needs centimetres, not
/// the f64 the integration runs in), and per sample whether every prediction was finite;
/// a sample that was not has NaN poses from its first bad step on.
#[derive(Clone, Debug)]
pub struct Rollouts {
    pub k: usize,
    pub t: usize,
    pub poses: Vec<f32>,
    pub finite: Vec<bool>,
}

impl Rollouts {
    pub fn pose(&self, k: usize, step: usize) -> &[f32] {
        let i = (k * self.t + step) * POSE_DIM;
        &self.poses[i..i + POSE_DIM]
    }
}

fn input_err(problem: String) -> Error {
    Error::Input { op: "plan", problem }
}

/// `[H, 8]` history rows from the last H+1 world poses `[H+1, 6]` and the H commands
/// `[H, 2]` driven between them: row k = (delta(pose_k, pose_k+1), cmd_k), docs/data.md, "Conventions".
pub fn history_from_poses(poses: &[Pose], cmds: &[[f64; 2]]) -> Result<Vec<f32>> {
    if poses.len() != cmds.len() + 1 || cmds.is_empty() {
        return Err(input_err(format!(
            "history_from_poses: poses must be [H+1, 6] and commands [H, 2]; got {} poses and {} commands",
            poses.len(),
            cmds.len()
        )));
    }
    if let Some(i) = poses.iter().flatten().chain(cmds.iter().flatten()).position(|x| !x.is_finite()) {
        return Err(input_err(format!("history_from_poses: non-finite value at flat index {i}")));
    }
    let mut out = Vec::with_capacity(cmds.len() * CHANNELS);
    for (w, u) in poses.windows(2).zip(cmds) {
        out.extend(delta(&w[0], &w[1]).iter().map(|&x| x as f32));
        out.extend(u.iter().map(|&x| x as f32));
    }
    Ok(out)
}

impl Predictor {
    /// K rollouts of `cmds` `[K, T, 2]` (raw `[v, ω]`) from `state`, any T ≥ 1: each model
    /// call predicts P steps for all K samples, whose windows then slide over the
    /// predicted deltas and the commands driven. `z` is one description's z_x
    /// `[damage_dim]`, shared by every sample. A last partial window repeats each
    /// sample's last command; its extra steps are dropped.
    pub fn rollouts(
        &self,
        state: &PlanState,
        cmds: &[f32],
        k: usize,
        t: usize,
        z: Option<&[f32]>,
    ) -> Result<Rollouts> {
        self.rollouts_batched(std::slice::from_ref(state), cmds, k, t, z)
    }

    /// The same K command sequences from each of B states (histories `[B, H, 8]`): one
    /// model call per P steps for all B·K samples. Sample `b·K + s` of the result is
    /// sequence s from state b (`Rollouts::k` = B·K).
    pub fn rollouts_batched(
        &self,
        states: &[PlanState],
        cmds: &[f32],
        k: usize,
        t: usize,
        z: Option<&[f32]>,
    ) -> Result<Rollouts> {
        let (h, p) = (self.history(), self.horizon());
        if k == 0 || t == 0 || cmds.len() != k * t * CMD_DIM {
            return Err(input_err(format!(
                "commands must be [K, T, 2] with K, T >= 1; got {} values for K = {k}, T = {t}",
                cmds.len()
            )));
        }
        if states.is_empty() {
            return Err(input_err("no state to plan from (B = 0)".into()));
        }
        for (b, st) in states.iter().enumerate() {
            if st.history.len() != h * CHANNELS {
                return Err(input_err(format!(
                    "the history must be [{h}, 8] (this model's H); got {} values (state {b})",
                    st.history.len()
                )));
            }
        }
        if let Some(i) = cmds.iter().position(|x| !x.is_finite()) {
            return Err(input_err(format!("non-finite command at flat index {i} (sample {})", i / (t * 2))));
        }
        let n = states.len() * k;
        let z_all: Option<Vec<f32>> = match z {
            Some(z) if z.len() == self.damage_dim() => Some(z.repeat(n)),
            Some(z) => {
                return Err(input_err(format!("z must be [{}], got {} values", self.damage_dim(), z.len())))
            }
            None => None,
        };
        let mut hist: Vec<f32> = states.iter().flat_map(|st| st.history.repeat(k)).collect();
        let mut pose: Vec<_> = states.iter().flat_map(|st| vec![st.pose; k]).collect();
        let mut out = Rollouts { k: n, t, poses: vec![f32::NAN; n * t * POSE_DIM], finite: vec![true; n] };
        let mut fut = vec![0f32; n * p * CMD_DIM];
        for start in (0..t).step_by(p) {
            for e in 0..n {
                for j in 0..p {
                    let step = (start + j).min(t - 1);
                    let src = ((e % k) * t + step) * CMD_DIM;
                    fut[(e * p + j) * CMD_DIM..][..CMD_DIM].copy_from_slice(&cmds[src..src + CMD_DIM]);
                }
            }
            // All K samples of one state share the first window's history: encode it once.
            let d = if start == 0 && states.len() == 1 && self.shared_encoder {
                self.predict_shared_unchecked(n, &states[0].history, &fut, z)?
            } else {
                self.predict_unchecked(n, &hist, &fut, z_all.as_deref())?
            };
            let mut next = Vec::with_capacity(hist.len());
            for s in 0..n {
                let mut rows: Vec<f32> = Vec::with_capacity(p * CHANNELS);
                for j in 0..p {
                    let mut dj: [f64; POSE_DIM] =
                        std::array::from_fn(|c| d[(s * p + j) * POSE_DIM + c] as f64);
                    if dj.iter().any(|x| !x.is_finite()) {
                        out.finite[s] = false;
                        dj = [0.0; POSE_DIM]; // keeps later windows finite; the sample is void anyway
                    }
                    if out.finite[s] {
                        pose[s] = integrate(&pose[s], &dj);
                        if start + j < t {
                            let o = (s * t + start + j) * POSE_DIM;
                            for (c, v) in pose[s].iter().enumerate() {
                                out.poses[o + c] = *v as f32;
                            }
                        }
                    }
                    rows.extend(dj.iter().map(|&x| x as f32));
                    rows.extend_from_slice(&fut[(s * p + j) * CMD_DIM..][..CMD_DIM]);
                }
                // The window slides by P: its oldest P rows out, the P new rows in.
                let old = &hist[s * h * CHANNELS..(s + 1) * h * CHANNELS];
                let keep = h.saturating_sub(p);
                next.extend_from_slice(&old[(h - keep) * CHANNELS..]);
                next.extend_from_slice(&rows[(p - (h - keep)) * CHANNELS..]);
            }
            hist = next;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::pose::rollout;

    #[test]
    fn history_rows_are_the_deltas_between_poses_and_the_commands_driven() {
        // 3 steps of 0.5 m forward while turning 0.1 rad each.
        let mut poses = vec![[1.0, 2.0, 0.0, 0.0, 0.0, 0.3]];
        let d = [0.5, 0.0, 0.0, 0.0, 0.0, 0.1];
        for _ in 0..3 {
            let next = integrate(poses.last().unwrap(), &d);
            poses.push(next);
        }
        let cmds = [[10.0, 2.0]; 3];
        let h = history_from_poses(&poses, &cmds).unwrap();
        assert_eq!(h.len(), 3 * 8);
        for row in h.chunks(8) {
            for (a, b) in row[..6].iter().zip(&d) {
                assert!((*a as f64 - b).abs() < 1e-6, "{row:?}");
            }
            assert_eq!(&row[6..], &[10.0, 2.0]);
        }
        // The inverse: the rows roll back out into the same poses.
        let ds: Vec<[f64; 6]> = h.chunks(8).map(|r| std::array::from_fn(|c| r[c] as f64)).collect();
        let back = rollout(&poses[0], &ds);
        assert!((back[3][0] - poses[3][0]).abs() < 1e-5 && (back[3][5] - poses[3][5]).abs() < 1e-6);
        let e = history_from_poses(&poses[..3], &cmds).unwrap_err().to_string();
        assert!(e.contains("[H+1, 6]"), "{e}");
        let mut bad = poses.clone();
        bad[1][2] = f64::NAN;
        assert!(history_from_poses(&bad, &cmds).unwrap_err().to_string().contains("non-finite"));
    }
}
