//! The SocketCAN back end: the gateway's [`Backend`] over two motor drives (left and right
//! wheel) speaking any protocol that implements the sans-IO [`Drives`] layer — ODrive CAN
//! Simple ([`OdriveDrives`]) and CiA 402 over CANopen ([`CanopenDrives`]). This file is only
//! the socket edge.
//!
//! A receive task on the Tokio runtime it is given (the gateway gives it one of its own; the
//! `socketcan` crate's async socket) feeds every frame, stamped with the kernel's receive
//! time (SO_TIMESTAMPNS), and the passing time to the drives: states go to a lock-free
//! latest-value slot, faults to the fault slot (a fatal one sends the drives' stop at once),
//! frames they ask for go out. The control thread's `command` first reads a socket that
//! passes only emergency stops for our two drives — one from anyone on the bus is fatal
//! before the next setpoint, however late the receive task runs — then writes the tick's
//! setpoint frames straight to a non-blocking socket: when the kernel queue is full
//! (`ENOBUFS`) the command is dropped and the next tick's newest one goes instead — never a
//! backlog. Stop frames are written once by whoever stops the drives; those a full queue
//! refuses are handed to the receive task, which writes them again every millisecond for up
//! to [`STOP_RETRY_WINDOW`] (the control thread never waits on the queue). The tick takes no
//! lock: its setpoint frames come from the drives' [`SetpointEncoder`], which the control
//! thread owns, and the newest [`plan::Plan`], which the receive task publishes after every
//! frame (and arm, disarm, reset and the e-stop after theirs); the counters it reads are
//! atomics the receive task keeps. The drives' protocol state sits behind one mutex, taken by
//! the receive task and by the rare requests (arm, disarm, reset, e-stop), never across a
//! write or a wait.

pub mod canopen_drives;
pub mod drives;
pub mod monitor;
pub mod odometry;
pub mod odrive_drives;
pub mod plan;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime};

use socketcan::tokio::CanSocket as AsyncCanSocket;
use socketcan::{CanFilter, CanFrame, CanSocket, EmbeddedFrame, Frame, Socket, SocketOptions};
use triple_buffer::{Input, Output, triple_buffer};

use crate::plan::PlanSlot;
use ugv_backend::{
    Backend, Command as BackendCommand, Fault, FaultSlot, LinkCounters, Lock, StateSample,
    WireFrame, WireTap,
};

pub use canopen_drives::{CanopenDrives, CanopenSettings};
pub use drives::{Drives, Frames, Outcome, SetpointEncoder};
pub use odometry::Geometry;
pub use odrive_drives::OdriveDrives;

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
    /// Feedback older than this is a lost link, s.
    pub feedback_timeout_s: f64,
}

/// What the receive task shares with the control thread besides the drives.
#[derive(Debug, Default)]
struct Shared {
    fault: FaultSlot,
    stop: AtomicBool,
    /// Commands dropped because the kernel queue was full.
    dropped_commands: AtomicU64,
    /// The drives' counters, as the receive task last read them.
    malformed: AtomicU64,
    bad_values: AtomicU64,
    /// Stop frames the kernel queue refused, for the receive task to send again.
    unsent_stop: Lock<Frames>,
    stop_unsent: AtomicBool,
    /// What the tick's setpoint frames need from the drives' state.
    plan: PlanSlot,
}

impl Shared {
    /// Writes the stop `frames` once; the rest, from the first the queue refused, go to the
    /// receive task (only this path takes the hand-over's lock).
    fn stop_with(&self, socket: &CanSocket, frames: &Frames) {
        let rest = unsent(socket, frames);
        if !rest.is_empty() {
            *self.unsent_stop.lock() = rest;
            self.stop_unsent.store(true, Ordering::Release);
        }
    }
}

/// The back end over drives `D`.
pub struct CanBackend<D: Drives> {
    socket: CanSocket,
    /// Non-blocking, filtered to emergency stops addressed to our nodes.
    estops: CanSocket,
    settings: CanSettings,
    name: &'static str,
    drives: Arc<Lock<D>>,
    encoder: D::Encoder,
    state: Output<Option<StateSample>>,
    shared: Arc<Shared>,
    task: tokio::task::JoinHandle<()>,
}

impl<D: Drives> CanBackend<D> {
    /// Opens the interface and starts the receive task on `runtime`; every frame on the bus
    /// goes to `tap` with its kernel receive time.
    pub fn open(
        mut drives: D,
        settings: CanSettings,
        runtime: &tokio::runtime::Handle,
        tap: WireTap,
    ) -> std::io::Result<Self> {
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
        let filters: Vec<CanFilter> =
            drives.estop_filters().into_iter().map(|(id, mask)| CanFilter::new(id, mask)).collect();
        estops.set_filters(&filters)?;
        let stop = CanSocket::open(&settings.iface)?;
        stop.set_nonblocking(true)?;
        let name = drives.name();
        let now = Instant::now();
        let opening = drives.open(now);
        let encoder = drives.encoder(now);
        let shared = Arc::new(Shared::default());
        shared.plan.store(drives.plan());
        let drives = Arc::new(Lock::new(drives));
        let (state_in, state_out) = triple_buffer(&None);
        let task = runtime.spawn(receive(rx, stop, drives.clone(), state_in, shared.clone(), tap));
        let state = state_out;
        let backend =
            CanBackend { socket, estops, settings, name, drives, encoder, state, shared, task };
        backend.send(&opening);
        Ok(backend)
    }

    /// Latches an emergency stop that anyone put on the bus for one of our drives since the
    /// last call.
    fn take_estops(&self) {
        while let Ok(frame) = self.estops.read_frame() {
            let stop = self.with_drives(|d| d.is_estop(&frame).then(|| d.stop()));
            if let Some(stop) = stop
                && self.shared.fault.latch(ugv_backend::FaultKind::DriveError)
            {
                self.shared.stop_with(&self.socket, &stop);
            }
        }
    }

    /// `change` on the drives' state, and its plan published for the tick.
    fn with_drives<T>(&self, change: impl FnOnce(&mut D) -> T) -> T {
        let mut d = self.drives.lock();
        let out = change(&mut d);
        self.shared.plan.store(d.plan());
        out
    }

    fn send(&self, frames: &Frames) {
        for f in frames.iter() {
            if self.socket.write_frame(f).is_err() {
                self.shared.dropped_commands.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// Writes `frames` in order until the kernel queue refuses one (`ENOBUFS`): that one and
/// those after it are returned unsent.
fn unsent(socket: &CanSocket, frames: &Frames) -> Frames {
    let mut refused = false;
    frames
        .iter()
        .filter(|f| {
            refused = refused || socket.write_frame(*f).is_err();
            refused
        })
        .copied()
        .collect()
}

/// How long the receive task keeps sending stop frames a full queue refused, every
/// millisecond, before it gives them up (the torque setpoints are zero by then anyway).
pub const STOP_RETRY_WINDOW: Duration = Duration::from_secs(1);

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

async fn receive<D: Drives>(
    rx: AsyncCanSocket,
    socket: CanSocket,
    drives: Arc<Lock<D>>,
    mut out: Input<Option<StateSample>>,
    shared: Arc<Shared>,
    tap: WireTap,
) {
    // Stop frames still to send, and until when.
    let mut retry: Option<(Frames, Instant)> = None;
    while !shared.stop.load(Ordering::Acquire) {
        ugv_backend::inject_panic("can-receive");
        if shared.stop_unsent.swap(false, Ordering::AcqRel) {
            let frames = std::mem::take(&mut *shared.unsent_stop.lock());
            retry = Some((frames, Instant::now() + STOP_RETRY_WINDOW));
        }
        if let Some((frames, until)) = retry {
            let rest = unsent(&socket, &frames);
            retry = (!rest.is_empty() && Instant::now() < until).then_some((rest, until));
        }
        let wait = Duration::from_millis(if retry.is_some() { 1 } else { 5 });
        let read = tokio::time::timeout(wait, rx.read_frame_with_timestamp());
        let frame = read.await.ok().and_then(Result::ok);
        let now = Instant::now();
        if let (true, Some((frame, received))) = (tap.is_on(), &frame)
            && let Some(wire) = wire_frame(frame)
        {
            tap.record(*received, wire);
        }
        let (heard, polled, stop) = {
            let mut d = drives.lock();
            let heard = frame
                .map(|(f, received)| d.on_frame(now, kernel_instant(Ok(received), now), &f))
                .unwrap_or_default();
            let polled = d.poll(now);
            // The drives stop once, when a fatal fault first latches: after that our own stop
            // frames come back to this socket and must not trigger another round.
            let faults = [heard.fault, polled.fault].into_iter().flatten();
            let latched =
                faults.filter(|f| f.fatal).fold(false, |l, f| shared.fault.latch(f.kind) | l);
            let counters = d.counters();
            shared.malformed.store(counters.malformed, Ordering::Relaxed);
            shared.bad_values.store(counters.bad_values, Ordering::Relaxed);
            let stop = latched.then(|| d.stop());
            shared.plan.store(d.plan());
            (heard, polled, stop)
        };
        if let Some(state) = heard.state {
            out.write(Some(state));
        }
        for f in [heard.fault, polled.fault].into_iter().flatten().filter(|f| !f.fatal) {
            shared.fault.raise(f);
        }
        if let Some(stop) = &stop {
            let rest = unsent(&socket, stop);
            if !rest.is_empty() {
                retry = Some((rest, now + STOP_RETRY_WINDOW));
            }
        }
        if polled.fault.is_none() && heard.fault.is_none() {
            shared.fault.clear_transient();
        }
        for f in heard.send.iter().chain(polled.send.iter()) {
            let _ = socket.write_frame(f);
        }
    }
}

/// A data or remote frame as the tap records it (error frames are counted, not recorded).
fn wire_frame(frame: &CanFrame) -> Option<WireFrame> {
    if matches!(frame, CanFrame::Error(_)) {
        return None;
    }
    let mut data = [0; 8];
    data[..frame.data().len()].copy_from_slice(frame.data());
    Some(WireFrame::Can {
        id: frame.raw_id(),
        extended: frame.is_extended(),
        remote: frame.is_remote_frame(),
        len: frame.dlc() as u8,
        data,
    })
}

impl<D: Drives> Backend for CanBackend<D> {
    fn name(&self) -> &'static str {
        self.name
    }

    fn latest_state(&mut self) -> Option<StateSample> {
        *self.state.read()
    }

    fn command(&mut self, command: BackendCommand) {
        self.take_estops();
        // A fatal fault (an emergency stop just read, or one the receive task saw) zeroes
        // torque here at once, before the control loop has even read it.
        let torques = match self.fault() {
            Some(f) if f.fatal => [0.0; 2],
            _ => {
                self.settings.geometry.motor_torques([command.torques.right, command.torques.left])
            }
        };
        let max = self.settings.max_motor_torque_nm;
        let torques = torques.map(|t| t.clamp(-max, max) as f32);
        let frames = self.encoder.frames(Instant::now(), self.shared.plan.load(), torques);
        self.send(&frames);
    }

    fn arm(&mut self) -> Result<(), Fault> {
        if let Some(f) = self.fault().filter(|f| f.fatal) {
            return Err(f);
        }
        let frames = self.with_drives(|d| {
            let now = Instant::now();
            d.readiness(now).map_err(|kind| Fault { kind, fatal: false })?;
            Ok(d.arm(now))
        })?;
        self.send(&frames);
        Ok(())
    }

    fn disarm(&mut self) {
        let frames = self.with_drives(|d| d.disarm(Instant::now()));
        self.send(&frames);
    }

    fn fault(&self) -> Option<Fault> {
        self.shared.fault.get()
    }

    fn reset(&mut self) {
        // Stop frames still waiting for the queue are news no more: the hand-over of none
        // ends their retry (sent after the reset, they would read as someone's new stop).
        *self.shared.unsent_stop.lock() = Frames::none();
        self.shared.stop_unsent.store(true, Ordering::Release);
        let frames = self.with_drives(|d| d.reset(Instant::now()));
        self.send(&frames);
        // Our own stop frames from the fault being cleared are still queued: not news.
        while self.estops.read_frame().is_ok() {}
        self.shared.fault.clear();
    }

    fn estop(&mut self) {
        let frames = self.with_drives(|d| d.stop());
        self.shared.stop_with(&self.socket, &frames);
    }

    fn counters(&self) -> LinkCounters {
        let s = &self.shared;
        LinkCounters {
            malformed: s.malformed.load(Ordering::Relaxed),
            bad_values: s.bad_values.load(Ordering::Relaxed),
            dropped_commands: s.dropped_commands.load(Ordering::Relaxed),
        }
    }
}

impl<D: Drives> Drop for CanBackend<D> {
    fn drop(&mut self) {
        self.disarm();
        self.shared.stop.store(true, Ordering::Release);
        self.task.abort();
        let c = self.counters();
        eprintln!(
            "can backend on {}: {} frames not ours or malformed, {} bad values, {} commands dropped on a full queue",
            self.settings.iface, c.malformed, c.bad_values, c.dropped_commands
        );
    }
}
