//! The ROS 2 wire, pure: rmw_zenoh's key expressions and liveliness tokens ([`graph`]), its
//! sample attachment ([`attachment`]) and the CDR messages the gateway speaks ([`messages`]).
//! No session, socket or clock: the Zenoh adapter (`crate::zenoh::ros2`) and the recording
//! both build on it.

pub mod attachment;
pub mod graph;
pub mod messages;

use ugv_control::State;

use messages::{
    Covariance, Header, Odometry, Pose, PoseWithCovariance, Quaternion, Time, Twist,
    TwistWithCovariance, Vector3,
};

/// `nav_msgs/msg/Odometry` as MCAP's `ros2msg` schema: the `.msg` text with its dependencies.
pub const ODOMETRY_MSGDEF: &str = include_str!("odometry.msg");

/// The odometry of a vehicle state (eq. (1)'s x, y, θ, v, ω), stamped `stamp`; `frames` =
/// (odom, base).
pub fn odometry(s: &State, stamp: Time, frames: &(String, String)) -> Odometry {
    Odometry {
        header: Header { stamp, frame_id: frames.0.clone() },
        child_frame_id: frames.1.clone(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Vector3 { x: s.x, y: s.y, z: 0.0 },
                orientation: Quaternion::yaw(s.theta),
            },
            covariance: Covariance::default(),
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 { x: s.v, ..Vector3::default() },
                angular: Vector3 { z: s.omega, ..Vector3::default() },
            },
            covariance: Covariance::default(),
        },
    }
}
