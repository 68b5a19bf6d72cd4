//! `zlik data import-ros2`: a real robot's rosbag2 recording → shards in our format
//! (docs/data.md, "Shards (MCAP)"). Poses come from `nav_msgs/msg/Odometry`, `geometry_msgs/msg/PoseStamped`
//! or `/tf` (`tf2_msgs/msg/TFMessage`, one child frame), in the world frame of REP
//! 105 (`odom` or `map`); commands from `geometry_msgs/msg/Twist`/`TwistStamped`
//! (v = linear.x, ω = angular.z) or `ackermann_msgs/msg/AckermannDriveStamped`
//! (ω = v·tan δ / wheelbase). Both are resampled onto the 20 Hz grid (`resample`).
pub mod bag;
pub mod msgs;
pub mod resample;

use crate::data::schema::{DamageClass, Step, Trial, VehicleInfo};
use crate::error::{Error, Result};
use glam::DQuat;
use msgs::decode;
use std::path::{Path, PathBuf};

/// Which clock places a message: its header stamp (when it was measured; the default)
/// or the bag's log time (when it was recorded).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stamps {
    Header,
    Log,
}

impl crate::choice::Choice for Stamps {
    const ALL: &'static [Self] = &[Stamps::Header, Stamps::Log];
    fn name(self) -> &'static str {
        match self {
            Stamps::Header => "header",
            Stamps::Log => "log",
        }
    }
    fn help(self) -> &'static str {
        match self {
            Stamps::Header => "The message's header stamp: when it was measured",
            Stamps::Log => "The bag's log time: when it was recorded",
        }
    }
}

pub struct ImportOptions {
    pub odom: String,
    /// For a `/tf` pose source: the child frame (REP 105: `base_link`).
    pub child_frame: String,
    pub cmd: String,
    pub stamps: Stamps,
    /// A pose gap longer than this (s) splits the recording into trials.
    pub gap_s: f64,
    /// Trials shorter than this (s) are left out, and reported.
    pub min_trial_s: f64,
    /// Longer stretches are cut into trials of this length (s): it bounds the memory
    /// one open trial takes, whatever the recording's length.
    pub max_trial_s: f64,
    pub vehicle: VehicleInfo,
    pub description: String,
    pub damage_class: DamageClass,
    /// Health by time range (`--descriptions`); empty: `description` and `damage_class`
    /// for the whole recording.
    pub ranges: Vec<HealthRange>,
}

/// What the robot's health was from `from_s` to `to_s` (seconds from the first pose).
#[derive(Clone, Debug, serde::Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HealthRange {
    pub from_s: f64,
    pub to_s: f64,
    pub description: String,
    pub damage_class: Option<DamageClass>,
}

/// `--descriptions FILE`: `[[range]]` tables of `HealthRange`, not overlapping.
pub fn read_ranges(path: &Path) -> Result<Vec<HealthRange>> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        range: Vec<HealthRange>,
    }
    let text = crate::util::read_text(path, "descriptions file", "pass a TOML file of [[range]] tables")?;
    let label = path.display().to_string();
    let f: File = toml::from_str(&text)
        .map_err(|e| Error::ConfigFile { file: label.clone(), problem: e.to_string() })?;
    let mut r = f.range;
    r.sort_by(|a, b| a.from_s.total_cmp(&b.from_s));
    for (i, x) in r.iter().enumerate() {
        let overlaps = r.get(i + 1).is_some_and(|n| n.from_s < x.to_s);
        if !(x.from_s.is_finite() && x.to_s.is_finite() && x.from_s < x.to_s) || overlaps {
            return Err(Error::ConfigFile {
                file: label,
                problem: format!(
                    "range {}..{} s: each needs from_s < to_s, and ranges may not overlap",
                    x.from_s, x.to_s
                ),
            });
        }
    }
    Ok(r)
}

/// `seg` cut where the health ranges change: (range index or None, the part). Parts no
/// range covers have `None`.
fn split_by_ranges(
    seg: &resample::Segment,
    first_ns: i128,
    ranges: &[HealthRange],
) -> Vec<(Option<usize>, resample::Segment)> {
    let which = |k: usize| {
        let t = (seg.start_ns + k as i128 * resample::STEP_NS - first_ns) as f64 * 1e-9;
        ranges.iter().position(|r| r.from_s <= t && t < r.to_s)
    };
    let mut out: Vec<(Option<usize>, resample::Segment)> = vec![];
    for k in 0..seg.poses.len() {
        let w = which(k);
        match out.last_mut() {
            Some((last, part)) if *last == w => {
                part.poses.push(seg.poses[k]);
                part.cmds.push(seg.cmds[k]);
            }
            _ => out.push((
                w,
                resample::Segment {
                    start_ns: seg.start_ns + k as i128 * resample::STEP_NS,
                    poses: vec![seg.poses[k]],
                    cmds: vec![seg.cmds[k]],
                },
            )),
        }
    }
    out
}

/// A pose sample: time (ns), position, orientation.
#[derive(Clone, Copy, Debug)]
pub struct PoseSample {
    pub ns: i128,
    pub position: [f64; 3],
    pub orientation: DQuat,
}

/// What an import did, for the user.
#[derive(Debug, Default)]
pub struct ImportReport {
    pub files: Vec<PathBuf>,
    pub bytes_read: u64,
    pub poses: usize,
    pub commands: usize,
    /// Pose messages skipped: a non-finite or zero quaternion or position.
    pub bad_poses: usize,
    pub trials: Vec<(String, usize)>,
    /// Segments shorter than `min_trial_s`: (start s into the recording, length s).
    pub too_short: Vec<(f64, f64)>,
    /// Stretches no `--descriptions` range covers: (start s, length s).
    pub undescribed: Vec<(f64, f64)>,
    /// The most pose and command samples held at once while resampling.
    pub peak_held: usize,
    /// Pose messages that repeat the stamp before them: dropped, the first kept; and how
    /// many of them said a different pose.
    pub repeated_stamps: usize,
    pub repeated_differing: usize,
}

fn quat(q: &msgs::Quaternion) -> Option<DQuat> {
    let v = DQuat::from_xyzw(q.x, q.y, q.z, q.w);
    let n = v.length();
    (n.is_finite() && n > 1e-9).then(|| v / n)
}

fn pose_sample(ns: i128, p: &msgs::Vector3, q: &msgs::Quaternion) -> Option<PoseSample> {
    let position = [p.x, p.y, p.z];
    let orientation = quat(q)?;
    position.iter().all(|x| x.is_finite()).then_some(PoseSample { ns, position, orientation })
}

/// A command sample: time (ns), `[v, ω]`.
pub type CmdSample = (i128, [f64; 2]);

/// Every file of the bag, message by message into `rs`; finished trials into `sink`.
fn read_streams(
    files: &[PathBuf],
    o: &ImportOptions,
    rep: &mut ImportReport,
    rs: &mut resample::Resampler,
    sink: &mut TrialSink,
    progress: &mut dyn FnMut(u64),
) -> Result<()> {
    for file in files {
        let mut f = std::fs::File::open(file).map_err(Error::io(file, "cannot open the bag file"))?;
        let summary = bag::summary(&mut f, file)?;
        let topics = bag::topics(&summary);
        let kind = |name: &str, what: &str, flag: &str| -> Result<String> {
            let Some(t) = topics.iter().find(|t| t.name == name) else {
                let list: Vec<String> =
                    topics.iter().map(|t| format!("{} ({})", t.name, t.ros_type)).collect();
                return Err(Error::data(
                    file,
                    format!("no {what} topic {name:?}; pass {flag} one of: {}", list.join(", ")),
                ));
            };
            if t.encoding != "cdr" {
                return Err(Error::data(
                    file,
                    format!("topic {name}: message encoding {:?}, expected cdr", t.encoding),
                ));
            }
            Ok(t.ros_type.clone())
        };
        let odom_type = kind(&o.odom, "pose", "--odom")?;
        let cmd_type = kind(&o.cmd, "command", "--cmd")?;
        let unsupported = |topic: &str, ty: &str, allowed: &str| {
            Error::data(
                file,
                format!("topic {topic} has type {ty}, which zlik does not import; supported: {allowed}"),
            )
        };
        const POSE_TYPES: &str =
            "nav_msgs/msg/Odometry, geometry_msgs/msg/PoseStamped, tf2_msgs/msg/TFMessage";
        const CMD_TYPES: &str =
            "geometry_msgs/msg/Twist, geometry_msgs/msg/TwistStamped, ackermann_msgs/msg/AckermannDriveStamped";
        if !POSE_TYPES.split(", ").any(|t| t == odom_type) {
            return Err(unsupported(&o.odom, &odom_type, POSE_TYPES));
        }
        if !CMD_TYPES.split(", ").any(|t| t == cmd_type) {
            return Err(unsupported(&o.cmd, &cmd_type, CMD_TYPES));
        }
        let clock = |header: &msgs::Header, log: u64| match o.stamps {
            Stamps::Header => header.stamp.ns(),
            Stamps::Log => log as i128,
        };
        let wheelbase = o.vehicle.wheelbase_m;
        let mut handle = |topic: &str, log: u64, data: &[u8]| -> Result<()> {
            let bad =
                |e: String| Error::data(file, format!("topic {topic}, a message at log time {log} ns: {e}"));
            if topic == o.odom {
                let sample = match odom_type.as_str() {
                    "nav_msgs/msg/Odometry" => {
                        let m: msgs::Odometry = decode(data).map_err(bad)?;
                        Some(pose_sample(
                            clock(&m.header, log),
                            &m.pose.pose.position,
                            &m.pose.pose.orientation,
                        ))
                    }
                    "geometry_msgs/msg/PoseStamped" => {
                        let m: msgs::PoseStamped = decode(data).map_err(bad)?;
                        Some(pose_sample(clock(&m.header, log), &m.pose.position, &m.pose.orientation))
                    }
                    _ => {
                        let m: msgs::TfMessage = decode(data).map_err(bad)?;
                        m.transforms.iter().find(|t| t.child_frame_id.0 == o.child_frame).map(|t| {
                            pose_sample(
                                clock(&t.header, log),
                                &t.transform.translation,
                                &t.transform.rotation,
                            )
                        })
                    }
                };
                match sample {
                    Some(Some(s)) => {
                        rep.poses += 1;
                        rs.push_pose(s)?
                    }
                    Some(None) => rep.bad_poses += 1,
                    None => {}
                }
            }
            if topic == o.cmd {
                let (ns, u) = match cmd_type.as_str() {
                    "geometry_msgs/msg/Twist" => {
                        let m: msgs::Twist = decode(data).map_err(bad)?;
                        (log as i128, [m.linear.x, m.angular.z])
                    }
                    "geometry_msgs/msg/TwistStamped" => {
                        let m: msgs::TwistStamped = decode(data).map_err(bad)?;
                        (clock(&m.header, log), [m.twist.linear.x, m.twist.angular.z])
                    }
                    _ => {
                        let m: msgs::AckermannDriveStamped = decode(data).map_err(bad)?;
                        let v = m.drive.speed as f64;
                        (clock(&m.header, log), [v, v * (m.drive.steering_angle as f64).tan() / wheelbase])
                    }
                };
                if u.iter().any(|x| !x.is_finite()) {
                    return Err(bad(format!("a non-finite command {u:?}")));
                }
                rep.commands += 1;
                rs.push_cmd((ns, u))?;
            }
            sink.take(rs)
        };
        let wanted = [o.odom.as_str(), o.cmd.as_str()];
        bag::for_each(file, &mut f, &summary, &wanted, &mut handle, &mut |n| {
            rep.bytes_read += n;
            progress(n)
        })?;
    }
    Ok(())
}

/// Where finished trials go: cut where the health ranges change, labelled, and written
/// to the shard (created with the first trial, so a failed import leaves no file).
struct TrialSink<'a> {
    o: &'a ImportOptions,
    bag: &'a Path,
    stem: String,
    tmp: PathBuf,
    w: Option<crate::data::shard::ShardWriter>,
    segments: usize,
    rep: ImportReport,
}

impl TrialSink<'_> {
    fn take(&mut self, rs: &mut resample::Resampler) -> Result<()> {
        let first_ns = rs.first_ns.unwrap_or(0);
        while let Some(seg) = rs.done.pop_front() {
            self.segments += 1;
            let secs = |ns: i128| (ns - first_ns) as f64 * 1e-9;
            if self.o.ranges.is_empty() {
                self.write(self.o.description.clone(), self.o.damage_class, &seg, secs(seg.start_ns))?;
                continue;
            }
            for (r, part) in split_by_ranges(&seg, first_ns, &self.o.ranges) {
                let len_s = part.poses.len() as f64 / crate::data::RATE_HZ;
                match r.map(|r| &self.o.ranges[r]) {
                    None => self.rep.undescribed.push((secs(part.start_ns), len_s)),
                    Some(_) if len_s < self.o.min_trial_s => {
                        self.rep.too_short.push((secs(part.start_ns), len_s))
                    }
                    Some(h) => {
                        let class = h.damage_class.unwrap_or(self.o.damage_class);
                        self.write(h.description.clone(), class, &part, secs(part.start_ns))?
                    }
                }
            }
        }
        Ok(())
    }

    fn write(
        &mut self,
        description: String,
        damage_class: DamageClass,
        seg: &resample::Segment,
        from_s: f64,
    ) -> Result<()> {
        let id = format!("{}-{:03}", self.stem, self.rep.trials.len());
        let steps: Vec<Step> = seg
            .poses
            .iter()
            .zip(&seg.cmds)
            .enumerate()
            .map(|(k, (pose, cmd))| Step {
                trial_id: id.clone(),
                step: k as u64,
                t: k as f64 / crate::data::RATE_HZ,
                pose: *pose,
                cmd: *cmd,
                twist: None,
                actuation: None,
            })
            .collect();
        let trial = Trial {
            trial_id: id.clone(),
            rate_hz: crate::data::RATE_HZ,
            vehicle: self.o.vehicle.clone(),
            damage_class,
            health: serde_json::json!({"source": "ros2", "bag": self.bag.display().to_string(), "from_s": from_s}),
            description,
            onset: None,
        };
        let w = match &mut self.w {
            Some(w) => w,
            None => self.w.insert(crate::data::shard::ShardWriter::create(&self.tmp)?),
        };
        w.write_trial(&trial, &steps, u64::try_from(seg.start_ns.max(0)).unwrap_or(0))?;
        self.rep.trials.push((id, steps.len()));
        Ok(())
    }
}

/// Import `bag` into `out` (a dataset folder; one shard named after the bag), streaming:
/// memory holds one chunk, the samples not yet on the grid and one open trial.
pub fn import(
    bag: &Path,
    out: &Path,
    o: &ImportOptions,
    progress: &mut dyn FnMut(u64),
) -> Result<ImportReport> {
    let files = bag::mcap_files(bag)?;
    crate::util::ensure_writable_dir(out)?;
    let stem = bag.file_stem().and_then(|s| s.to_str()).unwrap_or("bag").to_string();
    let shard = out.join(format!("{stem}.mcap"));
    // Removed on every failure below; renamed into place at the end.
    let tmp = crate::util::TempFile::new(shard.with_extension("mcap.partial"));
    let mut sink = TrialSink {
        o,
        bag,
        stem,
        tmp: tmp.path.clone(),
        w: None,
        segments: 0,
        rep: ImportReport { files: files.clone(), ..Default::default() },
    };
    let mut rs = resample::Resampler::new(
        [o.odom.as_str(), o.cmd.as_str()],
        o.stamps,
        o.gap_s,
        o.min_trial_s,
        o.max_trial_s,
    );
    let mut rep = ImportReport::default();
    let read = read_streams(&files, o, &mut rep, &mut rs, &mut sink, progress).and_then(|()| {
        rs.finish();
        sink.take(&mut rs)
    });
    let w = sink.w.take();
    if let Err(e) = read {
        drop(w);
        return Err(e);
    }
    let mut rep = ImportReport {
        bytes_read: rep.bytes_read,
        poses: rep.poses,
        commands: rep.commands,
        bad_poses: rep.bad_poses,
        peak_held: rs.peak_held,
        repeated_stamps: rs.repeated_stamps,
        repeated_differing: rs.repeated_differing,
        ..sink.rep
    };
    rep.too_short.append(&mut rs.too_short);
    rep.too_short.sort_by(|a, b| a.0.total_cmp(&b.0));
    let Some(w) = w else {
        let why = if sink.segments > 0 {
            "no stretch with a --descriptions range at least --min-trial-s long".to_string()
        } else {
            format!(
                "no stretch of at least {} s with both poses ({} read, {} skipped as non-finite) and commands ({}) to import",
                o.min_trial_s, rep.poses, rep.bad_poses, rep.commands
            )
        };
        return Err(Error::data(bag, why));
    };
    w.finish()?;
    tmp.commit(&shard)?;
    Ok(rep)
}
