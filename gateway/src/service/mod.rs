//! The command service: the one place where trajectories are submitted, queued and stopped
//! and the mode is commanded (arm, disarm, reset, e-stop), whether the request came over
//! HTTP, Zenoh or the MAVLink ground station. Those are thin adapters that turn a
//! [`ServiceError`] into their own wire form; none imports another.
//!
//! - Planning runs on Tokio's blocking pool, at most [`PLANNERS`] at a time, each within
//!   [`PLAN_BUDGET`]: the async workers never plan, so nothing waits behind a long path.
//! - The e-stop takes no queue: it raises a counter the control thread reads first thing in
//!   every tick ([`Shared::request_estop`]), so a full inbox or a busy planner cannot delay it.
//! - The control thread confirms each submission (a full queue or a latched mode refuses it,
//!   changing nothing), and the answer waits for the telemetry of that tick, so the next
//!   read of the state or of the current trajectory already shows it.
//! - Records are kept only for trajectories that can still be active or queued.

pub mod decimation;
pub mod error_body;
pub mod events;
pub mod identify;
pub mod params;
pub mod parts;
pub mod plan_path;
pub mod refused_inputs;
pub mod telemetry;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use tokio::sync::{Mutex, Semaphore, oneshot};
use ugv_backend::Lock;
use ugv_planner::{Bounds, ErrorKind, Plan, TeleopSetpoint, TrajectoryRequest};

use crate::config::FailsafeConfig;
use crate::core::failsafe::{Change, Failsafe, FailsafeAction, FailsafeSource};
use crate::core::handoff::{Answer, Rejection, Reply, Request, Shared, TeleopMessage};
use crate::core::refusal::{Action, Refusal, Remedy};
use crate::core::runtime::QUEUE_CAPACITY;
use crate::core::supervisor::Mode;
use crate::service::events::ServiceEvent;
use crate::service::params::{ParamError, ParamView, Params};
use crate::service::plan_path::PlanPath;
use crate::service::telemetry::Hub;

/// Requests planned at once; more wait. One, so that on a two-core computer a core stays
/// free for the control thread and the API whatever is being planned.
pub const PLANNERS: usize = 1;

/// The longest a request may wait for a planner, and then the longest its planning may take.
pub const PLAN_BUDGET: Duration = Duration::from_secs(5);

/// The longest the control loop may take to answer a request.
const ANSWER_WITHIN: Duration = Duration::from_secs(2);

/// Why the service refused a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServiceError {
    /// The request does not match the schema.
    #[error("{detail}")]
    InvalidRequest {
        /// The field at fault, when there is one.
        field: Option<String>,
        /// What is wrong.
        detail: String,
    },
    /// The planner cannot make a reference of it.
    #[error("{field}: {detail}")]
    Unplannable {
        /// The field at fault.
        field: String,
        /// What is wrong.
        detail: String,
    },
    /// More points, metres or seconds than a request may have.
    #[error("{field}: {detail}")]
    TooLarge {
        /// The field at fault.
        field: String,
        /// What is too large, and the bound.
        detail: String,
    },
    /// Planning did not finish within [`PLAN_BUDGET`].
    #[error("planning took longer than its budget of {} s: send fewer points", PLAN_BUDGET.as_secs())]
    PlanningBudget,
    /// The trajectory starts too far from the rover.
    #[error("{0}")]
    StartTooFar(String),
    /// The current mode does not allow it.
    #[error("{0}")]
    Refused(Refusal),
    /// The queue behind the active trajectory is full.
    #[error("the trajectory queue is full ({QUEUE_CAPACITY} waiting): nothing was changed")]
    QueueFull,
    /// Every planner, or the control loop's inbox, is taken: retry.
    #[error("{0}")]
    Busy(&'static str),
    /// The control loop did not answer in time.
    #[error("the control loop did not answer within {} s", ANSWER_WITHIN.as_secs())]
    Unresponsive,
    /// No trajectory is active.
    #[error("no trajectory is active")]
    NoTrajectory,
    /// A teleop setpoint that is not a pair of finite numbers.
    #[error("{0}")]
    InvalidSetpoint(String),
    /// A parameter change that is unknown, out of range or unsafe now.
    #[error("{0}")]
    Param(ParamError),
}

impl ServiceError {
    /// A stable machine-readable code.
    pub fn code(&self) -> &'static str {
        match self {
            ServiceError::InvalidRequest { .. } => "invalid_request",
            ServiceError::Unplannable { .. } => "unplannable",
            ServiceError::TooLarge { .. } => "too_large",
            ServiceError::PlanningBudget => "planning_budget_exceeded",
            ServiceError::StartTooFar(_) => "start_too_far",
            ServiceError::Refused(_) => "refused",
            ServiceError::QueueFull => "queue_full",
            ServiceError::Busy(_) => "busy",
            ServiceError::Unresponsive => "control_loop_unresponsive",
            ServiceError::NoTrajectory => "no_trajectory",
            ServiceError::InvalidSetpoint(_) => "invalid_setpoint",
            ServiceError::Param(ParamError::Unknown(_)) => "unknown_parameter",
            ServiceError::Param(ParamError::Unsafe { .. }) => "refused",
            ServiceError::Param(_) => "invalid_request",
        }
    }

    /// The field at fault, when there is one.
    pub fn field(&self) -> Option<&str> {
        match self {
            ServiceError::InvalidRequest { field, .. } => field.as_deref(),
            ServiceError::Unplannable { field, .. } | ServiceError::TooLarge { field, .. } => {
                Some(field).filter(|f| !f.is_empty()).map(String::as_str)
            }
            ServiceError::Param(e) => e.name(),
            _ => None,
        }
    }

    /// What clears it, when it is a refusal of the current mode (each adapter words it).
    pub fn remedy(&self) -> Remedy {
        match self {
            ServiceError::Refused(r) => r.remedy(),
            _ => Remedy::Nothing,
        }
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

/// How a new trajectory relates to the active one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SubmitMode {
    /// Replace it now.
    #[default]
    Replace,
    /// Follow it.
    Queue,
}

/// Inbox slots only a disarm or a controlled stop may take: a flood of other requests
/// cannot refuse them.
const SAFETY_RESERVE: usize = 16;

/// A mode command that goes through the control loop's inbox (the e-stop does not).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeCommand {
    /// Enable the drives.
    Arm,
    /// Disable the drives.
    Disarm,
    /// Clear a latched fault or e-stop.
    Reset,
}

/// The service.
pub struct Service {
    /// The control thread's queues.
    pub shared: Arc<Shared>,
    /// Telemetry fan-out.
    pub hub: Hub,
    /// The tunable parameters.
    pub params: Params,
    bounds: Bounds,
    max_start_offset_m: f64,
    next_id: AtomicU64,
    planners: Arc<Semaphore>,
    /// Records of the newest trajectories (the only ones that can be active or queued).
    records: Mutex<BTreeMap<u64, TrajectoryInfo>>,
    /// Their paths, for maps.
    paths: Mutex<BTreeMap<u64, Arc<PlanPath>>>,
    /// Where each ends (pose and speed): where a trajectory queued behind it starts.
    ends: Mutex<BTreeMap<u64, ugv_control::State>>,
    /// One parameter change at a time (each is made on top of the last).
    retuning: Mutex<()>,
    /// The HTTP/Zenoh operator's failsafe and its action, when configured.
    operator: Option<(Lock<Failsafe>, FailsafeAction)>,
}

/// `value` as a `T`, or the field that does not fit.
fn from_value<T: serde::de::DeserializeOwned>(value: serde_json::Value) -> Result<T, ServiceError> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let field = (path != ".").then_some(path);
        ServiceError::InvalidRequest { field, detail: e.into_inner().to_string() }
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

/// A trajectory request from JSON: the variant is chosen by `kind` first, so that a schema
/// error can name its field (serde loses the path inside internally tagged enums).
pub fn parse_trajectory(mut value: serde_json::Value) -> Result<TrajectoryRequest, ServiceError> {
    let invalid = |field: Option<&str>, detail: String| ServiceError::InvalidRequest {
        field: field.map(Into::into),
        detail,
    };
    let object =
        value.as_object_mut().ok_or_else(|| invalid(None, "expected a JSON object".into()))?;
    let kind = object
        .remove("kind")
        .ok_or_else(|| invalid(Some("kind"), "missing field `kind`".into()))?;
    Ok(match kind.as_str() {
        Some("waypoints") => TrajectoryRequest::Waypoints(from_value(value)?),
        Some("timed_poses") => TrajectoryRequest::TimedPoses(from_value(value)?),
        Some("primitive") => TrajectoryRequest::Primitive(from_value(value)?),
        Some("unicycle") => TrajectoryRequest::Unicycle(from_value(value)?),
        _ => {
            let detail = format!(
                "kind = {kind}: expected one of waypoints, timed_poses, primitive, unicycle"
            );
            return Err(invalid(Some("kind"), detail));
        }
    })
}

impl Service {
    /// The service over the control thread's `shared` queues and the telemetry `hub`.
    pub fn new(
        shared: Arc<Shared>,
        hub: Hub,
        bounds: Bounds,
        max_start_offset_m: f64,
        params: Params,
        operator_failsafe: Option<FailsafeConfig>,
    ) -> Arc<Self> {
        Arc::new(Service {
            shared,
            hub,
            params,
            bounds,
            max_start_offset_m,
            next_id: AtomicU64::new(1),
            planners: Arc::new(Semaphore::new(PLANNERS)),
            records: Mutex::new(BTreeMap::new()),
            paths: Mutex::new(BTreeMap::new()),
            ends: Mutex::new(BTreeMap::new()),
            retuning: Mutex::new(()),
            operator: operator_failsafe.map(|f| (Lock::new(Failsafe::new(f.timeout())), f.action)),
        })
    }

    /// The HTTP/Zenoh operator's heartbeat: it keeps the operator failsafe from tripping,
    /// and clears it once tripped. Without `[operator_failsafe]` it changes nothing. The
    /// answer is the mode now.
    pub fn operator_heartbeat(&self, now: Instant) -> Result<Mode, ServiceError> {
        if let Some((failsafe, action)) = &self.operator {
            let change = failsafe.lock().heard(now);
            if let Some(change) = change {
                self.failsafe(FailsafeSource::Operator, change, *action);
            }
        }
        let latest = *self.hub.latest.borrow();
        latest.map(|t| t.mode).ok_or(ServiceError::Busy("the control loop has not ticked yet"))
    }

    /// Watches the operator failsafe every 100 ms (with `[operator_failsafe]`): an operator
    /// silent for its timeout while the rover tracks is a controlled stop (`hold`) or only
    /// announced (`continue`).
    pub fn spawn_operator_watch(self: &Arc<Self>) {
        if self.operator.is_none() {
            return;
        }
        let service = self.clone();
        tokio::spawn(async move {
            let mut interval = tokio::time::interval(Duration::from_millis(100));
            loop {
                interval.tick().await;
                service.watch_operator(Instant::now());
            }
        });
    }

    fn watch_operator(&self, now: Instant) {
        let Some((failsafe, action)) = &self.operator else { return };
        let tracking = self.hub.latest.borrow().is_some_and(|t| t.mode == Mode::Tracking);
        let Some(change) = failsafe.lock().poll(now, tracking) else { return };
        self.failsafe(FailsafeSource::Operator, change, *action);
        if *action == FailsafeAction::Hold {
            let _ = self.stop();
        }
    }

    fn enqueue(&self, r: Request) -> Result<(), ServiceError> {
        let inbox = &self.shared.inbox;
        let safety = matches!(r, Request::Disarm(_) | Request::Stop);
        if !safety && inbox.len() + SAFETY_RESERVE >= inbox.capacity() {
            return Err(ServiceError::Busy("the control loop's inbox is full; retry"));
        }
        inbox.push(r).map_err(|_| ServiceError::Busy("the control loop's inbox is full; retry"))
    }

    /// `request` planned off the async workers, within the planner budget.
    async fn plan(
        &self,
        request: &TrajectoryRequest,
        rover: Option<ugv_control::State>,
    ) -> Result<Plan, ServiceError> {
        let permit = tokio::time::timeout(PLAN_BUDGET, self.planners.clone().acquire_owned())
            .await
            .ok()
            .and_then(Result::ok)
            .ok_or(ServiceError::Busy("every planner is busy; retry"))?;
        let (request, bounds) = (request.clone(), self.bounds);
        let job = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            ugv_planner::plan(&request, rover, &bounds)
        });
        let planned = tokio::time::timeout(PLAN_BUDGET, job)
            .await
            .map_err(|_| ServiceError::PlanningBudget)?
            .map_err(|_| ServiceError::Busy("the planner failed; retry"))?;
        planned.map_err(|e| match e.kind {
            ErrorKind::TooLong => ServiceError::TooLarge { field: e.field, detail: e.detail },
            _ => ServiceError::Unplannable { field: e.field, detail: e.detail },
        })
    }

    /// Where a trajectory starts from: a replacing one takes over the rover at its speed; a
    /// queued one starts where the last one in line ends (at its end speed), or, with none
    /// in line, from the rover at rest. The second value says which (true: a trajectory's
    /// end).
    async fn origin(&self, mode: SubmitMode) -> Option<(ugv_control::State, bool)> {
        // Just after start the first tick may not be published yet: wait for it (bounded).
        let mut first = self.hub.latest.clone();
        let _ = tokio::time::timeout(ANSWER_WITHIN, first.wait_for(Option::is_some)).await;
        let latest = (*self.hub.latest.borrow()).filter(|t| t.stats.ticks > 0);
        let t = latest.filter(|t| t.state.is_finite())?;
        if mode == SubmitMode::Replace {
            return Some((t.state, false));
        }
        // A trajectory is loaded or driving (id 0 is none): the newest one in line is the
        // newest submitted when some wait behind it, else the loaded one.
        let ends = self.ends.lock().await;
        let last = match (t.trajectory_id, t.queued) {
            (0, _) => None,
            (_, 0) => ends.get(&t.trajectory_id),
            _ => ends.last_key_value().map(|(_, end)| end),
        };
        Some(match last {
            Some(end) => (*end, true),
            None => (ugv_control::State { v: 0.0, omega: 0.0, ..t.state }, false),
        })
    }

    /// Plans `request` from the rover's pose without driving it, refused exactly as a
    /// submission would be: a dry run for a preview, and the check of a mission upload
    /// (driven only when a mode says so).
    pub async fn dry_run(
        &self,
        request: &TrajectoryRequest,
        mode: SubmitMode,
    ) -> Result<PlanPath, ServiceError> {
        let plan = self.prepare(request, mode).await?;
        Ok(PlanPath::of(&plan, request))
    }

    /// The path of trajectory `id` (active, queued or recent).
    pub async fn path(&self, id: u64) -> Result<PlanPath, ServiceError> {
        self.paths.lock().await.get(&id).map(|p| (**p).clone()).ok_or(ServiceError::NoTrajectory)
    }

    /// `request` planned from where it starts ([`Service::origin`]), and checked to start
    /// near it: a queued one is refused now, not dropped when its turn comes.
    async fn prepare(
        &self,
        request: &TrajectoryRequest,
        mode: SubmitMode,
    ) -> Result<Plan, ServiceError> {
        let origin = self.origin(mode).await;
        let plan = self.plan(request, origin.map(|(o, _)| o)).await?;
        let start = plan.start_pose();
        if let Some((o, after_another)) = origin {
            let offset = (start.x - o.x).hypot(start.y - o.y);
            if offset > self.max_start_offset_m {
                let from = if after_another {
                    format!("where the trajectory before it ends ({:.3}, {:.3})", o.x, o.y)
                } else {
                    "the rover".into()
                };
                return Err(ServiceError::StartTooFar(format!(
                    "the trajectory starts {offset:.3} m from {from}, more than limits.max_start_offset_m = {} m: \
                     start it there or use \"start_from_current_pose\": true",
                    self.max_start_offset_m
                )));
            }
        }
        Ok(plan)
    }

    /// Plans `request` from the rover's pose and hands it to the control loop: the one path
    /// of every trajectory, whether it came over HTTP, Zenoh or MAVLink.
    pub async fn submit(
        &self,
        request: &TrajectoryRequest,
        mode: SubmitMode,
    ) -> Result<TrajectoryInfo, ServiceError> {
        let plan = self.prepare(request, mode).await?;
        let path = Arc::new(PlanPath::of(&plan, request));
        let last = plan.sample(plan.duration());
        let (pose, inputs) = (last.pose, last.inputs);
        let end = ugv_control::State {
            x: pose.x,
            y: pose.y,
            theta: pose.theta,
            v: inputs.v,
            omega: inputs.omega,
        };
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let info = TrajectoryInfo {
            id,
            kind: kind_name(request),
            duration_s: plan.duration(),
            length_m: plan.length_m(),
            queued: mode == SubmitMode::Queue,
        };
        let (reply, answer) = oneshot::channel();
        let queue = mode == SubmitMode::Queue;
        self.enqueue(Request::Submit { id, plan: Arc::new(plan), queue, reply })?;
        let tick = match tokio::time::timeout(ANSWER_WITHIN, answer).await {
            Ok(Ok(Ok(tick))) => tick,
            Ok(Ok(Err(Rejection::Mode(refusal)))) => return Err(ServiceError::Refused(refusal)),
            Ok(Ok(Err(Rejection::QueueFull))) => return Err(ServiceError::QueueFull),
            _ => return Err(ServiceError::Unresponsive),
        };
        {
            let mut records = self.records.lock().await;
            records.insert(id, info.clone());
            let mut paths = self.paths.lock().await;
            paths.insert(id, path);
            while paths.len() > QUEUE_CAPACITY + 2 {
                paths.pop_first();
            }
            let mut ends = self.ends.lock().await;
            ends.insert(id, end);
            while ends.len() > QUEUE_CAPACITY + 2 {
                ends.pop_first();
            }
            // Only the active one, the queue and one in flight can still be asked for.
            while records.len() > QUEUE_CAPACITY + 2 {
                records.pop_first();
            }
        }
        self.published(tick).await;
        self.record(ServiceEvent::Reference { id, mode, request: request.clone() });
        tracing::info!(
            id,
            kind = info.kind,
            duration_s = info.duration_s,
            length_m = info.length_m,
            "trajectory accepted"
        );
        Ok(info)
    }

    /// Waits until the telemetry of control tick `tick` is published (bounded).
    async fn published(&self, tick: u64) {
        let mut latest = self.hub.latest.clone();
        let shown = latest.wait_for(|t| t.is_some_and(|t| t.seq >= tick));
        let _ = tokio::time::timeout(ANSWER_WITHIN, shown).await;
    }

    /// The active trajectory.
    pub async fn current(&self) -> Result<CurrentTrajectory, ServiceError> {
        let t = (*self.hub.latest.borrow())
            .filter(|t| t.trajectory_id != 0)
            .ok_or(ServiceError::NoTrajectory)?;
        let info = self
            .records
            .lock()
            .await
            .get(&t.trajectory_id)
            .cloned()
            .ok_or(ServiceError::NoTrajectory)?;
        Ok(CurrentTrajectory {
            info,
            elapsed_s: t.trajectory_elapsed_s,
            waypoint_index: t.waypoint_index,
            queue_length: t.queued,
        })
    }

    /// A controlled stop of the current trajectory (or teleop stream); the mode then.
    pub fn stop(&self) -> Result<Mode, ServiceError> {
        let stopped = self.stop_now();
        self.record_command("stop", &stopped);
        stopped
    }

    fn stop_now(&self) -> Result<Mode, ServiceError> {
        let t = (*self.hub.latest.borrow()).ok_or(ServiceError::NoTrajectory)?;
        if t.trajectory_id == 0 && t.mode != Mode::Tracking {
            return Err(ServiceError::NoTrajectory);
        }
        self.enqueue(Request::Stop)?;
        Ok(t.mode)
    }

    /// For the record (`recording`): what the service took.
    fn record(&self, event: ServiceEvent) {
        let _ = self.hub.events.send(event);
    }

    /// An operator's failsafe tripped or cleared: logged, counted and recorded as an event.
    pub fn failsafe(&self, source: FailsafeSource, change: Change, action: FailsafeAction) {
        let silent_s = match change {
            Change::Lost { silent_s } => {
                tracing::warn!(?source, ?action, silent_s, "failsafe: the operator fell silent");
                self.hub.failsafes.count(source);
                Some(silent_s)
            }
            Change::Regained => {
                tracing::info!(?source, "failsafe: the operator is heard again");
                None
            }
        };
        self.record(ServiceEvent::Failsafe { source, action, silent_s });
    }

    fn record_command(&self, command: &'static str, result: &Result<Mode, ServiceError>) {
        let result = match result {
            Ok(mode) => format!("ok: {mode:?}"),
            Err(e) => e.to_string(),
        };
        self.record(ServiceEvent::Command { command, result });
    }

    /// A mode command and the control loop's answer, returned once the tick that took it is
    /// published: what asks next (GET /v1/state, a ground station's heartbeat) sees it.
    pub async fn command(&self, command: ModeCommand) -> Result<Mode, ServiceError> {
        let answer = self.command_now(command).await;
        let name = match command {
            ModeCommand::Arm => "arm",
            ModeCommand::Disarm => "disarm",
            ModeCommand::Reset => "reset",
        };
        // Recorded first: a recording closes on the disarm's tick, and holds the disarm.
        self.record_command(name, &answer.clone().map(|a| a.mode));
        let answer = answer?;
        self.published(answer.tick).await;
        Ok(answer.mode)
    }

    async fn command_now(&self, command: ModeCommand) -> Result<Answer, ServiceError> {
        let (tx, rx) = oneshot::channel();
        let make: fn(Reply) -> Request = match command {
            ModeCommand::Arm => Request::Arm,
            ModeCommand::Disarm => Request::Disarm,
            ModeCommand::Reset => Request::Reset,
        };
        self.enqueue(make(tx))?;
        match tokio::time::timeout(ANSWER_WITHIN, rx).await {
            Ok(Ok(Ok(answer))) => Ok(answer),
            Ok(Ok(Err(refusal))) => Err(ServiceError::Refused(refusal)),
            _ => Err(ServiceError::Unresponsive),
        }
    }

    /// The latched e-stop, by the path no request can delay; answered once the control
    /// thread has zeroed the torque.
    pub async fn estop(&self) -> Result<Mode, ServiceError> {
        let answer = self.estop_now().await;
        self.record_command("estop", &answer);
        answer
    }

    async fn estop_now(&self) -> Result<Mode, ServiceError> {
        let n = self.shared.request_estop();
        let deadline = Instant::now() + ANSWER_WITHIN;
        while !self.shared.estop_done(n) {
            if Instant::now() > deadline {
                return Err(ServiceError::Unresponsive);
            }
            tokio::time::sleep(Duration::from_micros(500)).await;
        }
        Ok(Mode::EStopped)
    }

    /// Changes parameters, all or none: checked as the config file is, then applied by the
    /// control loop at a tick boundary unless unsafe in its mode. Answers every parameter
    /// once the change shows in the telemetry.
    pub async fn set_params(
        &self,
        changes: &[(usize, f64)],
    ) -> Result<Vec<ParamView>, ServiceError> {
        let _one_at_a_time = self.retuning.lock().await;
        let tunables = self.params.candidate(changes).map_err(ServiceError::Param)?;
        let (reply, answer) = oneshot::channel();
        self.enqueue(Request::Retune { tunables, reply })?;
        let tick = match tokio::time::timeout(ANSWER_WITHIN, answer).await {
            Ok(Ok(Ok(tick))) => tick,
            Ok(Ok(Err(e))) => return Err(ServiceError::Param(e.into())),
            _ => return Err(ServiceError::Unresponsive),
        };
        if let Err(e) = self.params.commit(tunables) {
            tracing::error!("saving the parameters: {e} (they are in force, not saved)");
        }
        self.published(tick).await;
        Ok(self.params.view())
    }

    /// Hands a teleop setpoint to the control loop; non-finite values are refused, and so is
    /// any setpoint while the rover is not armed (it would be dropped without a word).
    pub fn teleop(&self, sp: TeleopSetpoint) -> Result<(), ServiceError> {
        if !(sp.v_mps.is_finite() && sp.omega_radps.is_finite()) {
            return Err(ServiceError::InvalidSetpoint(
                "v_mps and omega_radps must be finite".into(),
            ));
        }
        let mode = self.hub.latest.borrow().map_or(Mode::Disarmed, |t| t.mode);
        if !mode.driving() {
            return Err(ServiceError::Refused(Refusal::NotArmed { action: Action::Teleop, mode }));
        }
        let _ = self.shared.teleop.force_push(TeleopMessage { at: Instant::now(), setpoint: sp });
        self.record(ServiceEvent::Teleop { setpoint: sp });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::handoff::Telemetry;

    /// A service on `configs/sim.toml`'s parameters, with no control thread behind it.
    fn service_of_sim() -> (Arc<Shared>, Hub, Arc<Service>) {
        let shared = Shared::new();
        let hub = crate::service::telemetry::spawn(shared.clone(), 500.0, Default::default());
        let sim = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/sim.toml");
        let params = Params::new(crate::config::Config::load(sim.as_ref()).unwrap(), None);
        let service =
            Service::new(shared.clone(), hub.clone(), Bounds::default(), 0.5, params, None);
        (shared, hub, service)
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn a_flood_of_requests_leaves_room_for_disarm_and_stop() {
        let (shared, _, service) = service_of_sim();
        // No control thread drains the inbox: arms fill it up to the reserve.
        let mut arms = 0;
        while service.enqueue(Request::Arm(oneshot::channel().0)).is_ok() {
            arms += 1;
        }
        let capacity = shared.inbox.capacity();
        assert_eq!(arms, capacity - SAFETY_RESERVE);
        assert!(service.enqueue(Request::Reset(oneshot::channel().0)).is_err());
        for k in 0..SAFETY_RESERVE {
            let r = if k % 2 == 0 { Request::Stop } else { Request::Disarm(oneshot::channel().0) };
            assert!(service.enqueue(r).is_ok(), "safety request {k} refused");
        }
        assert!(service.enqueue(Request::Stop).is_err(), "the inbox is bounded");
    }

    /// The control thread answers a request inside its tick and pushes that tick's telemetry
    /// only at its end; the drain publishes it up to 2 ms later. A command returns once the
    /// tick that took it is published, not at the answer.
    #[tokio::test(flavor = "multi_thread")]
    async fn a_mode_command_returns_once_the_tick_that_took_it_is_published() {
        let (shared, hub, service) = service_of_sim();
        let tick = |seq, mode| Telemetry { seq, mode, ..Telemetry::default() };
        assert!(shared.telemetry.push(tick(1, Mode::Disarmed)).is_ok());
        let control = shared.clone();
        let control = std::thread::spawn(move || {
            let request = loop {
                match control.inbox.pop() {
                    Some(r) => break r,
                    None => std::thread::sleep(Duration::from_millis(1)),
                }
            };
            let Request::Arm(reply) = request else { panic!("not the arm") };
            let _ = reply.send(Ok(Answer { mode: Mode::Armed, tick: 2 }));
            // The rest of the tick, slow enough for the drain to publish tick 1 again.
            std::thread::sleep(Duration::from_millis(30));
            assert!(control.telemetry.push(tick(2, Mode::Armed)).is_ok());
        });
        assert_eq!(service.command(ModeCommand::Arm).await, Ok(Mode::Armed));
        let shown = (*hub.latest.borrow()).map(|t| (t.seq, t.mode));
        assert_eq!(shown, Some((2, Mode::Armed)));
        control.join().unwrap();
    }
}
