//! From a recording's own clocks to the 20 Hz grid of docs/data.md, "Conventions": poses interpolated
//! (position linearly, orientation by slerp), commands held (zero-order: what the driver
//! last asked for), and a pose gap longer than a threshold ending one trial.
//!
//! Error bound, for a source at rate f (period τ) that is not on our grid: linear
//! interpolation of a path with bounded acceleration a misses by at most a·τ²/8, and a
//! slerp of a rotation at bounded angular acceleration α by at most α·τ²/8 (the same
//! bound on the rotation angle). At 50 Hz (τ = 20 ms) and a = 10 m/s², α = 10 rad/s²,
//! that is 0.5 mm and 0.5 mrad. On the grid itself (a 20 Hz source stamped at our
//! times), samples are taken as they are.
//!
//! Streaming: `Resampler` takes the two streams message by message, in any interleaving,
//! and hands out each trial as soon as it is complete. Both streams must be monotonic,
//! so a grid point is settled once a pose and a command stamped after it have arrived;
//! memory holds the samples between the oldest unsettled grid point and the newest
//! message (plus one open trial of at most `max_steps`), not the recording.
use super::{CmdSample, PoseSample, Stamps};
use crate::data::pose::{euler, Pose};
use crate::error::{Error, Result};
use glam::DMat3;
use std::collections::VecDeque;

/// 50 ms in ns (`crate::data::RATE_HZ` = 20).
pub const STEP_NS: i128 = 50_000_000;

/// A stretch of the recording on the grid: poses and the commands driven from them.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    pub start_ns: i128,
    pub poses: Vec<Pose>,
    pub cmds: Vec<[f64; 2]>,
}

/// Stamps that go backwards are an error: they mean several clocks in one topic.
/// `i` is the message's index in its topic, `prev` the stamp before it.
fn backwards(topic: &str, stamps: Stamps, i: usize, ns: i128, prev: i128) -> Error {
    let hint = match stamps {
        Stamps::Header => "header stamps from more than one clock? `--stamps log` uses the bag's log times",
        Stamps::Log => "the bag's log times are out of order; re-record or sort the bag (`mcap sort`)",
    };
    Error::Input {
        op: "import-ros2",
        problem: format!(
            "topic {topic}: message {i} is stamped {ns} ns, before message {} at {prev} ns ({hint})",
            i - 1
        ),
    }
}

fn pose_at(a: &PoseSample, b: &PoseSample, ns: i128) -> Pose {
    let span = (b.ns - a.ns) as f64;
    let f = if span > 0.0 { (ns - a.ns) as f64 / span } else { 0.0 };
    let p: [f64; 3] = std::array::from_fn(|i| a.position[i] + f * (b.position[i] - a.position[i]));
    let q = if f == 0.0 { a.orientation } else { a.orientation.slerp(b.orientation, f) };
    let (roll, pitch, yaw) = euler(&DMat3::from_quat(q));
    [p[0], p[1], p[2], roll, pitch, yaw]
}

/// The grid of one recording, built as the messages arrive.
pub struct Resampler {
    gap_ns: i128,
    min_steps: usize,
    max_steps: usize,
    stamps: Stamps,
    topics: [String; 2],
    /// Received counts (for error messages) and the last stamps.
    n: [usize; 2],
    last: [Option<i128>; 2],
    /// The first pose's stamp: the origin of every reported time.
    pub first_ns: Option<i128>,
    /// Pose samples from the bracket's lower end on; commands from the one in force on.
    poses: VecDeque<PoseSample>,
    cmds: VecDeque<CmdSample>,
    /// The current run (a stretch without a gap): its first stamp and the next grid index.
    run_t0: i128,
    k: i128,
    run_emitted: bool,
    open: Option<Segment>,
    /// Finished trials, oldest first; the caller drains them.
    pub done: VecDeque<Segment>,
    /// Stretches shorter than `min_steps`: (start s from the first pose, length s).
    pub too_short: Vec<(f64, f64)>,
    /// The most samples held at once (poses + commands): what the streaming costs.
    pub peak_held: usize,
    /// Pose messages stamped like the one before them, dropped (the first is kept), and
    /// how many of those said another pose (README, "A real robot's ROS 2 bag").
    pub repeated_stamps: usize,
    pub repeated_differing: usize,
}

impl Resampler {
    /// `topics`: the pose and command topic (for errors). Stretches under `min_s` are
    /// reported, not kept; a run longer than `max_s` is cut into trials of `max_s`.
    pub fn new(topics: [&str; 2], stamps: Stamps, gap_s: f64, min_s: f64, max_s: f64) -> Self {
        // 1e-6: a length like 0.1 s × 20 Hz lands a hair above its whole number.
        let steps = |s: f64| ((s * crate::data::RATE_HZ - 1e-6).ceil() as usize).max(2);
        Resampler {
            gap_ns: (gap_s * 1e9) as i128,
            min_steps: steps(min_s),
            max_steps: steps(max_s),
            stamps,
            topics: topics.map(str::to_string),
            n: [0; 2],
            last: [None; 2],
            first_ns: None,
            poses: VecDeque::new(),
            cmds: VecDeque::new(),
            run_t0: 0,
            k: 0,
            run_emitted: false,
            open: None,
            done: VecDeque::new(),
            too_short: vec![],
            peak_held: 0,
            repeated_stamps: 0,
            repeated_differing: 0,
        }
    }

    /// Checks stream `i`'s next stamp; false for a repeat (the first message counts).
    fn accept(&mut self, i: usize, ns: i128, repeat_ok: bool) -> Result<bool> {
        self.n[i] += 1;
        if let Some(prev) = self.last[i] {
            if ns < prev {
                return Err(backwards(&self.topics[i], self.stamps, self.n[i] - 1, ns, prev));
            }
            if ns == prev && !repeat_ok {
                return Ok(false);
            }
        }
        self.last[i] = Some(ns);
        Ok(true)
    }

    /// Of poses with equal stamps the first is kept; the others are counted, apart
    /// those that differ from it (two sources on one topic, or a stuck clock).
    pub fn push_pose(&mut self, s: PoseSample) -> Result<()> {
        if !self.accept(0, s.ns, false)? {
            self.repeated_stamps += 1;
            let kept = self.poses.back().filter(|p| p.ns == s.ns);
            if kept.is_some_and(|p| p.position != s.position || p.orientation != s.orientation) {
                self.repeated_differing += 1;
            }
            return Ok(());
        }
        if self.first_ns.is_none() {
            (self.first_ns, self.run_t0, self.k) = (Some(s.ns), s.ns, 0);
        }
        self.poses.push_back(s);
        self.advance(false);
        Ok(())
    }

    /// Of commands with equal stamps the last one is in force. A command repeating the
    /// one before it changes nothing a hold gives, so only its stamp is kept (`last`).
    pub fn push_cmd(&mut self, c: CmdSample) -> Result<()> {
        self.accept(1, c.0, true)?;
        match self.cmds.back_mut() {
            Some(b) if b.1 == c.1 => {}
            Some(b) if b.0 == c.0 => b.1 = c.1,
            _ => self.cmds.push_back(c),
        }
        self.advance(false);
        Ok(())
    }

    /// The end of the recording: everything left is settled.
    pub fn finish(&mut self) {
        self.advance(true);
        self.close();
    }

    fn secs(&self, ns: i128) -> f64 {
        (ns - self.first_ns.unwrap_or(ns)) as f64 * 1e-9
    }

    /// The open trial is finished: kept, or reported as too short.
    fn close(&mut self) {
        if let Some(seg) = self.open.take() {
            if seg.poses.len() < self.min_steps {
                let len_s = seg.poses.len() as f64 / crate::data::RATE_HZ;
                self.too_short.push((self.secs(seg.start_ns), len_s));
            } else {
                self.done.push_back(seg);
            }
        }
    }

    /// The run ends at the front pose; the next one (if any) starts a new grid.
    fn end_run(&mut self) {
        let last = self.poses.pop_front().map_or(self.run_t0, |p| p.ns);
        if !self.run_emitted {
            // Nothing on the grid (all of it before the first command).
            self.too_short.push((self.secs(self.run_t0), (last - self.run_t0) as f64 * 1e-9));
        }
        self.close();
        if let Some(next) = self.poses.front() {
            (self.run_t0, self.k, self.run_emitted) = (next.ns, 0, false);
        }
    }

    /// Settles every grid point the messages so far decide (all of them at the `end`).
    fn advance(&mut self, end: bool) {
        self.peak_held = self.peak_held.max(self.poses.len() + self.cmds.len());
        loop {
            let t = self.run_t0 + self.k * STEP_NS;
            while self.poses.len() >= 2
                && self.poses[1].ns <= t
                && self.poses[1].ns - self.poses[0].ns <= self.gap_ns
            {
                self.poses.pop_front();
            }
            let Some(&a) = self.poses.front() else { return };
            let b = match self.poses.get(1) {
                Some(b) if b.ns - a.ns > self.gap_ns && t > a.ns => {
                    self.end_run();
                    continue;
                }
                Some(b) if b.ns - a.ns > self.gap_ns => a,
                Some(b) => *b,
                None if t == a.ns => a,
                None if end => {
                    self.end_run();
                    continue;
                }
                None => return, // the next pose decides
            };
            // A command stamped at or before t may still come, unless one after it has.
            if !end && self.last[1].is_none_or(|ns| ns <= t) {
                return;
            }
            while self.cmds.len() >= 2 && self.cmds[1].0 <= t {
                self.cmds.pop_front();
            }
            let Some(&(c_ns, u)) = self.cmds.front() else {
                self.poses.clear(); // no command in the whole recording
                return;
            };
            self.k += 1;
            if c_ns > t {
                continue; // before the first command: the grid starts later
            }
            self.run_emitted = true;
            let seg = self.open.get_or_insert_with(|| Segment { start_ns: t, poses: vec![], cmds: vec![] });
            seg.poses.push(pose_at(&a, &b, t));
            seg.cmds.push(u);
            if seg.poses.len() >= self.max_steps {
                self.close();
            }
        }
    }
}

/// A whole recording at once (poses and commands each in time order).
pub fn segments(
    poses: &[PoseSample],
    cmds: &[CmdSample],
    gap_s: f64,
    min_s: f64,
    too_short: &mut Vec<(f64, f64)>,
) -> Result<Vec<Segment>> {
    let mut r = Resampler::new(["poses", "commands"], Stamps::Header, gap_s, min_s, f64::INFINITY);
    for &p in poses {
        r.push_pose(p)?;
    }
    for &c in cmds {
        r.push_cmd(c)?;
    }
    r.finish();
    too_short.append(&mut r.too_short);
    Ok(r.done.into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    fn sample(ns: i128, x: f64, yaw: f64) -> PoseSample {
        PoseSample { ns, position: [x, 0.0, 0.0], orientation: DQuat::from_rotation_z(yaw) }
    }

    /// 50 Hz poses moving 2 m/s and turning 0.5 rad/s for 3 s, a 1 s gap, 3 s more.
    fn recording() -> (Vec<PoseSample>, Vec<CmdSample>) {
        let mut poses: Vec<PoseSample> =
            (0..=150).map(|i| sample(i * 20_000_000, 0.04 * i as f64, 0.01 * i as f64)).collect();
        poses.extend((200..=350).map(|i| sample(i * 20_000_000, 0.04 * i as f64, 0.01 * i as f64)));
        (poses, vec![(30_000_000, [2.0, 0.5]), (1_000_000_000, [3.0, -0.5])])
    }

    #[test]
    fn grid_interpolation_hold_and_gaps() {
        let (poses, cmds) = recording();
        let mut short = vec![];
        let s = segments(&poses, &cmds, 0.5, 2.5, &mut short).unwrap();
        assert_eq!(s.len(), 2, "the 1 s gap splits the recording");
        // The first grid point with a command is 50 ms after the first pose.
        assert_eq!(s[0].start_ns, 50_000_000);
        assert_eq!(s[0].poses.len(), 60, "50 ms .. 3.0 s");
        for (k, p) in s[0].poses.iter().enumerate() {
            let t = 0.05 * (k + 1) as f64;
            assert!((p[0] - 2.0 * t).abs() < 1e-9 && (p[5] - 0.5 * t).abs() < 1e-9, "step {k}: {p:?}");
        }
        assert_eq!(s[0].cmds[0], [2.0, 0.5]);
        assert_eq!(s[0].cmds[19], [3.0, -0.5], "held from t = 1.0 s on");
        assert_eq!(s[0].cmds[18], [2.0, 0.5]);
        assert_eq!((s[1].start_ns, s[1].poses.len()), (4_000_000_000, 61));
        assert!(short.is_empty());
        // A minimum length longer than each stretch: both reported, none imported.
        assert!(segments(&poses, &cmds, 0.5, 3.5, &mut short).unwrap().is_empty());
        assert_eq!(short.len(), 2);
        let backwards = [sample(0, 0.0, 0.0), sample(5, 0.0, 0.0), sample(3, 0.0, 0.0)];
        let e = segments(&backwards, &cmds, 0.5, 0.0, &mut short).unwrap_err().to_string();
        assert!(e.contains("poses") && e.contains("message 2") && e.contains("--stamps log"), "{e}");
    }

    /// Fed message by message in time order (as a bag plays), the grid is the same as
    /// from the whole recording, and only a few samples are held at a time. (While the
    /// poses pause, changing commands pile up: a gap's end is only known at the next
    /// pose. Here they repeat during the gap, and repeats are not held.)
    #[test]
    fn streaming_equals_whole_and_holds_little() {
        let (poses, _) = recording();
        // 100 Hz commands that change every message, but during the gap (3 s .. 4 s).
        let wobble = |i: i128| if (300..400).contains(&i) { 0.0 } else { 1e-3 * (i % 2) as f64 };
        let cmds: Vec<CmdSample> = (3..700)
            .map(|i| (i * 10_000_000, if i < 100 { [2.0, 0.5] } else { [3.0, -0.5 - wobble(i)] }))
            .collect();
        let whole = segments(&poses, &cmds, 0.5, 2.5, &mut vec![]).unwrap();
        let mut r = Resampler::new(["p", "c"], Stamps::Header, 0.5, 2.5, f64::INFINITY);
        let (mut i, mut j) = (0, 0);
        while i < poses.len() || j < cmds.len() {
            if j == cmds.len() || i < poses.len() && poses[i].ns <= cmds[j].0 {
                r.push_pose(poses[i]).unwrap();
                i += 1;
            } else {
                r.push_cmd(cmds[j]).unwrap();
                j += 1;
            }
        }
        r.finish();
        assert_eq!(Vec::from(r.done), whole);
        // About one grid step of messages: 2.5 poses and 5 commands per 50 ms.
        assert!(r.peak_held <= 10, "held {} samples at once", r.peak_held);
    }

    /// A long run is cut into trials of `max_s` that continue one another on the grid;
    /// a short remainder is reported.
    #[test]
    fn long_runs_are_cut() {
        let (poses, cmds) = recording();
        let whole = segments(&poses, &cmds, 0.5, 0.0, &mut vec![]).unwrap();
        let mut r = Resampler::new(["p", "c"], Stamps::Header, 0.5, 1.0, 1.4);
        poses.iter().for_each(|&p| r.push_pose(p).unwrap());
        cmds.iter().for_each(|&c| r.push_cmd(c).unwrap());
        r.finish();
        let cut: Vec<Segment> = r.done.into();
        // 60 steps → 28 + 28 + 4 (too short); 61 → 28 + 28 + 5 (too short).
        assert_eq!(cut.iter().map(|s| s.poses.len()).collect::<Vec<_>>(), [28, 28, 28, 28]);
        assert_eq!(r.too_short.len(), 2);
        assert_eq!(cut[1].start_ns, cut[0].start_ns + 28 * STEP_NS);
        assert_eq!(cut[1].poses[..], whole[0].poses[28..56]);
        assert_eq!(cut[2].poses[..], whole[1].poses[..28]);
    }

    /// Poses sharing a stamp: the first is kept (the grid is the one without the
    /// repeats) and the repeats are counted, apart those that said another pose.
    #[test]
    fn repeated_pose_stamps_keep_the_first_and_are_counted() {
        let (poses, cmds) = recording();
        let whole = segments(&poses, &cmds, 0.5, 2.5, &mut vec![]).unwrap();
        let mut r = Resampler::new(["p", "c"], Stamps::Header, 0.5, 2.5, f64::INFINITY);
        cmds.iter().for_each(|&c| r.push_cmd(c).unwrap());
        for (i, &p) in poses.iter().enumerate() {
            r.push_pose(p).unwrap();
            match i % 10 {
                3 => r.push_pose(p).unwrap(), // the same message twice
                7 => r.push_pose(sample(p.ns, p.position[0] + 5.0, 1.0)).unwrap(),
                _ => {}
            }
        }
        r.finish();
        assert_eq!(Vec::from(r.done), whole, "the first pose of each stamp is the one used");
        let every = |k: usize| (0..poses.len()).filter(|i| i % 10 == k).count();
        assert_eq!((r.repeated_stamps, r.repeated_differing), (every(3) + every(7), every(7)));
    }
}
