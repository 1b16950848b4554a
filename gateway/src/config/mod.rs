//! The gateway's configuration: one strict TOML file (unknown fields are errors) with an
//! explicit [`Config::validate`] that names the field, the value and the allowed range.
//! Secrets may come from the environment: `UGV_API_TOKEN` overrides `http.token`.

pub mod sinks;

use std::net::SocketAddr;
use std::path::Path;

use anyhow::Context;
use serde::Deserialize;
use ugv_control::{ControlLaw, Gains, Law, Tuning, Vehicle};
use ugv_planner::TeleopLimits;

use crate::core::failsafe::FailsafeAction;
use crate::core::tunables::Tunables;

/// The environment variable that overrides `http.token`.
pub const TOKEN_ENV: &str = "UGV_API_TOKEN";

/// The environment variable that overrides the MAVLink signing keys (back end and ground
/// station).
pub const MAVLINK_KEY_ENV: &str = "UGV_MAVLINK_KEY";

/// A configuration value out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value} is out of range: must be {allowed}")]
pub struct ConfigError {
    /// Dotted path of the field, e.g. `control.rate_hz`.
    pub field: String,
    /// The rejected value, as text.
    pub value: String,
    /// The allowed range, in words.
    pub allowed: String,
}

/// `value` of `field` is not `allowed`.
fn bad_value(field: &str, value: String, allowed: &str) -> ConfigError {
    ConfigError { field: field.into(), value, allowed: allowed.into() }
}

/// The settings every CAN back end shares: the interface, two distinct node ids in `ids`,
/// the gear ratio and the mounting directions.
fn check_can(
    iface: &str,
    nodes: [u8; 2],
    ids: std::ops::RangeInclusive<u8>,
    gear_ratio: f64,
    direction: [f64; 2],
) -> Result<(), ConfigError> {
    if iface.is_empty() || iface.len() > 15 {
        return Err(bad_value(
            "backend.iface",
            format!("{iface:?}"),
            "a network interface name of 1 to 15 characters",
        ));
    }
    for (name, node) in [("backend.right_node", nodes[0]), ("backend.left_node", nodes[1])] {
        check(name, f64::from(node), f64::from(*ids.start()), f64::from(*ids.end()))?;
    }
    if nodes[0] == nodes[1] {
        return Err(bad_value(
            "backend.left_node",
            nodes[1].to_string(),
            "different from backend.right_node",
        ));
    }
    check("backend.gear_ratio", gear_ratio, 1e-3, 1e3)?;
    for (i, d) in direction.iter().enumerate() {
        if *d != 1.0 && *d != -1.0 {
            return Err(bad_value(&format!("backend.direction[{i}]"), d.to_string(), "+1 or -1"));
        }
    }
    Ok(())
}

fn check(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(ConfigError {
            field: field.into(),
            value: value.to_string(),
            allowed: format!("in [{lo}, {hi}]"),
        })
    }
}

/// `value` must be finite, > 0 and at most `hi`.
fn check_positive(field: &str, value: f64, hi: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 && value <= hi {
        Ok(())
    } else {
        Err(ConfigError {
            field: field.into(),
            value: value.to_string(),
            allowed: format!("in (0, {hi}]"),
        })
    }
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// This rover's name on the network (`ugv/<robot_id>/…`).
    pub robot_id: String,
    /// HTTP API.
    pub http: HttpConfig,
    /// Control loop.
    pub control: ControlConfig,
    /// Nominal vehicle parameters the controller is designed with.
    pub vehicle: Vehicle,
    /// Supervisor limits and watchdogs.
    pub limits: LimitsConfig,
    /// The vehicle back end.
    pub backend: BackendConfig,
    /// Zenoh.
    pub zenoh: ZenohConfig,
    /// The MAVLink ground-station link (optional).
    #[serde(default)]
    pub ground_station: Option<GroundStationConfig>,
    /// ROS 2 over rmw_zenoh (optional).
    #[serde(default)]
    pub ros2: Option<Ros2Config>,
    /// Every arming to MCAP (optional).
    #[serde(default)]
    pub recording: Option<sinks::RecordingConfig>,
    /// Foxglove live (optional).
    #[serde(default)]
    pub foxglove: Option<sinks::FoxgloveConfig>,
    /// The log (`[log]`, optional: its defaults).
    #[serde(default)]
    pub log: LogConfig,
    /// The HTTP/Zenoh operator's failsafe (optional): an operator that sends heartbeats
    /// (`POST /v1/operator/heartbeat`, Zenoh `cmd` `heartbeat`) and falls silent while the
    /// rover tracks trips it. `action` is `hold` or `continue`.
    #[serde(default)]
    pub operator_failsafe: Option<FailsafeConfig>,
}

/// The gateway as a ROS 2 node on rmw_zenoh (`[ros2]`): on the `[zenoh]` session, which must
/// reach the ROS graph's router (`rmw_zenohd`, `tcp/127.0.0.1:7447` by default); off with
/// `zenoh.enabled = false`, like everything on Zenoh.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Config {
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u32,
    /// The node's namespace, absolute (e.g. `/rover1`); relative topic names resolve in it.
    pub namespace: String,
    /// The node's name.
    pub node_name: String,
    /// Rate of the odometry and tracking topics, Hz (decimated by tick, as telemetry).
    pub rate_hz: f64,
    /// `header.frame_id` of the odometry (the world-fixed frame); paths must be in it.
    pub odom_frame: String,
    /// `child_frame_id` of the odometry (the rover).
    pub base_frame: String,
    /// Topic names, relative to the namespace unless they start with `/`.
    pub topics: Ros2Topics,
}

/// The ROS 2 topics (`[ros2.topics]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Topics {
    /// `nav_msgs/msg/Odometry` out.
    pub odom: String,
    /// `std_msgs/msg/Float64MultiArray` out: tracking errors, estimates and torques.
    pub tracking: String,
    /// `geometry_msgs/msg/Twist` or `TwistStamped` in: teleop.
    pub cmd_vel: String,
    /// `nav_msgs/msg/Path` in: a waypoint path to track.
    pub plan: String,
}

/// A MAVLink link's own end: connection string, our ids, signing.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MavlinkLinkConfig {
    /// Connection string: `udpin:`, `udpout:`, `tcpin:`, `tcpout:` HOST:PORT or
    /// `serial:PATH:BAUD`.
    pub address: String,
    /// Our system id.
    pub system_id: u8,
    /// Our component id.
    pub component_id: u8,
    /// MAVLink 2 signing key, 64 hex digits (or `UGV_MAVLINK_KEY`).
    #[serde(default)]
    pub signing_key: Option<String>,
}

/// The MAVLink back end.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MavlinkConfig {
    /// Our end of the link (`[backend.link]`).
    pub link: MavlinkLinkConfig,
    /// The rover's system id.
    pub target_system: u8,
    /// The rover's component id (1 = autopilot).
    pub target_component: u8,
    /// `actuator`, `velocity-px4`, `velocity-yaw-rate` or `velocity-ardupilot` (`docs/mavlink.md`:
    /// what each controls).
    pub profile: String,
    /// Wheel torque that actuator control ±1 means, N·m.
    pub max_wheel_torque_nm: f64,
    /// Speed of thrust 1 in the ArduPilot profile (its WP_SPEED), m/s.
    pub cruise_speed_mps: f64,
    /// In `velocity-px4`, how far ahead the commanded velocity points: 1 / PX4's RO_YAW_P, s.
    #[serde(default = "default_steering_horizon_s")]
    pub steering_horizon_s: f64,
    /// No rover HEARTBEAT for this long is a lost link, s.
    pub heartbeat_timeout_s: f64,
    /// No ODOMETRY (or LOCAL_POSITION_NED) for this long is a state timeout, s.
    pub state_timeout_s: f64,
    /// Wait for a COMMAND_ACK this long before retrying, s.
    pub ack_timeout_s: f64,
    /// Retries of an unacknowledged arm or disarm.
    pub command_retries: u32,
    /// How long the autopilot may answer an arm or its mode switch TEMPORARILY_REJECTED
    /// (still coming up) and be asked again before the arm counts as refused, s.
    #[serde(default = "default_arm_timeout_s")]
    pub arm_timeout_s: f64,
    /// Least setpoint rate, Hz (faster than the autopilot's offboard-loss timeout).
    pub keepalive_hz: f64,
    /// Most setpoints per second (none: one per changed command); 50 fits any profile into
    /// a 57 600-baud radio with ODOMETRY at 100 Hz.
    #[serde(default)]
    pub max_setpoint_hz: Option<f64>,
    /// Custom mode to switch to before arming (PX4 OFFBOARD = 6, ArduPilot Rover GUIDED =
    /// 15); none by default.
    #[serde(default)]
    pub set_mode: Option<u32>,
}

/// The ground-station link: mission upload, progress, the rover's position.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundStationConfig {
    /// Our end of the link (`[ground_station.link]`; the ids the ground station sees as
    /// the vehicle's).
    pub link: MavlinkLinkConfig,
    /// Wait for each requested mission item this long before asking again, s.
    pub item_timeout_s: f64,
    /// Ask this many times more before cancelling an upload.
    pub retries: u32,
    /// Rate of LOCAL_POSITION_NED, ATTITUDE and ODOMETRY to the ground station, Hz.
    pub telemetry_hz: f64,
    /// Home for global waypoints: latitude, degrees (with `home_lon_deg`).
    #[serde(default)]
    pub home_lat_deg: Option<f64>,
    /// Home for global waypoints: longitude, degrees.
    #[serde(default)]
    pub home_lon_deg: Option<f64>,
    /// What to do when every ground station falls silent while the rover drives in a mode
    /// one commanded (`[ground_station.failsafe]`; without it, nothing: ArduPilot's
    /// FS_GCS_ENABLE = 0).
    #[serde(default)]
    pub failsafe: Option<FailsafeConfig>,
}

/// The log.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    /// At most this many lines a second reach the log; the rest are dropped and counted.
    pub max_lines_per_s: u64,
}

impl Default for LogConfig {
    fn default() -> Self {
        LogConfig { max_lines_per_s: 200 }
    }
}

/// An operator failsafe: the silence that trips it and what it then does.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FailsafeConfig {
    /// Silence (no heartbeat) that trips it, s.
    pub timeout_s: f64,
    /// `hold` (a controlled stop, then hold armed), `continue` (announce only) or `rtl`
    /// (drive home; the ground station's only).
    pub action: FailsafeAction,
}

impl FailsafeConfig {
    fn validate(&self, section: &str) -> Result<(), ConfigError> {
        check(&format!("{section}.timeout_s"), self.timeout_s, 0.5, 600.0)
    }

    /// The silence that trips it.
    pub fn timeout(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.timeout_s)
    }
}

/// Zenoh settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohConfig {
    /// Join a Zenoh network at all.
    pub enabled: bool,
    /// `peer`, `client` or `router` (without it: the config file's, else `peer`).
    #[serde(default)]
    pub mode: Option<String>,
    /// Endpoints to connect to (routers or peers), e.g. `tcp/10.0.0.2:7447` (without it: the
    /// config file's, else none).
    #[serde(default)]
    pub connect: Option<Vec<String>>,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447` (without it: the config file's,
    /// else none).
    #[serde(default)]
    pub listen: Option<Vec<String>>,
    /// Find peers by multicast (without it: the config file's, else off).
    #[serde(default)]
    pub multicast_scouting: Option<bool>,
    /// Rate of `ugv/<id>/telemetry`, Hz.
    pub telemetry_rate_hz: f64,
    /// A Zenoh configuration file (Zenoh's JSON5 format) the session starts from: TLS, mTLS,
    /// user/password authentication, access-control rules. The fields above apply on top
    /// where they are set.
    #[serde(default)]
    pub config_file: Option<std::path::PathBuf>,
    /// Accept Zenoh commands (`reference`, `teleop`, `cmd`) from anyone although
    /// `http.token` is set (logged as a warning). Without it, a token needs a `config_file`
    /// with authentication or access control.
    #[serde(default)]
    pub allow_unauthenticated_commands: bool,
}

/// HTTP API settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HttpConfig {
    /// Listen address; loopback by default.
    pub bind: SocketAddr,
    /// Bearer token required on every mutating endpoint, when set.
    #[serde(default)]
    pub token: Option<String>,
    /// Largest request body, bytes.
    pub body_limit_bytes: usize,
    /// Allow cross-origin requests from any origin (off by default).
    #[serde(default)]
    pub cors_any_origin: bool,
    /// Host names the API answers to besides IP addresses and `localhost` (DNS rebinding).
    #[serde(default)]
    pub allowed_hosts: Vec<String>,
    /// Browser origins (`http://host:port`) allowed to command the rover besides our own.
    #[serde(default)]
    pub allowed_origins: Vec<String>,
    /// Serve a non-loopback address without a token (refused unless this is set).
    #[serde(default)]
    pub allow_unauthenticated_network: bool,
    /// Open connections served the whole API.
    #[serde(default = "default_max_connections")]
    pub max_connections: usize,
    /// Connections past `max_connections` on which only `POST /v1/estop`, `/healthz` and
    /// `/metrics` are served.
    #[serde(default = "default_reserved_connections")]
    pub reserved_connections: usize,
    /// Time a client gets to send a request's head; also the longest idle keep-alive, s.
    #[serde(default = "default_header_timeout_s")]
    pub header_timeout_s: f64,
    /// Time a client gets to send a request's whole body, counted from its head, s.
    #[serde(default = "default_body_timeout_s")]
    pub body_timeout_s: f64,
    /// HTTPS: the server's certificate and key, and a CA for client certificates.
    #[serde(default)]
    pub tls: Option<TlsConfig>,
    /// Serve a non-loopback address over plain HTTP (refused unless this is set or
    /// `tls` is; logged as a warning).
    #[serde(default)]
    pub allow_plaintext_network: bool,
    /// Per-client rate of planning requests and teleop sessions.
    #[serde(default)]
    pub rate_limit: RateLimitConfig,
}

/// `http.tls`: PEM files, reloaded on SIGHUP.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// The server's certificate chain, leaf first.
    pub cert: std::path::PathBuf,
    /// Its private key (PKCS#8, PKCS#1 or SEC1).
    pub key: std::path::PathBuf,
    /// When set, every client must present a certificate this CA signed (mTLS).
    #[serde(default)]
    pub client_ca: Option<std::path::PathBuf>,
}

/// `http.rate_limit`: a token bucket per client address.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RateLimitConfig {
    /// Tokens added per second.
    pub requests_per_s: f64,
    /// Tokens a bucket holds: requests a client may send at once.
    pub burst: u32,
}

impl Default for RateLimitConfig {
    fn default() -> Self {
        RateLimitConfig { requests_per_s: 10.0, burst: 20 }
    }
}

fn default_max_connections() -> usize {
    256
}

fn default_reserved_connections() -> usize {
    16
}

fn default_steering_horizon_s() -> f64 {
    0.5
}

fn default_arm_timeout_s() -> f64 {
    5.0
}

fn default_header_timeout_s() -> f64 {
    10.0
}

fn default_body_timeout_s() -> f64 {
    10.0
}

/// Control-loop settings.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// Dynamic loop.
    pub law: Law,
    /// Gains (Table 2 names), or None when `[control.tuning]` gives them
    /// ([`Config::gains`] has the gains in force).
    #[serde(default)]
    pub gains: Option<Gains>,
    /// Loop bandwidths and the estimators' time constant, instead of `[control.gains]`.
    #[serde(default)]
    pub tuning: Option<Tuning>,
    /// Initial adaptive states (τ̂d or τ̂n), N·m.
    pub initial_estimate_nm: [f64; 2],
    /// Bounds of the estimates |τ̂i| (projection), N·m; an estimate reaching its bound is a
    /// `diverged` fault. Default 10⁴ (no bound a working loop reaches).
    #[serde(default = "default_estimate_bound")]
    pub estimate_bound_nm: [f64; 2],
    /// The slowest rate the back end delivers state at, Hz: the loops run once per state
    /// sample, so the stability check samples them at this rate (or the tick rate, if
    /// slower). Default: the embedded simulator's rate; 50 Hz for a real back end.
    #[serde(default)]
    pub state_rate_hz: Option<f64>,
    /// Runs the control thread on SCHED_FIFO at this priority (1–99); normal scheduling
    /// when absent. Needs root, CAP_SYS_NICE or an rtprio limit: refused is a start error.
    #[serde(default)]
    pub realtime_priority: Option<u8>,
}

fn default_estimate_bound() -> [f64; 2] {
    [1e4, 1e4]
}

/// Supervisor limits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Largest |torque| on each wheel, N·m.
    pub max_wheel_torque_nm: f64,
    /// Largest rate of change of each wheel torque, N·m/s.
    pub max_torque_slew_nm_per_s: f64,
    /// State older than this is stale: zero torque and a latched fault, s.
    pub state_timeout_s: f64,
    /// A trajectory starting farther than this from the rover is rejected, m.
    pub max_start_offset_m: f64,
    /// The speed of a waypoint path whose source names none (a ground-station mission
    /// without DO_CHANGE_SPEED, a ROS 2 Path), m/s; unset, 1 m/s within the envelope.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_speed_mps: Option<f64>,
    /// Teleoperation limits and deadline; also the deceleration of a controlled stop.
    pub teleop: TeleopLimits,
    /// What the platform can do: requests are capped by it, measured motion is watched.
    pub envelope: EnvelopeConfig,
    /// How far from its reference the rover may be, and for how long.
    pub tracking: TrackingLimitsConfig,
}

/// The platform's own limits (`[limits.envelope]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct EnvelopeConfig {
    /// Top speed, m/s: the cap of every request's speed, and of the measured speed.
    pub max_speed_mps: f64,
    /// Top yaw rate, rad/s: the cap of every request's yaw rate, and of the measured one.
    pub max_yaw_rate_radps: f64,
    /// Largest acceleration, m/s²: the cap of every request's acceleration.
    pub max_accel_mps2: f64,
    /// How long the measured speed or yaw rate may exceed its cap before a controlled stop
    /// and a latched `envelope` fault, s.
    pub grace_s: f64,
}

/// Tracking limits (`[limits.tracking]`), for every source but teleop.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingLimitsConfig {
    /// Largest position error √(xe² + ye²), m.
    pub max_position_error_m: f64,
    /// Largest heading error |θe|, rad.
    pub max_heading_error_rad: f64,
    /// How long either may be exceeded before a controlled stop and a latched
    /// `tracking_error` fault, s.
    pub grace_s: f64,
}

impl LimitsConfig {
    /// The envelope every request is planned inside.
    pub fn planner_envelope(&self) -> ugv_planner::Envelope {
        let e = &self.envelope;
        ugv_planner::Envelope {
            max_speed_mps: e.max_speed_mps,
            max_yaw_rate_radps: e.max_yaw_rate_radps,
            max_accel_mps2: e.max_accel_mps2,
        }
    }

    /// What the supervisor watches each tick.
    pub fn watch_limits(&self) -> crate::core::envelope::WatchLimits {
        crate::core::envelope::WatchLimits {
            max_speed_mps: self.envelope.max_speed_mps,
            max_yaw_rate_radps: self.envelope.max_yaw_rate_radps,
            envelope_grace_s: self.envelope.grace_s,
            max_position_error_m: self.tracking.max_position_error_m,
            max_heading_error_rad: self.tracking.max_heading_error_rad,
            tracking_grace_s: self.tracking.grace_s,
        }
    }
}

/// Which back end drives the vehicle.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum BackendConfig {
    /// The embedded simulator.
    Sim(SimConfig),
    /// Two ODrive axes on SocketCAN.
    OdriveCan(OdriveCanConfig),
    /// Two CiA 402 drives over CANopen on SocketCAN.
    Cia402Can(Cia402CanConfig),
    /// A rover behind a MAVLink autopilot.
    Mavlink(MavlinkConfig),
}

/// The SocketCAN back end with two ODrive axes.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OdriveCanConfig {
    /// CAN interface, e.g. `can0` or `vcan0`.
    pub iface: String,
    /// Node id of the right wheel's axis.
    pub right_node: u8,
    /// Node id of the left wheel's axis.
    pub left_node: u8,
    /// Motor revolutions per wheel revolution.
    pub gear_ratio: f64,
    /// +1 or −1 per wheel so that positive motor motion drives it forward: [right, left].
    pub direction: [f64; 2],
    /// Largest motor torque sent, N·m.
    pub max_motor_torque_nm: f64,
    /// Heartbeats or encoder frames older than this are a lost link, s.
    pub feedback_timeout_s: f64,
}

/// The SocketCAN back end with two CiA 402 drives (CANopen), the gateway their NMT master.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cia402CanConfig {
    /// CAN interface, e.g. `can0` or `vcan0`.
    pub iface: String,
    /// CANopen node id (1–127) of the right wheel's drive.
    pub right_node: u8,
    /// CANopen node id of the left wheel's drive.
    pub left_node: u8,
    /// Motor revolutions per wheel revolution.
    pub gear_ratio: f64,
    /// +1 or −1 per wheel so that positive motor motion drives it forward: [right, left].
    pub direction: [f64; 2],
    /// Largest motor torque sent, N·m.
    pub max_motor_torque_nm: f64,
    /// TPDOs or heartbeats older than this are a lost link, s.
    pub feedback_timeout_s: f64,
    /// Our own NMT node id (our heartbeat's, and the drives' consumer entry's).
    pub master_node: u8,
    /// Our heartbeat period, ms.
    pub heartbeat_ms: u16,
    /// The drives stop when our heartbeat is this late (written to their 0x1016:1), ms.
    pub drive_consumer_ms: u16,
    /// The drives' heartbeat period (written to their 0x1017), ms.
    pub drive_heartbeat_ms: u16,
}

/// The embedded simulator's vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Integration rate, Hz.
    pub rate_hz: f64,
    /// True (τd1, τd2), N·m.
    pub tau_d_nm: [f64; 2],
    /// Optional step of the true uncertainty: time after start, s.
    #[serde(default)]
    pub step_time_s: Option<f64>,
    /// (τd1, τd2) after the step, N·m.
    #[serde(default)]
    pub step_tau_d_nm: Option<[f64; 2]>,
    /// Start pose: x, m.
    pub x_m: f64,
    /// Start pose: y, m.
    pub y_m: f64,
    /// Start pose: heading, rad.
    pub theta_rad: f64,
    /// Brake time constant of the disarmed vehicle, s.
    pub brake_time_constant_s: f64,
    /// The wheels' true friction (none when absent).
    #[serde(default)]
    pub wheel_friction: ugv_control::WheelFriction,
    /// The true vehicle, when it is not `[vehicle]` (the model the controller is given): a
    /// rover to identify.
    #[serde(default)]
    pub vehicle: Option<Vehicle>,
}

impl MavlinkLinkConfig {
    /// Checks the connection string, the ids and the key, naming fields under `section`.
    fn validate(&self, section: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, value: String, allowed: &str| ConfigError {
            field: format!("{section}.{field}"),
            value,
            allowed: allowed.into(),
        };
        ugv_mavlink::link::check_address(&self.address).map_err(|e| {
            bad(
                "address",
                format!("{:?}", self.address),
                &format!("a MAVLink connection string ({e})"),
            )
        })?;
        if self.system_id == 0 {
            return Err(bad("system_id", "0".into(), "in [1, 255]"));
        }
        if let Some(key) = &self.signing_key {
            ugv_mavlink::link::parse_key(key)
                .map_err(|e| bad("signing_key", "(hidden)".into(), &e))?;
        }
        Ok(())
    }

    /// The link settings (a validated config's key parses).
    pub fn settings(&self) -> ugv_mavlink::LinkSettings {
        let signing =
            self.signing_key.as_deref().and_then(|k| ugv_mavlink::link::parse_key(k).ok());
        ugv_mavlink::LinkSettings {
            address: self.address.clone(),
            system_id: self.system_id,
            component_id: self.component_id,
            signing: signing.map(|key| ugv_mavlink::Signing {
                key,
                link_id: 0,
                allow_unsigned: false,
            }),
        }
    }
}

impl Config {
    /// The tunable parameters of this self.
    pub fn tunables(&self) -> Tunables {
        let l = &self.limits;
        Tunables {
            gains: self.gains(),
            max_wheel_torque_nm: l.max_wheel_torque_nm,
            max_torque_slew_nm_per_s: l.max_torque_slew_nm_per_s,
            teleop: l.teleop,
            path_speed_mps: l.path_speed_mps.unwrap_or(
                ugv_planner::Limits::default().max_speed_mps.min(l.envelope.max_speed_mps),
            ),
        }
    }

    /// Sets the tunable parameters to `t`.
    pub fn set_tunables(&mut self, t: &Tunables) {
        // A changed gain is a raw gain: the tuning it may have come from no longer holds.
        self.control.gains = Some(t.gains);
        self.control.tuning = None;
        let l = &mut self.limits;
        l.max_wheel_torque_nm = t.max_wheel_torque_nm;
        l.max_torque_slew_nm_per_s = t.max_torque_slew_nm_per_s;
        l.teleop = t.teleop;
        l.path_speed_mps = Some(t.path_speed_mps);
    }

    /// Reads and validates a file; `UGV_API_TOKEN` overrides the token.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut config: Config =
            toml::from_str(&text).with_context(|| format!("in {}", path.display()))?;
        if let Ok(token) = std::env::var(TOKEN_ENV) {
            config.http.token = Some(token);
        }
        if let Ok(key) = std::env::var(MAVLINK_KEY_ENV) {
            if let BackendConfig::Mavlink(m) = &mut config.backend {
                m.link.signing_key = Some(key.clone());
            }
            if let Some(g) = &mut config.ground_station {
                g.link.signing_key = Some(key);
            }
        }
        config.validate().with_context(|| format!("in {}", path.display()))?;
        Ok(config)
    }

    /// The gains in force: `[control.gains]`, or those `[control.tuning]` derives for
    /// `[vehicle]` (`validate` refuses a file with neither).
    pub fn gains(&self) -> Gains {
        match (self.control.gains, self.control.tuning) {
            (Some(g), _) => g,
            (None, Some(t)) => t.gains(&self.vehicle),
            (None, None) => Gains::FITTED,
        }
    }

    /// Whether `[control.gains]` and `[control.tuning]` are given as they may be: exactly
    /// one of them, each in range.
    fn validate_gains(&self) -> Result<(), ConfigError> {
        let c = &self.control;
        let bad = |field: String, value: String, allowed: &str| ConfigError {
            field,
            value,
            allowed: allowed.into(),
        };
        match (c.gains, c.tuning) {
            (Some(_), Some(_)) => Err(bad(
                "control.gains".into(),
                "set".into(),
                "either [control.gains] or [control.tuning], not both",
            )),
            (None, Some(t)) => t.validate().map_err(|e| {
                bad(format!("control.tuning.{}", e.name), e.value.to_string(), e.allowed)
            }),
            (Some(g), None) => g.validate().map_err(|e| {
                bad(format!("control.gains.{}", e.name), e.value.to_string(), e.allowed)
            }),
            (None, None) => Err(bad(
                "control.gains".into(),
                "missing".into(),
                "[control.gains] (the paper's gains) or [control.tuning] (loop bandwidths, \
                 docs/gateway.md)",
            )),
        }
    }

    /// The state period the stability check samples the loops at, s.
    pub fn state_period_s(&self) -> f64 {
        let state_rate = self.control.state_rate_hz.unwrap_or(match &self.backend {
            BackendConfig::Sim(s) => s.rate_hz,
            _ => 50.0,
        });
        1.0 / state_rate.min(self.control.rate_hz)
    }

    /// The discrete loops sampled at [`Config::state_period_s`] must be stable with one
    /// period of delay (`ugv_control::stability`); the error names the loop and its gains.
    fn check_stability(&self) -> Result<(), ConfigError> {
        let gains = self.gains();
        let law =
            ControlLaw::new(self.vehicle, gains, self.control.law).map_err(|e| ConfigError {
                field: format!("control.gains.{}", e.name),
                value: e.value.to_string(),
                allowed: e.allowed.into(),
            })?;
        let period = self.state_period_s();
        let worst = ugv_control::stability::worst(&law, period, self.limits.envelope.max_speed_mps);
        if worst.stable() {
            return Ok(());
        }
        Err(ConfigError {
            field: "control.gains".into(),
            value: format!(
                "{} with vehicle.mass_kg = {}, vehicle.inertia_kg_m2 = {} sampled at {:.0} Hz \
                 (spectral radius {:.3}, damping ratio {:.2})",
                worst.name,
                self.vehicle.mass_kg,
                self.vehicle.inertia_kg_m2,
                1.0 / period,
                worst.radius,
                worst.damping
            ),
            allowed: format!(
                "a loop stable with one state period of delay (radius < 1) and damped \
                 (ratio ≥ {}): lower those gains, raise control.state_rate_hz, or use \
                 [control.tuning]; law {} is refused here",
                ugv_control::stability::MIN_DAMPING,
                self.control.law.name()
            ),
        })
    }

    /// What is valid but implausible for a real rover, in words (printed by
    /// `--check-config` and logged at start).
    pub fn warnings(&self) -> Vec<String> {
        let v = &self.vehicle;
        let mut out = Vec::new();
        let box_inertia = v.mass_kg * v.half_wheelbase_m * v.half_wheelbase_m;
        if v.inertia_kg_m2 > 3.0 * box_inertia {
            out.push(format!(
                "vehicle.inertia_kg_m2 = {} is {:.0}× m·R² = {box_inertia:.3} kg·m²: a rover's \
                 yaw inertia is about 0.5–1.5 m·R² (the paper's Table 1 has 16×)",
                v.inertia_kg_m2,
                v.inertia_kg_m2 / box_inertia
            ));
        }
        let accel = 2.0 * self.limits.max_wheel_torque_nm / (v.wheel_radius_m * v.mass_kg);
        let cap = self.limits.envelope.max_accel_mps2;
        if accel > 10.0 * cap {
            out.push(format!(
                "limits.max_wheel_torque_nm = {} accelerates vehicle.mass_kg = {} at up to \
                 {accel:.0} m/s², {:.0}× limits.envelope.max_accel_mps2: a loop gone wrong \
                 has that much to work with",
                self.limits.max_wheel_torque_nm,
                v.mass_kg,
                accel / cap
            ));
        }
        out
    }

    fn validate_ros2(&self, r: &Ros2Config) -> Result<(), ConfigError> {
        use crate::ros2_wire::graph::is_valid_name;
        let bad = |field: &str, value: &str, allowed: &str| ConfigError {
            field: field.into(),
            value: format!("{value:?}"),
            allowed: allowed.into(),
        };
        // ROS 2 keeps domain ids in 0–232 (DDS port arithmetic; rmw_zenoh follows).
        check("ros2.domain_id", f64::from(r.domain_id), 0.0, 232.0)?;
        check("ros2.rate_hz", r.rate_hz, 0.1, self.control.rate_hz)?;
        const TOKENS: &str = "letters, digits and '_' (no leading digit)";
        if !is_valid_name(&r.namespace, true) {
            let allowed = format!("'/' or '/'-separated names of {TOKENS}, from '/'");
            return Err(bad("ros2.namespace", &r.namespace, &allowed));
        }
        if r.node_name.contains('/') || !is_valid_name(&r.node_name, false) {
            return Err(bad("ros2.node_name", &r.node_name, &format!("a name of {TOKENS}")));
        }
        let t = &r.topics;
        for (field, name) in [
            ("ros2.topics.odom", &t.odom),
            ("ros2.topics.tracking", &t.tracking),
            ("ros2.topics.cmd_vel", &t.cmd_vel),
            ("ros2.topics.plan", &t.plan),
        ] {
            if !is_valid_name(name, false) {
                let allowed = format!("a topic name: '/'-separated names of {TOKENS}");
                return Err(bad(field, name, &allowed));
            }
        }
        for (field, frame) in
            [("ros2.odom_frame", &r.odom_frame), ("ros2.base_frame", &r.base_frame)]
        {
            if frame.is_empty() {
                return Err(bad(field, frame, "a frame id such as odom or base_link"));
            }
        }
        Ok(())
    }

    /// Checks every value; the error names the field, the value and the range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field: &str, value: String, allowed: &str| ConfigError {
            field: field.into(),
            value,
            allowed: allowed.into(),
        };
        if self.robot_id.is_empty()
            || !self.robot_id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(bad(
                "robot_id",
                format!("{:?}", self.robot_id),
                "non-empty ASCII letters, digits, - or _",
            ));
        }
        if self.http.token.as_deref().is_some_and(|t| t.len() < 16) {
            return Err(bad("http.token", "(hidden)".into(), "at least 16 characters"));
        }
        let h = &self.http;
        if !h.bind.ip().is_loopback() && h.token.is_none() && !h.allow_unauthenticated_network {
            return Err(bad(
                "http.bind",
                h.bind.to_string(),
                "a loopback address, unless http.token (or UGV_API_TOKEN) is set or \
                 http.allow_unauthenticated_network = true",
            ));
        }
        if !h.bind.ip().is_loopback() && h.tls.is_none() && !h.allow_plaintext_network {
            return Err(bad(
                "http.bind",
                h.bind.to_string(),
                "a loopback address, unless http.tls is set (HTTPS) or \
                 http.allow_plaintext_network = true",
            ));
        }
        check("http.rate_limit.requests_per_s", h.rate_limit.requests_per_s, 0.01, 1e6)?;
        check("http.rate_limit.burst", f64::from(h.rate_limit.burst), 1.0, 1e6)?;
        for (i, o) in h.allowed_origins.iter().enumerate() {
            if !(o.starts_with("http://") || o.starts_with("https://")) || o.ends_with('/') {
                return Err(bad(
                    &format!("http.allowed_origins[{i}]"),
                    format!("{o:?}"),
                    "an origin such as http://dash.example:3000 (scheme, host, port; no path)",
                ));
            }
        }
        check(
            "http.body_limit_bytes",
            self.http.body_limit_bytes as f64,
            1024.0,
            64.0 * 1024.0 * 1024.0,
        )?;
        check("http.max_connections", h.max_connections as f64, 1.0, 10_000.0)?;
        check("http.reserved_connections", h.reserved_connections as f64, 1.0, 1000.0)?;
        check("http.header_timeout_s", h.header_timeout_s, 0.1, 600.0)?;
        check("http.body_timeout_s", h.body_timeout_s, 0.1, 600.0)?;
        check("control.rate_hz", self.control.rate_hz, 10.0, 5000.0)?;
        if let Some(p) = self.control.realtime_priority {
            check("control.realtime_priority", f64::from(p), 1.0, 99.0)?;
        }
        self.validate_gains()?;
        for (i, v) in self.control.initial_estimate_nm.iter().enumerate() {
            check(&format!("control.initial_estimate_nm[{i}]"), *v, -1e4, 1e4)?;
        }
        for (i, v) in self.control.estimate_bound_nm.iter().enumerate() {
            check(&format!("control.estimate_bound_nm[{i}]"), *v, 1e-3, 1e6)?;
            let start = self.control.initial_estimate_nm[i].abs();
            if start >= *v {
                return Err(bad(
                    &format!("control.estimate_bound_nm[{i}]"),
                    v.to_string(),
                    &format!("above |control.initial_estimate_nm[{i}]| = {start}"),
                ));
            }
        }
        if let Some(r) = self.control.state_rate_hz {
            check("control.state_rate_hz", r, 1.0, 20_000.0)?;
        }
        self.vehicle
            .validate()
            .map_err(|e| bad(&format!("vehicle.{}", e.name), e.value.to_string(), e.allowed))?;
        let l = &self.limits;
        check("limits.max_wheel_torque_nm", l.max_wheel_torque_nm, 1e-3, 1e5)?;
        check("limits.max_torque_slew_nm_per_s", l.max_torque_slew_nm_per_s, 1e-3, 1e7)?;
        check("limits.state_timeout_s", l.state_timeout_s, 1e-3, 10.0)?;
        check("limits.max_start_offset_m", l.max_start_offset_m, 0.0, 1e4)?;
        let e = &l.envelope;
        check("limits.envelope.max_speed_mps", e.max_speed_mps, 1e-3, 100.0)?;
        check("limits.envelope.max_yaw_rate_radps", e.max_yaw_rate_radps, 1e-3, 100.0)?;
        check("limits.envelope.max_accel_mps2", e.max_accel_mps2, 1e-3, 100.0)?;
        check("limits.envelope.grace_s", e.grace_s, 0.0, 10.0)?;
        if let Some(v) = l.path_speed_mps {
            check_positive("limits.path_speed_mps", v, e.max_speed_mps)?;
        }
        // Teleop within the envelope.
        let tl = &l.teleop;
        check_positive("limits.teleop.max_speed_mps", tl.max_speed_mps, e.max_speed_mps)?;
        check_positive("limits.teleop.max_accel_mps2", tl.max_accel_mps2, e.max_accel_mps2)?;
        check_positive(
            "limits.teleop.max_angular_rate_radps",
            tl.max_angular_rate_radps,
            e.max_yaw_rate_radps,
        )?;
        check_positive("limits.teleop.max_angular_accel_radps2", tl.max_angular_accel_radps2, 1e3)?;
        check_positive("limits.teleop.deadline_s", tl.deadline_s, 60.0)?;
        let t = &l.tracking;
        check("limits.tracking.max_position_error_m", t.max_position_error_m, 1e-3, 1e3)?;
        check("limits.tracking.max_heading_error_rad", t.max_heading_error_rad, 1e-3, 4.0)?;
        check("limits.tracking.grace_s", t.grace_s, 0.0, 60.0)?;
        let z = &self.zenoh;
        if let Some(mode) = &z.mode
            && !["peer", "client", "router"].contains(&mode.as_str())
        {
            return Err(bad("zenoh.mode", format!("{mode:?}"), "one of peer, client, router"));
        }
        check("zenoh.telemetry_rate_hz", z.telemetry_rate_hz, 0.1, 1000.0)?;
        if z.enabled
            && self.http.token.is_some()
            && z.config_file.is_none()
            && !z.allow_unauthenticated_commands
        {
            return Err(bad(
                "zenoh.allow_unauthenticated_commands",
                "false".into(),
                "true, or a zenoh.config_file with authentication or access control: with \
                 http.token set, the Zenoh keys ugv/<id>/reference, teleop and cmd must not be \
                 open to anyone",
            ));
        }
        if let Some(r) = &self.ros2 {
            self.validate_ros2(r)?;
        }
        if let Some(f) = &self.foxglove {
            check("foxglove.rate_hz", f.rate_hz, 0.1, self.control.rate_hz)?;
            if !f.bind.ip().is_loopback() && !f.allow_network {
                return Err(bad(
                    "foxglove.bind",
                    f.bind.to_string(),
                    "a loopback address, or foxglove.allow_network = true (the server has no \
                     authentication: anyone who reaches it reads the telemetry)",
                ));
            }
        }
        if let Some(r) = &self.recording {
            check("recording.max_files", r.max_files as f64, 1.0, 1e5)?;
            // Each file's share of the bound holds at least a couple of seconds of telemetry.
            let least = 1e6 * r.max_files as f64;
            check("recording.max_bytes", r.max_bytes as f64, least, 1e15)?;
        }
        for (i, e) in z.connect.iter().chain(&z.listen).flatten().enumerate() {
            if !e.contains('/') {
                return Err(bad(
                    &format!("zenoh endpoint {i}"),
                    format!("{e:?}"),
                    "a Zenoh locator such as tcp/127.0.0.1:7447",
                ));
            }
        }
        match &self.backend {
            BackendConfig::Sim(s) => {
                check("backend.rate_hz", s.rate_hz, 50.0, 20_000.0)?;
                for (i, v) in s.tau_d_nm.iter().enumerate() {
                    check(&format!("backend.tau_d_nm[{i}]"), *v, -1e4, 1e4)?;
                }
                check("backend.x_m", s.x_m, -1e6, 1e6)?;
                check("backend.y_m", s.y_m, -1e6, 1e6)?;
                check("backend.theta_rad", s.theta_rad, -1e3, 1e3)?;
                check("backend.brake_time_constant_s", s.brake_time_constant_s, 1e-3, 10.0)?;
                if let Some(v) = &s.vehicle {
                    v.validate().map_err(|e| {
                        bad(&format!("backend.vehicle.{}", e.name), e.value.to_string(), e.allowed)
                    })?;
                }
                let f = &s.wheel_friction;
                for (i, wheel) in ["right", "left"].iter().enumerate() {
                    let at = |what: &str| format!("backend.wheel_friction.{what}[{i}] ({wheel})");
                    check(&at("coulomb_nm"), f.coulomb_nm[i], 0.0, 1e4)?;
                    check(&at("viscous_nm_s_per_rad"), f.viscous_nm_s_per_rad[i], 0.0, 1e4)?;
                }
                match (s.step_time_s, s.step_tau_d_nm) {
                    (None, None) => {}
                    (Some(t), Some(after)) => {
                        check("backend.step_time_s", t, 0.0, 1e6)?;
                        for (i, v) in after.iter().enumerate() {
                            check(&format!("backend.step_tau_d_nm[{i}]"), *v, -1e4, 1e4)?;
                        }
                    }
                    _ => {
                        return Err(bad(
                            "backend.step_time_s",
                            "(one of two)".into(),
                            "given together with backend.step_tau_d_nm",
                        ));
                    }
                }
            }
            BackendConfig::OdriveCan(c) => {
                let nodes = [c.right_node, c.left_node];
                check_can(&c.iface, nodes, 0..=63, c.gear_ratio, c.direction)?;
                check("backend.max_motor_torque_nm", c.max_motor_torque_nm, 1e-3, 1e4)?;
                check("backend.feedback_timeout_s", c.feedback_timeout_s, 1e-3, 10.0)?;
            }
            BackendConfig::Cia402Can(c) => {
                let nodes = [c.right_node, c.left_node];
                check_can(&c.iface, nodes, 1..=127, c.gear_ratio, c.direction)?;
                check("backend.max_motor_torque_nm", c.max_motor_torque_nm, 1e-3, 1e4)?;
                check("backend.feedback_timeout_s", c.feedback_timeout_s, 1e-3, 10.0)?;
                check("backend.master_node", f64::from(c.master_node), 1.0, 127.0)?;
                if nodes.contains(&c.master_node) {
                    return Err(bad(
                        "backend.master_node",
                        c.master_node.to_string(),
                        "a node id neither drive uses",
                    ));
                }
                check("backend.heartbeat_ms", f64::from(c.heartbeat_ms), 1.0, 10_000.0)?;
                if c.drive_consumer_ms <= c.heartbeat_ms {
                    return Err(bad(
                        "backend.drive_consumer_ms",
                        c.drive_consumer_ms.to_string(),
                        "longer than backend.heartbeat_ms (CiA 301: the consumer time must exceed the producer's)",
                    ));
                }
                let half = c.feedback_timeout_s * 1e3 / 2.0;
                check("backend.drive_heartbeat_ms", f64::from(c.drive_heartbeat_ms), 1.0, half)?;
            }
            BackendConfig::Mavlink(m) => {
                m.link.validate("backend.link")?;
                if ugv_mavlink::Profile::parse(&m.profile).is_none() {
                    return Err(bad(
                        "backend.profile",
                        format!("{:?}", m.profile),
                        "one of actuator, velocity-px4, velocity-yaw-rate, velocity-ardupilot",
                    ));
                }
                check("backend.target_system", f64::from(m.target_system), 1.0, 255.0)?;
                check("backend.max_wheel_torque_nm", m.max_wheel_torque_nm, 1e-3, 1e5)?;
                check("backend.cruise_speed_mps", m.cruise_speed_mps, 1e-3, 100.0)?;
                check("backend.heartbeat_timeout_s", m.heartbeat_timeout_s, 1.5, 60.0)?;
                check("backend.state_timeout_s", m.state_timeout_s, 1e-3, 10.0)?;
                check("backend.ack_timeout_s", m.ack_timeout_s, 1e-3, 10.0)?;
                check("backend.command_retries", f64::from(m.command_retries), 0.0, 20.0)?;
                check("backend.arm_timeout_s", m.arm_timeout_s, 0.1, 120.0)?;
                check("backend.steering_horizon_s", m.steering_horizon_s, 0.01, 10.0)?;
                check("backend.keepalive_hz", m.keepalive_hz, 2.0, 1000.0)?;
                if let Some(hz) = m.max_setpoint_hz {
                    check("backend.max_setpoint_hz", hz, m.keepalive_hz, 1000.0)?;
                }
            }
        }
        check("log.max_lines_per_s", self.log.max_lines_per_s as f64, 10.0, 100_000.0)?;
        if let Some(f) = &self.operator_failsafe {
            f.validate("operator_failsafe")?;
            if f.action == FailsafeAction::Rtl {
                return Err(bad(
                    "operator_failsafe.action",
                    "rtl".into(),
                    "hold or continue (rtl is the ground station's: [ground_station.failsafe])",
                ));
            }
        }
        if let Some(g) = &self.ground_station {
            g.link.validate("ground_station.link")?;
            check("ground_station.item_timeout_s", g.item_timeout_s, 1e-2, 60.0)?;
            check("ground_station.retries", f64::from(g.retries), 0.0, 100.0)?;
            check("ground_station.telemetry_hz", g.telemetry_hz, 0.1, 100.0)?;
            if let Some(f) = &g.failsafe {
                f.validate("ground_station.failsafe")?;
            }
            match (g.home_lat_deg, g.home_lon_deg) {
                (None, None) => {}
                (Some(lat), Some(lon)) => {
                    check("ground_station.home_lat_deg", lat, -85.0, 85.0)?;
                    check("ground_station.home_lon_deg", lon, -180.0, 180.0)?;
                }
                _ => {
                    return Err(bad(
                        "ground_station.home_lat_deg",
                        "(one of two)".into(),
                        "given together with ground_station.home_lon_deg",
                    ));
                }
            }
        }
        self.check_stability()
    }
}
