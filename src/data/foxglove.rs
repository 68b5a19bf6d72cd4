//! What Foxglove's 3D panel needs to show a shard: the vehicle's pose as
//! `foxglove.FrameTransform` (world → base_link) on `/tf` and `foxglove.PoseInFrame` on
//! `/zlik/pose`, JSON-encoded with the fields of Foxglove's published schemas
//! (github.com/foxglove/schemas). Orientations are quaternions there, ZYX Euler in ours.
use crate::data::pose::{rotation, Pose};
use glam::DQuat;
use serde_json::{json, Value};

pub const TF_TOPIC: &str = "/tf";
pub const POSE_TOPIC: &str = "/zlik/pose";
pub const TF_SCHEMA: &str = "foxglove.FrameTransform";
pub const POSE_SCHEMA: &str = "foxglove.PoseInFrame";
pub const WORLD_FRAME: &str = "world";
pub const VEHICLE_FRAME: &str = "base_link";

/// Log time of generated trial 0: 2025-01-01T00:00:00Z, a real epoch (viewers show
/// dates); a seed moves it by whole hours so sets of other seeds do not overlap.
pub const SIM_EPOCH_NS: u64 = 1_735_689_600 * 1_000_000_000;

pub fn seed_offset_ns(seed: u64) -> u64 {
    (seed % 10_000) * 3_600 * 1_000_000_000
}

fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn xyz(what: &str) -> Value {
    let n = |c: &str| json!({"type": "number", "description": format!("{c} of the {what}")});
    json!({"type": "object", "properties": {"x": n("x"), "y": n("y"), "z": n("z")}})
}

fn quaternion() -> Value {
    let n = |c: &str| json!({"type": "number", "description": format!("{c} component")});
    json!({"type": "object", "title": "foxglove.Quaternion",
        "properties": {"x": n("x"), "y": n("y"), "z": n("z"), "w": n("w")}})
}

fn stamp_schema() -> Value {
    json!({"type": "object", "title": "time", "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}})
}

/// JSON Schema of `foxglove.FrameTransform`.
pub fn tf_schema() -> String {
    json!({"title": TF_SCHEMA, "type": "object", "description": "The vehicle frame in the world frame",
        "properties": {
            "timestamp": stamp_schema(),
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": xyz("translation"),
            "rotation": quaternion()}})
    .to_string()
}

/// JSON Schema of `foxglove.PoseInFrame`.
pub fn pose_schema() -> String {
    json!({"title": POSE_SCHEMA, "type": "object", "description": "The vehicle's pose",
        "properties": {
            "timestamp": stamp_schema(),
            "frame_id": {"type": "string"},
            "pose": {"type": "object", "title": "foxglove.Pose", "properties": {
                "position": xyz("position"), "orientation": quaternion()}}}})
    .to_string()
}

fn quat_json(p: &Pose) -> Value {
    let q = DQuat::from_mat3(&rotation(p[3], p[4], p[5]));
    json!({"x": q.x, "y": q.y, "z": q.z, "w": q.w})
}

/// The `/tf` message of a pose at log time `ns`.
pub fn tf_message(ns: u64, p: &Pose) -> Vec<u8> {
    json!({"timestamp": time(ns), "parent_frame_id": WORLD_FRAME, "child_frame_id": VEHICLE_FRAME,
        "translation": {"x": p[0], "y": p[1], "z": p[2]}, "rotation": quat_json(p)})
    .to_string()
    .into_bytes()
}

/// The `/zlik/pose` message of a pose at log time `ns`.
pub fn pose_message(ns: u64, p: &Pose) -> Vec<u8> {
    json!({"timestamp": time(ns), "frame_id": WORLD_FRAME,
        "pose": {"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": quat_json(p)}})
    .to_string()
    .into_bytes()
}

/// `zlik data export-foxglove`: add `/tf` and `/zlik/pose` to a shard written before
/// they existed, every other message copied as it is (twist, actuation and unknown
/// topics included). Log times from before 2000 (older generators started at 0) move to
/// `SIM_EPOCH_NS` on, so viewers show a real date. Returns false when the shard already
/// has the channels.
pub fn add_to_shard(path: &std::path::Path) -> crate::Result<bool> {
    use crate::error::Error;
    use std::collections::HashMap;
    let bytes = std::fs::read(path).map_err(Error::io(path, "cannot read the shard"))?;
    let bad = |e: String| Error::data(path, e);
    let mut stream = mcap::MessageStream::new(&bytes).map_err(|e| bad(format!("not an MCAP file ({e})")))?;
    let tmp = path.with_extension("mcap.foxglove");
    let file = std::fs::File::create(&tmp).map_err(Error::io(&tmp, "cannot create the new shard"))?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library(concat!("zlik ", env!("CARGO_PKG_VERSION")))
        .create(std::io::BufWriter::new(file))
        .map_err(|e| bad(e.to_string()))?;
    let (tf, pose) = crate::data::shard::foxglove_channels(&mut w).map_err(|e| bad(e.to_string()))?;
    let mut ids: HashMap<u16, u16> = HashMap::new();
    let mut seq = 0u32;
    let mut shift: Option<u64> = None;
    let mut put = |w: &mut mcap::Writer<_>, channel: u16, ns: u64, data: &[u8]| {
        seq += 1;
        let h = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: seq,
            log_time: ns,
            publish_time: ns,
        };
        w.write_to_known_channel(&h, data).map_err(|e| bad(e.to_string()))
    };
    for m in stream.by_ref() {
        let m = m.map_err(|e| bad(format!("corrupt MCAP ({e})")))?;
        if m.channel.topic == TF_TOPIC || m.channel.topic == POSE_TOPIC {
            drop(w);
            std::fs::remove_file(&tmp).ok();
            return Ok(false);
        }
        let id = match ids.get(&m.channel.id) {
            Some(id) => *id,
            None => {
                let schema = match &m.channel.schema {
                    Some(s) => w.add_schema(&s.name, &s.encoding, &s.data).map_err(|e| bad(e.to_string()))?,
                    None => 0,
                };
                let meta = m.channel.metadata.clone();
                let id = w
                    .add_channel(schema, &m.channel.topic, &m.channel.message_encoding, &meta)
                    .map_err(|e| bad(e.to_string()))?;
                ids.insert(m.channel.id, id);
                id
            }
        };
        let sh =
            *shift.get_or_insert(if m.log_time < 946_684_800 * 1_000_000_000 { SIM_EPOCH_NS } else { 0 });
        let ns = m.log_time + sh;
        put(&mut w, id, ns, &m.data)?;
        if m.channel.topic == crate::data::schema::STEP_TOPIC {
            let step: crate::data::schema::Step = serde_json::from_slice(&m.data)
                .map_err(|e| bad(format!("a /zlik/step message does not parse ({e})")))?;
            put(&mut w, tf, ns, &tf_message(ns, &step.pose))?;
            put(&mut w, pose, ns, &pose_message(ns, &step.pose))?;
        }
    }
    w.finish().map_err(|e| bad(e.to_string()))?;
    drop(w);
    std::fs::rename(&tmp, path).map_err(Error::io(path, "cannot replace the shard"))?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quaternion_is_the_zyx_pose() {
        let p: Pose = [1.0, 2.0, 0.5, 0.1, -0.2, 2.5];
        let v: Value = serde_json::from_slice(&tf_message(SIM_EPOCH_NS + 1_500_000_000, &p)).unwrap();
        let r = &v["rotation"];
        let q = DQuat::from_xyzw(
            r["x"].as_f64().unwrap(),
            r["y"].as_f64().unwrap(),
            r["z"].as_f64().unwrap(),
            r["w"].as_f64().unwrap(),
        );
        let (roll, pitch, yaw) = crate::data::pose::euler(&glam::DMat3::from_quat(q));
        assert!((roll - 0.1).abs() < 1e-12 && (pitch + 0.2).abs() < 1e-12 && (yaw - 2.5).abs() < 1e-12);
        assert_eq!(v["timestamp"]["sec"], 1_735_689_601);
        assert_eq!(v["timestamp"]["nsec"], 500_000_000);
        assert_eq!(v["translation"]["z"], 0.5);
    }
}
