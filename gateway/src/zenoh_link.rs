//! The gateway on Zenoh, everything under `ugv/<robot_id>/`:
//!
//! - subscribes `reference` (the HTTP trajectory schema), `teleop` (`{"v_mps", "omega_radps"}`)
//!   and `cmd` (`arm`, `disarm`, `estop`, `reset`, as text or `{"cmd": "arm"}`); a rejected
//!   message is answered on `errors` with the HTTP API's `{error, detail, field}`;
//! - publishes `telemetry` (the `GET /v1/state` JSON) at a configured rate with congestion
//!   control *drop*, and `status` (the mode transition) on every supervisor change;
//! - answers the queryables `state` and `config` (the token never leaves);
//! - holds the liveliness token `alive`.
//!
//! Peer mode with multicast scouting off by default; routers and listen endpoints come from
//! the configuration. Several gateways share one network under their own ids.

use std::sync::Arc;
use std::time::Duration;

use anyhow::anyhow;
use serde::{Deserialize, Serialize};
use zenoh::qos::CongestionControl;

use crate::api_error::ErrorBody;
use crate::config::ZenohConfig;
use crate::service::{ModeCommand, Service, SubmitMode, parse_trajectory};
use crate::telemetry::StateReport;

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
    set(&mut zc, "mode", serde_json::to_string(&cfg.mode)?)?;
    set(&mut zc, "listen/endpoints", serde_json::to_string(&cfg.listen)?)?;
    set(&mut zc, "connect/endpoints", serde_json::to_string(&cfg.connect)?)?;
    set(&mut zc, "scouting/multicast/enabled", cfg.multicast_scouting.to_string())?;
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
        .await
        .map_err(|e| anyhow!("declaring {prefix}/errors: {e}"))?;
    let errors = Arc::new(errors);
    let report = {
        let errors = errors.clone();
        move |body: ErrorBody| {
            let errors = errors.clone();
            async move {
                tracing::warn!(error = body.error, detail = %body.detail, "rejected a Zenoh message");
                let _ = errors.put(serde_json::to_vec(&body).unwrap_or_default()).await;
            }
        }
    };

    // reference
    let sub = session
        .declare_subscriber(format!("{prefix}/reference"))
        .await
        .map_err(|e| anyhow!("{e}"))?;
    {
        let (app, report) = (app.clone(), report.clone());
        tasks.push(tokio::spawn(async move {
            while let Ok(sample) = sub.recv_async().await {
                let bytes = sample.payload().to_bytes();
                if bytes.len() > body_limit {
                    let detail = format!(
                        "{} bytes: at most http.body_limit_bytes = {body_limit}",
                        bytes.len()
                    );
                    report(ErrorBody { error: "body_too_large", detail, field: None }).await;
                    continue;
                }
                let parsed = serde_json::from_slice(&bytes)
                    .map_err(|e| ErrorBody {
                        error: "malformed_json",
                        detail: e.to_string(),
                        field: None,
                    })
                    .and_then(|v| parse_trajectory(v).map_err(|e| ErrorBody::from(&e)));
                let result = match parsed {
                    Ok(req) => app
                        .submit(&req, SubmitMode::Replace)
                        .await
                        .map(|_| ())
                        .map_err(|e| ErrorBody::from(&e)),
                    Err(e) => Err(e),
                };
                if let Err(body) = result {
                    report(body).await;
                }
            }
        }));
    }

    // teleop
    let sub =
        session.declare_subscriber(format!("{prefix}/teleop")).await.map_err(|e| anyhow!("{e}"))?;
    {
        let (app, report) = (app.clone(), report.clone());
        tasks.push(tokio::spawn(async move {
            while let Ok(sample) = sub.recv_async().await {
                let result = serde_json::from_slice(&sample.payload().to_bytes())
                    .map_err(|e| ErrorBody {
                        error: "invalid_setpoint",
                        detail: e.to_string(),
                        field: None,
                    })
                    .and_then(|sp| app.teleop(sp).map_err(|e| ErrorBody::from(&e)));
                if let Err(body) = result {
                    report(body).await;
                }
            }
        }));
    }

    // cmd
    let sub =
        session.declare_subscriber(format!("{prefix}/cmd")).await.map_err(|e| anyhow!("{e}"))?;
    {
        let (app, report) = (app.clone(), report.clone());
        tasks.push(tokio::spawn(async move {
            while let Ok(sample) = sub.recv_async().await {
                let text = String::from_utf8_lossy(&sample.payload().to_bytes()).trim().to_string();
                let word = serde_json::from_str::<CmdMessage>(&text).map(|m| m.cmd).unwrap_or(text);
                let command = match word.as_str() {
                    "arm" => Some(Some(ModeCommand::Arm)),
                    "disarm" => Some(Some(ModeCommand::Disarm)),
                    "reset" => Some(Some(ModeCommand::Reset)),
                    "estop" => Some(None),
                    _ => None,
                };
                let result = match command {
                    Some(Some(c)) => app.command(c).await.map(|_| ()),
                    Some(None) => app.estop().await.map(|_| ()),
                    None => Ok(()),
                };
                let result = match (command, result) {
                    (Some(_), r) => r.map_err(|e| ErrorBody::from(&e)),
                    (None, _) => Err(ErrorBody {
                        error: "unknown_command",
                        detail: format!("{word:?}: expected arm, disarm, estop or reset"),
                        field: Some("cmd".into()),
                    }),
                };
                if let Err(body) = result {
                    report(body).await;
                }
            }
        }));
    }

    // telemetry at the configured rate, dropped under congestion
    let publisher = session
        .declare_publisher(format!("{prefix}/telemetry"))
        .congestion_control(CongestionControl::Drop)
        .await
        .map_err(|e| anyhow!("{e}"))?;
    {
        let mut latest = app.hub.latest.clone();
        let period = Duration::from_secs_f64(1.0 / cfg.telemetry_rate_hz);
        tasks.push(tokio::spawn(async move {
            let mut interval = tokio::time::interval(period);
            interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                interval.tick().await;
                let t = *latest.borrow_and_update();
                if let Some(t) = t {
                    let _ = publisher
                        .put(serde_json::to_vec(&StateReport::from(&t)).unwrap_or_default())
                        .await;
                }
            }
        }));
    }

    // status on every supervisor change
    let status =
        session.declare_publisher(format!("{prefix}/status")).await.map_err(|e| anyhow!("{e}"))?;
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

    // queryables
    for (name, answer) in [("state", None), ("config", Some(config_json))] {
        let q = session
            .declare_queryable(format!("{prefix}/{name}"))
            .await
            .map_err(|e| anyhow!("{e}"))?;
        let latest = app.hub.latest.clone();
        tasks.push(tokio::spawn(async move {
            while let Ok(query) = q.recv_async().await {
                let payload = match &answer {
                    Some(text) => text.clone().into_bytes(),
                    None => {
                        let t = *latest.borrow();
                        serde_json::to_vec(&t.as_ref().map(StateReport::from)).unwrap_or_default()
                    }
                };
                let _ = query.reply(query.key_expr().clone(), payload).await;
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
