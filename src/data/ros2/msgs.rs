//! The ROS 2 messages a recording's odometry and commands come in, as their CDR layout
//! (OMG CDR, what rosbag2 stores; decoded by the `cdr` crate, fields in .msg order).
use serde::Deserialize;

#[derive(Clone, Copy, Debug, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub fn ns(&self) -> i128 {
        self.sec as i128 * 1_000_000_000 + self.nanosec as i128
    }
}

#[derive(Clone, Debug, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

#[derive(Clone, Copy, Debug, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Clone, Copy, Debug, Deserialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

#[derive(Clone, Copy, Debug, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// A row-major 6×6 covariance (`float64[36]`: a fixed array, no length prefix).
type Covariance = [[f64; 6]; 6];

#[derive(Clone, Copy, Debug, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    pub covariance: Covariance,
}

#[derive(Clone, Copy, Debug, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    pub covariance: Covariance,
}

/// `nav_msgs/msg/Odometry`: pose in `header.frame_id`, twist in `child_frame_id`.
#[derive(Clone, Debug, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

/// `geometry_msgs/msg/PoseStamped` (motion capture).
#[derive(Clone, Debug, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

#[derive(Clone, Copy, Debug, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

#[derive(Clone, Debug, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Clone, Debug, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}

#[derive(Clone, Copy, Debug, Deserialize)]
pub struct AckermannDrive {
    pub steering_angle: f32,
    pub steering_angle_velocity: f32,
    pub speed: f32,
    pub acceleration: f32,
    pub jerk: f32,
}

/// `ackermann_msgs/msg/AckermannDriveStamped`.
#[derive(Clone, Debug, Deserialize)]
pub struct AckermannDriveStamped {
    pub header: Header,
    pub drive: AckermannDrive,
}

/// Decode one CDR message (its 4-byte encapsulation header first, as rosbag2 stores it).
pub fn decode<'de, T: Deserialize<'de>>(data: &'de [u8]) -> Result<T, String> {
    cdr::deserialize::<T>(data).map_err(|e| e.to_string())
}
