//! The ROS 2 (Jazzy) messages the gateway speaks, as serde structs in the field order of
//! their `.msg` definitions, and their CDR encoding: the 4-byte encapsulation header
//! `00 01 00 00` (CDR, little-endian) and the body by `cdr-encoding` (alignment counted from
//! the first byte after the header, as Fast-CDR does). A `float64[36]` covariance is six
//! `[f64; 6]` rows: a fixed array has no length prefix in CDR.

// The fields are those of the `.msg` definition each type names.
#![allow(missing_docs)]

use byteorder::LittleEndian;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// A ROS message type: its name and its RIHS01 type hash (REP 2011; the values rosbags'
/// `hash_rihs01` computes for Jazzy, checked by the interop test).
pub trait RosMessage: Serialize + DeserializeOwned {
    /// `pkg/msg/Type`.
    const NAME: &'static str;
    /// `RIHS01_<64 hex>`.
    const HASH: &'static str;

    /// The DDS type name rmw_zenoh puts in keys: `pkg::msg::dds_::Type_`.
    fn dds_name() -> String {
        let (package, name) = Self::NAME.split_once("/msg/").unwrap_or(("", Self::NAME));
        format!("{package}::msg::dds_::{name}_")
    }
}

/// The encapsulation header of CDR little-endian (PLAIN_CDR, options 0).
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// `message` as a CDR payload with its encapsulation header.
pub fn to_cdr<M: RosMessage>(message: &M) -> Vec<u8> {
    let body = cdr_encoding::to_vec::<M, LittleEndian>(message)
        .expect("ROS messages have known lengths and no maps");
    [CDR_LE.as_slice(), &body].concat()
}

/// A CDR payload as `M`, or what is wrong with it.
pub fn from_cdr<M: RosMessage>(payload: &[u8]) -> Result<M, String> {
    let Some((header, body)) = payload.split_at_checked(4) else {
        return Err(format!("{} bytes: shorter than the CDR encapsulation header", payload.len()));
    };
    if header[..2] != CDR_LE[..2] {
        return Err(format!(
            "encapsulation {:02x}{:02x}: only CDR little-endian (0001) is read",
            header[0], header[1]
        ));
    }
    cdr_encoding::from_bytes::<M, LittleEndian>(body)
        .map(|(m, _)| m)
        .map_err(|e| format!("not a {}: {e}", M::NAME))
}

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// `ns` since the Unix epoch.
    pub fn from_ns(ns: i64) -> Self {
        Time {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `geometry_msgs/msg/Vector3` (and the layout of `Point`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    /// A rotation by `theta` about z.
    pub fn yaw(theta: f64) -> Self {
        let (s, c) = (theta / 2.0).sin_cos();
        Quaternion { x: 0.0, y: 0.0, z: s, w: c }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

/// A `float64[36]` covariance, row-major.
pub type Covariance = [[f64; 6]; 6];

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    pub covariance: Covariance,
}

/// `nav_msgs/msg/Odometry`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

/// `nav_msgs/msg/Path`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub header: Header,
    pub poses: Vec<PoseStamped>,
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    pub label: String,
    pub size: u32,
    pub stride: u32,
}

/// `std_msgs/msg/MultiArrayLayout`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    pub dim: Vec<MultiArrayDimension>,
    pub data_offset: u32,
}

/// `std_msgs/msg/Float64MultiArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64MultiArray {
    pub layout: MultiArrayLayout,
    pub data: Vec<f64>,
}

macro_rules! ros_message {
    ($type:ty, $name:literal, $hash:literal) => {
        impl RosMessage for $type {
            const NAME: &'static str = $name;
            const HASH: &'static str = $hash;
        }
    };
}

ros_message!(
    Odometry,
    "nav_msgs/msg/Odometry",
    "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
);
ros_message!(
    Twist,
    "geometry_msgs/msg/Twist",
    "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
);
ros_message!(
    TwistStamped,
    "geometry_msgs/msg/TwistStamped",
    "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
);
ros_message!(
    Path,
    "nav_msgs/msg/Path",
    "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b"
);
ros_message!(
    Float64MultiArray,
    "std_msgs/msg/Float64MultiArray",
    "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f"
);

#[cfg(test)]
mod tests {
    use super::*;

    fn odometry() -> Odometry {
        Odometry {
            header: Header { stamp: Time { sec: 1, nanosec: 2 }, frame_id: "odom".into() },
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Vector3 { x: 1.5, y: -2.0, z: 0.0 },
                    orientation: Quaternion::yaw(0.3),
                },
                covariance: [[0.0; 6]; 6],
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: Vector3 { x: 0.5, y: 0.0, z: 0.0 },
                    angular: Vector3 { x: 0.0, y: 0.0, z: 0.1 },
                },
                covariance: [[0.0; 6]; 6],
            },
        }
    }

    #[test]
    fn odometry_has_the_layout_rosbags_writes() {
        let bytes = to_cdr(&odometry());
        // 724 B with these frame ids (research notes §3.4, from rosbags' serialize_cdr).
        assert_eq!(bytes.len(), 724);
        let head =
            "00010000 01000000 02000000 05000000 6f646f6d00 000000 0a000000 626173655f6c696e6b00";
        let head: Vec<u8> = head
            .replace(' ', "")
            .as_bytes()
            .chunks(2)
            .map(|h| u8::from_str_radix(std::str::from_utf8(h).unwrap(), 16).unwrap())
            .collect();
        assert_eq!(bytes[..head.len()], head);
        // Padding to 8 after "base_link\0" (ends at body offset 34): x at body offset 40.
        assert_eq!(bytes[4 + 40..4 + 48], 1.5f64.to_le_bytes());
        assert_eq!(from_cdr::<Odometry>(&bytes), Ok(odometry()));
    }

    #[test]
    fn a_twist_is_52_bytes_and_reads_back() {
        let t = Twist { linear: Vector3 { x: 0.5, y: 0.0, z: 0.0 }, ..Twist::default() };
        let bytes = to_cdr(&t);
        assert_eq!(bytes.len(), 52);
        assert_eq!(from_cdr::<Twist>(&bytes), Ok(t));
    }

    #[test]
    fn a_path_reads_back_and_bad_payloads_are_named() {
        let pose = |x| PoseStamped {
            header: Header { stamp: Time::default(), frame_id: "odom".into() },
            pose: Pose { position: Vector3 { x, y: 1.0, z: 0.0 }, ..Pose::default() },
        };
        let path = Path { header: Header::default(), poses: vec![pose(1.0), pose(2.0)] };
        assert_eq!(from_cdr::<Path>(&to_cdr(&path)), Ok(path));
        assert!(from_cdr::<Twist>(&[0, 1]).unwrap_err().contains("shorter"));
        assert!(from_cdr::<Twist>(&[0, 0, 0, 0]).unwrap_err().contains("little-endian"));
        assert!(
            from_cdr::<Twist>(&[0, 1, 0, 0, 1]).unwrap_err().contains("geometry_msgs/msg/Twist")
        );
    }

    #[test]
    fn dds_names_are_the_ones_rmw_zenoh_keys_use() {
        assert_eq!(Odometry::dds_name(), "nav_msgs::msg::dds_::Odometry_");
        assert_eq!(Float64MultiArray::dds_name(), "std_msgs::msg::dds_::Float64MultiArray_");
    }
}
