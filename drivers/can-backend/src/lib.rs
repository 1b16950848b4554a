//! The SocketCAN back end: the gateway's [`Backend`] over two motor drives (left and right
//! wheel) speaking a [`DriveProtocol`] (ODrive CAN Simple today).
//!
//! A receive task on the Tokio runtime it is given (the gateway gives it one of its own; the
//! `socketcan` crate's async socket) decodes feedback, stamped with the kernel's receive
//! time (SO_TIMESTAMPNS): encoder velocities become (v, ω) and a pose integrated along exact
//! arcs, published to a lock-free latest-value slot; heartbeats and their error bits and
//! error frames (bus-off is fatal, the rest transient) become classified faults, and a fatal
//! fault sends zero torque and Estop at once. The control thread's `command` first reads a
//! socket that passes only Estops for our two drives — an Estop from anyone on the bus is
//! fatal before the next torque frame, however late the receive task runs — then writes the
//! two torque frames straight to a non-blocking socket: when the kernel queue is full
//! (`ENOBUFS`) the command is dropped and the next tick's newest one goes instead — never a
//! backlog.

pub mod odometry;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime};

use socketcan::tokio::CanSocket as AsyncCanSocket;
use socketcan::{
    CanError, CanErrorFrame, CanFilter, CanFrame, CanSocket, Frame, Socket, SocketOptions,
};
use triple_buffer::{Input, Output, triple_buffer};
use ugv_backend::{Backend, Command as BackendCommand, Fault, FaultKind, FaultSlot, StateSample};
use ugv_control::{State, WheelTorques};
use ugv_odrive_can::odrive::{Command, ODrive, decode_command};
use ugv_odrive_can::{AxisFeedback, DriveProtocol};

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

/// Counters and switches shared with the receive thread.
#[derive(Debug, Default)]
struct Shared {
    fault: FaultSlot,
    stop: AtomicBool,
    armed: AtomicBool,
    /// Frames that were not ours or were malformed.
    junk_frames: AtomicU64,
    /// Commands dropped because the kernel queue was full.
    dropped_commands: AtomicU64,
    /// Drive errors are ignored until then, after a reset (read by the receive thread only).
    clearing_until: std::sync::Mutex<Option<Instant>>,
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
        Ok(CanBackend { socket, estops, settings, state: state_out, shared, task })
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

fn stop_all(socket: &CanSocket, nodes: [u8; 2]) {
    for n in nodes {
        let _ = socket.write_frame(&ODrive.torque::<CanFrame>(n, 0.0));
        let _ = socket.write_frame(&ODrive.estop::<CanFrame>(n));
    }
}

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

/// Bus-off stops the vehicle; other error frames (lost arbitration, protocol and
/// transceiver errors, controller warnings) are transient.
fn bus_fault(frame: &CanErrorFrame) -> Fault {
    Fault { kind: FaultKind::BusError, fatal: matches!(frame.into_error(), CanError::BusOff) }
}

async fn receive(
    rx: AsyncCanSocket,
    estop: CanSocket,
    s: CanSettings,
    mut out: Input<Option<StateSample>>,
    shared: Arc<Shared>,
) {
    let start = Instant::now();
    let timeout = Duration::from_secs_f64(s.feedback_timeout_s);
    let mut heartbeat = [None::<Instant>; 2];
    let mut motion = [None::<(Instant, f64)>; 2];
    let mut state = State::default();
    let mut last = None::<Instant>;
    // Once fatal, stay quiet: our own Estop frames come back to this socket and must not
    // trigger another round.
    let fatal = |kind| {
        if shared.fault.latch(kind) {
            stop_all(&estop, s.nodes);
        }
    };
    while !shared.stop.load(Ordering::Acquire) {
        let read = tokio::time::timeout(Duration::from_millis(5), rx.read_frame_with_timestamp());
        let frame = read.await.ok().and_then(Result::ok);
        let now = Instant::now();
        if let Some((frame, received)) = frame {
            let stamp = kernel_instant(Ok(received), now);
            let axis = |node: u8| s.nodes.iter().position(|&n| n == node);
            if let CanFrame::Error(e) = &frame {
                let f = bus_fault(e);
                if f.fatal {
                    fatal(f.kind);
                } else {
                    shared.fault.raise(f);
                }
            } else if let Ok(fb) = ODrive.decode(&frame) {
                match fb {
                    AxisFeedback::Status { node, error, .. } => {
                        if let Some(i) = axis(node) {
                            heartbeat[i] = Some(now);
                            let clearing = shared
                                .clearing_until
                                .lock()
                                .ok()
                                .and_then(|c| *c)
                                .is_some_and(|u| now < u);
                            if error != 0 && !clearing {
                                fatal(FaultKind::DriveError);
                            }
                        }
                    }
                    AxisFeedback::Motion { node, vel_rev_s, .. } => {
                        if let Some(i) = axis(node) {
                            motion[i] = Some((stamp, f64::from(vel_rev_s)));
                            // Publish once per fresh pair: both wheels newer than the last
                            // state, so (v, ω) never mixes a new wheel with an old one.
                            let fresh = |m: Option<(Instant, f64)>| {
                                m.is_some_and(|(t, _)| last.is_none_or(|l| t > l))
                            };
                            if let [Some((_, vr)), Some((_, vl))] = motion
                                && fresh(motion[0])
                                && fresh(motion[1])
                            {
                                let dt = last.map_or(0.0, |l: Instant| {
                                    stamp.saturating_duration_since(l).as_secs_f64()
                                });
                                state = odometry::advance(&state, dt);
                                (state.v, state.omega) = s.geometry.body_rates([vr, vl]);
                                last = Some(stamp);
                                out.write(Some(StateSample { stamp, state }));
                            }
                        }
                    }
                }
            } else if let Ok((_, Command::Estop)) = decode_command(&frame) {
                // The control thread's Estop socket acts on these (`take_estops`).
            } else {
                shared.junk_frames.fetch_add(1, Ordering::Relaxed);
            }
        }
        let stale = |t: Option<Instant>| {
            t.map_or(now.duration_since(start) > timeout, |t| {
                now.saturating_duration_since(t) > timeout
            })
        };
        if heartbeat.iter().any(|&h| stale(h)) || motion.iter().any(|m| stale(m.map(|m| m.0))) {
            if shared.armed.load(Ordering::Acquire) {
                fatal(FaultKind::LinkLost);
            } else {
                shared.fault.raise(Fault { kind: FaultKind::LinkLost, fatal: false });
            }
        } else {
            shared.fault.clear_transient();
        }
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
        let fatal = self.fault().is_some_and(|f| f.fatal);
        let torques = if fatal { WheelTorques { right: 0.0, left: 0.0 } } else { torques };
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
        for node in self.settings.nodes {
            self.send(&ODrive.clear_errors(node));
            for f in ODrive.enable::<CanFrame>(node) {
                self.send(&f);
            }
        }
        self.shared.armed.store(true, Ordering::Release);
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
        let until = Instant::now() + Duration::from_secs_f64(self.settings.feedback_timeout_s);
        *self.shared.clearing_until.lock().unwrap_or_else(|e| e.into_inner()) = Some(until);
        // Our own Estops from the fault being cleared are still queued: they are not news.
        while self.estops.read_frame().is_ok() {}
        self.shared.fault.clear();
    }
}

impl Drop for CanBackend {
    fn drop(&mut self) {
        self.disarm();
        self.shared.stop.store(true, Ordering::Release);
        self.task.abort();
        eprintln!(
            "can backend on {}: {} frames not ours or malformed, {} commands dropped on a full queue",
            self.settings.iface,
            self.shared.junk_frames.load(Ordering::Relaxed),
            self.shared.dropped_commands.load(Ordering::Relaxed)
        );
    }
}
