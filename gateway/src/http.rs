//! The HTTP API (axum): trajectories in, mode requests, state, telemetry (SSE), teleop
//! (WebSocket), Prometheus metrics, health and the OpenAPI document. Every mutating
//! endpoint needs the bearer token when one is configured; bodies are size-limited JSON.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{DefaultBodyLimit, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use futures::{Stream, StreamExt};
use serde::{Deserialize, Serialize};
use tokio::sync::{Mutex, oneshot};
use tokio_stream::wrappers::BroadcastStream;
use ugv_planner::{Bounds, Plan, TeleopSetpoint, TrajectoryRequest};

use crate::api_error::{ApiError, ErrorBody};
use crate::handoff::{Reply, Request, Shared, TeleopMessage};
use crate::supervisor::Mode;
use crate::telemetry::{Hub, StateReport, metrics_text};

/// What the handlers share.
pub struct App {
    /// The control thread's queues.
    pub shared: Arc<Shared>,
    /// Telemetry fan-out.
    pub hub: Hub,
    /// Bearer token for mutating endpoints, when set.
    pub token: Option<String>,
    /// Planner bounds.
    pub bounds: Bounds,
    /// Largest distance between a trajectory's start and the rover, m.
    pub max_start_offset_m: f64,
    next_id: AtomicU64,
    plans: Mutex<HashMap<u64, TrajectoryInfo>>,
}

impl App {
    /// The handlers' shared state.
    pub fn new(
        shared: Arc<Shared>,
        hub: Hub,
        token: Option<String>,
        bounds: Bounds,
        max_start_offset_m: f64,
    ) -> Arc<Self> {
        Arc::new(App {
            shared,
            hub,
            token,
            bounds,
            max_start_offset_m,
            next_id: AtomicU64::new(1),
            plans: Mutex::new(HashMap::new()),
        })
    }
}

/// What the API says of an accepted trajectory.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct TrajectoryInfo {
    /// Id, increasing from 1.
    pub id: u64,
    /// Request kind (`waypoints`, `timed_poses`, `primitive`, `unicycle`).
    pub kind: &'static str,
    /// Planned duration, s (a loop: to the end of its first periodic lap).
    pub duration_s: f64,
    /// Planned length, m (a loop: one lap).
    pub length_m: f64,
    /// Whether it was queued behind the active one.
    pub queued: bool,
}

/// The active trajectory's progress.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct CurrentTrajectory {
    /// The trajectory.
    #[serde(flatten)]
    pub info: TrajectoryInfo,
    /// Seconds since it started (0 until armed).
    pub elapsed_s: f64,
    /// Index of the waypoint being approached.
    pub waypoint_index: usize,
    /// Trajectories queued behind it.
    pub queue_length: usize,
}

/// The mode after a request.
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct ModeReply {
    /// Supervisor mode.
    pub mode: Mode,
}

/// `POST /v1/trajectories` options.
#[derive(Debug, Clone, Copy, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
pub struct SubmitQuery {
    /// `replace` (default) the active trajectory, or `queue` it behind.
    #[serde(default)]
    pub mode: SubmitMode,
}

/// How a new trajectory relates to the active one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SubmitMode {
    /// Replace it now.
    #[default]
    Replace,
    /// Follow it.
    Queue,
}

/// `GET /v1/telemetry` options.
#[derive(Debug, Clone, Copy, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
pub struct TelemetryQuery {
    /// Events per second, at most the control rate (default 50).
    pub rate_hz: Option<f64>,
}

/// `GET /v1/teleop` options (browsers cannot set headers on a WebSocket).
#[derive(Debug, Clone, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
pub struct TeleopQuery {
    /// The bearer token, when not sent as a header.
    pub token: Option<String>,
}

/// The API's routes.
pub fn router(app: Arc<App>, body_limit: usize, cors_any_origin: bool) -> Router {
    let router = Router::new()
        .route("/v1/trajectories", post(submit))
        .route("/v1/trajectories/current", get(current).delete(stop))
        .route("/v1/arm", post(arm))
        .route("/v1/disarm", post(disarm))
        .route("/v1/estop", post(estop))
        .route("/v1/reset", post(reset))
        .route("/v1/state", get(state))
        .route("/v1/telemetry", get(telemetry))
        .route("/v1/teleop", get(teleop))
        .route("/metrics", get(metrics))
        .route("/healthz", get(healthz))
        .route("/openapi.json", get(openapi))
        .layer(DefaultBodyLimit::max(body_limit))
        .with_state(app);
    if cors_any_origin { router.layer(tower_http::cors::CorsLayer::permissive()) } else { router }
}

fn authorize(app: &App, headers: &HeaderMap, query_token: Option<&str>) -> Result<(), ApiError> {
    let Some(token) = &app.token else { return Ok(()) };
    let given = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .or(query_token);
    match given {
        Some(g) if constant_time_eq(g.as_bytes(), token.as_bytes()) => Ok(()),
        Some(_) => {
            Err(ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", "wrong bearer token"))
        }
        None => Err(ApiError::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "this endpoint needs `Authorization: Bearer <token>`",
        )),
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A JSON body: 413 when too large, 415 when not JSON, 400 when malformed.
fn json_body(
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<serde_json::Value, ApiError> {
    let bytes = body.map_err(|e| {
        let status = e.status();
        let code =
            if status == StatusCode::PAYLOAD_TOO_LARGE { "body_too_large" } else { "bad_body" };
        ApiError::new(status, code, e.body_text())
    })?;
    let json = headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).is_some_and(|v| {
        v.split(';').next().is_some_and(|m| m.trim().eq_ignore_ascii_case("application/json"))
    });
    if !json {
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported_media_type",
            "send `Content-Type: application/json`",
        ));
    }
    serde_json::from_slice(&bytes)
        .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "malformed_json", e.to_string()))
}

/// `value` as a `T`, or 422 naming the field that does not fit.
fn from_value<T: serde::de::DeserializeOwned>(
    value: serde_json::Value,
    prefix: &str,
) -> Result<T, ApiError> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let field = match (prefix, path.as_str()) {
            (p, ".") => p.to_string(),
            ("", rest) => rest.to_string(),
            (p, rest) => format!("{p}.{rest}"),
        };
        ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_request",
            e.into_inner().to_string(),
        )
        .with_field(field)
    })
}

/// A trajectory request: the variant is chosen by `kind` first, so that a schema error can
/// name its field (serde loses the path inside internally tagged enums).
pub fn trajectory_request(mut value: serde_json::Value) -> Result<TrajectoryRequest, ApiError> {
    let kind = value
        .as_object_mut()
        .ok_or_else(|| {
            ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_request",
                "expected a JSON object",
            )
        })?
        .remove("kind")
        .ok_or_else(|| {
            ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_request",
                "missing field `kind`",
            )
            .with_field("kind")
        })?;
    Ok(match kind.as_str() {
        Some("waypoints") => TrajectoryRequest::Waypoints(from_value(value, "")?),
        Some("timed_poses") => TrajectoryRequest::TimedPoses(from_value(value, "")?),
        Some("primitive") => TrajectoryRequest::Primitive(from_value(value, "")?),
        Some("unicycle") => TrajectoryRequest::Unicycle(from_value(value, "")?),
        _ => {
            return Err(ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_request",
                format!(
                    "kind = {kind}: expected one of waypoints, timed_poses, primitive, unicycle"
                ),
            )
            .with_field("kind"));
        }
    })
}

fn kind_name(r: &TrajectoryRequest) -> &'static str {
    match r {
        TrajectoryRequest::Waypoints(_) => "waypoints",
        TrajectoryRequest::TimedPoses(_) => "timed_poses",
        TrajectoryRequest::Primitive(_) => "primitive",
        TrajectoryRequest::Unicycle(_) => "unicycle",
    }
}

fn enqueue(app: &App, r: Request) -> Result<(), ApiError> {
    app.shared.inbox.push(r).map_err(|_| {
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "busy",
            "the control loop's inbox is full; retry",
        )
    })
}

/// Accept a trajectory: plan it and hand it to the control loop.
#[utoipa::path(post, path = "/v1/trajectories", request_body = TrajectoryRequest, params(SubmitQuery),
    responses((status = 201, body = TrajectoryInfo), (status = 400, body = ErrorBody), (status = 401, body = ErrorBody),
              (status = 409, body = ErrorBody), (status = 413, body = ErrorBody), (status = 415, body = ErrorBody),
              (status = 422, body = ErrorBody)))]
async fn submit(
    State(app): State<Arc<App>>,
    query: Result<Query<SubmitQuery>, axum::extract::rejection::QueryRejection>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<(StatusCode, Json<TrajectoryInfo>), ApiError> {
    authorize(&app, &headers, None)?;
    let Query(q) =
        query.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "bad_query", e.body_text()))?;
    let request = trajectory_request(json_body(&headers, body)?)?;
    let info = app.submit_request(&request, q.mode).await?;
    Ok((StatusCode::CREATED, Json(info)))
}

impl App {
    /// Plans `request` from the rover's pose and hands it to the control loop: the one path
    /// of every trajectory, whether it came over HTTP, Zenoh or MAVLink.
    pub async fn submit_request(
        &self,
        request: &TrajectoryRequest,
        mode: SubmitMode,
    ) -> Result<TrajectoryInfo, ApiError> {
        let latest = *self.hub.latest.borrow();
        // A replacing path takes over at the rover's speed; a queued one starts later, at rest.
        let rover =
            latest.filter(|t| t.stats.ticks > 0 && t.state.is_finite()).map(|t| match mode {
                SubmitMode::Replace => t.state,
                SubmitMode::Queue => ugv_control::State { v: 0.0, omega: 0.0, ..t.state },
            });
        let plan: Plan = ugv_planner::plan(request, rover, &self.bounds).map_err(|e| {
            ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "unplannable", e.detail.clone())
                .with_field(e.field.clone())
        })?;
        let start = plan.start_pose();
        if let Some(r) = rover
            && mode == SubmitMode::Replace
        {
            let offset = (start.x - r.x).hypot(start.y - r.y);
            if offset > self.max_start_offset_m {
                return Err(ApiError::new(
                    StatusCode::CONFLICT,
                    "start_too_far",
                    format!(
                        "the trajectory starts {offset:.3} m from the rover, more than limits.max_start_offset_m = {} m: \
                         start it at the rover or use \"start_from_current_pose\": true",
                        self.max_start_offset_m
                    ),
                ));
            }
        }
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let info = TrajectoryInfo {
            id,
            kind: kind_name(request),
            duration_s: plan.duration(),
            length_m: plan.length_m(),
            queued: mode == SubmitMode::Queue,
        };
        enqueue(
            self,
            Request::Submit { id, plan: Arc::new(plan), queue: mode == SubmitMode::Queue },
        )?;
        self.plans.lock().await.insert(id, info.clone());
        tracing::info!(
            id,
            kind = info.kind,
            duration_s = info.duration_s,
            length_m = info.length_m,
            "trajectory accepted"
        );
        Ok(info)
    }

    /// A controlled stop of the current trajectory (or teleop stream).
    pub fn stop(&self) -> Result<(), ApiError> {
        enqueue(self, Request::Stop)
    }

    /// A mode request (arm, disarm, e-stop, reset) and the control loop's answer.
    pub async fn command(&self, make: fn(Reply) -> Request) -> Result<Mode, ApiError> {
        let (tx, rx) = oneshot::channel();
        enqueue(self, make(tx))?;
        match tokio::time::timeout(Duration::from_secs(2), rx).await {
            Ok(Ok(Ok(mode))) => Ok(mode),
            Ok(Ok(Err(refusal))) => {
                Err(ApiError::new(StatusCode::CONFLICT, "refused", refusal.to_string()))
            }
            _ => Err(ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "control_loop_unresponsive",
                "the control loop did not answer within 2 s",
            )),
        }
    }

    /// Hands a teleop setpoint to the control loop; non-finite values are refused.
    pub fn teleop(&self, sp: TeleopSetpoint) -> Result<(), ErrorBody> {
        if sp.v_mps.is_finite() && sp.omega_radps.is_finite() {
            let _ =
                self.shared.teleop.force_push(TeleopMessage { at: Instant::now(), setpoint: sp });
            Ok(())
        } else {
            Err(ErrorBody {
                error: "invalid_setpoint",
                detail: "v_mps and omega_radps must be finite".into(),
                field: None,
            })
        }
    }
}

fn no_trajectory() -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "no_trajectory", "no trajectory is active")
}

/// The active trajectory.
#[utoipa::path(get, path = "/v1/trajectories/current",
    responses((status = 200, body = CurrentTrajectory), (status = 404, body = ErrorBody)))]
async fn current(State(app): State<Arc<App>>) -> Result<Json<CurrentTrajectory>, ApiError> {
    let t =
        (*app.hub.latest.borrow()).filter(|t| t.trajectory_id != 0).ok_or_else(no_trajectory)?;
    let info = app.plans.lock().await.get(&t.trajectory_id).cloned().ok_or_else(no_trajectory)?;
    Ok(Json(CurrentTrajectory {
        info,
        elapsed_s: t.trajectory_elapsed_s,
        waypoint_index: t.waypoint_index,
        queue_length: t.queued,
    }))
}

/// Controlled stop: brake to rest within the teleop limits and hold.
#[utoipa::path(delete, path = "/v1/trajectories/current",
    responses((status = 202, body = ModeReply), (status = 401, body = ErrorBody), (status = 404, body = ErrorBody)))]
async fn stop(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
) -> Result<(StatusCode, Json<ModeReply>), ApiError> {
    authorize(&app, &headers, None)?;
    let t = (*app.hub.latest.borrow()).ok_or_else(no_trajectory)?;
    if t.trajectory_id == 0 && t.mode != Mode::Tracking {
        return Err(no_trajectory());
    }
    app.stop()?;
    Ok((StatusCode::ACCEPTED, Json(ModeReply { mode: t.mode })))
}

async fn mode_request(
    app: &App,
    headers: &HeaderMap,
    make: fn(Reply) -> Request,
) -> Result<Json<ModeReply>, ApiError> {
    authorize(app, headers, None)?;
    Ok(Json(ModeReply { mode: app.command(make).await? }))
}

/// Enable the drives (from Disarmed).
#[utoipa::path(post, path = "/v1/arm", responses((status = 200, body = ModeReply), (status = 409, body = ErrorBody)))]
async fn arm(State(app): State<Arc<App>>, headers: HeaderMap) -> Result<Json<ModeReply>, ApiError> {
    mode_request(&app, &headers, Request::Arm).await
}

/// Disable the drives.
#[utoipa::path(post, path = "/v1/disarm", responses((status = 200, body = ModeReply), (status = 409, body = ErrorBody)))]
async fn disarm(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
) -> Result<Json<ModeReply>, ApiError> {
    mode_request(&app, &headers, Request::Disarm).await
}

/// Latched emergency stop: zero torque at the next tick.
#[utoipa::path(post, path = "/v1/estop", responses((status = 200, body = ModeReply)))]
async fn estop(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
) -> Result<Json<ModeReply>, ApiError> {
    mode_request(&app, &headers, Request::EStop).await
}

/// Clear a latched fault or e-stop (to Disarmed).
#[utoipa::path(post, path = "/v1/reset", responses((status = 200, body = ModeReply), (status = 409, body = ErrorBody)))]
async fn reset(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
) -> Result<Json<ModeReply>, ApiError> {
    mode_request(&app, &headers, Request::Reset).await
}

/// Pose, velocities, errors, estimates, mode and tick statistics of the newest tick.
#[utoipa::path(get, path = "/v1/state", responses((status = 200, body = StateReport), (status = 503, body = ErrorBody)))]
async fn state(State(app): State<Arc<App>>) -> Result<Json<StateReport>, ApiError> {
    let t = (*app.hub.latest.borrow()).ok_or_else(|| {
        ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "starting", "no control tick yet")
    })?;
    Ok(Json(StateReport::from(&t)))
}

/// Server-Sent Events: `state` events at `rate_hz`, `transition` events on every mode change.
#[utoipa::path(get, path = "/v1/telemetry", params(TelemetryQuery), responses((status = 200, description = "text/event-stream")))]
async fn telemetry(
    State(app): State<Arc<App>>,
    query: Result<Query<TelemetryQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Sse<impl Stream<Item = Result<Event, std::convert::Infallible>>>, ApiError> {
    let Query(q) =
        query.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "bad_query", e.body_text()))?;
    let rate = q.rate_hz.unwrap_or(50.0);
    if !(rate.is_finite() && rate > 0.0 && rate <= 5000.0) {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "bad_query",
            format!("rate_hz = {rate}: must be in (0, 5000]"),
        )
        .with_field("rate_hz"));
    }
    let spacing = Duration::from_secs_f64(1.0 / rate);
    let mut last: Option<Instant> = None;
    let ticks =
        BroadcastStream::new(app.hub.ticks.subscribe()).filter_map(move |t| {
            let keep = t.ok().filter(|_| {
                let now = Instant::now();
                let due = last.is_none_or(|l| now.duration_since(l) >= spacing);
                if due {
                    last = Some(now);
                }
                due
            });
            futures::future::ready(keep.and_then(|t| {
                Event::default().event("state").json_data(StateReport::from(&t)).ok()
            }))
        });
    let transitions = BroadcastStream::new(app.hub.transitions.subscribe()).filter_map(|t| {
        futures::future::ready(
            t.ok().and_then(|t| Event::default().event("transition").json_data(t).ok()),
        )
    });
    let events = futures::stream::select(ticks, transitions).map(Ok);
    Ok(Sse::new(events).keep_alive(KeepAlive::default()))
}

/// WebSocket taking the live (v, ω) setpoint stream as JSON text frames.
#[utoipa::path(get, path = "/v1/teleop", params(TeleopQuery), responses((status = 101, description = "WebSocket")))]
async fn teleop(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    query: Result<Query<TeleopQuery>, axum::extract::rejection::QueryRejection>,
    ws: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    let Query(q) =
        query.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "bad_query", e.body_text()))?;
    authorize(&app, &headers, q.token.as_deref())?;
    Ok(ws.on_upgrade(move |socket| teleop_session(app, socket)))
}

async fn teleop_session(app: Arc<App>, mut socket: WebSocket) {
    while let Some(Ok(msg)) = socket.recv().await {
        let text = match msg {
            Message::Text(t) => t,
            Message::Close(_) => break,
            _ => continue,
        };
        let reply = match serde_json::from_str::<TeleopSetpoint>(&text) {
            Ok(sp) if sp.v_mps.is_finite() && sp.omega_radps.is_finite() => {
                let _ = app
                    .shared
                    .teleop
                    .force_push(TeleopMessage { at: Instant::now(), setpoint: sp });
                None
            }
            Ok(_) => Some(ErrorBody {
                error: "invalid_setpoint",
                detail: "v_mps and omega_radps must be finite".into(),
                field: None,
            }),
            Err(e) => {
                Some(ErrorBody { error: "invalid_setpoint", detail: e.to_string(), field: None })
            }
        };
        if let Some(body) = reply {
            let text = serde_json::to_string(&body).unwrap_or_default();
            if socket.send(Message::Text(text.into())).await.is_err() {
                break;
            }
        }
    }
}

/// Prometheus text format: mode, tick period, jitter histogram, overruns, faults, errors.
#[utoipa::path(get, path = "/metrics", responses((status = 200, description = "text/plain; version=0.0.4")))]
async fn metrics(State(app): State<Arc<App>>) -> impl IntoResponse {
    let latest = *app.hub.latest.borrow();
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        metrics_text(latest.as_ref(), &app.hub.faults),
    )
}

/// Liveness: 200 while the control loop ticks, 503 with the reason when it stalled,
/// stopped or never started.
#[utoipa::path(get, path = "/healthz", responses((status = 200, body = ModeReply), (status = 503, body = ErrorBody)))]
async fn healthz(State(app): State<Arc<App>>) -> Result<Json<ModeReply>, ApiError> {
    let dead = |why: String| ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "not_ticking", why);
    app.shared.control_alive(Instant::now()).map_err(dead)?;
    let t = (*app.hub.latest.borrow()).ok_or_else(|| dead("no telemetry yet".into()))?;
    Ok(Json(ModeReply { mode: t.mode }))
}

#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "ugv-gateway",
        description = "Trajectories in, dual-loop adaptive control, torques out."
    ),
    paths(
        submit, current, stop, arm, disarm, estop, reset, state, telemetry, teleop, metrics,
        healthz
    ),
    components(schemas(
        TrajectoryRequest,
        TeleopSetpoint,
        ErrorBody,
        TrajectoryInfo,
        CurrentTrajectory,
        ModeReply,
        StateReport,
        Mode
    ))
)]
struct ApiDoc;

/// The OpenAPI document of this API, generated from its types.
async fn openapi() -> impl IntoResponse {
    Json(<ApiDoc as utoipa::OpenApi>::openapi())
}
