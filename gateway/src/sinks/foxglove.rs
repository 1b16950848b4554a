//! Foxglove live (`[foxglove]`): the Foxglove SDK's WebSocket server with the recording's
//! channels — `/telemetry` (the `/v1/state` JSON: the state of eq. (1), the errors of
//! eq. (5), estimates and torques; decimated by tick to `rate_hz`), `/transitions` and
//! `/events` — each JSON with its JSON Schema, so Foxglove's "Open connection" to
//! `ws://<bind>` plots the rover without configuration. Read-only: the server offers no
//! client publishing, parameters or services, so it is no command door. Messages are
//! serialized only while a client subscribes.
//!
//! The SDK speaks the `foxglove.sdk.v1` subprotocol (the message set of the older
//! `foxglove.websocket.v1` under a new name); a client offering only the old name is
//! refused by the SDK with a 400.

use std::sync::Arc;

use anyhow::anyhow;
use foxglove::{
    ChannelBuilder, Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};
use tokio::sync::broadcast::error::RecvError;

use crate::config::sinks::FoxgloveConfig;
use crate::service::parts;
use crate::service::telemetry::{Hub, StateReport};
use crate::sinks::schemas::{Schemas, transition_json};

/// The running server; dropping it stops it.
pub struct FoxgloveLive {
    server: Option<WebSocketServerHandle>,
    task: tokio::task::JoinHandle<()>,
    /// The server and the channels hold it weakly: it lives as long as this.
    _context: Arc<Context>,
}

impl FoxgloveLive {
    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.server.as_ref().map_or(0, WebSocketServerHandle::port)
    }
}

impl Drop for FoxgloveLive {
    fn drop(&mut self) {
        self.task.abort();
        if let Some(s) = self.server.take() {
            drop(s.stop());
        }
    }
}

/// Starts the server and the task that feeds it from `hub`.
pub async fn start(
    cfg: &FoxgloveConfig,
    hub: &Hub,
    schemas: Schemas,
) -> anyhow::Result<FoxgloveLive> {
    let ctx = Context::new();
    let channel = |topic: &str, name: &str, schema: &str| -> anyhow::Result<Arc<RawChannel>> {
        ChannelBuilder::new(topic)
            .context(&ctx)
            .message_encoding("json")
            .schema(Schema::new(name, "jsonschema", schema.as_bytes().to_vec()))
            .build_raw()
            .map_err(|e| anyhow!("foxglove channel {topic}: {e}"))
    };
    let telemetry = channel("/telemetry", "ugv.StateReport", &schemas.telemetry)?;
    let transitions = channel("/transitions", "ugv.Transition", &schemas.transition)?;
    let events = channel("/events", "ugv.ServiceEvent", &schemas.event)?;
    let server = WebSocketServer::new()
        .name("ugv-gateway")
        .bind(cfg.bind.ip().to_string(), cfg.bind.port())
        .context(&ctx)
        .start()
        .await
        .map_err(|e| anyhow!("foxglove.bind {}: {e}", cfg.bind))?;
    let (hub, rate_hz) = (hub.clone(), cfg.rate_hz);
    let task = parts::task(&hub.parts.clone(), "foxglove", move || {
        let (telemetry, transitions, events) =
            (telemetry.clone(), transitions.clone(), events.clone());
        let (mut ticks, mut changes, mut taken) =
            (hub.ticks_at(rate_hz), hub.transitions.subscribe(), hub.events.subscribe());
        async move {
            loop {
                tokio::select! {
                    t = ticks.next() => match t {
                        Some(t) if telemetry.has_sinks() => {
                            let json = serde_json::to_vec(&StateReport::from(&t)).unwrap_or_default();
                            telemetry.log(&json);
                        }
                        Some(_) => {}
                        None => break,
                    },
                    t = changes.recv() => match t {
                        Ok(t) => transitions.log(&transition_json(&t)),
                        Err(RecvError::Closed) => break,
                        Err(RecvError::Lagged(_)) => {}
                    },
                    e = taken.recv() => match e {
                        Ok(e) => events.log(&serde_json::to_vec(&e).unwrap_or_default()),
                        Err(RecvError::Closed) => break,
                        Err(RecvError::Lagged(_)) => {}
                    },
                }
            }
        }
    });
    Ok(FoxgloveLive { server: Some(server), task, _context: ctx })
}
