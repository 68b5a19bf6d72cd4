//! From a recording's own clocks to the 20 Hz grid of SPEC §2.1: poses interpolated
//! (position linearly, orientation by slerp), commands held (zero-order: what the driver
//! last asked for), and a pose gap longer than a threshold ending one trial.
//!
//! Error bound, for a source at rate f (period τ) that is not on our grid: linear
//! interpolation of a path with bounded acceleration a misses by at most a·τ²/8, and a
//! slerp of a rotation at bounded angular acceleration α by at most α·τ²/8 (the same
//! bound on the rotation angle). At 50 Hz (τ = 20 ms) and a = 10 m/s², α = 10 rad/s²,
//! that is 0.5 mm and 0.5 mrad. On the grid itself (a 20 Hz source stamped at our
//! times), samples are taken as they are.
use super::{CmdSample, PoseSample, Stamps};
use crate::data::pose::{euler, Pose};
use crate::error::{Error, Result};
use glam::DMat3;

/// 50 ms in ns (`crate::data::RATE_HZ` = 20).
pub const STEP_NS: i128 = 50_000_000;

/// A stretch of the recording on the grid: poses and the commands driven from them.
#[derive(Clone, Debug)]
pub struct Segment {
    pub start_ns: i128,
    pub poses: Vec<Pose>,
    pub cmds: Vec<[f64; 2]>,
}

/// Stamps that go backwards are an error: they mean several clocks in one topic.
pub fn check_monotonic(ns: &[i128], topic: &str, stamps: Stamps) -> Result<()> {
    if let Some(i) = (1..ns.len()).find(|&i| ns[i] < ns[i - 1]) {
        let hint = match stamps {
            Stamps::Header => {
                "header stamps from more than one clock? `--stamps log` uses the bag's log times"
            }
            Stamps::Log => "the bag's log times are out of order; re-record or sort the bag (`mcap sort`)",
        };
        return Err(Error::Input {
            op: "import-ros2",
            problem: format!(
                "topic {topic}: message {i} is stamped {} ns, before message {} at {} ns ({hint})",
                ns[i],
                i - 1,
                ns[i - 1]
            ),
        });
    }
    Ok(())
}

fn pose_at(a: &PoseSample, b: &PoseSample, ns: i128) -> Pose {
    let span = (b.ns - a.ns) as f64;
    let f = if span > 0.0 { (ns - a.ns) as f64 / span } else { 0.0 };
    let p: [f64; 3] = std::array::from_fn(|i| a.position[i] + f * (b.position[i] - a.position[i]));
    let q = if f == 0.0 { a.orientation } else { a.orientation.slerp(b.orientation, f) };
    let (roll, pitch, yaw) = euler(&DMat3::from_quat(q));
    [p[0], p[1], p[2], roll, pitch, yaw]
}

/// The trials of a recording. `poses` and `cmds` are in time order. Segments shorter
/// than `min_s` go to `too_short` as (start s, length s) from the first pose.
pub fn segments(
    poses: &[PoseSample],
    cmds: &[CmdSample],
    gap_s: f64,
    min_s: f64,
    too_short: &mut Vec<(f64, f64)>,
) -> Vec<Segment> {
    let mut poses = poses.to_vec();
    poses.dedup_by_key(|p| p.ns); // a repeated stamp: the first message counts
    let gap = (gap_s * 1e9) as i128;
    let (Some(first), Some(first_cmd)) = (poses.first().map(|p| p.ns), cmds.first().map(|c| c.0)) else {
        return vec![];
    };
    let mut out = vec![];
    let mut start = 0;
    for end in 1..=poses.len() {
        if end < poses.len() && poses[end].ns - poses[end - 1].ns <= gap {
            continue;
        }
        let run = &poses[start..end];
        start = end;
        let (t0, t1) = (run[0].ns, run[run.len() - 1].ns);
        // The grid keeps the run's first stamp as its origin; it starts at the first grid
        // point with a command already given.
        let skip = if first_cmd > t0 { (first_cmd - t0 + STEP_NS - 1) / STEP_NS } else { 0 };
        let n = if t1 >= t0 + skip * STEP_NS { ((t1 - t0) / STEP_NS - skip + 1) as usize } else { 0 };
        let len_s = n as f64 / crate::data::RATE_HZ;
        if n < 2 || len_s < min_s {
            too_short.push(((t0 - first) as f64 * 1e-9, (t1 - t0) as f64 * 1e-9));
            continue;
        }
        let (mut j, mut c) = (0usize, 0usize);
        let mut seg = Segment { start_ns: t0 + skip * STEP_NS, poses: vec![], cmds: vec![] };
        for k in 0..n {
            let t = seg.start_ns + k as i128 * STEP_NS;
            while j + 1 < run.len() && run[j + 1].ns <= t {
                j += 1;
            }
            let b = if j + 1 < run.len() { &run[j + 1] } else { &run[j] };
            seg.poses.push(pose_at(&run[j], b, t));
            while c + 1 < cmds.len() && cmds[c + 1].0 <= t {
                c += 1;
            }
            seg.cmds.push(cmds[c].1);
        }
        out.push(seg);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    fn sample(ns: i128, x: f64, yaw: f64) -> PoseSample {
        PoseSample { ns, position: [x, 0.0, 0.0], orientation: DQuat::from_rotation_z(yaw) }
    }

    #[test]
    fn grid_interpolation_hold_and_gaps() {
        // 50 Hz poses moving 2 m/s and turning 0.5 rad/s for 3 s, a 1 s gap, 3 s more.
        let mut poses: Vec<PoseSample> =
            (0..=150).map(|i| sample(i * 20_000_000, 0.04 * i as f64, 0.01 * i as f64)).collect();
        poses.extend((200..=350).map(|i| sample(i * 20_000_000, 0.04 * i as f64, 0.01 * i as f64)));
        let cmds = vec![(30_000_000, [2.0, 0.5]), (1_000_000_000, [3.0, -0.5])];
        let mut short = vec![];
        let s = segments(&poses, &cmds, 0.5, 2.5, &mut short);
        assert_eq!(s.len(), 2, "the 1 s gap splits the recording");
        // The first grid point with a command is 50 ms after the first pose.
        assert_eq!(s[0].start_ns, 50_000_000);
        for (k, p) in s[0].poses.iter().enumerate() {
            let t = 0.05 * (k + 1) as f64;
            assert!((p[0] - 2.0 * t).abs() < 1e-9 && (p[5] - 0.5 * t).abs() < 1e-9, "step {k}: {p:?}");
        }
        assert_eq!(s[0].cmds[0], [2.0, 0.5]);
        assert_eq!(s[0].cmds[19], [3.0, -0.5], "held from t = 1.0 s on");
        assert_eq!(s[0].cmds[18], [2.0, 0.5]);
        assert_eq!(s[1].start_ns, 4_000_000_000);
        assert!(short.is_empty());
        // A minimum length longer than each stretch: both reported, none imported.
        assert!(segments(&poses, &cmds, 0.5, 3.5, &mut short).is_empty());
        assert_eq!(short.len(), 2);
        let e = check_monotonic(&[0, 5, 3], "/odom", Stamps::Header).unwrap_err().to_string();
        assert!(e.contains("/odom") && e.contains("message 2") && e.contains("--stamps log"), "{e}");
    }
}
