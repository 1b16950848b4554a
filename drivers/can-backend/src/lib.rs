//! The SocketCAN back end: the gateway's [`Backend`] over two motor drives (left and right
//! wheel) speaking a [`DriveProtocol`] (ODrive CAN Simple today).
//!
//! A receive task on the Tokio runtime it is given (the gateway gives it one of its own; the
//! `socketcan` crate's async socket) feeds every frame, stamped with the kernel's receive
//! time (SO_TIMESTAMPNS), to the sans-IO [`monitor`]: states go to a lock-free latest-value
//! slot, faults to the fault slot (a fatal one sends zero torque and Estop at once). The
//! control thread's `command` first reads a socket that passes only Estops for our two
//! drives — an Estop from anyone on the bus is fatal before the next torque frame, however
//! late the receive task runs — then writes the two torque frames straight to a
//! non-blocking socket (zero until both axes are confirmed in closed loop): when the kernel
//! queue is full (`ENOBUFS`) the command is dropped and the next tick's newest one goes
//! instead — never a backlog.
//!
//! The drives' watchdogs (`axis.config.enable_watchdog`, `watchdog_timeout` on ODrive) are
//! fed only by this setpoint path: one torque frame per axis per control tick, armed or
//! not, and nothing else we send is periodic. If the gateway dies, the frames stop and the
//! drives go idle on their own within their timeout.

pub mod monitor;
pub mod odometry;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime};

use socketcan::tokio::CanSocket as AsyncCanSocket;
use socketcan::{CanFilter, CanFrame, CanSocket, Frame, Socket, SocketOptions};
use triple_buffer::{Input, Output, triple_buffer};
use ugv_backend::{
    Backend, Command as BackendCommand, Fault, FaultKind, FaultSlot, LinkCounters, StateSample,
};
use ugv_control::WheelTorques;
use ugv_odrive_can::DriveProtocol;
use ugv_odrive_can::odrive::{Command, ODrive, decode_command};

use crate::monitor::Monitor;
pub use odometry::Geometry;

/// The receive socket's buffer: about 4 s of a saturated 1 Mbit/s bus.
const RECEIVE_BUFFER_BYTES: libc::c_int = 8 << 20;

/// Settings of the CAN back end.
#[derive(Debug, Clone, PartialEq)]
pub struct CanSettings {
    /// CAN interface, e.g. `vcan0` or `can0`.
    pub iface: String,
    /// Node ids (right, left).
    pub nodes: [u8; 2],
    /// Wheel geometry, gearing and mounting directions.
    pub geometry: Geometry,
    /// Largest motor torque sent, N·m.
    pub max_motor_torque_nm: f64,
    /// Heartbeats or encoder estimates older than this are a lost link, s.
    pub feedback_timeout_s: f64,
}

/// Counters and switches shared with the receive task.
#[derive(Debug, Default)]
struct Shared {
    fault: FaultSlot,
    /// Why arming would be refused now (empty: ready).
    not_ready: FaultSlot,
    stop: AtomicBool,
    armed: AtomicBool,
    /// Resets so far (the receive task opens its post-reset window on each).
    resets: AtomicU64,
    /// Armed and both axes confirmed in closed loop: torque may go out.
    closed_loop: AtomicBool,
    /// Frames that were malformed or not ours.
    malformed: AtomicU64,
    /// Encoder values rejected as non-finite or implausible.
    bad_values: AtomicU64,
    /// Commands dropped because the kernel queue was full.
    dropped_commands: AtomicU64,
}

impl Shared {
    fn set_readiness(&self, not_ready: Option<Fault>) {
        match not_ready {
            Some(f) => {
                self.not_ready.raise(f);
            }
            None => self.not_ready.clear(),
        }
    }

    fn set_counters(&self, c: LinkCounters) {
        self.malformed.store(c.malformed, Ordering::Relaxed);
        self.bad_values.store(c.bad_values, Ordering::Relaxed);
    }
}

/// The back end.
pub struct CanBackend {
    socket: CanSocket,
    /// Non-blocking, filtered to Estops addressed to our nodes.
    estops: CanSocket,
    settings: CanSettings,
    state: Output<Option<StateSample>>,
    shared: Arc<Shared>,
    task: tokio::task::JoinHandle<()>,
}

impl CanBackend {
    /// Opens the interface and starts the receive task on `runtime`.
    pub fn open(settings: CanSettings, runtime: &tokio::runtime::Handle) -> std::io::Result<Self> {
        let socket = CanSocket::open(&settings.iface)?;
        socket.set_nonblocking(true)?;
        let _context = runtime.enter();
        let rx = AsyncCanSocket::open(&settings.iface)?;
        rx.set_error_filter_accept_all()?;
        rx.set_recv_timestamp(true)?;
        // A deep receive queue (the kernel's default holds ~200 frames, a tenth of a second
        // of this bus) so a stalled receive task loses no frames: forced past rmem_max where
        // we may (root), else as large as rmem_max allows.
        let size: libc::c_int = RECEIVE_BUFFER_BYTES;
        if rx.set_socket_option(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, &size).is_err() {
            rx.set_socket_option(libc::SOL_SOCKET, libc::SO_RCVBUF, &size)?;
        }
        let estops = CanSocket::open(&settings.iface)?;
        estops.set_nonblocking(true)?;
        let filters = settings
            .nodes
            .map(|n| CanFilter::new(ODrive.estop::<CanFrame>(n).raw_id(), libc::CAN_SFF_MASK));
        estops.set_filters(&filters)?;
        let estop = CanSocket::open(&settings.iface)?;
        let (state_in, state_out) = triple_buffer(&None);
        let shared = Arc::new(Shared::default());
        let task = runtime.spawn(receive(rx, estop, settings.clone(), state_in, shared.clone()));
        let backend = CanBackend { socket, estops, settings, state: state_out, shared, task };
        // Drives left in closed loop (by a gateway that died, or anyone) go idle.
        for node in backend.settings.nodes {
            backend.send(&ODrive.disable(node));
        }
        Ok(backend)
    }

    /// Latches an Estop that anyone put on the bus for one of our drives since the last call.
    fn take_estops(&self) {
        while let Ok(frame) = self.estops.read_frame() {
            let ours = |n: u8| self.settings.nodes.contains(&n);
            let estop = matches!(decode_command(&frame), Ok((n, Command::Estop)) if ours(n));
            if estop && self.shared.fault.latch(FaultKind::DriveError) {
                stop_all(&self.socket, self.settings.nodes);
            }
        }
    }

    fn send(&self, f: &CanFrame) {
        if self.socket.write_frame(f).is_err() {
            self.shared.dropped_commands.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Zero torque and Estop to both drives. Unlike a torque command, an Estop must not be lost
/// to a full kernel queue (`ENOBUFS`): each frame is tried again every millisecond, for up
/// to [`ESTOP_ATTEMPTS`] ms, while the queue drains.
fn stop_all(socket: &CanSocket, nodes: [u8; 2]) {
    for n in nodes {
        for frame in [ODrive.torque::<CanFrame>(n, 0.0), ODrive.estop::<CanFrame>(n)] {
            for _ in 0..ESTOP_ATTEMPTS {
                if socket.write_frame(&frame).is_ok() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
}

/// How often [`stop_all`] tries each frame.
const ESTOP_ATTEMPTS: usize = 20;

/// The kernel's receive time of a frame as an `Instant`: its age on the wall clock taken
/// from `now` (a stepped wall clock or a missing timestamp falls back to `now`).
fn kernel_instant(received: std::io::Result<SystemTime>, now: Instant) -> Instant {
    received
        .ok()
        .and_then(|t| SystemTime::now().duration_since(t).ok())
        .filter(|age| *age < Duration::from_secs(1))
        .and_then(|age| now.checked_sub(age))
        .unwrap_or(now)
}

async fn receive(
    rx: AsyncCanSocket,
    estop: CanSocket,
    s: CanSettings,
    mut out: Input<Option<StateSample>>,
    shared: Arc<Shared>,
) {
    let timeout = Duration::from_secs_f64(s.feedback_timeout_s);
    let mut monitor = Monitor::new(ODrive, s.nodes, s.geometry, timeout, Instant::now());
    let (mut armed, mut resets) = (false, 0);
    // Once fatal, stay quiet: our own Estop frames come back to this socket and must not
    // trigger another round.
    let raise = |f: Fault| {
        if !f.fatal {
            shared.fault.raise(f);
        } else if shared.fault.latch(f.kind) {
            stop_all(&estop, s.nodes);
        }
    };
    while !shared.stop.load(Ordering::Acquire) {
        let read = tokio::time::timeout(Duration::from_millis(5), rx.read_frame_with_timestamp());
        let frame = read.await.ok().and_then(Result::ok);
        let now = Instant::now();
        // The control thread's arm, disarm and reset, in the order it made them.
        let (now_armed, now_resets) =
            (shared.armed.load(Ordering::Acquire), shared.resets.load(Ordering::Acquire));
        if now_resets != resets {
            resets = now_resets;
            monitor.reset(now);
        }
        match (armed, now_armed) {
            (false, true) => monitor.arm(now),
            (true, false) => monitor.disarm(),
            _ => {}
        }
        armed = now_armed;
        if let Some((frame, received)) = frame {
            let o = monitor.handle(now, kernel_instant(Ok(received), now), &frame);
            if let Some(state) = o.state {
                out.write(Some(state));
            }
            if let Some(f) = o.fault {
                raise(f);
            }
            if let Some(node) = o.idle {
                let _ = estop.write_frame(&ODrive.disable::<CanFrame>(node));
            }
        }
        match monitor.poll(now) {
            Some(f) => raise(f),
            None => shared.fault.clear_transient(),
        }
        shared.closed_loop.store(monitor.driving(), Ordering::Release);
        let ready = monitor.readiness(now).err().map(|kind| Fault { kind, fatal: false });
        shared.set_readiness(ready);
        shared.set_counters(monitor.counters());
    }
}

impl Backend for CanBackend {
    fn name(&self) -> &'static str {
        "odrive-can"
    }

    fn latest_state(&mut self) -> Option<StateSample> {
        *self.state.read()
    }

    fn command(&mut self, command: BackendCommand) {
        let torques = command.torques;
        self.take_estops();
        // A fatal fault (an Estop just read, or one the receive task saw) zeroes torque here
        // at once, before the control loop has even read it.
        // No torque into an axis not confirmed in closed loop (just armed, or dropped out).
        let fatal = self.fault().is_some_and(|f| f.fatal);
        let closed_loop = self.shared.closed_loop.load(Ordering::Acquire);
        let torques =
            if fatal || !closed_loop { WheelTorques { right: 0.0, left: 0.0 } } else { torques };
        let m = self.settings.geometry.motor_torques([torques.right, torques.left]);
        let max = self.settings.max_motor_torque_nm;
        for (node, t) in self.settings.nodes.into_iter().zip(m) {
            self.send(&ODrive.torque(node, t.clamp(-max, max) as f32));
        }
    }

    fn arm(&mut self) -> Result<(), Fault> {
        if let Some(f) = self.fault().filter(|f| f.fatal) {
            return Err(f);
        }
        if let Some(f) = self.shared.not_ready.get() {
            return Err(f);
        }
        // Armed before the enable frames leave: the receive task then reads every heartbeat
        // that answers them as armed.
        self.shared.armed.store(true, Ordering::Release);
        for node in self.settings.nodes {
            self.send(&ODrive.clear_errors(node));
            for f in ODrive.enable::<CanFrame>(node) {
                self.send(&f);
            }
        }
        Ok(())
    }

    fn disarm(&mut self) {
        self.shared.armed.store(false, Ordering::Release);
        for node in self.settings.nodes {
            self.send(&ODrive.torque(node, 0.0));
            self.send(&ODrive.disable(node));
        }
    }

    fn fault(&self) -> Option<Fault> {
        self.shared.fault.get()
    }

    fn reset(&mut self) {
        for node in self.settings.nodes {
            self.send(&ODrive.clear_errors(node));
        }
        // Heartbeats still in flight may carry the old error: ignore drive errors briefly.
        self.shared.resets.fetch_add(1, Ordering::AcqRel);
        // Our own Estops from the fault being cleared are still queued: they are not news.
        while self.estops.read_frame().is_ok() {}
        self.shared.fault.clear();
    }

    fn estop(&mut self) {
        self.shared.armed.store(false, Ordering::Release);
        stop_all(&self.socket, self.settings.nodes);
    }

    fn counters(&self) -> LinkCounters {
        LinkCounters {
            malformed: self.shared.malformed.load(Ordering::Relaxed),
            bad_values: self.shared.bad_values.load(Ordering::Relaxed),
            dropped_commands: self.shared.dropped_commands.load(Ordering::Relaxed),
        }
    }
}

impl Drop for CanBackend {
    fn drop(&mut self) {
        self.disarm();
        self.shared.stop.store(true, Ordering::Release);
        self.task.abort();
        eprintln!(
            "can backend on {}: {} frames not ours or malformed, {} bad values, {} commands dropped on a full queue",
            self.settings.iface,
            self.shared.malformed.load(Ordering::Relaxed),
            self.shared.bad_values.load(Ordering::Relaxed),
            self.shared.dropped_commands.load(Ordering::Relaxed)
        );
    }
}
