//! The gateway on Zenoh, everything under `ugv/<robot_id>/`:
//!
//! - subscribes `reference` (the HTTP trajectory schema, replacing the active one),
//!   `reference/queue` (queued behind it), `teleop` (`{"v_mps", "omega_radps"}`, refused while
//!   not armed) and `cmd` (`arm`, `disarm`, `estop`, `reset`, `stop` — the controlled stop —,
//!   as text or `{"cmd": "arm"}`); every put on `reference`, `reference/queue` and `cmd` is
//!   answered on `ack`: `{robot_id, key, accepted: true, trajectory}` (the accepted
//!   trajectory, with its id) or `{…, mode}` (the mode after a command), or
//!   `{…, accepted: false, error}` with the HTTP API's `{error, detail, field}`, and the put's
//!   attachment echoed as `request` when it had one; a rejected message (teleop too) is also
//!   answered on `errors` with the bare error;
//! - answers the queryable `submit` (a trajectory request; the reply is the accepted
//!   trajectory, or the JSON error) and `state` and `config`, each under its own key
//!   `ugv/<robot_id>/<name>` with `robot_id` in the payload, so a wildcard query over a
//!   fleet gets one reply per robot (the token never leaves);
//! - publishes `telemetry` (the `GET /v1/state` JSON with `robot_id`): each tick at most once,
//!   decimated by tick number to `telemetry_rate_hz` (as the SSE stream), congestion control
//!   *drop*; and `status` (the mode transition) on every supervisor change;
//! - sets the Encoding `application/json` on every publication and reply;
//! - holds the liveliness token `alive`;
//! - with `[ros2]`, is also a ROS 2 node on rmw_zenoh ([`ros2`]).
//!
//! The session starts from `zenoh.config_file` when set; `mode`, `listen`, `connect` and
//! `multicast_scouting` from the TOML apply on top only where the TOML sets them. Without a
//! file, what the TOML leaves out is peer mode, no endpoints and no multicast scouting.
//! The transport reassembles no message over `http.body_limit_bytes` + 64 KiB (a file may
//! set less), so no input is buffered past the largest one any key takes. Every refusal is
//! counted in `ugv_refused_inputs_total` (door `zenoh`, or `ros2`).
//! Several gateways share one network under their own ids.

pub mod ros2;

use std::sync::Arc;
use std::time::Duration;

use anyhow::anyhow;
use serde::{Deserialize, Serialize};
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

use crate::config::ZenohConfig;
use crate::core::refusal::Remedy;
use crate::core::supervisor::Mode;
use crate::service::error_body::ErrorBody;
use crate::service::parts;
use crate::service::refused_inputs::{Door, RefusedInputs};
use crate::service::telemetry::StateReport;
use crate::service::{
    ModeCommand, Service, ServiceError, SubmitMode, TrajectoryInfo, parse_trajectory,
};

/// A command on `ugv/<id>/cmd` in its JSON form.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CmdMessage {
    cmd: String,
}

/// The open session and what it declared; dropping it leaves the network.
pub struct ZenohLink {
    session: zenoh::Session,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl ZenohLink {
    /// Closes the session.
    pub async fn close(self) {
        for t in &self.tasks {
            t.abort();
        }
        let _ = self.session.close().await;
    }
}

/// Opens the session and starts the subscribers, publishers and queryables.
pub async fn start(
    cfg: &ZenohConfig,
    robot_id: &str,
    app: Arc<Service>,
    config_json: String,
    body_limit: usize,
    ros2: Option<&crate::config::Ros2Config>,
) -> anyhow::Result<ZenohLink> {
    let mut zc = match &cfg.config_file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow!("zenoh.config_file {}: {e}", path.display()))?,
        None => zenoh::Config::default(),
    };
    if cfg.config_file.is_some() && !cfg.allow_unauthenticated_commands && !guarded(&zc) {
        return Err(anyhow!(
            "zenoh.config_file enables neither access_control nor transport/auth/usrpwd: the \
             command keys under ugv/{robot_id}/ would be open to anyone (set \
             zenoh.allow_unauthenticated_commands = true to accept that)"
        ));
    }
    if cfg.allow_unauthenticated_commands {
        tracing::warn!(
            "Zenoh commands are accepted from anyone (zenoh.allow_unauthenticated_commands)"
        );
    }
    let set = |zc: &mut zenoh::Config, key: &str, value: String| {
        zc.insert_json5(key, &value).map_err(|e| anyhow!("zenoh config {key} = {value}: {e}"))
    };
    // The TOML's keys on top of the file; without a file, our defaults where it is silent.
    let ours = cfg.config_file.is_none();
    let or_default = |set: Option<String>, default: &str| set.or(ours.then(|| default.into()));
    for (key, value, default) in [
        ("mode", cfg.mode.as_ref().map(|m| serde_json::json!(m).to_string()), "\"peer\""),
        ("listen/endpoints", cfg.listen.as_ref().map(|l| serde_json::json!(l).to_string()), "[]"),
        ("connect/endpoints", cfg.connect.as_ref().map(|c| serde_json::json!(c).to_string()), "[]"),
        ("scouting/multicast/enabled", cfg.multicast_scouting.map(|m| m.to_string()), "false"),
    ] {
        if let Some(value) = or_default(value, default) {
            set(&mut zc, key, value)?;
        }
    }
    // No message larger than the largest input we take is reassembled: the transport drops
    // it fragment by fragment, before it is buffered whole (a file may set less).
    let rx_limit = body_limit + RX_HEADROOM_BYTES;
    let file_limit = zc.get_json(RX_MAX_MESSAGE_SIZE).ok().and_then(|v| v.parse::<usize>().ok());
    set(
        &mut zc,
        RX_MAX_MESSAGE_SIZE,
        file_limit.map_or(rx_limit, |f| f.min(rx_limit)).to_string(),
    )?;
    tracing::info!(
        mode = zc.get_json("mode").unwrap_or_default(),
        listen = zc.get_json("listen/endpoints").unwrap_or_default(),
        connect = zc.get_json("connect/endpoints").unwrap_or_default(),
        "opening the Zenoh session"
    );
    let session = zenoh::open(zc).await.map_err(|e| anyhow!("opening the Zenoh session: {e}"))?;
    let prefix = format!("ugv/{robot_id}");
    // One gateway per robot id: another one's liveliness token refuses this start.
    let holders = session
        .liveliness()
        .get(format!("{prefix}/alive"))
        .timeout(Duration::from_millis(500))
        .await
        .map_err(|e| anyhow!("asking Zenoh for ugv/{robot_id}/alive: {e}"))?;
    if let Ok(reply) = holders.recv_async().await
        && reply.result().is_ok()
    {
        let _ = session.close().await;
        return Err(anyhow!(
            "another gateway already holds robot_id = {robot_id:?} on this Zenoh network \
             (its liveliness token ugv/{robot_id}/alive answered): give each rover its own id"
        ));
    }
    let mut tasks = Vec::new();

    let errors = session
        .declare_publisher(format!("{prefix}/errors"))
        .encoding(Encoding::APPLICATION_JSON)
        .await
        .map_err(|e| anyhow!("declaring {prefix}/errors: {e}"))?;
    let refusals =
        Refusals { errors: Arc::new(errors), refused: app.hub.refused.clone(), door: Door::Zenoh };
    let acks = session
        .declare_publisher(format!("{prefix}/ack"))
        .encoding(Encoding::APPLICATION_JSON)
        .await
        .map_err(|e| anyhow!("declaring {prefix}/ack: {e}"))?;
    let acks =
        Arc::new(Acks { publisher: acks, refusals: refusals.clone(), robot_id: robot_id.into() });
    if let Some(ros2) = ros2 {
        let refusals = Refusals { door: Door::Ros2, ..refusals.clone() };
        tasks.extend(crate::zenoh::ros2::start(&session, ros2, app.clone(), refusals).await?);
    }

    // reference (replace) and reference/queue
    for (key, mode) in [("reference", SubmitMode::Replace), ("reference/queue", SubmitMode::Queue)]
    {
        let sub = session
            .declare_subscriber(format!("{prefix}/{key}"))
            .await
            .map_err(|e| anyhow!("{e}"))?;
        let (app, acks) = (app.clone(), acks.clone());
        let part = if mode == SubmitMode::Replace { "zenoh-reference" } else { "zenoh-queue" };
        app.hub.parts.started(part);
        tasks.push(tokio::spawn(async move {
            while let Ok(sample) = sub.recv_async().await {
                parts::guarded(&app.hub.parts, part, async {
                    let bytes = sample.payload().to_bytes();
                    let outcome = match submit(&app, &bytes, mode, body_limit).await {
                        Ok(info) => Outcome::Trajectory(info),
                        Err(body) => Outcome::Error(body),
                    };
                    acks.answer(key, &sample, outcome).await;
                })
                .await;
            }
        }));
    }

    // submit: the same as a query, answered with the trajectory or the error
    let q =
        session.declare_queryable(format!("{prefix}/submit")).await.map_err(|e| anyhow!("{e}"))?;
    {
        let (app, key) = (app.clone(), format!("{prefix}/submit"));
        tasks.push(tokio::spawn(async move {
            while let Ok(query) = q.recv_async().await {
                let bytes = query.payload().map(|p| p.to_bytes().to_vec()).unwrap_or_default();
                let answer = submit(&app, &bytes, SubmitMode::Replace, body_limit).await;
                let _ = match answer {
                    Ok(info) => {
                        let json = serde_json::to_vec(&info).unwrap_or_default();
                        query.reply(&key, json).encoding(Encoding::APPLICATION_JSON).await
                    }
                    Err(body) => {
                        app.hub.refused.count(Door::Zenoh);
                        let json = serde_json::to_vec(&body.truncated()).unwrap_or_default();
                        query.reply_err(json).encoding(Encoding::APPLICATION_JSON).await
                    }
                };
            }
        }));
    }

    // teleop
    let sub =
        session.declare_subscriber(format!("{prefix}/teleop")).await.map_err(|e| anyhow!("{e}"))?;
    {
        let (app, refusals) = (app.clone(), refusals.clone());
        app.hub.parts.started("zenoh-teleop");
        tasks.push(tokio::spawn(async move {
            while let Ok(sample) = sub.recv_async().await {
                parts::guarded(&app.hub.parts, "zenoh-teleop", async {
                    let result = serde_json::from_slice(&sample.payload().to_bytes())
                        .map_err(|e| ErrorBody {
                            error: "invalid_setpoint",
                            detail: e.to_string(),
                            field: None,
                        })
                        .and_then(|sp| app.teleop(sp).map_err(|e| error_body(&e)));
                    if let Err(body) = result {
                        refusals.report(body).await;
                    }
                })
                .await;
            }
        }));
    }

    // cmd
    let sub =
        session.declare_subscriber(format!("{prefix}/cmd")).await.map_err(|e| anyhow!("{e}"))?;
    {
        let (app, acks) = (app.clone(), acks.clone());
        app.hub.parts.started("zenoh-cmd");
        tasks.push(tokio::spawn(async move {
            while let Ok(sample) = sub.recv_async().await {
                parts::guarded(&app.hub.parts, "zenoh-cmd", command(&app, &acks, &sample)).await;
            }
        }));
    }

    // telemetry: each tick at most once, decimated by tick number, dropped under congestion
    let publisher = session
        .declare_publisher(format!("{prefix}/telemetry"))
        .encoding(Encoding::APPLICATION_JSON)
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(|e| anyhow!("{e}"))?;
    {
        let mut ticks = app.hub.ticks_at(cfg.telemetry_rate_hz);
        let robot_id = robot_id.to_string();
        tasks.push(tokio::spawn(async move {
            while let Some(t) = ticks.next().await {
                let report = StateReply { robot_id: &robot_id, state: Some(StateReport::from(&t)) };
                let json = serde_json::to_vec(&report).unwrap_or_default();
                let _ = publisher.put(json).await;
            }
        }));
    }

    // status on every supervisor change
    let status = session
        .declare_publisher(format!("{prefix}/status"))
        .encoding(Encoding::APPLICATION_JSON)
        .await
        .map_err(|e| anyhow!("{e}"))?;
    {
        let mut transitions = app.hub.transitions.subscribe();
        tasks.push(tokio::spawn(async move {
            loop {
                match transitions.recv().await {
                    Ok(t) => {
                        let _ = status.put(serde_json::to_vec(&t).unwrap_or_default()).await;
                    }
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => continue,
                    Err(_) => break,
                }
            }
        }));
    }

    // queryables, each answering under its own key with the robot's id
    for (name, answer) in [("state", None), ("config", Some(config_json))] {
        let key = format!("{prefix}/{name}");
        let q = session.declare_queryable(&key).await.map_err(|e| anyhow!("{e}"))?;
        let (latest, robot_id) = (app.hub.latest.clone(), robot_id.to_string());
        tasks.push(tokio::spawn(async move {
            while let Ok(query) = q.recv_async().await {
                let payload = match &answer {
                    Some(text) => text.clone().into_bytes(),
                    None => {
                        let t = *latest.borrow();
                        let state = t.as_ref().map(StateReport::from);
                        let reply = StateReply { robot_id: &robot_id, state };
                        serde_json::to_vec(&reply).unwrap_or_default()
                    }
                };
                let _ = query.reply(&key, payload).encoding(Encoding::APPLICATION_JSON).await;
            }
        }));
    }

    let token = session
        .liveliness()
        .declare_token(format!("{prefix}/alive"))
        .await
        .map_err(|e| anyhow!("{e}"))?;
    tasks.push(tokio::spawn(async move {
        // Keep the token for the life of the session.
        let _token = token;
        std::future::pending::<()>().await;
    }));
    Ok(ZenohLink { session, tasks })
}

/// One put on `cmd`: the mode command it names, answered on `ack`.
async fn command(app: &Service, acks: &Acks, sample: &Sample) {
    let bytes = sample.payload().to_bytes();
    if bytes.len() > MAX_CMD_BYTES {
        let detail = format!("{} bytes: a command is at most {MAX_CMD_BYTES}", bytes.len());
        let body = ErrorBody { error: "body_too_large", detail, field: Some("cmd".into()) };
        acks.answer("cmd", sample, Outcome::Error(body)).await;
        return;
    }
    let text = String::from_utf8_lossy(&bytes).trim().to_string();
    let word = serde_json::from_str::<CmdMessage>(&text).map(|m| m.cmd).unwrap_or(text);
    let result = match word.as_str() {
        "arm" => app.command(ModeCommand::Arm).await,
        "disarm" => app.command(ModeCommand::Disarm).await,
        "reset" => app.command(ModeCommand::Reset).await,
        "estop" => app.estop().await,
        "stop" => app.stop(),
        "heartbeat" => app.operator_heartbeat(std::time::Instant::now()),
        _ => {
            let body = ErrorBody {
                error: "unknown_command",
                detail: format!("{word:?}: expected arm, disarm, estop, heartbeat, reset or stop"),
                field: Some("cmd".into()),
            };
            acks.answer("cmd", sample, Outcome::Error(body)).await;
            return;
        }
    };
    let outcome = result.map_or_else(|e| Outcome::Error(error_body(&e)), Outcome::Mode);
    acks.answer("cmd", sample, outcome).await;
}

/// Where a door's rejected messages go: counted, logged and answered on `ugv/<id>/errors`.
#[derive(Clone)]
pub(crate) struct Refusals {
    errors: Arc<zenoh::pubsub::Publisher<'static>>,
    refused: Arc<RefusedInputs>,
    door: Door,
}

impl Refusals {
    /// Counts, logs and answers one rejected message, its detail cut short.
    pub(crate) async fn report(&self, body: ErrorBody) {
        self.refused.count(self.door);
        let body = body.truncated();
        let door = self.door.label();
        tracing::warn!(door, error = body.error, detail = %body.detail, "rejected a message");
        let _ = self.errors.put(serde_json::to_vec(&body).unwrap_or_default()).await;
    }
}

/// The Zenoh setting that bounds the size of a message the transport reassembles.
const RX_MAX_MESSAGE_SIZE: &str = "transport/link/rx/max_message_size";

/// What a message may carry beside its payload (key, attachment, encoding), bytes.
const RX_HEADROOM_BYTES: usize = 64 * 1024;

/// The largest `cmd` payload read (`{"cmd": "disarm"}` is 17 bytes).
const MAX_CMD_BYTES: usize = 256;

/// The longest attachment echoed as an ack's `request`, bytes.
const MAX_TAG_BYTES: usize = 128;

/// Where the puts on `reference`, `reference/queue` and `cmd` are answered.
struct Acks {
    publisher: zenoh::pubsub::Publisher<'static>,
    refusals: Refusals,
    robot_id: String,
}

/// What a put on a command key came to.
#[derive(Debug, Serialize)]
#[serde(rename_all = "snake_case")]
enum Outcome {
    /// A reference accepted: the trajectory and its id.
    Trajectory(TrajectoryInfo),
    /// A command carried out: the mode after it.
    Mode(Mode),
    /// Refused, with why.
    Error(ErrorBody),
}

/// The answer on `ugv/<id>/ack`.
#[derive(Debug, Serialize)]
struct Ack<'a> {
    robot_id: &'a str,
    key: &'a str,
    accepted: bool,
    /// The put's attachment, so a client can match answers to its puts.
    #[serde(skip_serializing_if = "Option::is_none")]
    request: Option<String>,
    #[serde(flatten)]
    outcome: &'a Outcome,
}

impl Acks {
    /// Answers `sample` (a put on `key`) with `outcome`; a refusal also goes to `errors`.
    async fn answer(&self, key: &str, sample: &zenoh::sample::Sample, outcome: Outcome) {
        let outcome = match outcome {
            Outcome::Error(body) => Outcome::Error(body.truncated()),
            accepted => accepted,
        };
        let request = sample.attachment().map(|a| {
            let mut tag = String::from_utf8_lossy(&a.to_bytes()).into_owned();
            crate::service::error_body::cut_to(&mut tag, MAX_TAG_BYTES);
            tag
        });
        let accepted = !matches!(outcome, Outcome::Error(_));
        let ack = Ack { robot_id: &self.robot_id, key, accepted, request, outcome: &outcome };
        let _ = self.publisher.put(serde_json::to_vec(&ack).unwrap_or_default()).await;
        if let Outcome::Error(body) = outcome {
            self.refusals.report(body).await;
        }
    }
}

/// What `ugv/<id>/state` and `telemetry` carry: whose state, and the state (null before the
/// first tick).
#[derive(Debug, Serialize)]
struct StateReply<'a> {
    robot_id: &'a str,
    #[serde(flatten)]
    state: Option<StateReport>,
}

/// A trajectory request in `bytes` submitted in `mode`, or the JSON error to answer.
async fn submit(
    app: &Service,
    bytes: &[u8],
    mode: SubmitMode,
    body_limit: usize,
) -> Result<crate::service::TrajectoryInfo, ErrorBody> {
    if bytes.len() > body_limit {
        let detail = format!("{} bytes: at most http.body_limit_bytes = {body_limit}", bytes.len());
        return Err(ErrorBody { error: "body_too_large", detail, field: None });
    }
    let value = serde_json::from_slice(bytes).map_err(|e| ErrorBody {
        error: "malformed_json",
        detail: e.to_string(),
        field: None,
    })?;
    let request = parse_trajectory(value).map_err(|e| error_body(&e))?;
    app.submit(&request, mode).await.map_err(|e| error_body(&e))
}

/// Whether a Zenoh configuration guards its keys: access control, or user/password
/// authentication of every peer.
fn guarded(zc: &zenoh::Config) -> bool {
    let json = |key: &str| zc.get_json(key).unwrap_or_default();
    json("access_control/enabled") == "true"
        || !matches!(json("transport/auth/usrpwd/user").as_str(), "" | "null")
}

/// What `ugv/<id>/config` answers: the configuration, without secrets.
#[derive(Debug, Serialize)]
pub struct PublicConfig<'a> {
    /// Robot id.
    pub robot_id: &'a str,
    /// Control settings.
    pub control: &'a crate::config::ControlConfig,
    /// Nominal vehicle.
    pub vehicle: &'a ugv_control::Vehicle,
    /// Limits.
    pub limits: &'a crate::config::LimitsConfig,
}

/// What a Zenoh or ROS 2 client is answered with on `errors`: the service's error, with what
/// such a client does about a refusal.
pub(crate) fn error_body(e: &ServiceError) -> ErrorBody {
    let mut body = ErrorBody::from(e);
    body.detail.push_str(match e.remedy() {
        Remedy::Reset => ": publish reset on cmd first",
        Remedy::Arm => ": publish arm on cmd first",
        Remedy::Retry => "; retry when the vehicle reports",
        Remedy::DriveSettings => "; see docs/gateway.md, \"Drive settings the gateway expects\"",
        Remedy::WaitThenReset => ": wait for the stop, then publish reset on cmd",
        Remedy::Nothing => "",
    });
    body
}
