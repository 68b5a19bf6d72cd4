//! `zlik data import-ros2`: a real robot's rosbag2 recording → shards in our format
//! (SPEC §2.2). Poses come from `nav_msgs/msg/Odometry`, `geometry_msgs/msg/PoseStamped`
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Stamps {
    Header,
    Log,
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

/// Poses `[ns, sample]` and commands `[ns, [v, ω]]` of every file of the bag.
fn read_streams(
    files: &[PathBuf],
    o: &ImportOptions,
    rep: &mut ImportReport,
    progress: &mut dyn FnMut(u64),
) -> Result<(Vec<PoseSample>, Vec<CmdSample>)> {
    let (mut poses, mut cmds) = (vec![], vec![]);
    for file in files {
        let mut f = std::fs::File::open(file).map_err(Error::io(file, "cannot open the bag file"))?;
        let topics = bag::topics(&bag::summary(&mut f, file)?);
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
                        m.transforms.iter().find(|t| t.child_frame_id == o.child_frame).map(|t| {
                            pose_sample(
                                clock(&t.header, log),
                                &t.transform.translation,
                                &t.transform.rotation,
                            )
                        })
                    }
                };
                match sample {
                    Some(Some(s)) => poses.push(s),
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
                cmds.push((ns, u));
            }
            Ok(())
        };
        let wanted = [o.odom.as_str(), o.cmd.as_str()];
        bag::for_each(file, &wanted, &mut handle, &mut |n| {
            rep.bytes_read += n;
            progress(n)
        })?;
    }
    rep.poses = poses.len();
    rep.commands = cmds.len();
    Ok((poses, cmds))
}

/// Import `bag` into `out` (a dataset folder; one shard named after the bag).
pub fn import(
    bag: &Path,
    out: &Path,
    o: &ImportOptions,
    progress: &mut dyn FnMut(u64),
) -> Result<ImportReport> {
    let files = bag::mcap_files(bag)?;
    let mut rep = ImportReport { files: files.clone(), ..Default::default() };
    let (poses, cmds) = read_streams(&files, o, &mut rep, progress)?;
    resample::check_monotonic(&poses.iter().map(|p| p.ns).collect::<Vec<_>>(), &o.odom, o.stamps)?;
    resample::check_monotonic(&cmds.iter().map(|c| c.0).collect::<Vec<_>>(), &o.cmd, o.stamps)?;
    let segments = resample::segments(&poses, &cmds, o.gap_s, o.min_trial_s, &mut rep.too_short);
    if segments.is_empty() {
        return Err(Error::data(
            bag,
            format!(
                "no stretch of at least {} s with both poses ({} read, {} skipped as non-finite) and commands ({}) to import",
                o.min_trial_s, rep.poses, rep.bad_poses, rep.commands
            ),
        ));
    }
    crate::util::ensure_writable_dir(out)?;
    let stem = bag.file_stem().and_then(|s| s.to_str()).unwrap_or("bag").to_string();
    let shard = out.join(format!("{stem}.mcap"));
    let tmp = shard.with_extension("mcap.partial");
    let mut w = crate::data::shard::ShardWriter::create(&tmp)?;
    let first_ns = poses.first().map_or(0, |p| p.ns);
    let secs = |ns: i128| (ns - first_ns) as f64 * 1e-9;
    let mut parts: Vec<(String, DamageClass, resample::Segment)> = vec![];
    for seg in &segments {
        if o.ranges.is_empty() {
            parts.push((o.description.clone(), o.damage_class, seg.clone()));
            continue;
        }
        for (r, part) in split_by_ranges(seg, first_ns, &o.ranges) {
            let len_s = part.poses.len() as f64 / crate::data::RATE_HZ;
            match r.map(|r| &o.ranges[r]) {
                None => rep.undescribed.push((secs(part.start_ns), len_s)),
                Some(_) if len_s < o.min_trial_s => rep.too_short.push((secs(part.start_ns), len_s)),
                Some(h) => {
                    parts.push((h.description.clone(), h.damage_class.unwrap_or(o.damage_class), part))
                }
            }
        }
    }
    for (i, (description, damage_class, seg)) in parts.iter().enumerate() {
        let id = format!("{stem}-{i:03}");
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
            vehicle: o.vehicle.clone(),
            damage_class: *damage_class,
            health: serde_json::json!({"source": "ros2", "bag": bag.display().to_string(), "from_s": secs(seg.start_ns)}),
            description: description.clone(),
        };
        let start = u64::try_from(seg.start_ns.max(0)).unwrap_or(0);
        w.write_trial(&trial, &steps, start)?;
        rep.trials.push((id, steps.len()));
    }
    if parts.is_empty() {
        drop(w);
        std::fs::remove_file(&tmp).ok();
        return Err(Error::data(bag, "no stretch with a --descriptions range at least --min-trial-s long"));
    }
    w.finish()?;
    std::fs::rename(&tmp, &shard).map_err(Error::io(&shard, "cannot move the finished shard into place"))?;
    Ok(rep)
}
