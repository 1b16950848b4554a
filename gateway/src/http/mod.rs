//! The HTTP API (axum): trajectories in, mode requests, state, telemetry (SSE), teleop
//! (WebSocket), Prometheus metrics, health and the OpenAPI document. Every mutating
//! endpoint needs the bearer token when one is configured; bodies are size-limited JSON.

pub mod body_deadline;
pub mod dashboard;
pub mod error;
pub mod guard;
pub mod openapi;
pub mod rate_limit;
pub mod server;
pub mod tls;
pub mod ws_bearer;

use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{DefaultBodyLimit, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use futures::{Stream, StreamExt};
use serde::{Deserialize, Serialize};
use tokio_stream::wrappers::BroadcastStream;
use ugv_planner::{TeleopSetpoint, TrajectoryRequest};

use crate::core::supervisor::Mode;
use crate::http::error::ApiError;
use crate::http::guard::Guard;
use crate::http::rate_limit::RateLimit;
use crate::service::error_body::ErrorBody;
use crate::service::identify::{self, IdentifyFailure, IdentifyReport, IdentifyRequest, NotReady};
use crate::service::params::{self, ParamError, ParamView};
use crate::service::plan_path::PlanPath;
use crate::service::refused_inputs::{Door, RefusedInputs};
use crate::service::telemetry::{StateReport, metrics_text};
use crate::service::{
    CurrentTrajectory, ModeCommand, Service, ServiceError, SubmitMode, TrajectoryInfo,
    parse_trajectory,
};

/// What the handlers share: the command service and the HTTP-only settings.
pub struct App {
    /// The command service (the same one Zenoh and the ground station use).
    pub service: Arc<Service>,
    /// Bearer token for mutating endpoints, when set.
    pub token: Option<String>,
}

impl App {
    /// The handlers' shared state.
    pub fn new(service: Arc<Service>, token: Option<String>) -> Arc<Self> {
        Arc::new(App { service, token })
    }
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
#[into_params(parameter_in = Query)]
pub struct SubmitQuery {
    /// `replace` (default) the active trajectory, or `queue` it behind.
    #[serde(default)]
    pub mode: SubmitMode,
    /// Plan it and answer the planned path (200), refused as a submission would be, without
    /// driving or queueing anything: a preview.
    #[serde(default)]
    pub dry_run: bool,
}

/// `GET /v1/telemetry` options.
#[derive(Debug, Clone, Copy, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct TelemetryQuery {
    /// State events per second of control ticks (default 50): the ticks whose number
    /// crosses a multiple of `control rate / rate_hz`, every tick at the control rate or above.
    #[param(minimum = 0.01, maximum = 5000.0)]
    pub rate_hz: Option<f64>,
}

/// `GET /v1/teleop` options. A browser, which cannot set headers on a WebSocket, should offer
/// the token as a subprotocol instead (`crate::http::ws_bearer`): a URL is kept by proxies
/// and logs.
#[derive(Debug, Clone, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct TeleopQuery {
    /// The bearer token, when sent neither as a header nor as a subprotocol (kept for
    /// scripts; it leaves the token in the URL).
    pub token: Option<String>,
}

/// What every request passes before a handler: the browser door, the per-client rate and
/// the body's size and deadline.
#[derive(Clone)]
pub struct Doors {
    /// Allowed hosts and origins.
    pub guard: Guard,
    /// Per-client token buckets (planning and teleop).
    pub rate: Arc<RateLimit>,
    /// Body size and deadline.
    pub body: BodyLimits,
}

/// The API's routes, behind the [`Doors`].
pub fn router(app: Arc<App>, doors: &Doors) -> Router {
    let routes = Router::new()
        .route("/v1/trajectories", post(submit))
        .route("/v1/trajectories/current", get(current).delete(stop))
        .route("/v1/trajectories/{id}/path", get(trajectory_path))
        .route("/", get(crate::http::dashboard::index))
        .route("/ui/{file}", get(crate::http::dashboard::file))
        .route("/v1/identify", post(identify))
        .route("/v1/arm", post(arm))
        .route("/v1/disarm", post(disarm))
        .route("/v1/estop", post(estop))
        .route("/v1/reset", post(reset))
        .route("/v1/operator/heartbeat", post(operator_heartbeat))
        .route("/v1/state", get(state))
        .route("/v1/params", get(params).patch(change_params))
        .route("/v1/telemetry", get(telemetry))
        .route("/v1/teleop", get(teleop))
        .route("/metrics", get(metrics))
        .route("/healthz", get(healthz))
        .route("/openapi.json", get(openapi))
        .fallback(not_found);
    behind_the_door(routes, app, doors)
}

/// What a connection past `http.max_connections` is served: the e-stop, health and metrics
/// (a watchdog or fleet monitor still sees a busy gateway alive), and a 503 for anything else.
pub fn reserve_router(app: Arc<App>, doors: &Doors) -> Router {
    let routes = Router::new()
        .route("/v1/estop", post(estop))
        .route("/healthz", get(healthz))
        .route("/metrics", get(metrics))
        .fallback(at_capacity);
    behind_the_door(routes, app, doors)
}

/// The size of a request body, and the time to send it.
#[derive(Debug, Clone, Copy)]
pub struct BodyLimits {
    /// Largest body, bytes.
    pub bytes: usize,
    /// Time to send it.
    pub timeout: Duration,
}

/// Layers, innermost first: the body read whole within its deadline, the rate limit, and
/// outermost the browser door, so the cheapest refusal comes first.
fn behind_the_door(routes: Router<Arc<App>>, app: Arc<App>, doors: &Doors) -> Router {
    use axum::middleware::from_fn_with_state;
    let cors_any_origin = doors.guard.any_origin;
    let router = routes
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(doors.body.bytes))
        .layer(from_fn_with_state(doors.body, crate::http::body_deadline::body_deadline))
        .layer(from_fn_with_state(
            (doors.rate.clone(), app.clone()),
            crate::http::rate_limit::rate_limit,
        ))
        .layer(from_fn_with_state(Arc::new(doors.guard.clone()), crate::http::guard::guard))
        .layer(from_fn_with_state(app.service.hub.refused.clone(), count_refusals))
        .with_state(app);
    if cors_any_origin { router.layer(tower_http::cors::CorsLayer::permissive()) } else { router }
}

/// Counts every request answered 4xx, whichever layer or handler refused it.
async fn count_refusals(
    State(refused): State<Arc<RefusedInputs>>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    let response = next.run(request).await;
    if response.status().is_client_error() {
        refused.count(Door::Http);
    }
    response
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

/// Accept a trajectory: plan it and hand it to the control loop (or, with `dry_run`, only
/// answer its planned path).
#[utoipa::path(post, path = "/v1/trajectories", request_body = TrajectoryRequest, params(SubmitQuery),
    security(("bearer" = [])),
    responses((status = 201, body = TrajectoryInfo), (status = 200, body = PlanPath, description = "dry run: the planned path, nothing driven"), (status = 400, body = ErrorBody), (status = 401, body = ErrorBody), (status = 408, body = ErrorBody, description = "the body did not arrive whole within http.body_timeout_s"), (status = 409, body = ErrorBody), (status = 413, body = ErrorBody), (status = 415, body = ErrorBody), (status = 422, body = ErrorBody), (status = 429, body = ErrorBody, description = "past this client's http.rate_limit; Retry-After says when to try again", headers(("Retry-After" = u64, description = "seconds"))), (status = 503, body = ErrorBody)))]
async fn submit(
    State(app): State<Arc<App>>,
    query: Result<Query<SubmitQuery>, axum::extract::rejection::QueryRejection>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    authorize(&app, &headers, None)?;
    let Query(q) =
        query.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "bad_query", e.body_text()))?;
    let request = parse_trajectory(json_body(&headers, body)?)?;
    if q.dry_run {
        return Ok(Json(app.service.dry_run(&request, q.mode).await?).into_response());
    }
    let info = app.service.submit(&request, q.mode).await?;
    Ok((StatusCode::CREATED, Json(info)).into_response())
}

/// The planned path of a trajectory (the active one, a queued one or a recent one), as a
/// polyline with its waypoints.
#[utoipa::path(get, path = "/v1/trajectories/{id}/path", params(("id" = u64, Path, description = "trajectory id")),
    responses((status = 200, body = PlanPath), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody)))]
async fn trajectory_path(
    State(app): State<Arc<App>>,
    id: Result<axum::extract::Path<u64>, axum::extract::rejection::PathRejection>,
) -> Result<Json<PlanPath>, ApiError> {
    let axum::extract::Path(id) =
        id.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "bad_path", e.body_text()))?;
    Ok(Json(app.service.path(id).await?))
}

/// The active trajectory.
#[utoipa::path(get, path = "/v1/trajectories/current",
    responses((status = 200, body = CurrentTrajectory), (status = 404, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn current(State(app): State<Arc<App>>) -> Result<Json<CurrentTrajectory>, ApiError> {
    Ok(Json(app.service.current().await?))
}

/// Controlled stop: brake to rest within the teleop limits and hold.
#[utoipa::path(delete, path = "/v1/trajectories/current", security(("bearer" = [])),
    responses((status = 202, body = ModeReply), (status = 401, body = ErrorBody), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn stop(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
) -> Result<(StatusCode, Json<ModeReply>), ApiError> {
    authorize(&app, &headers, None)?;
    Ok((StatusCode::ACCEPTED, Json(ModeReply { mode: app.service.stop()? })))
}

async fn mode_request(
    app: &App,
    headers: &HeaderMap,
    command: ModeCommand,
) -> Result<Json<ModeReply>, ApiError> {
    authorize(app, headers, None)?;
    Ok(Json(ModeReply { mode: app.service.command(command).await? }))
}

/// Identify the rover: from rest, armed, drive a bounded excitation manoeuvre (about 30 s,
/// within `room_m` of where it stands) and fit its mass, yaw inertia and each wheel's
/// friction. Answers when done, with the `[vehicle]` section for the config; aborted (and
/// the rover stopped) on a fault, an e-stop, a stop, another trajectory or teleop, or
/// leaving its room.
#[utoipa::path(post, path = "/v1/identify", request_body = IdentifyRequest, security(("bearer" = [])),
    responses((status = 200, body = IdentifyReport), (status = 400, body = ErrorBody), (status = 401, body = ErrorBody), (status = 409, body = ErrorBody), (status = 415, body = ErrorBody), (status = 422, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn identify(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<IdentifyReport>, ApiError> {
    authorize(&app, &headers, None)?;
    let request = identify::parse_request(json_body(&headers, body)?)?;
    let geometry = app.service.params.vehicle();
    let fitted = app.service.identify(&request, &geometry).await.map_err(identify_error)?;
    Ok(Json(IdentifyReport::new(&fitted, &geometry)))
}

/// The HTTP face of an identification that gave no vehicle.
fn identify_error(e: IdentifyFailure) -> ApiError {
    let detail = e.to_string();
    match e {
        IdentifyFailure::Refused(s) => ApiError::from(s),
        IdentifyFailure::NotReady(NotReady::BadBound(field)) => {
            ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "bad_bound", detail).with_field(field)
        }
        IdentifyFailure::NotReady(NotReady::NoRoom { .. }) => {
            ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "no_room", detail).with_field("room_m")
        }
        IdentifyFailure::NotReady(_) => ApiError::new(StatusCode::CONFLICT, "not_ready", detail),
        IdentifyFailure::Aborted(_) => ApiError::new(StatusCode::CONFLICT, "aborted", detail),
        IdentifyFailure::Silent => {
            ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "no_state", detail)
        }
        IdentifyFailure::Fit(_) => {
            ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "fit_failed", detail)
        }
    }
}

/// Enable the drives (from Disarmed).
#[utoipa::path(post, path = "/v1/arm", security(("bearer" = [])),
    responses((status = 200, body = ModeReply), (status = 401, body = ErrorBody), (status = 409, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn arm(State(app): State<Arc<App>>, headers: HeaderMap) -> Result<Json<ModeReply>, ApiError> {
    mode_request(&app, &headers, ModeCommand::Arm).await
}

/// Disable the drives.
#[utoipa::path(post, path = "/v1/disarm", security(("bearer" = [])),
    responses((status = 200, body = ModeReply), (status = 401, body = ErrorBody), (status = 409, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn disarm(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
) -> Result<Json<ModeReply>, ApiError> {
    mode_request(&app, &headers, ModeCommand::Disarm).await
}

/// Latched emergency stop: zero torque at the next tick, by a path no other request can
/// delay (it does not queue behind them).
#[utoipa::path(post, path = "/v1/estop", security(("bearer" = [])),
    responses((status = 200, body = ModeReply), (status = 401, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn estop(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
) -> Result<Json<ModeReply>, ApiError> {
    authorize(&app, &headers, None)?;
    Ok(Json(ModeReply { mode: app.service.estop().await? }))
}

/// The operator's heartbeat (with `[operator_failsafe]`: silent past its timeout while the
/// rover tracks, the gateway stops or announces it); answers the mode.
#[utoipa::path(post, path = "/v1/operator/heartbeat", security(("bearer" = [])),
    responses((status = 200, body = ModeReply), (status = 401, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn operator_heartbeat(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
) -> Result<Json<ModeReply>, ApiError> {
    authorize(&app, &headers, None)?;
    Ok(Json(ModeReply { mode: app.service.operator_heartbeat(Instant::now())? }))
}

/// Clear a latched fault or e-stop (to Disarmed).
#[utoipa::path(post, path = "/v1/reset", security(("bearer" = [])),
    responses((status = 200, body = ModeReply), (status = 401, body = ErrorBody), (status = 409, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn reset(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
) -> Result<Json<ModeReply>, ApiError> {
    mode_request(&app, &headers, ModeCommand::Reset).await
}

/// Every tunable parameter (gains, torque and teleop limits), as MAVLink shows them too.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ParamList {
    /// The parameters, in MAVLink `param_index` order.
    pub params: Vec<ParamView>,
    /// Changes applied since the gateway started.
    pub changes: u64,
}

/// Parameter changes by name, all applied or none: `{"K1": 12.0}`.
#[derive(Debug, Clone, Deserialize, utoipa::ToSchema)]
#[schema(example = json!({"K1": 12.0}))]
pub struct ParamChanges(pub std::collections::BTreeMap<String, f64>);

fn param_list(app: &App) -> ParamList {
    ParamList { params: app.service.params.view(), changes: app.service.params.revision() }
}

/// The tunable parameters and their values, units and ranges.
#[utoipa::path(get, path = "/v1/params", responses((status = 200, body = ParamList)))]
async fn params(State(app): State<Arc<App>>) -> Json<ParamList> {
    Json(param_list(&app))
}

/// Change parameters: validated as the config file is, refused where unsafe in the current
/// mode (409, saying which), applied at a tick boundary; not saved unless the gateway runs
/// with `--params-file`.
#[utoipa::path(patch, path = "/v1/params", request_body = ParamChanges, security(("bearer" = [])),
    responses((status = 200, body = ParamList), (status = 400, body = ErrorBody), (status = 401, body = ErrorBody), (status = 409, body = ErrorBody), (status = 422, body = ErrorBody), (status = 503, body = ErrorBody)))]
async fn change_params(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<ParamList>, ApiError> {
    authorize(&app, &headers, None)?;
    let ParamChanges(by_name) =
        serde_json::from_value(json_body(&headers, body)?).map_err(|e| {
            let detail = format!("expected an object of parameter names and numbers: {e}");
            ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_request", detail)
        })?;
    let changes = by_name
        .into_iter()
        .map(|(name, v)| params::index_of(&name).map(|i| (i, v)).ok_or(ParamError::Unknown(name)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(ServiceError::Param)?;
    if !changes.is_empty() {
        app.service.set_params(&changes).await?;
    }
    Ok(Json(param_list(&app)))
}

/// The newest tick's state, and the parts of the gateway that are down.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct StateView {
    /// The tick.
    #[serde(flatten)]
    pub state: StateReport,
    /// Supervised parts not running now (a panic or an exit; restarting, or a back end's
    /// thread that is not restarted), by name; absent when every part runs.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub degraded: Vec<String>,
}

/// Pose, velocities, errors, estimates, mode and tick statistics of the newest tick.
#[utoipa::path(get, path = "/v1/state", responses((status = 200, body = StateView), (status = 503, body = ErrorBody)))]
async fn state(State(app): State<Arc<App>>) -> Result<Json<StateView>, ApiError> {
    let t = (*app.service.hub.latest.borrow()).ok_or_else(|| {
        ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "starting", "no control tick yet")
    })?;
    let degraded = app.service.hub.parts.degraded();
    Ok(Json(StateView { state: StateReport::from(&t), degraded }))
}

/// Server-Sent Events: `state` events at `rate_hz`, `transition` events on every mode change.
#[utoipa::path(get, path = "/v1/telemetry", params(TelemetryQuery),
    responses((status = 200, content_type = "text/event-stream", description = "`state` events (StateReport) and `transition` events"), (status = 400, body = ErrorBody)))]
async fn telemetry(
    State(app): State<Arc<App>>,
    query: Result<Query<TelemetryQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Sse<impl Stream<Item = Result<Event, std::convert::Infallible>>>, ApiError> {
    let Query(q) =
        query.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "bad_query", e.body_text()))?;
    let rate = q.rate_hz.unwrap_or(50.0);
    if !(rate.is_finite() && (0.01..=5000.0).contains(&rate)) {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "bad_query",
            format!("rate_hz = {rate}: must be in [0.01, 5000]"),
        )
        .with_field("rate_hz"));
    }
    let ticks = futures::stream::unfold(app.service.hub.ticks_at(rate), |mut ticks| async move {
        ticks.next().await.map(|t| (t, ticks))
    })
    .filter_map(|t| {
        futures::future::ready(
            Event::default().event("state").json_data(StateReport::from(&t)).ok(),
        )
    });
    let transitions =
        BroadcastStream::new(app.service.hub.transitions.subscribe()).filter_map(|t| {
            futures::future::ready(
                t.ok().and_then(|t| Event::default().event("transition").json_data(t).ok()),
            )
        });
    let events = futures::stream::select(ticks, transitions).map(Ok);
    Ok(Sse::new(events).keep_alive(KeepAlive::default()))
}

/// The largest teleop frame taken: a setpoint is under a hundred bytes. A larger one ends
/// the session before it is buffered (and the teleop deadline stops the rover).
pub const MAX_TELEOP_FRAME_BYTES: usize = 1024;

/// WebSocket taking the live (v, ω) setpoint stream as JSON text frames (at most
/// [`MAX_TELEOP_FRAME_BYTES`] each).
#[utoipa::path(get, path = "/v1/teleop", params(TeleopQuery), security(("bearer" = [])),
    responses((status = 101, description = "WebSocket of TeleopSetpoint text frames"), (status = 400, body = ErrorBody), (status = 401, body = ErrorBody), (status = 429, body = ErrorBody, description = "past this client's http.rate_limit; Retry-After says when to try again", headers(("Retry-After" = u64, description = "seconds")))))]
async fn teleop(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    query: Result<Query<TeleopQuery>, axum::extract::rejection::QueryRejection>,
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let Query(q) =
        query.map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "bad_query", e.body_text()))?;
    let offered = crate::http::ws_bearer::offered_token(&headers);
    authorize(&app, &headers, offered.as_deref().or(q.token.as_deref()))?;
    let ws = ws.map_err(|e| ApiError::new(e.status(), "not_a_websocket", e.body_text()))?;
    let ws = ws.protocols([crate::http::ws_bearer::TELEOP_PROTOCOL]);
    let ws = ws.max_frame_size(MAX_TELEOP_FRAME_BYTES).max_message_size(MAX_TELEOP_FRAME_BYTES);
    Ok(ws.on_upgrade(move |socket| teleop_session(app, socket)))
}

async fn teleop_session(app: Arc<App>, mut socket: WebSocket) {
    let refused = &app.service.hub.refused;
    while let Some(msg) = socket.recv().await {
        let text = match msg {
            Ok(Message::Text(t)) => t,
            Ok(Message::Close(_)) => break,
            Ok(_) => continue,
            Err(_) => {
                // A frame over its limit, or a broken one: the session ends.
                refused.count(Door::Teleop);
                break;
            }
        };
        let reply = match serde_json::from_str::<TeleopSetpoint>(&text) {
            Ok(sp) => app.service.teleop(sp).err().map(|e| ErrorBody::from(&e)),
            Err(e) => {
                Some(ErrorBody { error: "invalid_setpoint", detail: e.to_string(), field: None })
            }
        };
        if let Some(body) = reply {
            refused.count(Door::Teleop);
            let text = serde_json::to_string(&body).unwrap_or_default();
            if socket.send(Message::Text(text.into())).await.is_err() {
                break;
            }
        }
    }
}

/// Prometheus text format: mode, tick period, jitter histogram, overruns, faults, errors.
#[utoipa::path(get, path = "/metrics",
    responses((status = 200, content_type = "text/plain; version=0.0.4", description = "Prometheus text format")))]
async fn metrics(State(app): State<Arc<App>>) -> impl IntoResponse {
    let latest = *app.service.hub.latest.borrow();
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        metrics_text(latest.as_ref(), &app.service.hub),
    )
}

async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::new(StatusCode::NOT_FOUND, "not_found", format!("no endpoint {}", uri.path()))
}

async fn at_capacity() -> ApiError {
    ApiError::new(
        StatusCode::SERVICE_UNAVAILABLE,
        "at_capacity",
        "all connections are in use (http.max_connections): only POST /v1/estop, /healthz and \
         /metrics are served",
    )
}

async fn method_not_allowed(method: axum::http::Method, uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        format!("{method} is not allowed on {}", uri.path()),
    )
}

/// What `/healthz` says while the control loop ticks.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Health {
    /// Supervisor mode.
    pub mode: Mode,
    /// `ok`, or `degraded` while a part is down.
    pub status: &'static str,
    /// The parts that are down, by name (see `/v1/state`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub degraded: Vec<String>,
}

/// Liveness: 200 while the control loop ticks (`degraded`, naming the parts, while a
/// supervised part is down), 503 with the reason when it stalled, stopped or never started.
#[utoipa::path(get, path = "/healthz", responses((status = 200, body = Health), (status = 503, body = ErrorBody)))]
async fn healthz(State(app): State<Arc<App>>) -> Result<Json<Health>, ApiError> {
    let dead = |why: String| ApiError::new(StatusCode::SERVICE_UNAVAILABLE, "not_ticking", why);
    app.service.shared.control_alive(Instant::now()).map_err(dead)?;
    let t = (*app.service.hub.latest.borrow()).ok_or_else(|| dead("no telemetry yet".into()))?;
    let degraded = app.service.hub.parts.degraded();
    let status = if degraded.is_empty() { "ok" } else { "degraded" };
    Ok(Json(Health { mode: t.mode, status, degraded }))
}

#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "ugv-gateway",
        description = "Trajectories in, dual-loop adaptive control, torques out."
    ),
    paths(
        submit,
        current,
        stop,
        trajectory_path,
        identify,
        arm,
        disarm,
        estop,
        reset,
        operator_heartbeat,
        state,
        params,
        change_params,
        telemetry,
        teleop,
        metrics,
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
        StateView,
        Health,
        ParamList,
        ParamChanges,
        PlanPath,
        IdentifyRequest,
        IdentifyReport,
        Mode,
        SubmitMode,
        crate::core::supervisor::Transition,
        crate::core::failsafe::FailsafeSource,
        crate::core::failsafe::FailsafeAction,
        crate::service::events::ServiceEvent
    ))
)]
struct ApiDoc;

/// The OpenAPI document (without security schemes): the recorder's schemas come from it.
pub fn api_document() -> serde_json::Value {
    crate::http::openapi::document(&<ApiDoc as utoipa::OpenApi>::openapi(), false)
}

/// The OpenAPI document of this API, generated from its types.
async fn openapi(State(app): State<Arc<App>>) -> impl IntoResponse {
    let generated = <ApiDoc as utoipa::OpenApi>::openapi();
    Json(crate::http::openapi::document(&generated, app.token.is_some()))
}
