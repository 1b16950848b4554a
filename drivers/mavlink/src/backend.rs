//! The MAVLink back end: the gateway's [`Backend`] over a rover behind an autopilot.
//!
//! Two threads share one link. The receive thread tracks the rover's HEARTBEAT (type,
//! armed flag, custom mode), turns ODOMETRY — or LOCAL_POSITION_NED with the newest
//! ATTITUDE — into states in the core's frames ([`crate::frames`]) stamped with the time
//! the vehicle measured them ([`crate::clock`]), takes
//! COMMAND_ACKs and counts messages that do not decode. The send thread sends our HEARTBEAT
//! at 1 Hz (MAV_TYPE_ONBOARD_CONTROLLER), each changed command as soon as the control
//! thread hands it over (it is woken, not polled; a command equal to the last is not a new
//! setpoint; at most `max_setpoint_hz` of them), re-sends the last setpoint at
//! `keepalive_hz` so an autopilot's offboard-loss timer never fires while we are alive, and sends no setpoint at all while disarmed — on a
//! 57 600-baud radio the link carries what changed and little else. Before a configured
//! mode switch (PX4 OFFBOARD, ArduPilot GUIDED) it streams setpoints for [`PRESTREAM`]
//! (PX4 accepts OFFBOARD only after a stream of more than 2 Hz). It runs arming and
//! disarming with COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM, ACK waits and retries: an
//! unanswered command is re-sent `command_retries` times, a TEMPORARILY_REJECTED one (an
//! autopilot still coming up) is asked again until `arm_timeout_s`, and an arm stays
//! [`Backend::arm_pending`] until the autopilot ACCEPTED it. It watches the heartbeat and
//! state ages, and, once the arm is confirmed, that the autopilot stays armed and in the mode
//! we asked for. A fatal fault (heartbeat or state lost while armed, arming refused, the
//! autopilot disarming itself or leaving our mode) sends a stop setpoint and a disarm at
//! once and latches.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU32, AtomicU64, Ordering};
use std::thread::{JoinHandle, Thread};
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult,
    MavState, MavType,
};
use mavlink::error::MessageReadError;
use triple_buffer::{Input, Output, triple_buffer};
use ugv_backend::{
    Actuation, Backend, Command, Fault, FaultKind, FaultSlot, LinkCounters, StateSample, WireTap,
};

use crate::clock::VehicleClock;
use crate::frames::{self, FrameError};
use crate::link::{Link, LinkSettings, Received};
use crate::profile::Setpoints;

/// Settings of the MAVLink back end.
#[derive(Debug, Clone, PartialEq)]
pub struct MavlinkSettings {
    /// The link to the rover.
    pub link: LinkSettings,
    /// Output profile, scaling and target ids.
    pub setpoints: Setpoints,
    /// No rover HEARTBEAT for this long is a lost link, s.
    pub heartbeat_timeout_s: f64,
    /// No state message for this long is a state timeout, s.
    pub state_timeout_s: f64,
    /// Wait this long for a COMMAND_ACK before retrying, s.
    pub ack_timeout_s: f64,
    /// Retries of an unacknowledged arm or disarm.
    pub command_retries: u32,
    /// How long an arm (and its mode switch) may be answered TEMPORARILY_REJECTED and asked
    /// again while the autopilot comes up before it counts as refused, s.
    pub arm_timeout_s: f64,
    /// Least rate of the setpoint stream, Hz (above the autopilot's offboard-loss rate).
    pub keepalive_hz: f64,
    /// Most setpoints per second (a changed command waits for the interval; the newest is
    /// sent); none: one per changed command. 50 keeps every profile within a 57 600-baud
    /// radio with ODOMETRY at 100 Hz (`examples/link_budget.rs`).
    pub max_setpoint_hz: Option<f64>,
    /// A custom mode to switch to (MAV_CMD_DO_SET_MODE) before each arm: PX4's OFFBOARD is
    /// main mode 6, ArduPilot Rover's GUIDED is 15.
    pub set_mode: Option<u32>,
}

/// What the receive and send threads share with the control thread.
#[derive(Debug, Default)]
struct Shared {
    fault: FaultSlot,
    stop: AtomicBool,
    /// The gateway asked for the drives on.
    armed: AtomicBool,
    /// Arm (1) or disarm (2) requested and not yet started by the send thread.
    request: AtomicU8,
    /// The last COMMAND_ACK: command id << 8 | (result + 1); 0: none since the last send.
    ack: AtomicU32,
    /// Times since `start`, µs; 0 = never.
    heartbeat_us: AtomicU64,
    state_us: AtomicU64,
    malformed_us: AtomicU64,
    bad_value_us: AtomicU64,
    /// The rover's HEARTBEAT: armed flag, custom mode, types.
    vehicle_armed: AtomicBool,
    custom_mode: AtomicU32,
    vehicle_type: AtomicU32,
    autopilot: AtomicU32,
    /// The autopilot ACCEPTED our last arm, at `confirmed_us`.
    confirmed: AtomicBool,
    confirmed_us: AtomicU64,
    /// Commands handed over by the control thread.
    commands: AtomicU64,
    /// Messages that did not decode; setpoints the link refused to send.
    malformed: AtomicU64,
    /// States rejected as non-finite or implausible.
    bad_values: AtomicU64,
    send_errors: AtomicU64,
    sent_setpoints: AtomicU64,
    states: AtomicU64,
}

/// Link counters, for logs, benchmarks and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkStatus {
    /// A rover HEARTBEAT was seen within the timeout.
    pub connected: bool,
    /// The rover's HEARTBEAT says it is armed.
    pub vehicle_armed: bool,
    /// The rover's custom mode.
    pub custom_mode: u32,
    /// The MAV_TYPE its HEARTBEAT announces (10 = GROUND_ROVER); 0 before the first.
    pub vehicle_type: u32,
    /// Messages that did not decode.
    pub malformed: u64,
    /// Setpoints sent.
    pub sent_setpoints: u64,
    /// Sends that failed.
    pub send_errors: u64,
    /// State messages taken (ODOMETRY, or LOCAL_POSITION_NED with ATTITUDE).
    pub states: u64,
}

/// The back end.
pub struct MavlinkBackend {
    settings: MavlinkSettings,
    command: Input<Command>,
    /// The last command handed over (an equal one is not a new setpoint).
    last_command: Command,
    state: Output<Option<StateSample>>,
    shared: Arc<Shared>,
    start: Instant,
    sender: Thread,
    threads: Vec<JoinHandle<()>>,
}

const ARM: u8 = 1;
const DISARM: u8 = 2;

/// How long setpoints stream before a configured mode switch is asked for: PX4 switches to
/// OFFBOARD only after more than a second of them (its offboard page, "Offboard Mode
/// (Generic/All Frames)"); a switch refused as TEMPORARILY_REJECTED is asked again anyway.
pub const PRESTREAM: Duration = Duration::from_millis(1200);

fn micros(start: Instant, now: Instant) -> u64 {
    now.saturating_duration_since(start).as_micros() as u64
}

impl MavlinkBackend {
    /// Opens the link and starts the receive and send threads.
    pub fn open(settings: MavlinkSettings) -> std::io::Result<Self> {
        MavlinkBackend::open_tapped(settings, WireTap::off())
    }

    /// [`MavlinkBackend::open`], with every packet on the link recorded to `tap`.
    pub fn open_tapped(settings: MavlinkSettings, tap: WireTap) -> std::io::Result<Self> {
        let link = Link::open(&settings.link, Duration::from_millis(20))?.tapped(tap);
        let start = Instant::now();
        let shared = Arc::new(Shared::default());
        let (state_in, state_out) = triple_buffer(&None);
        let (command_in, command_out) = triple_buffer(&Command::STOP);
        let receiver = {
            let (link, shared, s) = (link.clone(), shared.clone(), settings.clone());
            std::thread::Builder::new()
                .name("mavlink-rx".into())
                .spawn(move || receive(&link, &s, start, state_in, &shared))?
        };
        let sender = {
            let (shared, s) = (shared.clone(), settings.clone());
            std::thread::Builder::new()
                .name("mavlink-tx".into())
                .spawn(move || Sender::new(link, s, start, command_out, shared).run_or_stop())?
        };
        // Every transport's reads time out (TCP at 100 ms inside the mavlink crate), so both
        // threads end soon after `stop`.
        let threads = vec![sender, receiver];
        let sender = threads[0].thread().clone();
        Ok(MavlinkBackend {
            settings,
            command: command_in,
            last_command: Command::STOP,
            state: state_out,
            shared,
            start,
            sender,
            threads,
        })
    }

    /// The link's counters and the rover's reported state.
    pub fn status(&self) -> LinkStatus {
        let s = &self.shared;
        let hb = s.heartbeat_us.load(Ordering::Acquire);
        let now = micros(self.start, Instant::now());
        LinkStatus {
            connected: hb != 0
                && (now - hb.min(now)) as f64 <= self.settings.heartbeat_timeout_s * 1e6,
            vehicle_armed: s.vehicle_armed.load(Ordering::Acquire),
            custom_mode: s.custom_mode.load(Ordering::Acquire),
            vehicle_type: s.vehicle_type.load(Ordering::Acquire),
            malformed: s.malformed.load(Ordering::Relaxed),
            sent_setpoints: s.sent_setpoints.load(Ordering::Relaxed),
            send_errors: s.send_errors.load(Ordering::Relaxed),
            states: s.states.load(Ordering::Relaxed),
        }
    }
}

fn receive(
    link: &Link,
    s: &MavlinkSettings,
    start: Instant,
    mut out: Input<Option<StateSample>>,
    shared: &Shared,
) {
    let target = u32::from(s.setpoints.target_system);
    let (mut attitude, mut clock) = (None, VehicleClock::default());
    while !shared.stop.load(Ordering::Acquire) {
        ugv_backend::inject_panic("mavlink-rx");
        let (header, msg) = match link.receive() {
            Ok(Received::Message(header, msg)) => (header, msg),
            // No command from a vehicle is ours to serve: undecodable is malformed.
            Ok(Received::UnknownCommand(_)) | Err(MessageReadError::Parse(_)) => {
                shared.malformed.fetch_add(1, Ordering::Relaxed);
                let now = micros(start, Instant::now()).max(1);
                shared.malformed_us.store(now, Ordering::Release);
                continue;
            }
            Err(MessageReadError::Io(e)) => {
                if !matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) {
                    // A closed TCP peer or a vanished serial port: the heartbeat watch will
                    // report the loss; do not spin.
                    std::thread::sleep(Duration::from_millis(20));
                }
                continue;
            }
        };
        if header.system_id != target {
            continue;
        }
        let now = Instant::now();
        let now_us = micros(start, now).max(1);
        let state = match &msg {
            MavMessage::HEARTBEAT(hb) if header.component_id == s.setpoints.target_component => {
                let armed = hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                shared.vehicle_armed.store(armed, Ordering::Release);
                shared.custom_mode.store(hb.custom_mode, Ordering::Release);
                shared.autopilot.store(hb.autopilot as u32, Ordering::Release);
                let was = shared.vehicle_type.swap(hb.mavtype as u32, Ordering::AcqRel);
                if was != hb.mavtype as u32 && hb.mavtype != MavType::MAV_TYPE_GROUND_ROVER {
                    eprintln!(
                        "mavlink: system {target} announces {:?}, not a ground rover",
                        hb.mavtype
                    );
                }
                shared.heartbeat_us.store(now_us, Ordering::Release);
                None
            }
            MavMessage::ODOMETRY(o) => Some((frames::state_from_odometry(o), o.time_usec)),
            MavMessage::ATTITUDE(a) => {
                attitude = Some(a.clone());
                None
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                let measured_us = u64::from(p.time_boot_ms) * 1_000;
                attitude.as_ref().map(|a| (frames::state_from_position_attitude(p, a), measured_us))
            }
            MavMessage::COMMAND_ACK(ack) => {
                shared
                    .ack
                    .store((ack.command as u32) << 8 | (ack.result as u32 + 1), Ordering::Release);
                None
            }
            _ => None,
        };
        match state {
            Some((Ok(state), measured_us)) => {
                shared.state_us.store(now_us, Ordering::Release);
                shared.states.fetch_add(1, Ordering::Relaxed);
                let stamp = start + Duration::from_micros(clock.stamp(measured_us, now_us));
                out.write(Some(StateSample { stamp, state }));
            }
            Some((Err(FrameError::NotFinite | FrameError::Implausible), _)) => {
                shared.bad_values.fetch_add(1, Ordering::Relaxed);
                shared.bad_value_us.store(now_us, Ordering::Release);
            }
            Some((Err(_), _)) => {
                shared.malformed.fetch_add(1, Ordering::Relaxed);
                shared.malformed_us.store(now_us, Ordering::Release);
            }
            None => {}
        }
    }
}

/// A step of arming or disarming.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Step {
    SetMode(u32),
    Arm,
    Disarm,
}

impl Step {
    fn command(self) -> MavCmd {
        match self {
            Step::SetMode(_) => MavCmd::MAV_CMD_DO_SET_MODE,
            Step::Arm | Step::Disarm => MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        }
    }
}

/// A command in flight, waiting for its COMMAND_ACK.
struct Pending {
    step: Step,
    attempt: u32,
    deadline: Instant,
    /// The autopilot answered TEMPORARILY_REJECTED: at `deadline`, ask anew.
    ask_again: bool,
    /// An arm not confirmed by then is refused.
    give_up: Instant,
}

/// Whether a HEARTBEAT's `custom_mode` is the mode we asked for with DO_SET_MODE: PX4 puts
/// its main mode in bits 16–23, ArduPilot (and our sim rover) the mode number itself.
fn in_mode(autopilot: u32, custom_mode: u32, asked: u32) -> bool {
    if autopilot == MavAutopilot::MAV_AUTOPILOT_PX4 as u32 {
        (custom_mode >> 16) & 0xFF == asked
    } else {
        custom_mode == asked
    }
}

/// The send thread's state.
struct Sender {
    link: Link,
    s: MavlinkSettings,
    start: Instant,
    commands: Output<Command>,
    shared: Arc<Shared>,
    seen: u64,
    last_setpoint: Instant,
    last_heartbeat: Option<Instant>,
    pending: Option<Pending>,
    /// An arm waiting for the setpoint stream to run [`PRESTREAM`] before its mode switch.
    prestream_until: Option<Instant>,
    /// When the current arm was asked for (its `arm_timeout_s` runs from here).
    arm_asked: Instant,
}

impl Sender {
    fn new(
        link: Link,
        s: MavlinkSettings,
        start: Instant,
        commands: Output<Command>,
        shared: Arc<Shared>,
    ) -> Self {
        Sender {
            link,
            s,
            start,
            commands,
            shared,
            seen: 0,
            last_setpoint: start,
            last_heartbeat: None,
            pending: None,
            prestream_until: None,
            arm_asked: start,
        }
    }

    /// [`Sender::run`]; should it panic (the hook has logged it), nothing drives the link
    /// any more: the vehicle is stopped and disarmed, and the loss latched as fatal, so the
    /// control loop stops the rover too.
    fn run_or_stop(mut self) {
        if std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.run())).is_err() {
            self.stop(FaultKind::LinkLost, Instant::now());
        }
    }

    fn run(&mut self) {
        let keepalive = Duration::from_secs_f64(1.0 / self.s.keepalive_hz);
        let spacing =
            self.s.max_setpoint_hz.map_or(Duration::ZERO, |hz| Duration::from_secs_f64(1.0 / hz));
        while !self.shared.stop.load(Ordering::Acquire) {
            ugv_backend::inject_panic("mavlink-tx");
            let now = Instant::now();
            if self.last_heartbeat.is_none_or(|t| now - t >= Duration::from_secs(1))
                && self.heartbeat()
            {
                self.last_heartbeat = Some(now);
            }
            self.watch(now);
            self.arming(now);
            let n = self.shared.commands.load(Ordering::Acquire);
            let streaming = self.shared.armed.load(Ordering::Acquire);
            let since = now - self.last_setpoint;
            if streaming && ((n != self.seen && since >= spacing) || since >= keepalive) {
                self.seen = n;
                let command = if self.shared.fault.is_fatal() {
                    Command::STOP
                } else {
                    *self.commands.read()
                };
                self.setpoint(&command, now);
            }
            std::thread::park_timeout(Duration::from_millis(2).min(keepalive));
        }
        self.setpoint(&Command::STOP, Instant::now());
        self.send_step(Step::Disarm, 0);
    }

    /// Whether the message went out (send errors are counted).
    fn send(&self, msg: &MavMessage) -> bool {
        self.link.send(msg).unwrap_or_else(|_| {
            self.shared.send_errors.fetch_add(1, Ordering::Relaxed);
            false
        })
    }

    fn heartbeat(&self) -> bool {
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }))
    }

    fn setpoint(&mut self, command: &Command, now: Instant) {
        let msg = self.s.setpoints.message(command, micros(self.start, now));
        if self.send(&msg) {
            self.shared.sent_setpoints.fetch_add(1, Ordering::Relaxed);
        }
        self.last_setpoint = now;
    }

    fn send_step(&self, step: Step, confirmation: u8) {
        self.shared.ack.store(0, Ordering::Release);
        let (param1, param2) = match step {
            Step::SetMode(mode) => {
                (MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits().into(), mode as f32)
            }
            Step::Arm => (1.0, 0.0),
            Step::Disarm => (0.0, 0.0),
        };
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1,
            param2,
            command: step.command(),
            target_system: self.s.setpoints.target_system,
            target_component: self.s.setpoints.target_component,
            confirmation,
            ..COMMAND_LONG_DATA::DEFAULT
        }));
    }

    /// Heartbeat and state ages: lost while armed is fatal (stop, disarm, latch); lost while
    /// disarmed is transient and clears when the rover is back.
    fn watch(&mut self, now: Instant) {
        let now_us = micros(self.start, now);
        let age = |t: &AtomicU64| {
            let t = t.load(Ordering::Acquire);
            now_us.saturating_sub(t) as f64 * 1e-6
        };
        let lost = age(&self.shared.heartbeat_us) > self.s.heartbeat_timeout_s;
        let stale = age(&self.shared.state_us) > self.s.state_timeout_s;
        let recent = |t: &AtomicU64| t.load(Ordering::Acquire) != 0 && age(t) < 1.0;
        let kind = if lost {
            Some(FaultKind::LinkLost)
        } else if stale {
            Some(FaultKind::StateTimeout)
        } else if let Some(kind) = self.disobeyed() {
            Some(kind)
        } else if recent(&self.shared.bad_value_us) {
            Some(FaultKind::BadValue)
        } else if self.shared.malformed_us.load(Ordering::Acquire) != 0
            && age(&self.shared.malformed_us) < 1.0
        {
            Some(FaultKind::Malformed)
        } else {
            None
        };
        let fatal = matches!(
            kind,
            Some(
                FaultKind::LinkLost
                    | FaultKind::StateTimeout
                    | FaultKind::BadValue
                    | FaultKind::VehicleDisarmed
                    | FaultKind::ModeLeft
            )
        ) && self.shared.armed.load(Ordering::Acquire);
        match kind {
            Some(kind) if fatal => self.stop(kind, now),
            Some(kind) => {
                self.shared.fault.raise(Fault { kind, fatal: false });
            }
            None => self.shared.fault.clear_transient(),
        }
    }

    /// Once the autopilot confirmed our arm, a HEARTBEAT sent after that which says it is
    /// disarmed, or in another mode than the one we asked for, means it no longer follows us.
    fn disobeyed(&self) -> Option<FaultKind> {
        let s = &self.shared;
        if !s.armed.load(Ordering::Acquire) || !s.confirmed.load(Ordering::Acquire) {
            return None;
        }
        if s.heartbeat_us.load(Ordering::Acquire) <= s.confirmed_us.load(Ordering::Acquire) {
            return None;
        }
        if !s.vehicle_armed.load(Ordering::Acquire) {
            return Some(FaultKind::VehicleDisarmed);
        }
        let (autopilot, mode) =
            (s.autopilot.load(Ordering::Acquire), s.custom_mode.load(Ordering::Acquire));
        self.s
            .set_mode
            .filter(|&asked| !in_mode(autopilot, mode, asked))
            .map(|_| FaultKind::ModeLeft)
    }

    /// Latches a fatal fault: stop setpoint and disarm, at once.
    fn stop(&mut self, kind: FaultKind, now: Instant) {
        if self.shared.fault.latch(kind) {
            self.shared.armed.store(false, Ordering::Release);
            self.setpoint(&Command::STOP, now);
            self.send_step(Step::Disarm, 0);
            self.pending = None;
        }
    }

    /// Starts requested arms (after a mode switch, when configured) and disarms, and
    /// retries each command until acknowledged. A refused or unanswered mode switch or arm
    /// is a fatal ArmRefused, and so is one still TEMPORARILY_REJECTED at `arm_timeout_s`;
    /// an unanswered disarm is given up (the setpoints are zero).
    fn arming(&mut self, now: Instant) {
        let request = self.shared.request.swap(0, Ordering::AcqRel);
        if request == ARM {
            self.arm_asked = now;
        }
        let first = match request {
            ARM if self.s.set_mode.is_some() => {
                // The mode switch waits for the stream to have run a while.
                self.prestream_until = Some(now + PRESTREAM);
                None
            }
            ARM => Some(Step::Arm),
            DISARM => {
                self.prestream_until = None;
                Some(Step::Disarm)
            }
            _ => None,
        };
        if let Some(step) = first {
            return self.begin(step, now);
        }
        if let (Some(until), Some(mode)) = (self.prestream_until, self.s.set_mode)
            && now >= until
        {
            self.prestream_until = None;
            return self.begin(Step::SetMode(mode), now);
        }
        let Some(p) = &mut self.pending else { return };
        let ack = self.shared.ack.load(Ordering::Acquire);
        let step = p.step;
        let result = |r: MavResult| ack & 0xFF == r as u32 + 1;
        if ack >> 8 == step.command() as u32 {
            self.shared.ack.store(0, Ordering::Release);
            let temporarily = result(MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
            if step != Step::Disarm && temporarily && now < p.give_up {
                // Still coming up (PX4 before its checks pass): ask again in a moment.
                p.ask_again = true;
                p.deadline = now + Duration::from_secs_f64(self.s.ack_timeout_s);
                return;
            }
            self.pending = None;
            match step {
                _ if !result(MavResult::MAV_RESULT_ACCEPTED) && step != Step::Disarm => {
                    self.stop(FaultKind::ArmRefused, now)
                }
                Step::SetMode(_) => self.begin(Step::Arm, now),
                Step::Arm => {
                    self.shared.confirmed_us.store(micros(self.start, now), Ordering::Release);
                    self.shared.confirmed.store(true, Ordering::Release);
                }
                Step::Disarm => {}
            }
        } else if now >= p.deadline && p.ask_again {
            p.ask_again = false;
            p.attempt = 0;
            p.deadline = now + Duration::from_secs_f64(self.s.ack_timeout_s);
            self.send_step(step, 0);
        } else if now >= p.deadline && p.attempt >= self.s.command_retries {
            self.pending = None;
            if step != Step::Disarm {
                self.stop(FaultKind::ArmRefused, now);
            }
        } else if now >= p.deadline {
            p.attempt += 1;
            p.deadline = now + Duration::from_secs_f64(self.s.ack_timeout_s);
            let attempt = p.attempt.min(255) as u8;
            self.send_step(step, attempt);
        }
    }

    fn begin(&mut self, step: Step, now: Instant) {
        let deadline = now + Duration::from_secs_f64(self.s.ack_timeout_s);
        let give_up = self.arm_asked + Duration::from_secs_f64(self.s.arm_timeout_s);
        self.pending = Some(Pending { step, attempt: 0, deadline, ask_again: false, give_up });
        self.send_step(step, 0);
    }
}

impl Backend for MavlinkBackend {
    fn name(&self) -> &'static str {
        "mavlink"
    }

    fn actuation(&self) -> Actuation {
        self.settings.setpoints.profile.actuation()
    }

    fn latest_state(&mut self) -> Option<StateSample> {
        *self.state.read()
    }

    fn command(&mut self, command: Command) {
        let command = if self.shared.fault.is_fatal() { Command::STOP } else { command };
        if command == self.last_command {
            return; // held between state samples: the keepalive re-sends it
        }
        self.last_command = command;
        self.command.write(command);
        self.shared.commands.fetch_add(1, Ordering::Release);
        self.sender.unpark();
    }

    fn arm(&mut self) -> Result<(), Fault> {
        if let Some(f) = self.shared.fault.get().filter(|f| f.fatal) {
            return Err(f);
        }
        if !self.status().connected {
            return Err(Fault { kind: FaultKind::LinkLost, fatal: false });
        }
        self.shared.confirmed.store(false, Ordering::Release);
        self.shared.armed.store(true, Ordering::Release);
        self.shared.request.store(ARM, Ordering::Release);
        self.sender.unpark();
        Ok(())
    }

    fn vehicle_mode(&self) -> Option<u32> {
        let s = self.status();
        s.connected.then_some(s.custom_mode)
    }

    fn arm_pending(&self) -> bool {
        let s = &self.shared;
        s.armed.load(Ordering::Acquire) && !s.confirmed.load(Ordering::Acquire)
    }

    fn disarm(&mut self) {
        self.shared.armed.store(false, Ordering::Release);
        self.shared.confirmed.store(false, Ordering::Release);
        self.last_command = Command::STOP;
        self.command.write(Command::STOP);
        self.shared.commands.fetch_add(1, Ordering::Release);
        self.shared.request.store(DISARM, Ordering::Release);
        self.sender.unpark();
    }

    fn fault(&self) -> Option<Fault> {
        self.shared.fault.get()
    }

    fn reset(&mut self) {
        self.shared.fault.clear();
    }

    fn counters(&self) -> LinkCounters {
        let s = &self.shared;
        LinkCounters {
            malformed: s.malformed.load(Ordering::Relaxed),
            bad_values: s.bad_values.load(Ordering::Relaxed),
            dropped_commands: s.send_errors.load(Ordering::Relaxed),
        }
    }
}

impl Drop for MavlinkBackend {
    fn drop(&mut self) {
        self.disarm();
        self.shared.stop.store(true, Ordering::Release);
        self.sender.unpark();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        let s = self.status();
        eprintln!(
            "mavlink backend on {}: {} setpoints sent, {} send errors, {} malformed messages",
            self.settings.link.address, s.sent_setpoints, s.send_errors, s.malformed
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_reports_its_main_mode_in_bits_16_to_23_others_the_number() {
        let px4 = MavAutopilot::MAV_AUTOPILOT_PX4 as u32;
        assert!(in_mode(px4, 6 << 16, 6), "OFFBOARD");
        assert!(in_mode(px4, (6 << 16) | (3 << 24), 6), "a sub mode does not matter");
        assert!(!in_mode(px4, 4 << 16, 6), "AUTO is not OFFBOARD");
        let ardupilot = MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA as u32;
        assert!(in_mode(ardupilot, 15, 15) && !in_mode(ardupilot, 4, 15));
    }
}
