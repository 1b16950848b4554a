//! Two CiA 402 drives over CANopen as [`Drives`], the gateway being the NMT master, SYNC
//! producer and SDO client (objects and frames in `ugv_cia402`, the dictionary in
//! `drivers/cia402/ugv-cia402.eds`).
//!
//! - **Bring-up**, per drive, one SDO at a time (each answered before the next, resent after
//!   [`SDO_TIMEOUT`], the whole sequence restarted after [`SDO_ATTEMPTS`] silent tries):
//!   NMT enter pre-operational; read the rated torque 0x6076 (the per-mille scale of 0x6071
//!   and 0x6077) and the encoder resolution 0x608F:1; modes of operation 0x6060 = 10 (cyclic
//!   synchronous torque); RPDO1 and TPDO1/2 mapped and given their transmission types
//!   (0x1400/0x1600, 0x1800/0x1A00, 0x1801/0x1A01: disabled, cleared, entries, count,
//!   enabled — CiA 301 §7.5.2.36); the drive's heartbeat 0x1017 and its consumer of ours
//!   0x1016:1; NMT start. An SDO abort is a fatal drive error naming the object and the
//!   abort code ([`ConfigError`]); a drive that boots again (its boot-up message) is
//!   brought up again.
//! - **Every control tick** ([`CanopenEncoder`]): RPDO1 to each drive (controlword
//!   0x6040, target torque 0x6071, zero unless both drives are in Operation enabled and we
//!   are armed), then SYNC; our own heartbeat (as NMT node `master_node`) every
//!   `heartbeat_ms`, from the tick too — if the control thread or the process dies, the
//!   drives' heartbeat consumers (0x1016) stop them.
//! - **Power state machine** (CiA 402): the controlword walks each drive one step per tick
//!   towards Operation enabled while armed, towards Ready to switch on when not; the e-stop
//!   is a quick stop (controlword 0x0002, zero torque), held until the gateway's reset; a
//!   reset sends a fault reset (bit 7's rising edge) and brings a drive that is no longer
//!   operational (or refused its configuration) up again from NMT pre-operational.
//! - **Feedback**: TPDO1's statusword and velocity go through the same [`Monitor`] rules as
//!   ODrive's heartbeats and encoder estimates (pairing, staleness, confirmation after an
//!   arm, the post-reset window); the drives' heartbeats are watched too (a lost heartbeat
//!   is a lost link, fatal while armed). EMCY: a heartbeat lost by the drive (0x8130) is
//!   [`FaultKind::WatchdogExpired`], bus warnings (0x8110/0x8120/0x8140) a transient bus
//!   error, any other code a fatal drive error.

use std::time::{Duration, Instant};

use socketcan::{CanFrame, EmbeddedFrame};
use ugv_backend::{Fault, FaultKind, LinkCounters};
use ugv_cia402::emcy::{Emcy, EmcyClass};
use ugv_cia402::nmt::{NmtCommand, NmtState};
use ugv_cia402::objects::{self, Object};
use ugv_cia402::pdo::{self, Rpdo1, Tpdo1, Tpdo2};
use ugv_cia402::power::{ControlCommand, PowerState};
use ugv_cia402::sdo::{SdoAbort, SdoRequest, SdoResponse};
use ugv_cia402::{FrameError, cob};
use ugv_odrive_can::AxisFeedback;

use crate::CanSettings;
use crate::drives::{Drives, Frames, Outcome, SetpointEncoder};
use crate::monitor::{Monitor, bus_fault};
use crate::plan::Plan;

/// An SDO not answered within this is sent again.
pub const SDO_TIMEOUT: Duration = Duration::from_millis(50);
/// Tries of one SDO before the bring-up starts over.
pub const SDO_ATTEMPTS: u32 = 4;

/// The CANopen side of the settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CanopenSettings {
    /// Our NMT node id, in our heartbeat and the drives' consumer entry.
    pub master_node: u8,
    /// Our heartbeat period, ms.
    pub heartbeat_ms: u16,
    /// The drives stop when our heartbeat is this late (their 0x1016), ms.
    pub drive_consumer_ms: u16,
    /// The drives' heartbeat period (their 0x1017), ms.
    pub drive_heartbeat_ms: u16,
}

/// A drive refused its configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("CiA 402 drive {node}: SDO to 0x{:04x}:{} aborted: {abort} (0x{:08x})", .object.0, .object.1, .abort.code())]
pub struct ConfigError {
    /// The drive.
    pub node: u8,
    /// The object it refused.
    pub object: Object,
    /// Why.
    pub abort: SdoAbort,
}

/// One step of a drive's bring-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Step {
    Nmt(NmtCommand),
    Sdo(SdoRequest),
}

/// What configuring one PDO takes: its communication objects, mapping index, COB-ID,
/// entries and transmission type.
struct PdoSetup {
    cob_id: Object,
    transmission: Object,
    mapping: u16,
    id: u32,
    entries: &'static [u32],
    every: u8,
}

/// The bring-up of a drive, as SDO requests and NMT commands in order.
fn bring_up(node: u8, s: &CanopenSettings) -> Vec<Step> {
    let write =
        |object: Object, value: u32, len: u8| Step::Sdo(SdoRequest::download(object, value, len));
    let mut steps = vec![
        Step::Nmt(NmtCommand::EnterPreOperational),
        Step::Sdo(SdoRequest::Upload { object: objects::RATED_TORQUE }),
        Step::Sdo(SdoRequest::Upload { object: objects::ENCODER_INCREMENTS }),
        write(objects::MODES_OF_OPERATION, objects::CYCLIC_SYNCHRONOUS_TORQUE as u8 as u32, 1),
    ];
    let n = u32::from(node);
    let pdos = [
        PdoSetup {
            cob_id: objects::RPDO1_COB_ID,
            transmission: objects::RPDO1_TRANSMISSION,
            mapping: objects::RPDO1_MAPPING,
            id: u32::from(cob::RPDO1) + n,
            entries: &pdo::RPDO1_MAP,
            every: 1,
        },
        PdoSetup {
            cob_id: objects::TPDO1_COB_ID,
            transmission: objects::TPDO1_TRANSMISSION,
            mapping: objects::TPDO1_MAPPING,
            id: u32::from(cob::TPDO1) + n,
            entries: &pdo::TPDO1_MAP,
            every: 1,
        },
        PdoSetup {
            cob_id: objects::TPDO2_COB_ID,
            transmission: objects::TPDO2_TRANSMISSION,
            mapping: objects::TPDO2_MAPPING,
            id: u32::from(cob::TPDO2) + n,
            entries: &pdo::TPDO2_MAP,
            every: pdo::TPDO2_EVERY,
        },
    ];
    for p in pdos {
        // CiA 301 §7.5.2.36: disable, clear the count, write the entries, set the count,
        // the transmission type, enable.
        steps.push(write(p.cob_id, 0x8000_0000 | p.id, 4));
        steps.push(write((p.mapping, 0), 0, 1));
        for (i, e) in p.entries.iter().enumerate() {
            steps.push(write((p.mapping, i as u8 + 1), *e, 4));
        }
        steps.push(write((p.mapping, 0), p.entries.len() as u32, 1));
        steps.push(write(p.transmission, u32::from(p.every), 1));
        steps.push(write(p.cob_id, p.id, 4));
    }
    steps.push(write(objects::PRODUCER_HEARTBEAT, u32::from(s.drive_heartbeat_ms), 2));
    let consumer = u32::from(s.master_node) << 16 | u32::from(s.drive_consumer_ms);
    steps.push(write(objects::CONSUMER_HEARTBEAT, consumer, 4));
    steps.push(Step::Nmt(NmtCommand::Start));
    steps
}

/// One drive as the master sees it.
#[derive(Debug, Clone)]
struct Drive {
    node: u8,
    steps: Vec<Step>,
    /// The next step of the bring-up; `steps.len()` once up.
    next: usize,
    /// The SDO in flight: when sent, and how often.
    waiting: Option<(Instant, u32)>,
    rated_torque_mnm: u32,
    increments_per_rev: u32,
    power: PowerState,
    heartbeat: Option<(Instant, NmtState)>,
}

impl Drive {
    fn up(&self) -> bool {
        self.next == self.steps.len()
    }

    fn restart(&mut self) {
        (self.next, self.waiting, self.power) = (0, None, PowerState::SwitchOnDisabled);
    }
}

/// Target torque 0x6071 for `nm`, per mille of the rated torque `rated_mnm` (0: not read yet).
fn per_mille(nm: f32, rated_mnm: u32) -> i16 {
    if rated_mnm == 0 {
        return 0;
    }
    (f64::from(nm) * 1e6 / f64::from(rated_mnm))
        .round()
        .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

/// The tick's RPDO1 to each drive, SYNC, and our heartbeat when due.
#[derive(Debug, Clone)]
pub struct CanopenEncoder {
    nodes: [u8; 2],
    master_node: u8,
    heartbeat: Duration,
    next_heartbeat: Instant,
    /// The plan's fault resets this encoder has sent.
    resets_sent: u8,
}

impl SetpointEncoder for CanopenEncoder {
    fn frames(&mut self, now: Instant, plan: Plan, motor_torques_nm: [f32; 2]) -> Frames {
        // A reset asked for since the last tick: one fault-reset controlword (bit 7's edge).
        let reset = std::mem::replace(&mut self.resets_sent, plan.resets) != plan.resets;
        let mut frames = Frames::none();
        for (i, torque) in motor_torques_nm.into_iter().enumerate() {
            let controlword =
                if reset { ControlCommand::FaultReset.controlword() } else { plan.controlwords[i] };
            let rated = plan.rated_torque_mnm[i];
            let target_torque = if plan.driving { per_mille(torque, rated) } else { 0 };
            frames.push(Rpdo1 { controlword, target_torque }.frame(self.nodes[i]));
        }
        frames.push(pdo::sync());
        if now >= self.next_heartbeat {
            frames.push(NmtState::Operational.heartbeat(self.master_node));
            self.next_heartbeat = now + self.heartbeat;
        }
        frames
    }
}

/// Two CiA 402 drives.
#[derive(Debug, Clone)]
pub struct CanopenDrives {
    monitor: Monitor<()>,
    drives: [Drive; 2],
    settings: CanopenSettings,
    timeout: Duration,
    start: Instant,
    armed: bool,
    quick_stop: bool,
    /// Fault resets asked for (wrapping; see [`Plan::resets`]).
    resets: u8,
    config_error: Option<ConfigError>,
    foreign: u64,
}

impl CanopenDrives {
    /// The drives of `settings` (right, left), brought up from `now` on.
    pub fn new(settings: &CanSettings, canopen: CanopenSettings, now: Instant) -> Self {
        let timeout = Duration::from_secs_f64(settings.feedback_timeout_s);
        let drive = |node: u8| Drive {
            node,
            steps: bring_up(node, &canopen),
            next: 0,
            waiting: None,
            rated_torque_mnm: 0,
            increments_per_rev: 0,
            power: PowerState::SwitchOnDisabled,
            heartbeat: None,
        };
        CanopenDrives {
            monitor: Monitor::new((), settings.nodes, settings.geometry, timeout, now),
            drives: settings.nodes.map(drive),
            settings: canopen,
            timeout,
            start: now,
            armed: false,
            quick_stop: false,
            resets: 0,
            config_error: None,
            foreign: 0,
        }
    }

    /// Why the last bring-up failed, if it did.
    pub fn config_error(&self) -> Option<ConfigError> {
        self.config_error
    }

    /// Each drive's power state, as its last statusword said.
    pub fn power(&self) -> [PowerState; 2] {
        self.drives.each_ref().map(|d| d.power)
    }

    fn index(&self, node: u8) -> Option<usize> {
        self.drives.iter().position(|d| d.node == node)
    }

    fn fatal(kind: FaultKind) -> Outcome {
        Outcome { fault: Some(Fault { kind, fatal: true }), ..Outcome::default() }
    }

    fn sdo_answer(&mut self, i: usize, r: SdoResponse) -> Outcome {
        let d = &mut self.drives[i];
        let Some(Step::Sdo(request)) = d.steps.get(d.next).copied() else {
            return Outcome::default();
        };
        let object = match request {
            SdoRequest::Download { object, .. } | SdoRequest::Upload { object } => object,
            SdoRequest::Abort { object, .. } => object,
        };
        if r.object() != object || d.waiting.is_none() {
            return Outcome::default();
        }
        match r {
            SdoResponse::Aborted { code, .. } => {
                let e = ConfigError { node: d.node, object, abort: SdoAbort::from_code(code) };
                self.config_error = Some(e);
                d.waiting = None;
                return Self::fatal(FaultKind::DriveError);
            }
            SdoResponse::Uploaded { .. } if object == objects::RATED_TORQUE => {
                d.rated_torque_mnm = r.value().unwrap_or(0);
            }
            SdoResponse::Uploaded { .. } if object == objects::ENCODER_INCREMENTS => {
                d.increments_per_rev = r.value().unwrap_or(0);
            }
            _ => {}
        }
        d.next += 1;
        d.waiting = None;
        Outcome::default()
    }

    fn tpdo1(&mut self, now: Instant, stamp: Instant, i: usize, t: Tpdo1) -> Outcome {
        let d = &mut self.drives[i];
        d.power = PowerState::from_statusword(t.statusword);
        let faulted = matches!(d.power, PowerState::Fault | PowerState::FaultReactionActive);
        let status = AxisFeedback::Status {
            node: d.node,
            error: u32::from(faulted),
            enabled: d.power.torque_enabled(),
            watchdog_expired: false,
        };
        let vel_rev_s = if d.increments_per_rev == 0 {
            0.0
        } else {
            (f64::from(t.velocity_actual) / f64::from(d.increments_per_rev)) as f32
        };
        let motion = AxisFeedback::Motion { node: d.node, pos_rev: 0.0, vel_rev_s };
        let s = self.monitor.feedback(now, now, Ok(status));
        let m = self.monitor.feedback(now, stamp, Ok(motion));
        Outcome { state: m.state, fault: s.fault.or(m.fault), send: Frames::none() }
    }

    /// An EMCY of drive `i`: ignored while its statusword may still show the fault we reset
    /// (the monitor's post-reset window); after that, a new fault.
    fn emcy(&mut self, now: Instant, i: usize, e: Emcy) -> Outcome {
        let clearing = self.monitor.clearing(i, now);
        let (kind, fatal) = match e.class() {
            EmcyClass::Reset => return Outcome::default(),
            _ if clearing => return Outcome::default(),
            EmcyClass::HeartbeatLost => (FaultKind::WatchdogExpired, true),
            EmcyClass::BusWarning => (FaultKind::BusError, false),
            EmcyClass::DriveFault => (FaultKind::DriveError, true),
        };
        Outcome { fault: Some(Fault { kind, fatal }), ..Outcome::default() }
    }

    fn heartbeat(&mut self, now: Instant, i: usize, state: NmtState) -> Outcome {
        let d = &mut self.drives[i];
        d.heartbeat = Some((now, state));
        // A boot-up message: the drive restarted (power, reset), its configuration is gone.
        if state == NmtState::BootUp && d.next > 0 {
            d.restart();
            if self.armed {
                return Self::fatal(FaultKind::AxisIdle);
            }
        }
        Outcome::default()
    }

    /// Frames that are ours (echoed by the kernel) or part of the protocol we speak.
    fn ours(&self, id: u16) -> bool {
        let (function, node) = cob::split(id);
        let ours = self.index(node).is_some();
        match function {
            cob::NMT | cob::SYNC => true,
            cob::RPDO1 | cob::SDO_RX => ours,
            cob::HEARTBEAT => node == self.settings.master_node,
            _ => false,
        }
    }

    /// Drive `i`'s controlword (a fault reset is the encoder's, see [`Plan::resets`]).
    fn controlword(&self, i: usize) -> u16 {
        let command = if self.quick_stop {
            ControlCommand::QuickStop
        } else {
            self.drives[i].power.towards(self.armed)
        };
        command.controlword()
    }
}

impl Drives for CanopenDrives {
    type Encoder = CanopenEncoder;

    fn name(&self) -> &'static str {
        "cia402"
    }

    fn open(&mut self, _now: Instant) -> Frames {
        // Drives left enabled (by a gateway that died, or anyone) stop torque at once.
        let mut f: Frames = self
            .drives
            .iter()
            .map(|d| Rpdo1 { controlword: 0x0006, target_torque: 0 }.frame(d.node))
            .collect();
        f.push(pdo::sync());
        f
    }

    fn on_frame(&mut self, now: Instant, stamp: Instant, frame: &CanFrame) -> Outcome {
        if let CanFrame::Error(e) = frame {
            return Outcome { fault: Some(bus_fault(e)), ..Outcome::default() };
        }
        let embedded_can::Id::Standard(id) = frame.id() else {
            self.foreign += 1;
            return Outcome::default();
        };
        let id = id.as_raw();
        let (function, node) = cob::split(id);
        let Some(i) = self.index(node).filter(|_| node != 0) else {
            if !self.ours(id) {
                self.foreign += 1;
            }
            return Outcome::default();
        };
        let decoded: Result<Outcome, FrameError> = match function {
            cob::TPDO1 => Tpdo1::decode(frame).map(|(_, t)| self.tpdo1(now, stamp, i, t)),
            cob::TPDO2 => Tpdo2::decode(frame).map(|_| Outcome::default()),
            cob::SDO_TX => SdoResponse::decode(frame).map(|(_, r)| self.sdo_answer(i, r)),
            cob::EMCY => Emcy::decode(frame).map(|(_, e)| self.emcy(now, i, e)),
            cob::HEARTBEAT => NmtState::decode(frame).map(|(_, s)| self.heartbeat(now, i, s)),
            _ if self.ours(id) => Ok(Outcome::default()),
            _ => Err(FrameError::WrongId(id)),
        };
        decoded.unwrap_or_else(|_| {
            self.foreign += 1;
            Outcome::default()
        })
    }

    fn poll(&mut self, now: Instant) -> Outcome {
        let mut send = Frames::none();
        for d in &mut self.drives {
            match (d.steps.get(d.next).copied(), d.waiting) {
                (None, _) => {}
                (Some(Step::Nmt(c)), _) => {
                    send.push(c.frame(d.node));
                    d.next += 1;
                }
                (Some(Step::Sdo(r)), None) => {
                    send.push(r.frame(d.node));
                    d.waiting = Some((now, 1));
                }
                (Some(Step::Sdo(r)), Some((sent, tries))) if now - sent > SDO_TIMEOUT => {
                    if tries < SDO_ATTEMPTS {
                        send.push(r.frame(d.node));
                        d.waiting = Some((now, tries + 1));
                    } else {
                        d.restart();
                    }
                }
                _ => {}
            }
        }
        let silent = self.drives.iter().any(|d| {
            let last = d.heartbeat.map_or(self.start, |(t, _)| t);
            now.saturating_duration_since(last) > self.timeout
        });
        let fault = if silent {
            Some(Fault { kind: FaultKind::LinkLost, fatal: self.armed })
        } else {
            self.monitor.poll(now)
        };
        Outcome { state: None, fault, send }
    }

    fn encoder(&self, now: Instant) -> CanopenEncoder {
        CanopenEncoder {
            nodes: self.drives.each_ref().map(|d| d.node),
            master_node: self.settings.master_node,
            heartbeat: Duration::from_millis(self.settings.heartbeat_ms.into()),
            next_heartbeat: now,
            resets_sent: self.resets,
        }
    }

    fn plan(&self) -> Plan {
        Plan {
            driving: self.driving(),
            controlwords: [0, 1].map(|i| self.controlword(i)),
            resets: self.resets,
            rated_torque_mnm: self.drives.each_ref().map(|d| d.rated_torque_mnm),
        }
    }

    fn arm(&mut self, now: Instant) -> Frames {
        self.armed = true;
        self.monitor.arm(now);
        Frames::none()
    }

    fn disarm(&mut self, _now: Instant) -> Frames {
        self.armed = false;
        self.monitor.disarm();
        Frames::none()
    }

    fn reset(&mut self, now: Instant) -> Frames {
        self.monitor.reset(now);
        self.quick_stop = false;
        self.resets = self.resets.wrapping_add(1);
        // A drive that refused its configuration, or is no longer operational (stopped or
        // pre-operational by someone's NMT command), is brought up again from NMT
        // pre-operational.
        let refused = self.config_error.take().is_some();
        for d in &mut self.drives {
            let operational = d.heartbeat.is_some_and(|(_, s)| s == NmtState::Operational);
            if refused || (d.up() && !operational) {
                d.restart();
            }
        }
        Frames::none()
    }

    fn stop(&mut self) -> Frames {
        self.armed = false;
        self.quick_stop = true;
        self.monitor.disarm();
        let mut f: Frames = self
            .drives
            .iter()
            .map(|d| {
                Rpdo1 { controlword: ControlCommand::QuickStop.controlword(), target_torque: 0 }
                    .frame(d.node)
            })
            .collect();
        f.push(pdo::sync());
        f
    }

    fn is_estop(&self, _frame: &CanFrame) -> bool {
        // CANopen has no e-stop frame of its own: a drive quick-stopped or faulted by anyone
        // shows in its statusword, which the monitor treats as an axis leaving control.
        false
    }

    fn estop_filters(&self) -> Vec<(u32, u32)> {
        Vec::new()
    }

    fn driving(&self) -> bool {
        let enabled = self.drives.iter().all(|d| d.power.torque_enabled());
        self.armed && !self.quick_stop && enabled && self.monitor.driving()
    }

    fn readiness(&self, now: Instant) -> Result<(), FaultKind> {
        if self.config_error.is_some() {
            return Err(FaultKind::DriveError);
        }
        let heard = self.drives.iter().all(|d| {
            d.heartbeat.is_some_and(|(t, s)| {
                s == NmtState::Operational && now.saturating_duration_since(t) <= self.timeout
            })
        });
        if !self.drives.iter().all(Drive::up) || !heard {
            return Err(FaultKind::LinkLost);
        }
        self.monitor.readiness(now)
    }

    fn counters(&self) -> LinkCounters {
        let m = self.monitor.counters();
        LinkCounters { malformed: m.malformed + self.foreign, ..m }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::Geometry;
    use ugv_cia402::emcy::code;
    use ugv_cia402::emulated::EmulatedDrive;

    const RIGHT: u8 = 3;
    const LEFT: u8 = 4;
    const MASTER: u8 = 0x7F;

    /// The master and two emulated drives on one synthetic bus, at 500 Hz ticks.
    struct Bus {
        master: CanopenDrives,
        encoder: CanopenEncoder,
        drives: [EmulatedDrive; 2],
        t0: Instant,
        ms: u64,
        faults: Vec<Fault>,
        states: usize,
        /// Every frame on the bus, with its time in ms.
        log: Vec<(u64, CanFrame)>,
        /// The master stops ticking (a dead gateway).
        dead: bool,
    }

    impl Bus {
        fn new() -> Self {
            let t0 = Instant::now();
            let settings = CanSettings {
                iface: "test".into(),
                nodes: [RIGHT, LEFT],
                geometry: Geometry {
                    wheel_radius_m: 0.1,
                    half_wheelbase_m: 0.25,
                    gear_ratio: 1.0,
                    direction: [1.0, 1.0],
                },
                max_motor_torque_nm: 100.0,
                feedback_timeout_s: 0.35,
            };
            let canopen = CanopenSettings {
                master_node: MASTER,
                heartbeat_ms: 50,
                drive_consumer_ms: 200,
                drive_heartbeat_ms: 50,
            };
            let master = CanopenDrives::new(&settings, canopen, t0);
            Bus {
                encoder: master.encoder(t0),
                master,
                drives: [EmulatedDrive::new(RIGHT), EmulatedDrive::new(LEFT)],
                t0,
                ms: 0,
                faults: Vec::new(),
                states: 0,
                log: Vec::new(),
                dead: false,
            }
        }

        fn now(&self) -> Instant {
            self.t0 + Duration::from_millis(self.ms)
        }

        /// Puts `frames` on the bus: every node sees them, the master its own too (the
        /// kernel's loopback); what the drives answer goes on the bus in turn.
        fn deliver(&mut self, frames: Vec<CanFrame>) {
            let mut queue = std::collections::VecDeque::from(frames);
            while let Some(f) = queue.pop_front() {
                self.log.push((self.ms, f));
                let (now, secs) = (self.now(), self.ms as f64 / 1e3);
                if !self.dead {
                    let o = self.master.on_frame(now, now, &f);
                    self.take(o, &mut queue);
                }
                for d in &mut self.drives {
                    d.receive(secs, &f, &mut |f| queue.push_back(f));
                }
            }
        }

        fn take(&mut self, o: Outcome, queue: &mut std::collections::VecDeque<CanFrame>) {
            self.faults.extend(o.fault);
            self.states += usize::from(o.state.is_some());
            queue.extend(o.send.iter().copied());
        }

        /// `ms` milliseconds: the drives and the master polled every millisecond, a tick of
        /// `torques` every second.
        fn run(&mut self, ms: u64, torques: [f32; 2]) {
            for _ in 0..ms {
                self.ms += 1;
                let (now, secs) = (self.now(), self.ms as f64 / 1e3);
                let mut out = Vec::new();
                for d in &mut self.drives {
                    d.poll(secs, &mut |f| out.push(f));
                }
                if !self.dead {
                    let o = self.master.poll(now);
                    self.faults
                        .extend(o.fault.filter(|f| f.fatal || f.kind != FaultKind::LinkLost));
                    out.extend(o.send.iter().copied());
                    if self.ms.is_multiple_of(2) {
                        let plan = self.master.plan();
                        out.extend(self.encoder.frames(now, plan, torques).iter().copied());
                    }
                }
                self.deliver(out);
            }
        }

        fn fatal(&self) -> Vec<FaultKind> {
            self.faults.iter().filter(|f| f.fatal).map(|f| f.kind).collect()
        }

        /// Target torques (‰) of the RPDOs from the `from`-th frame on the bus on.
        fn targets(&self, from: usize) -> Vec<i16> {
            self.log[from..]
                .iter()
                .filter_map(|(_, f)| Rpdo1::decode(f).ok().map(|(_, r)| r.target_torque))
                .collect()
        }

        fn up_and_ready() -> Bus {
            let mut b = Bus::new();
            b.run(400, [0.0; 2]);
            assert!(b.drives.iter().all(|d| d.nmt() == NmtState::Operational), "{:?}", b.drives);
            assert_eq!(b.master.readiness(b.now()), Ok(()), "after the bring-up");
            assert_eq!(b.fatal(), []);
            b
        }
    }

    #[test]
    fn the_bring_up_configures_both_drives_by_sdo_then_starts_them() {
        let b = Bus::up_and_ready();
        for d in &b.drives {
            assert_eq!(d.power(), PowerState::ReadyToSwitchOn, "shut down, ready, while disarmed");
        }
        assert_eq!(
            b.master.drives.each_ref().map(|d| d.rated_torque_mnm),
            [20_000; 2],
            "read from 0x6076"
        );
        assert_eq!(b.master.drives.each_ref().map(|d| d.increments_per_rev), [65_536; 2]);
        // Every SDO was answered (none aborted) and both got the same sequence.
        let requests = |node: u8| {
            b.log
                .iter()
                .filter(|(_, f)| SdoRequest::decode(f).is_ok_and(|(n, _)| n == node))
                .count()
        };
        assert_eq!(requests(RIGHT), bring_up(RIGHT, &b.master.settings).len() - 2);
        assert_eq!(requests(LEFT), requests(RIGHT));
        assert!(b.states > 100, "TPDO1 pairs become states: {}", b.states);
        assert_eq!(b.master.counters().malformed, 0, "nothing on the bus is junk to us");
    }

    #[test]
    fn an_arm_walks_the_power_states_and_torque_flows_only_once_both_are_enabled() {
        let mut b = Bus::up_and_ready();
        b.master.arm(b.now());
        let armed_at = b.log.len();
        b.run(20, [1.5, -2.0]);
        assert_eq!(b.master.power(), [PowerState::OperationEnabled; 2]);
        assert!(b.master.driving());
        assert_eq!(b.fatal(), []);
        // Zero until both drives reported Operation enabled, then 1.5 N·m of 20 = 75 ‰.
        let targets = b.targets(armed_at);
        let first = targets.iter().position(|t| *t != 0).unwrap();
        assert!(first >= 4, "torque before both drives were enabled: {targets:?}");
        assert_eq!(&targets[first..first + 2], [75, -100]);
        assert!((b.drives[0].applied_torque_nm() - 1.5).abs() < 1e-9);
        // Disarm: shut down, zero torque.
        b.master.disarm(b.now());
        let off = b.log.len();
        b.run(10, [1.5, -2.0]);
        assert!(b.targets(off).iter().all(|t| *t == 0));
        assert_eq!(b.drives.map(|d| d.power()), [PowerState::ReadyToSwitchOn; 2]);
    }

    #[test]
    fn the_quick_stop_holds_zero_torque_until_the_reset() {
        let mut b = Bus::up_and_ready();
        b.master.arm(b.now());
        b.run(20, [1.0, 1.0]);
        let stop = b.master.stop();
        let stopped_at = b.log.len();
        b.deliver(stop.iter().copied().collect());
        assert_eq!(b.drives.map(|d| d.power()), [PowerState::QuickStopActive; 2]);
        assert_eq!(b.drives.map(|d| d.applied_torque_nm()), [0.0; 2]);
        b.run(50, [1.0, 1.0]);
        assert!(b.targets(stopped_at).iter().all(|t| *t == 0), "nonzero torque after the stop");
        assert_eq!(b.drives.map(|d| d.power()), [PowerState::QuickStopActive; 2], "held");
        b.master.reset(b.now());
        b.master.arm(b.now());
        b.run(30, [1.0, 1.0]);
        assert_eq!(b.drives.map(|d| d.power()), [PowerState::OperationEnabled; 2], "re-armed");
    }

    #[test]
    fn a_drive_fault_is_fatal_and_a_fault_reset_clears_it() {
        let mut b = Bus::up_and_ready();
        b.master.arm(b.now());
        b.run(20, [1.0, 1.0]);
        let mut emcy = Vec::new();
        b.drives[1].fault(code::OVER_CURRENT, &mut |f| emcy.push(f));
        b.deliver(emcy);
        b.run(4, [1.0, 1.0]);
        assert_eq!(b.fatal()[0], FaultKind::DriveError, "the EMCY");
        assert_eq!(b.drives[1].power(), PowerState::Fault);
        assert!(!b.master.driving());
        b.master.disarm(b.now());
        b.faults.clear();
        b.master.reset(b.now());
        b.run(20, [0.0; 2]);
        assert_eq!(b.drives.map(|d| d.power()), [PowerState::ReadyToSwitchOn; 2], "fault reset");
        assert_eq!(b.fatal(), [], "the Fault statuswords in flight are in the post-reset window");
        // Re-armed, a drive that faults at once (inside the reset's window, but after its
        // statusword showed the old fault gone) is a drive error again, not an axis going idle.
        b.master.reset(b.now());
        b.master.arm(b.now());
        b.run(20, [1.0, 1.0]);
        assert_eq!(b.master.power(), [PowerState::OperationEnabled; 2]);
        let mut emcy = Vec::new();
        b.drives[1].fault(code::OVER_CURRENT, &mut |f| emcy.push(f));
        b.deliver(emcy);
        b.run(4, [1.0, 1.0]);
        assert_eq!(b.fatal().first(), Some(&FaultKind::DriveError), "{:?}", b.faults);
    }

    #[test]
    fn a_silent_gateway_stops_the_drives_and_a_silent_drive_is_a_lost_link() {
        let mut b = Bus::up_and_ready();
        b.master.arm(b.now());
        b.run(20, [1.0, 1.0]);
        b.dead = true;
        b.run(100, [0.0; 2]);
        assert_eq!(b.drives.map(|d| d.power()), [PowerState::OperationEnabled; 2], "within 200 ms");
        b.run(200, [0.0; 2]);
        assert_eq!(b.drives.map(|d| d.power()), [PowerState::Fault; 2], "their consumer expired");
        assert_eq!(b.drives.map(|d| d.applied_torque_nm()), [0.0; 2]);

        let mut b = Bus::up_and_ready();
        b.master.arm(b.now());
        b.run(20, [1.0, 1.0]);
        // The plant dies: the master ticks on, nobody answers.
        b.drives = [EmulatedDrive::new(90), EmulatedDrive::new(91)];
        b.run(400, [1.0, 1.0]);
        assert_eq!(b.fatal().first(), Some(&FaultKind::LinkLost), "{:?}", b.faults);
    }

    #[test]
    fn a_reset_brings_a_drive_stopped_by_nmt_up_again() {
        let mut b = Bus::up_and_ready();
        // Someone stops node 4 (NMT stop): its heartbeat says so, it is no longer ready.
        b.deliver(vec![NmtCommand::Stop.frame(LEFT)]);
        b.run(200, [0.0; 2]);
        assert_eq!(b.drives[1].nmt(), NmtState::Stopped);
        assert_eq!(b.master.readiness(b.now()), Err(FaultKind::LinkLost));
        b.master.reset(b.now());
        b.run(400, [0.0; 2]);
        assert_eq!(b.drives[1].nmt(), NmtState::Operational, "configured and started again");
        assert_eq!(b.master.readiness(b.now()), Ok(()));
    }

    #[test]
    fn an_sdo_abort_is_a_named_configuration_error() {
        let mut b = Bus::new();
        // A drive that refuses cyclic synchronous torque: its answer to 0x6060 aborted.
        b.run(1, [0.0; 2]);
        let step = b.master.drives[0].steps.iter().position(|s| {
            matches!(s, Step::Sdo(SdoRequest::Download { object, .. }) if *object == objects::MODES_OF_OPERATION)
        });
        b.master.drives[0].next = step.unwrap();
        b.master.drives[0].waiting = Some((b.now(), 1));
        let abort = SdoResponse::Aborted { object: objects::MODES_OF_OPERATION, code: 0x0609_0030 };
        b.deliver(vec![abort.frame(RIGHT)]);
        assert_eq!(b.fatal(), [FaultKind::DriveError]);
        let e = b.master.config_error().unwrap();
        assert_eq!(e.abort, SdoAbort::InvalidValue);
        assert_eq!(
            e.to_string(),
            "CiA 402 drive 3: SDO to 0x6060:0 aborted: invalid value for parameter (0x06090030)"
        );
        assert_eq!(b.master.readiness(b.now()), Err(FaultKind::DriveError));
    }
}
