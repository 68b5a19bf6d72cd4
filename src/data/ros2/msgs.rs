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
    pub frame_id: CdrString,
}

/// The longest string a message may hold (a frame id is a few bytes).
const MAX_STRING: u32 = 1 << 16;

/// A CDR string (u32 length with the NUL, the bytes) whose length is checked before any
/// memory is taken: the `cdr` crate allocates a string's declared length before reading
/// it, so one corrupt length in a bag would abort the process (found by the fuzzer).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CdrString(pub String);

impl<'de> Deserialize<'de> for CdrString {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Bytes;
        impl<'de> serde::de::Visitor<'de> for Bytes {
            type Value = CdrString;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "a CDR string of at most {MAX_STRING} bytes")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<CdrString, A::Error> {
                use serde::de::Error;
                let len: u32 = seq.next_element()?.ok_or_else(|| A::Error::custom("a string's length"))?;
                if len > MAX_STRING {
                    return Err(A::Error::custom(format!(
                        "a string of {len} bytes, over {MAX_STRING}: the message is corrupt"
                    )));
                }
                let mut b = Vec::with_capacity(len as usize);
                for _ in 0..len {
                    b.push(seq.next_element::<u8>()?.ok_or_else(|| A::Error::custom("a string's bytes"))?);
                }
                b.pop(); // the terminating NUL
                String::from_utf8(b)
                    .map(CdrString)
                    .map_err(|_| A::Error::custom("a string that is not UTF-8"))
            }
        }
        // CDR has no framing: a tuple reads the length and then as many bytes as it says.
        d.deserialize_tuple(usize::MAX, Bytes)
    }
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
    pub child_frame_id: CdrString,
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
    pub child_frame_id: CdrString,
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A header as rosbag2 stores it: CDR little-endian, stamp, then the frame id.
    fn header(len: u32, text: &[u8]) -> Vec<u8> {
        let mut b = vec![0, 1, 0, 0];
        b.extend(7i32.to_le_bytes());
        b.extend(9u32.to_le_bytes());
        b.extend(len.to_le_bytes());
        b.extend(text);
        b
    }

    #[test]
    fn a_string_length_past_the_message_is_an_error_not_an_abort() {
        let h: Header = decode(&header(5, b"odom\0")).unwrap();
        assert_eq!((h.stamp.ns(), h.frame_id.0.as_str()), (7_000_000_009, "odom"));
        let e = decode::<Header>(&header(0xFFFF_FFF0, b"odom\0")).unwrap_err();
        assert!(e.contains("over 65536"), "{e}");
        assert!(decode::<Header>(&header(9, b"odom\0")).is_err(), "a length past the end");
    }
}
