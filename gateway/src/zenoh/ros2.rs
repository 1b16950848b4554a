//! The gateway as a ROS 2 node on rmw_zenoh (Jazzy), on the `[zenoh]` session (`[ros2]`):
//!
//! - publishes `nav_msgs/msg/Odometry` on `<ns>/odom` (pose x, y, θ as a yaw quaternion and
//!   twist v, ω of the plant state eq. (1) measures; `odom_frame` → `base_frame`; stamped
//!   with the system clock) and `std_msgs/msg/Float64MultiArray` on `<ns>/tracking`: the
//!   errors of eq. (5) and the velocity errors of eq. (12), the lumped estimates, the
//!   torques sent and law E's wheel-friction estimates (NaN with the paper's laws), in the
//!   order of [`TRACKING_FIELDS`] (also the array's dimension label);
//!   both decimated by tick to `rate_hz`;
//! - subscribes `geometry_msgs/msg/Twist` and `TwistStamped` on `<ns>/cmd_vel` as teleop
//!   (linear.x, angular.z; the teleop deadline and limits apply, and refusals are answered on
//!   `ugv/<id>/errors`) and `nav_msgs/msg/Path` on `<ns>/plan` as a waypoint path (positions
//!   in `odom_frame`, default limits), replacing the active trajectory;
//! - holds the liveliness tokens of the node and each endpoint, so `ros2 topic list`, `echo`
//!   and `pub` find them, and sends rmw_zenoh's attachment with every sample; like rmw_zenoh,
//!   takes no sample without one (answered on `errors`), nor one of another type hash (its key
//!   is not ours).
//!
//! With `http.token` set, the session must be authenticated as for every Zenoh command.

use std::sync::Arc;

use anyhow::anyhow;
use ugv_planner::teleop::TeleopSetpoint;
use ugv_planner::{Limits, TrajectoryRequest, Waypoint, WaypointPath};
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;

use crate::config::Ros2Config;
use crate::ros2_wire::attachment::{Attachment, Sequence};
use crate::ros2_wire::graph::{Endpoint, Node, Role, gid, resolve};
use crate::ros2_wire::messages::*;
use crate::ros2_wire::odometry;
use crate::service::error_body::ErrorBody;
use crate::service::parts;
use crate::service::telemetry::{StateReport, WheelFrictionReport};
use crate::service::{Service, SubmitMode};

/// The values on the tracking topic, in order.
pub const TRACKING_FIELDS: [&str; 13] = [
    "xe_m",
    "ye_m",
    "thetae_rad",
    "ve_mps",
    "omegae_radps",
    "estimate_tau_d1_nm",
    "estimate_tau_d2_nm",
    "torque_right_nm",
    "torque_left_nm",
    "coulomb_right_nm",
    "coulomb_left_nm",
    "viscous_right_nm_s_per_rad",
    "viscous_left_nm_s_per_rad",
];

/// History depth announced for every endpoint (KEEP_LAST, as rclcpp's default 10).
const DEPTH: u32 = 10;

/// The node's endpoints and their tasks on `session`; the tasks hold the tokens.
pub(crate) async fn start(
    session: &zenoh::Session,
    cfg: &Ros2Config,
    app: Arc<Service>,
    refusals: crate::zenoh::Refusals,
) -> anyhow::Result<Vec<tokio::task::JoinHandle<()>>> {
    let node = Node {
        domain_id: cfg.domain_id,
        zid: session.zid().to_string(),
        namespace: cfg.namespace.clone(),
        name: cfg.node_name.clone(),
    };
    let declare = |key: String| {
        let liveliness = session.liveliness();
        async move { liveliness.declare_token(&key).await.map_err(|e| anyhow!("declaring {key}: {e}")) }
    };
    let mut tokens = vec![declare(node.token()).await?];
    let mut tasks = Vec::new();
    let mut endpoints = 0;
    let mut endpoint = |role, topic: &str, dds_type: String, hash: &str| {
        endpoints += 1;
        let topic = resolve(&cfg.namespace, topic);
        Endpoint { id: endpoints, role, topic, dds_type, hash: hash.into(), depth: DEPTH }
    };
    let odom = endpoint(Role::Publisher, &cfg.topics.odom, Odometry::dds_name(), Odometry::HASH);
    let tracking = endpoint(
        Role::Publisher,
        &cfg.topics.tracking,
        Float64MultiArray::dds_name(),
        Float64MultiArray::HASH,
    );
    let twist = endpoint(Role::Subscription, &cfg.topics.cmd_vel, Twist::dds_name(), Twist::HASH);
    let stamped = endpoint(
        Role::Subscription,
        &cfg.topics.cmd_vel,
        TwistStamped::dds_name(),
        TwistStamped::HASH,
    );
    let plan = endpoint(Role::Subscription, &cfg.topics.plan, Path::dds_name(), Path::HASH);

    let mut publishers = Vec::new();
    for e in [&odom, &tracking] {
        let key = node.data_key(e);
        let publisher = session
            .declare_publisher(key.clone())
            .encoding(Encoding::APPLICATION_CDR)
            .congestion_control(CongestionControl::Drop)
            .await
            .map_err(|e| anyhow!("declaring {key}: {e}"))?;
        let token = node.endpoint_token(e);
        publishers.push((publisher, Sequence::new(gid(&token))));
        tokens.push(declare(token).await?);
    }
    {
        let mut ticks = app.hub.ticks_at(cfg.rate_hz);
        let frames = (cfg.odom_frame.clone(), cfg.base_frame.clone());
        tasks.push(tokio::spawn(async move {
            while let Some(t) = ticks.next().await {
                let s = StateReport::from(&t);
                let now_ns = now_ns();
                let odom = odometry(&s.vehicle_state(), Time::from_ns(now_ns), &frames);
                let payloads = [to_cdr(&odom), to_cdr(&tracking_array(&s))];
                for ((publisher, seq), payload) in publishers.iter_mut().zip(payloads) {
                    let attachment = seq.next(now_ns).to_bytes().to_vec();
                    let _ = publisher.put(payload).attachment(attachment).await;
                }
            }
        }));
    }

    for (e, kind) in
        [(&twist, Inbound::Twist), (&stamped, Inbound::TwistStamped), (&plan, Inbound::Path)]
    {
        let key = node.data_key(e);
        let sub = session
            .declare_subscriber(key.clone())
            .await
            .map_err(|e| anyhow!("declaring {key}: {e}"))?;
        tokens.push(declare(node.endpoint_token(e)).await?);
        let (app, refusals, odom_frame) = (app.clone(), refusals.clone(), cfg.odom_frame.clone());
        let part = if matches!(kind, Inbound::Path) { "ros2-plan" } else { "ros2-cmd-vel" };
        app.hub.parts.started(part);
        tasks.push(tokio::spawn(async move {
            while let Ok(sample) = sub.recv_async().await {
                parts::guarded(&app.hub.parts, part, async {
                    // As rmw_zenoh's own subscriptions: no sample without its attachment.
                    let attachment = sample.attachment().map(|a| a.to_bytes());
                    let attached =
                        Attachment::from_bytes(attachment.as_deref().unwrap_or_default());
                    let payload = sample.payload().to_bytes();
                    let taken = match attached {
                        Ok(_) => receive(kind, &payload, &app, &odom_frame).await,
                        Err(detail) => {
                            Err(ErrorBody { error: "invalid_attachment", detail, field: None })
                        }
                    };
                    if let Err(body) = taken {
                        refusals.report(body).await;
                    }
                })
                .await;
            }
        }));
    }

    tasks.push(tokio::spawn(async move {
        // Keep the tokens for the life of the session.
        let _tokens = tokens;
        std::future::pending::<()>().await;
    }));
    tracing::info!(
        node = %format!("{}/{}", cfg.namespace.trim_end_matches('/'), cfg.node_name),
        domain_id = cfg.domain_id,
        "ROS 2 node on rmw_zenoh: {}, {} out; {}, {} in",
        odom.topic,
        tracking.topic,
        twist.topic,
        plan.topic
    );
    Ok(tasks)
}

/// What one of our subscriptions receives.
#[derive(Debug, Clone, Copy)]
enum Inbound {
    Twist,
    TwistStamped,
    Path,
}

/// Decodes `payload` and hands it to the service: teleop, or a trajectory.
async fn receive(
    kind: Inbound,
    payload: &[u8],
    app: &Service,
    odom_frame: &str,
) -> Result<(), ErrorBody> {
    let malformed = |detail: String| ErrorBody { error: "malformed_cdr", detail, field: None };
    let twist = match kind {
        Inbound::Twist => from_cdr::<Twist>(payload),
        Inbound::TwistStamped => from_cdr::<TwistStamped>(payload).map(|m| m.twist),
        Inbound::Path => {
            let path = from_cdr::<Path>(payload).map_err(malformed)?;
            let request = waypoints(&path, odom_frame, app.params.tunables().path_limits())?;
            let submitted = app.submit(&request, SubmitMode::Replace).await;
            return submitted.map(|_| ()).map_err(|e| super::error_body(&e));
        }
    };
    let t = twist.map_err(malformed)?;
    let sp = TeleopSetpoint { v_mps: t.linear.x, omega_radps: t.angular.z };
    app.teleop(sp).map_err(|e| super::error_body(&e))
}

/// A `nav_msgs/Path` in `odom_frame` as a waypoint path through its positions, planned
/// within `limits`.
fn waypoints(
    path: &Path,
    odom_frame: &str,
    limits: Limits,
) -> Result<TrajectoryRequest, ErrorBody> {
    if path.header.frame_id != odom_frame {
        return Err(ErrorBody {
            error: "invalid_trajectory",
            detail: format!(
                "a path in frame {:?}: the gateway plans in {odom_frame:?} (ros2.odom_frame)",
                path.header.frame_id
            ),
            field: Some("header.frame_id".into()),
        });
    }
    let points = path
        .poses
        .iter()
        .map(|p| Waypoint {
            x_m: p.pose.position.x,
            y_m: p.pose.position.y,
            heading_rad: None,
            speed_mps: None,
        })
        .collect();
    Ok(TrajectoryRequest::Waypoints(WaypointPath {
        points,
        limits,
        stop_at_end: true,
        looped: false,
        start_from_current_pose: false,
    }))
}

/// The tracking values of one tick, in the order of [`TRACKING_FIELDS`].
fn tracking_array(s: &StateReport) -> Float64MultiArray {
    // NaN where the law estimates no friction (the paper's laws).
    let friction = s.wheel_friction.unwrap_or(WheelFrictionReport {
        coulomb_nm: [f64::NAN; 2],
        viscous_nm_s_per_rad: [f64::NAN; 2],
    });
    let data = vec![
        s.xe_m,
        s.ye_m,
        s.thetae_rad,
        s.ve_mps,
        s.omegae_radps,
        s.estimate_nm[0],
        s.estimate_nm[1],
        s.torque_nm[0],
        s.torque_nm[1],
        friction.coulomb_nm[0],
        friction.coulomb_nm[1],
        friction.viscous_nm_s_per_rad[0],
        friction.viscous_nm_s_per_rad[1],
    ];
    let dim = MultiArrayDimension {
        label: TRACKING_FIELDS.join(","),
        size: data.len() as u32,
        stride: data.len() as u32,
    };
    Float64MultiArray { layout: MultiArrayLayout { dim: vec![dim], data_offset: 0 }, data }
}

/// The system clock, ns since the Unix epoch (ROS time without a simulated clock).
fn now_ns() -> i64 {
    let d = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    d.as_nanos() as i64
}
