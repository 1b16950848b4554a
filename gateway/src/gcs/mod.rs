//! The MAVLink ground-station link: QGroundControl, MAVProxy or a pymavlink script sees the
//! gateway as a GROUND_ROVER. An uploaded mission (the mission protocol of
//! `ugv_mavlink::mission`) becomes a waypoint path for the trajectory planner, started from
//! the rover's current pose, through the same path as an HTTP POST; MISSION_CLEAR_ALL is a
//! controlled stop; MISSION_SET_CURRENT, MAV_CMD_DO_SET_MISSION_CURRENT and
//! MAV_CMD_MISSION_START restart from an item (always answered: a restart that cannot be made
//! keeps the current item and says why in a STATUSTEXT); COMMAND_LONG
//! MAV_CMD_COMPONENT_ARM_DISARM arms and disarms: where the back end must ask an autopilot
//! first, the arm is answered IN_PROGRESS at once and ACCEPTED, DENIED or FAILED when the
//! autopilot has answered ([`arm_outcome`]). Refused missions and skipped items are
//! explained in STATUSTEXT. Progress goes back as MISSION_CURRENT (with the mission's size and
//! state, on change and at 1 Hz) and MISSION_ITEM_REACHED, the rover's state as
//! LOCAL_POSITION_NED, ATTITUDE and ODOMETRY at `telemetry_hz`, with a 1 Hz HEARTBEAT.
//! With `[ground_station.failsafe]`, every ground station (MAV_TYPE_GCS) silent for its
//! timeout while the rover is armed in AUTO, RTL or GUIDED is the operator failsafe
//! ([`crate::core::failsafe`]): HOLD, RTL or drive on, said in a STATUSTEXT.
//!
//! Two threads share the link: one receives (and answers), one sends the periodic streams;
//! each is a supervised part (`gcs-rx`, `gcs-tx`), started again should it fail.

// SET_MODE, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, MAV_CMD_GET_HOME_POSITION and
// MAV_CMD_REQUEST_PROTOCOL_VERSION are superseded in the XML, but MAVProxy and QGroundControl
// still send them.
#![allow(deprecated)]

pub mod kernel_drops;
pub mod params;
pub mod telemetry;
pub mod vehicle_mode;

use std::sync::Arc;
use std::sync::atomic::{AtomicU16, Ordering};
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    COMMAND_ACK_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA, MISSION_ITEM_REACHED_DATA, MavAutopilot,
    MavCmd, MavMessage, MavMissionResult, MavModeFlag, MavResult, MavSeverity, MavState, MavType,
    MissionState, STATUSTEXT_DATA,
};
use ugv_mavlink::Link;
use ugv_mavlink::frames;
use ugv_mavlink::link::{Received, UnknownCommand};
use ugv_mavlink::mission::{Event, Home, MissionPlan, MissionServer, MissionSettings};
use ugv_mavlink::streams::{IntervalError, Schedule};
use ugv_planner::TrajectoryRequest;
use ugv_planner::request::{Waypoint, WaypointPath};

use ugv_backend::Lock;

use crate::config::{FailsafeConfig, GroundStationConfig};
use crate::core::failsafe::{Change, Failsafe, FailsafeAction, FailsafeSource};
use crate::core::handoff::Telemetry;
use crate::core::refusal::{Refusal, Remedy};
use crate::core::supervisor::{Mode, Transition};
use crate::gcs::vehicle_mode::{Ours, VehicleMode, displayed};
use crate::service::params::{PARAMS, Tunables};
use crate::service::parts;
use crate::service::refused_inputs::Door;
use crate::service::{ModeCommand, Service, ServiceError, SubmitMode};
use params::ParamRequest;

/// The mission being followed: its trajectory id and the mission seq of each path point.
#[derive(Debug, Default)]
struct Progress {
    trajectory_id: Option<u64>,
    seqs: Vec<u16>,
    /// Where each of them is (ENU, m).
    at: Vec<(f64, f64)>,
    /// Points the path has before the mission's (a turn, a speed change from where the
    /// rover stood): the trajectory's waypoint index counts them too.
    added: usize,
    /// The index (into `seqs`) being approached; all before it were reported reached.
    next: usize,
    finished: bool,
}

impl Progress {
    /// The mission items reached while the trajectory approaches its point `waypoint_index`.
    fn reached(&self, waypoint_index: usize) -> usize {
        waypoint_index.saturating_sub(self.added).min(self.seqs.len())
    }

    /// The current item: the one approached (the last once all are reached), or, before a
    /// mission runs, the one AUTO or an arm will start from.
    fn current(&self) -> Option<u16> {
        self.seqs.get(self.next.min(self.seqs.len().saturating_sub(1))).copied()
    }
}

struct ModeState {
    selected: VehicleMode,
    ours: Ours,
}

struct GroundStation {
    link: Link,
    app: Arc<Service>,
    server: Lock<MissionServer>,
    progress: Lock<Progress>,
    runtime: tokio::runtime::Handle,
    /// The id of the next STATUSTEXT (its chunks share it).
    next_text_id: AtomicU16,
    /// Periodic messages (SET_MESSAGE_INTERVAL changes them).
    schedule: Lock<Schedule>,
    /// The selected vehicle mode, and which trajectories are the link's own.
    mode: Lock<ModeState>,
    home: Option<Home>,
    started: Instant,
    /// An arm answered IN_PROGRESS: who asked, for the final COMMAND_ACK, and the tick that
    /// showed it pending (only later ticks decide it).
    arm_asked_by: Lock<Option<((u8, u8), u64)>>,
    /// The parameter values the link last announced.
    announced: Lock<Tunables>,
    /// The ground-station failsafe and its action, when configured.
    failsafe: Option<(Lock<Failsafe>, FailsafeAction)>,
    /// Our local UDP port (a `udpin:` link), whose kernel drops are counted.
    port: Option<u16>,
}

/// The final answer to an arm answered IN_PROGRESS, once the tick `t` shows one.
fn arm_outcome(t: &Telemetry) -> Option<MavResult> {
    match t.mode {
        m if m.driving() && t.arm_pending => None,
        m if m.driving() => Some(MavResult::MAV_RESULT_ACCEPTED),
        Mode::Fault if t.latched.and_then(|l| l.fault) == Some("arm_refused") => {
            Some(MavResult::MAV_RESULT_DENIED)
        }
        _ => Some(MavResult::MAV_RESULT_FAILED),
    }
}

// Message ids of what we stream or send on request.
const HEARTBEAT: u32 = 0;
const SYS_STATUS: u32 = 1;
const ATTITUDE: u32 = 30;
const LOCAL_POSITION_NED: u32 = 32;
const GLOBAL_POSITION_INT: u32 = 33;
const GPS_GLOBAL_ORIGIN: u32 = 49;
const NAV_CONTROLLER_OUTPUT: u32 = 62;
const AUTOPILOT_VERSION: u32 = 148;
const HOME_POSITION: u32 = 242;
const PROTOCOL_VERSION: u32 = 300;
const EXTENDED_SYS_STATE: u32 = 245;
const ODOMETRY: u32 = 331;

/// The streams and their default intervals: position and guidance at `telemetry_hz`, status
/// at 1 Hz, home every 5 s (with a home), AUTOPILOT_VERSION on request, as ArduPilot does.
fn schedule(period: Duration, home: bool, now: Instant) -> Schedule {
    let second = Some(Duration::from_secs(1));
    let mut streams = vec![
        (HEARTBEAT, second),
        (SYS_STATUS, second),
        (EXTENDED_SYS_STATE, second),
        (LOCAL_POSITION_NED, Some(period)),
        (ATTITUDE, Some(period)),
        (ODOMETRY, Some(period)),
        (NAV_CONTROLLER_OUTPUT, Some(period)),
        (AUTOPILOT_VERSION, None),
    ];
    if home {
        let five = Some(Duration::from_secs(5));
        streams.extend([
            (GLOBAL_POSITION_INT, Some(period)),
            (HOME_POSITION, five),
            (GPS_GLOBAL_ORIGIN, five),
        ]);
    }
    Schedule::new(&streams, now)
}

/// Opens the link and starts its two threads (they run for the life of the process).
pub fn start(
    config: &GroundStationConfig,
    app: Arc<Service>,
    runtime: tokio::runtime::Handle,
) -> std::io::Result<()> {
    let link = Link::open(&config.link.settings(), Duration::from_millis(20))?;
    let home = config
        .home_lat_deg
        .zip(config.home_lon_deg)
        .map(|(lat_deg, lon_deg)| Home { lat_deg, lon_deg });
    let server = MissionServer::new(MissionSettings {
        item_timeout: Duration::from_secs_f64(config.item_timeout_s),
        retries: config.retries,
        home,
        ids: (config.link.system_id, config.link.component_id),
    });
    let announced = app.params.tunables();
    let shared = Arc::new(GroundStation {
        link,
        app,
        server: Lock::new(server),
        progress: Lock::new(Progress::default()),
        runtime,
        next_text_id: AtomicU16::new(1),
        schedule: Lock::new(schedule(
            Duration::from_secs_f64(1.0 / config.telemetry_hz),
            home.is_some(),
            Instant::now(),
        )),
        home,
        started: Instant::now(),
        arm_asked_by: Lock::new(None),
        announced: Lock::new(announced),
        mode: Lock::new(ModeState { selected: VehicleMode::Hold, ours: Ours::default() }),
        port: kernel_drops::udpin_port(&config.link.address),
        failsafe: config
            .failsafe
            .map(|f: FailsafeConfig| (Lock::new(Failsafe::new(f.timeout())), f.action)),
    });
    let (rx, parts) = (shared.clone(), shared.app.hub.parts.clone());
    parts::thread(&parts, "gcs-rx", move || rx.receive())?;
    parts::thread(&parts, "gcs-tx", move || {
        shared.stream(shared.app.hub.transitions.subscribe());
    })?;
    Ok(())
}

impl GroundStation {
    fn send(&self, msg: &MavMessage) {
        if let Err(e) = self.link.send(msg) {
            tracing::debug!("ground station: send failed: {e}");
        }
    }

    fn receive(&self) {
        loop {
            let received = self.link.receive();
            if received.is_ok() {
                self.app.hub.ground_station.messages.fetch_add(1, Ordering::Relaxed);
            }
            let (header, msg) = match received {
                Ok(Received::Message(header, msg)) => (header, msg),
                Ok(Received::UnknownCommand(c)) => {
                    self.refuse_unknown(&c);
                    continue;
                }
                Err(mavlink::error::MessageReadError::Parse(e)) => {
                    self.refused();
                    tracing::debug!("ground station: undecodable message: {e}");
                    continue;
                }
                Err(mavlink::error::MessageReadError::Io(e)) => {
                    if !matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) {
                        std::thread::sleep(Duration::from_millis(20));
                    }
                    continue;
                }
            };
            let peer = (header.system_id as u8, header.component_id);
            if let MavMessage::HEARTBEAT(h) = &msg
                && h.mavtype == MavType::MAV_TYPE_GCS
            {
                self.ground_station_heard(Instant::now());
            }
            let long = match &msg {
                MavMessage::COMMAND_LONG(c) => Some(c.clone()),
                MavMessage::COMMAND_INT(c) => Some(COMMAND_LONG_DATA {
                    param1: c.param1,
                    param2: c.param2,
                    param3: c.param3,
                    param4: c.param4,
                    param5: c.x as f32,
                    param6: c.y as f32,
                    param7: c.z,
                    command: c.command,
                    target_system: c.target_system,
                    target_component: c.target_component,
                    confirmation: 0,
                }),
                _ => None,
            };
            if let MavMessage::SET_MODE(m) = &msg {
                if m.target_system == self.link.system_id() {
                    let result = self.set_mode(m.custom_mode);
                    if result != MavResult::MAV_RESULT_ACCEPTED {
                        self.refused();
                    }
                    tracing::info!(custom_mode = m.custom_mode, ?result, "ground station SET_MODE");
                }
                continue;
            }
            if let Some(r) =
                params::request(&msg, (self.link.system_id(), self.link.component_id()))
            {
                self.param(r);
                continue;
            }
            if let Some(c) = &long {
                let own = (self.link.system_id(), self.link.component_id());
                if c.target_system == own.0
                    && (c.target_component == 0 || c.target_component == own.1)
                {
                    self.command(peer, c);
                }
                continue;
            }
            let outcome = self.server.lock().handle(peer, &msg, Instant::now());
            for reply in &outcome.replies {
                if let MavMessage::MISSION_ACK(a) = reply
                    && a.mavtype != MavMissionResult::MAV_MISSION_ACCEPTED
                {
                    self.refused();
                }
                self.send(reply);
            }
            match outcome.event {
                Some(Event::Uploaded(plan)) => {
                    for (seq, command) in &plan.skipped {
                        self.say(
                            MavSeverity::MAV_SEVERITY_INFO,
                            &format!("item {seq} skipped: {command:?}"),
                        );
                    }
                    let result = match self.check(&plan) {
                        Ok(()) => {
                            let first = plan.points[0].seq;
                            *self.progress.lock() =
                                Progress { seqs: vec![first], ..Progress::default() };
                            MavMissionResult::MAV_MISSION_ACCEPTED
                        }
                        Err(why) => {
                            self.refused();
                            self.say(
                                MavSeverity::MAV_SEVERITY_WARNING,
                                &format!("mission refused: {why}"),
                            );
                            MavMissionResult::MAV_MISSION_INVALID
                        }
                    };
                    let ack = self.server.lock().ack(result);
                    if let Some(ack) = ack {
                        self.send(&ack);
                    }
                    if result == MavMissionResult::MAV_MISSION_ACCEPTED {
                        let first = plan.points[0].seq;
                        let current = self
                            .server
                            .lock()
                            .current(first, MissionState::MISSION_STATE_NOT_STARTED);
                        self.send(&current);
                    }
                }
                Some(Event::Refused(refusal)) => {
                    tracing::warn!("ground station mission refused: {}", refusal.detail);
                    self.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("mission refused: {}", refusal.detail),
                    );
                }
                Some(Event::SetCurrent(seq)) => {
                    let _ = self.restart(seq, self.armed());
                }
                Some(Event::Cleared) => {
                    *self.progress.lock() = Progress::default();
                    self.mode.lock().selected = VehicleMode::Hold;
                    let _ = self.app.stop();
                    tracing::info!("ground station cleared the mission: controlled stop");
                }
                None => {}
            }
        }
    }

    /// A command whose id the dialect does not know, addressed to us: UNSUPPORTED, as for
    /// the ids it knows that we do not serve.
    fn refuse_unknown(&self, c: &UnknownCommand) {
        let own = (self.link.system_id(), self.link.component_id());
        if c.target_system != own.0 || (c.target_component != 0 && c.target_component != own.1) {
            return;
        }
        self.refused();
        tracing::debug!(command = c.command, "ground station: unknown command: UNSUPPORTED");
        if let Err(e) = self.link.refuse_unknown(c, MavResult::MAV_RESULT_UNSUPPORTED) {
            tracing::debug!("ground station: send failed: {e}");
        }
    }

    /// Answers a parameter request; a set goes through the service as an HTTP PATCH does.
    fn param(&self, request: ParamRequest) {
        let params = &self.app.params;
        match request {
            ParamRequest::List => {
                let t = params.tunables();
                for (i, p) in PARAMS.iter().enumerate() {
                    self.send(&params::value(&t, i, p.name));
                }
            }
            ParamRequest::Read(i, name) => self.send(&params::value(&params.tunables(), i, name)),
            ParamRequest::Set(i, name, v) => {
                if let Err(e) = self.runtime.block_on(self.app.set_params(&[(i, v)])) {
                    self.refused();
                    tracing::warn!("ground station PARAM_SET refused: {e}");
                    self.say(MavSeverity::MAV_SEVERITY_WARNING, &format!("param refused: {e}"));
                }
                let t = params.tunables();
                *self.announced.lock() = t;
                self.send(&params::value(&t, i, name));
            }
            ParamRequest::Unknown(name) => {
                self.refused();
                self.say(MavSeverity::MAV_SEVERITY_WARNING, &format!("unknown parameter {name:?}"));
            }
        }
    }

    /// PARAM_VALUE for each parameter changed elsewhere (HTTP) since it was last announced.
    fn announce_params(&self) {
        let now = self.app.params.tunables();
        let mut announced = self.announced.lock();
        for i in (0..PARAMS.len()).filter(|&i| announced.get(i) != now.get(i)) {
            self.send(&params::value(&now, i, PARAMS[i].name));
        }
        *announced = now;
    }

    /// One more input refused on this link (`/metrics`).
    fn refused(&self) {
        self.app.hub.refused.count(Door::GroundStation);
    }

    /// STATUSTEXT for the operator: a text longer than one message's 50 bytes goes in
    /// chunks that share an id (MAVLink 2; QGroundControl and MAVProxy join them).
    fn say(&self, severity: MavSeverity, text: &str) {
        let id = self.next_text_id.fetch_add(1, Ordering::Relaxed).max(1);
        let mut chunks = Vec::new();
        let mut rest = text;
        loop {
            let cut = rest
                .char_indices()
                .map(|(i, c)| i + c.len_utf8())
                .take_while(|e| *e <= 50)
                .last()
                .unwrap_or(0);
            chunks.push(&rest[..cut]);
            rest = &rest[cut..];
            // A chunk that fills all 50 bytes says "more follows": end with a shorter one.
            if cut < 50 {
                break;
            }
        }
        for (k, chunk) in chunks.iter().enumerate() {
            self.send(&MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                severity,
                text: (*chunk).into(),
                id,
                chunk_seq: k as u8,
            }));
        }
    }

    /// Follows the accepted mission from item `seq`, answering MISSION_CURRENT either way:
    /// the new item, or (a restart that cannot be made, said in a STATUSTEXT) the old one.
    fn restart(&self, seq: u16, armed: bool) -> Result<(), String> {
        let plan = self.server.lock().points_from(seq).map_err(|r| r.detail);
        let drive = self.mode.lock().selected == VehicleMode::Auto && armed;
        let result = plan.and_then(|p| {
            if drive {
                return self.follow(&p);
            }
            // Not driving: the item becomes current, for AUTO or an arm to start from.
            let current = self.server.lock().current(seq, MissionState::MISSION_STATE_NOT_STARTED);
            self.send(&current);
            *self.progress.lock() = Progress { seqs: vec![seq], ..Progress::default() };
            Ok(())
        });
        if let Err(why) = &result {
            tracing::warn!("ground station: restart at item {seq} refused: {why}");
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("restart at {seq} refused: {why}"),
            );
            let p = self.progress.lock();
            let current = p.current();
            let state = if p.trajectory_id.is_some() {
                MissionState::MISSION_STATE_ACTIVE
            } else {
                MissionState::MISSION_STATE_NOT_STARTED
            };
            drop(p);
            let msg = self.server.lock().current(current.unwrap_or(0), state);
            self.send(&msg);
        }
        result
    }

    /// The waypoint path of `plan` from the rover's pose, and how many points were put
    /// before the mission's (to name items in the planner's errors). A first item behind
    /// the rover is reached by a turn towards it first, as for RTL (an autopilot would turn
    /// on the spot; the planner makes no path that starts by reversing its heading).
    fn path(&self, plan: &MissionPlan) -> (TrajectoryRequest, usize) {
        let mut waypoints: Vec<Waypoint> = plan
            .points
            .iter()
            .map(|p| Waypoint { x_m: p.x_m, y_m: p.y_m, heading_rad: None, speed_mps: p.speed_mps })
            .collect();
        let mut added = 0;
        let latest = self.latest();
        if let (Some(t), Some(first)) = (latest, plan.points.first())
            && let Some(turn) = turn_towards(&t.state, (first.x_m, first.y_m))
        {
            waypoints.insert(0, turn);
            added += 1;
        }
        // A speed change before the first waypoint: from where the rover stands.
        if let (Some(speed), Some(t)) = (plan.start_speed_mps, latest) {
            let here = Waypoint {
                x_m: t.state.x,
                y_m: t.state.y,
                heading_rad: None,
                speed_mps: Some(speed),
            };
            waypoints.insert(0, here);
            added += 1;
        }
        let request = TrajectoryRequest::Waypoints(WaypointPath {
            points: waypoints,
            limits: self.app.params.tunables().path_limits(),
            stop_at_end: true,
            looped: false,
            start_from_current_pose: true,
        });
        (request, added)
    }

    /// The planner's refusal of `plan`, naming the mission item (it says `points[k]`).
    fn explain(plan: &MissionPlan, added: usize, e: &ServiceError) -> String {
        let item = e
            .field()
            .and_then(|f| f.strip_prefix("points[")?.split(']').next()?.parse::<usize>().ok())
            .and_then(|k| plan.points.get(k.checked_sub(added)?));
        match item {
            Some(p) => format!("item {}: {}", p.seq, words(e)),
            None => words(e),
        }
    }

    /// Whether the planner accepts `plan` from here (an upload is checked, not driven).
    fn check(&self, plan: &MissionPlan) -> Result<(), String> {
        let (request, added) = self.path(plan);
        self.runtime
            .block_on(self.app.dry_run(&request, SubmitMode::Replace))
            .map(|_| ())
            .map_err(|e| Self::explain(plan, added, &e))
    }

    /// Plans `plan` from the rover's pose and makes it the current trajectory.
    fn follow(&self, plan: &MissionPlan) -> Result<(), String> {
        let points = &plan.points;
        let (request, added) = self.path(plan);
        match self.runtime.block_on(self.app.submit(&request, SubmitMode::Replace)) {
            Ok(info) => {
                tracing::info!(
                    id = info.id,
                    items = points.len(),
                    "ground station mission started"
                );
                *self.progress.lock() = Progress {
                    trajectory_id: Some(info.id),
                    seqs: points.iter().map(|p| p.seq).collect(),
                    at: points.iter().map(|p| (p.x_m, p.y_m)).collect(),
                    added,
                    next: 0,
                    finished: false,
                };
                self.mode.lock().ours.mission = Some(info.id);
                let current =
                    self.server.lock().current(points[0].seq, MissionState::MISSION_STATE_ACTIVE);
                self.send(&current);
                Ok(())
            }
            Err(e) => {
                tracing::warn!("ground station mission refused: {e}");
                Err(Self::explain(plan, added, &e))
            }
        }
    }

    /// Drives home (the local origin) from the rover's pose; with home behind it, by a
    /// turn of 1 m radius towards home first (the planner makes no path that starts by
    /// reversing its heading).
    fn go_home(&self) -> Result<(), String> {
        let here = self.latest().map(|t| t.state).unwrap_or_default();
        let point = |x_m, y_m| Waypoint { x_m, y_m, heading_rad: None, speed_mps: None };
        let mut points = vec![point(here.x, here.y)];
        points.extend(turn_towards(&here, (0.0, 0.0)));
        points.push(point(0.0, 0.0));
        let request = TrajectoryRequest::Waypoints(WaypointPath {
            points,
            limits: self.app.params.tunables().path_limits(),
            stop_at_end: true,
            looped: false,
            start_from_current_pose: true,
        });
        let info = self
            .runtime
            .block_on(self.app.submit(&request, SubmitMode::Replace))
            .map_err(|e| words(&e))?;
        self.mode.lock().ours.rtl = Some(info.id);
        Ok(())
    }

    /// Whether the rover is armed (a mode then has something to do at once): an arm
    /// answered a moment ago shows, since a mode command returns once its tick is published.
    fn armed(&self) -> bool {
        self.latest().is_some_and(|t| t.mode.driving())
    }

    /// The newest published tick.
    fn latest(&self) -> Option<Telemetry> {
        *self.app.hub.latest.borrow()
    }

    /// Enters `mode`: HOLD stops, AUTO follows the mission from the current item, RTL
    /// drives home — at once when armed, at the arm otherwise; GUIDED leaves the rover to
    /// HTTP, Zenoh and teleop.
    fn enter(&self, mode: VehicleMode, armed: bool) -> Result<(), String> {
        if mode == VehicleMode::Auto && self.server.lock().items().is_empty() {
            return Err("AUTO needs a mission: upload one first".into());
        }
        self.mode.lock().selected = mode;
        if !armed {
            return Ok(());
        }
        match mode {
            VehicleMode::Hold => {
                let _ = self.app.stop(); // nothing to stop is fine: it holds
                Ok(())
            }
            VehicleMode::Auto => {
                let seq = self.progress.lock().current().unwrap_or(0);
                self.restart(seq, armed)
            }
            VehicleMode::Rtl => self.go_home(),
            VehicleMode::Guided => Ok(()),
        }
    }

    /// SET_MODE or DO_SET_MODE with an ArduPilot Rover `custom_mode`.
    fn set_mode(&self, custom_mode: u32) -> MavResult {
        let result = VehicleMode::from_custom(custom_mode)
            .ok_or_else(|| {
                format!("mode {custom_mode} is not one of HOLD 4, AUTO 10, RTL 11, GUIDED 15")
            })
            .and_then(|m| self.enter(m, self.armed()));
        match result {
            Ok(()) => MavResult::MAV_RESULT_ACCEPTED,
            Err(why) => {
                tracing::warn!("ground station: mode change to {custom_mode} refused: {why}");
                self.say(MavSeverity::MAV_SEVERITY_WARNING, &format!("mode change refused: {why}"));
                MavResult::MAV_RESULT_DENIED
            }
        }
    }

    fn command(&self, peer: (u8, u8), c: &COMMAND_LONG_DATA) {
        let (command, param1) = (c.command, c.param1);
        let result = match command {
            // param1: the item (MISSION_START: the first item; 0 is the start).
            MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT | MavCmd::MAV_CMD_MISSION_START => {
                let seq = if param1.is_finite() && param1 >= 0.0 { param1 as u16 } else { 0 };
                if command == MavCmd::MAV_CMD_MISSION_START {
                    self.mode.lock().selected = VehicleMode::Auto;
                }
                match self.restart(seq, self.armed()) {
                    Ok(()) => MavResult::MAV_RESULT_ACCEPTED,
                    Err(_) => MavResult::MAV_RESULT_DENIED,
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => self.set_mode(c.param2 as u32),
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let now = Instant::now();
                match self.schedule.lock().set_interval(param1 as u32, c.param2, now) {
                    Ok(()) => MavResult::MAV_RESULT_ACCEPTED,
                    Err(IntervalError::Unknown) => MavResult::MAV_RESULT_UNSUPPORTED,
                    Err(IntervalError::Invalid) => MavResult::MAV_RESULT_DENIED,
                }
            }
            // The old single-message requests are REQUEST_MESSAGE of their message.
            MavCmd::MAV_CMD_REQUEST_MESSAGE
            | MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
            | MavCmd::MAV_CMD_GET_HOME_POSITION
            | MavCmd::MAV_CMD_REQUEST_PROTOCOL_VERSION => {
                let id = match command {
                    MavCmd::MAV_CMD_REQUEST_MESSAGE => param1 as u32,
                    MavCmd::MAV_CMD_GET_HOME_POSITION => HOME_POSITION,
                    MavCmd::MAV_CMD_REQUEST_PROTOCOL_VERSION => PROTOCOL_VERSION,
                    _ => AUTOPILOT_VERSION,
                };
                let latest = self.latest();
                match self.message(id, latest.as_ref(), Instant::now()) {
                    Some(msg) => {
                        self.send(&msg);
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    None if self.schedule.lock().knows(id) => {
                        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                    }
                    None => MavResult::MAV_RESULT_UNSUPPORTED,
                }
            }
            // MAVLink defines 0 (disarm) and 1 (arm) only.
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if param1 != 0.0 && param1 != 1.0 => {
                self.say(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("arm/disarm refused: param1 {param1} is neither 0 nor 1"),
                );
                MavResult::MAV_RESULT_UNSUPPORTED
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                let arm = param1 == 1.0;
                let command = if arm { ModeCommand::Arm } else { ModeCommand::Disarm };
                // Already so is done, as ArduPilot answers it (MAVSDK arms before every
                // mission start, armed or not).
                let answer = match self.runtime.block_on(self.app.command(command)) {
                    Err(ServiceError::Refused(Refusal::AlreadyArmed(mode))) => Ok(Some(mode)),
                    Err(ServiceError::Refused(Refusal::AlreadyDisarmed)) => Ok(None),
                    answer => answer.map(|_| None),
                };
                match answer {
                    Ok(already) => {
                        // Armed in AUTO or RTL: that mode starts now (once the vehicle has
                        // confirmed the arm), unless it was armed and driving already; in
                        // HOLD it holds.
                        let selected = self.mode.lock().selected;
                        if arm
                            && already != Some(Mode::Tracking)
                            && matches!(selected, VehicleMode::Auto | VehicleMode::Rtl)
                            && let Err(why) = self.enter(selected, true)
                        {
                            self.say(MavSeverity::MAV_SEVERITY_WARNING, &why);
                        }
                        let tick = if arm { self.latest() } else { None };
                        match tick.map(|t| (t.seq, arm_outcome(&t))) {
                            Some((seq, None)) => {
                                *self.arm_asked_by.lock() = Some((peer, seq));
                                MavResult::MAV_RESULT_IN_PROGRESS
                            }
                            Some((_, Some(result))) => result,
                            None => MavResult::MAV_RESULT_ACCEPTED,
                        }
                    }
                    Err(e) => {
                        tracing::warn!("ground station arm/disarm refused: {}", words(&e));
                        MavResult::MAV_RESULT_DENIED
                    }
                }
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        if !matches!(result, MavResult::MAV_RESULT_ACCEPTED | MavResult::MAV_RESULT_IN_PROGRESS) {
            self.refused();
        }
        self.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            target_system: peer.0,
            target_component: peer.1,
            ..COMMAND_ACK_DATA::DEFAULT
        }));
    }

    /// Message `id` now, if we can make it (some need a tick, some a home).
    fn message(&self, id: u32, latest: Option<&Telemetry>, now: Instant) -> Option<MavMessage> {
        let ms = (now - self.started).as_millis() as u32;
        let home = self.home;
        let msg = match (id, latest) {
            (HEARTBEAT, _) => {
                let m = self.mode.lock();
                let shown = displayed(m.selected, latest.map_or(0, |t| t.trajectory_id), m.ours);
                let armed = latest.is_some_and(|t| t.mode.driving() && !t.arm_pending);
                heartbeat(latest.map_or(Mode::Disarmed, |t| t.mode), armed, shown)
            }
            (AUTOPILOT_VERSION, _) => MavMessage::AUTOPILOT_VERSION(telemetry::autopilot_version(
                u64::from(self.link.system_id()),
            )),
            (EXTENDED_SYS_STATE, _) => {
                MavMessage::EXTENDED_SYS_STATE(telemetry::extended_sys_state())
            }
            (HOME_POSITION, _) => MavMessage::HOME_POSITION(telemetry::home_position(home?)),
            (PROTOCOL_VERSION, _) => MavMessage::PROTOCOL_VERSION(telemetry::protocol_version()),
            (GPS_GLOBAL_ORIGIN, _) => MavMessage::GPS_GLOBAL_ORIGIN(telemetry::origin(home?)),
            (SYS_STATUS, Some(t)) => {
                MavMessage::SYS_STATUS(telemetry::sys_status(t, self.app.hub.control_hz))
            }
            (LOCAL_POSITION_NED, Some(t)) => {
                MavMessage::LOCAL_POSITION_NED(frames::position_attitude_from_state(&t.state, ms).0)
            }
            (ATTITUDE, Some(t)) => {
                MavMessage::ATTITUDE(frames::position_attitude_from_state(&t.state, ms).1)
            }
            (ODOMETRY, Some(t)) => {
                let us = (now - self.started).as_micros() as u64;
                MavMessage::ODOMETRY(frames::odometry_from_state(&t.state, us))
            }
            (GLOBAL_POSITION_INT, Some(t)) => {
                MavMessage::GLOBAL_POSITION_INT(telemetry::global_position(t, home?, ms))
            }
            (NAV_CONTROLLER_OUTPUT, Some(t)) => {
                let next = {
                    let p = self.progress.lock();
                    p.at.get(p.next).copied().filter(|_| p.trajectory_id.is_some())
                };
                MavMessage::NAV_CONTROLLER_OUTPUT(telemetry::nav_controller(t, next))
            }
            _ => return None,
        };
        Some(msg)
    }

    fn stream(&self, mut transitions: tokio::sync::broadcast::Receiver<Transition>) {
        let mut last_current = None;
        let mut drops_read = Instant::now();
        loop {
            let now = Instant::now();
            if let Some(port) = self.port
                && now >= drops_read
            {
                let drops = kernel_drops::udp_drops(port).unwrap_or(0);
                self.app.hub.ground_station.kernel_drops.store(drops, Ordering::Relaxed);
                drops_read = now + Duration::from_secs(1);
            }
            let latest = self.latest();
            let due = self.schedule.lock().due(now);
            for id in due {
                if id == HEARTBEAT {
                    last_current = None; // MISSION_CURRENT again with every heartbeat
                }
                if let Some(msg) = self.message(id, latest.as_ref(), now) {
                    self.send(&msg);
                }
            }
            // Every supervisor transition, in words.
            while let Ok(t) = transitions.try_recv() {
                let fault = t.fault.map(|f| format!(" ({f:?})")).unwrap_or_default();
                let severity = if matches!(t.to, Mode::Fault | Mode::EStopped) {
                    MavSeverity::MAV_SEVERITY_CRITICAL
                } else {
                    MavSeverity::MAV_SEVERITY_INFO
                };
                self.say(severity, &format!("{:?} -> {:?}: {:?}{fault}", t.from, t.to, t.reason));
            }
            if let Some(t) = latest {
                let current = self.progress(t.trajectory_id, t.waypoint_index, t.mode);
                if current.is_some() && current != last_current {
                    last_current = current;
                    if let Some((seq, state)) = current {
                        let msg = self.server.lock().current(seq, state);
                        self.send(&msg);
                    }
                }
            }
            if let Some(msg) = self.server.lock().poll(now) {
                self.send(&msg);
            }
            self.finish_arm(latest.as_ref());
            self.announce_params();
            self.watch_ground_stations(now);
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// A ground station's HEARTBEAT: the failsafe, if it had tripped, is cleared.
    fn ground_station_heard(&self, now: Instant) {
        let Some((failsafe, action)) = &self.failsafe else { return };
        let change = failsafe.lock().heard(now);
        if let Some(change) = change {
            self.say(MavSeverity::MAV_SEVERITY_INFO, "failsafe cleared: ground station heard");
            self.app.failsafe(FailsafeSource::GroundStation, change, *action);
        }
    }

    /// Trips the failsafe when every ground station has been silent for its timeout while
    /// the rover is armed in a mode one commanded, and acts.
    fn watch_ground_stations(&self, now: Instant) {
        let Some((failsafe, action)) = &self.failsafe else { return };
        let selected = self.mode.lock().selected;
        let engaged = self.armed() && selected != VehicleMode::Hold;
        let Some(change @ Change::Lost { silent_s }) = failsafe.lock().poll(now, engaged) else {
            return;
        };
        let (then, mode) = match action {
            FailsafeAction::Hold => ("HOLD", Some(VehicleMode::Hold)),
            FailsafeAction::Rtl if selected != VehicleMode::Rtl => ("RTL", Some(VehicleMode::Rtl)),
            FailsafeAction::Rtl | FailsafeAction::Continue => ("continuing", None),
        };
        self.say(
            MavSeverity::MAV_SEVERITY_CRITICAL,
            &format!("failsafe: no ground station for {silent_s:.1} s: {then}"),
        );
        self.app.failsafe(FailsafeSource::GroundStation, change, *action);
        if let Some(mode) = mode
            && let Err(why) = self.enter(mode, true)
        {
            // RTL refused (no path home from here): hold instead.
            self.say(MavSeverity::MAV_SEVERITY_WARNING, &format!("failsafe {then}: {why}: HOLD"));
            let _ = self.enter(VehicleMode::Hold, true);
        }
    }

    /// The final COMMAND_ACK of an arm answered IN_PROGRESS, once the vehicle has answered.
    fn finish_arm(&self, latest: Option<&Telemetry>) {
        let mut asked = self.arm_asked_by.lock();
        let Some((peer, seq)) = *asked else { return };
        let Some(result) = latest.filter(|t| t.seq > seq).and_then(arm_outcome) else { return };
        *asked = None;
        drop(asked);
        if result != MavResult::MAV_RESULT_ACCEPTED {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "arming failed: the vehicle refused or did not answer",
            );
        }
        self.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            result,
            target_system: peer.0,
            target_component: peer.1,
            ..COMMAND_ACK_DATA::DEFAULT
        }));
    }

    /// Reports items reached since the last call; the current item's seq and the mission's
    /// state.
    fn progress(
        &self,
        trajectory_id: u64,
        index: usize,
        mode: Mode,
    ) -> Option<(u16, MissionState)> {
        let mut p = self.progress.lock();
        let id = p.trajectory_id?;
        let reached = if trajectory_id == id {
            p.reached(index)
        } else if mode == Mode::Finished && !p.finished {
            // The mission's trajectory ended where it should: its last item is reached too.
            p.finished = true;
            p.seqs.len()
        } else {
            p.next
        };
        for i in p.next..reached {
            self.send(&MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA {
                seq: p.seqs[i],
            }));
        }
        p.next = p.next.max(reached);
        let state = if p.finished {
            MissionState::MISSION_STATE_COMPLETE
        } else {
            MissionState::MISSION_STATE_ACTIVE
        };
        p.current().map(|s| (s, state))
    }
}

/// With `target` more than 90° off the heading of a rover at `here`, the point 1 m to its
/// side towards it: driving there first turns the rover towards the target.
fn turn_towards(here: &ugv_control::State, (x, y): (f64, f64)) -> Option<Waypoint> {
    let towards = (y - here.y).atan2(x - here.x) - here.theta;
    let off = towards.sin().atan2(towards.cos()); // wrapped to (−π, π]
    (off.abs() > std::f64::consts::FRAC_PI_2).then(|| {
        let side = here.theta + std::f64::consts::FRAC_PI_2 * off.signum();
        Waypoint {
            x_m: here.x + side.cos(),
            y_m: here.y + side.sin(),
            heading_rad: None,
            speed_mps: None,
        }
    })
}

/// Our HEARTBEAT: SAFETY_ARMED only once the vehicle has confirmed the arm.
fn heartbeat(mode: Mode, armed: bool, shown: VehicleMode) -> MavMessage {
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    match shown {
        VehicleMode::Auto => base_mode |= MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED,
        VehicleMode::Guided | VehicleMode::Rtl => {
            base_mode |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        }
        VehicleMode::Hold => {}
    }
    if armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    let system_status = match mode {
        Mode::Disarmed => MavState::MAV_STATE_STANDBY,
        Mode::Armed | Mode::Tracking | Mode::Finished => MavState::MAV_STATE_ACTIVE,
        Mode::Fault | Mode::EStopped => MavState::MAV_STATE_CRITICAL,
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: shown as u32,
        mavtype: MavType::MAV_TYPE_GROUND_ROVER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode,
        system_status,
        mavlink_version: 3,
    })
}

/// A service error as a ground station operator reads it: what was wrong, and what to do
/// about a refusal (a ground station has no reset of a latched mode: that is HTTP's or
/// Zenoh's).
fn words(e: &ServiceError) -> String {
    let advice = match e.remedy() {
        Remedy::Reset => ": reset it over HTTP (POST /v1/reset) or Zenoh (cmd reset) first",
        Remedy::Arm => ": arm first",
        Remedy::Retry => "; retry when the vehicle reports",
        Remedy::DriveSettings => "; see docs/gateway.md, \"Drive settings the gateway expects\"",
        Remedy::WaitThenReset => ": wait for the stop, then reset over HTTP or Zenoh",
        Remedy::Nothing => "",
    };
    format!("{e}{advice}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::refusal::{Action, Refusal};

    #[test]
    fn a_ground_station_is_told_where_a_latched_mode_is_reset() {
        let latched = Refusal::Latched { action: Action::AcceptTrajectory, mode: Mode::Fault };
        assert_eq!(
            words(&ServiceError::Refused(latched)),
            "cannot accept a trajectory while Fault: reset it over HTTP (POST /v1/reset) or \
             Zenoh (cmd reset) first"
        );
        let teleop = Refusal::NotArmed { action: Action::Teleop, mode: Mode::Disarmed };
        assert_eq!(
            words(&ServiceError::Refused(teleop)),
            "cannot teleop while Disarmed: not armed: arm first"
        );
        assert_eq!(words(&ServiceError::QueueFull), ServiceError::QueueFull.to_string());
    }

    #[test]
    fn items_count_as_reached_only_past_the_points_put_before_them() {
        let p = Progress { seqs: vec![2, 3, 4], added: 1, ..Progress::default() };
        // Approaching the speed change's start point (0), then item 2 (1): nothing reached.
        assert_eq!((p.reached(0), p.reached(1)), (0, 0));
        assert_eq!((p.reached(2), p.reached(3), p.reached(9)), (1, 2, 3));
        let none_added = Progress { seqs: vec![0, 1], ..Progress::default() };
        assert_eq!((none_added.reached(0), none_added.reached(1)), (0, 1));
    }
}
