//! The SocketCAN back end: the gateway's [`Backend`] over two motor drives (left and right
//! wheel) speaking any protocol that implements the sans-IO [`Drives`] layer — ODrive CAN
//! Simple ([`OdriveDrives`]) and CiA 402 over CANopen ([`CanopenDrives`]). This file is only
//! the socket edge.
//!
//! A receive task on the Tokio runtime it is given (the gateway gives it one of its own; the
//! `socketcan` crate's async socket) owns the drives' protocol state. It feeds them every
//! frame, stamped with the kernel's receive time (SO_TIMESTAMPNS), the passing time and the
//! gateway's requests (arm, disarm, reset, stop, in order through a channel); states go to a
//! lock-free latest-value slot, faults to the fault slot (a fatal one sends the drives' stop
//! at once, tried again while the kernel queue is full), counters to atomics, and after
//! every step the drives' [`DriveView`] to another latest-value slot.
//!
//! The control thread holds no lock and never waits. Its `command` first reads a socket
//! that passes only emergency stops for our two drives — one from anyone on the bus is
//! fatal before the next setpoint, however late the receive task runs — then builds the
//! tick's setpoint frames from the newest view and writes them straight to a non-blocking
//! socket: when the kernel queue is full (`ENOBUFS`) the command is dropped and the next
//! tick's newest one goes instead — never a backlog, never a retry on the control thread.

pub mod canopen_drives;
pub mod drives;
pub mod monitor;
pub mod odometry;
pub mod odrive_drives;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime};

use socketcan::tokio::CanSocket as AsyncCanSocket;
use socketcan::{CanFilter, CanFrame, CanSocket, EmbeddedFrame, Frame, Socket, SocketOptions};
use triple_buffer::{Input, Output, triple_buffer};
use ugv_backend::{
    Backend, Command as BackendCommand, Fault, FaultSlot, LinkCounters, StateSample, WireFrame,
    WireTap,
};

pub use canopen_drives::{CanopenDrives, CanopenSettings};
pub use drives::{DriveView, Drives, Frames, Outcome, Ticker};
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

/// What the receive task shares with the control thread besides the slots.
#[derive(Debug, Default)]
struct Shared {
    fault: FaultSlot,
    malformed: AtomicU64,
    bad_values: AtomicU64,
    /// Commands dropped because the kernel queue was full.
    dropped_commands: AtomicU64,
}

impl Shared {
    fn counted(&self, c: LinkCounters) {
        self.malformed.store(c.malformed, Ordering::Relaxed);
        self.bad_values.store(c.bad_values, Ordering::Relaxed);
    }
}

/// What the control thread asks of the drives, in order.
#[derive(Debug)]
enum Request {
    Arm,
    Disarm,
    Reset,
    Stop,
    /// Handle what came before, then end the task (and say so).
    Close(std::sync::mpsc::Sender<()>),
}

/// The back end over drives `D`.
pub struct CanBackend<D: Drives> {
    socket: CanSocket,
    /// Non-blocking, filtered to emergency stops addressed to our nodes.
    estops: CanSocket,
    settings: CanSettings,
    name: &'static str,
    view: Output<D::View>,
    ticker: Ticker,
    /// Armed by the gateway: torque may go out once the view says the drives drive.
    armed: bool,
    requests: tokio::sync::mpsc::UnboundedSender<Request>,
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
        let tx = CanSocket::open(&settings.iface)?;
        tx.set_nonblocking(true)?;
        let name = drives.name();
        let now = Instant::now();
        let opening = drives.open(now);
        let (state_in, state_out) = triple_buffer(&None);
        let (view_in, view_out) = triple_buffer(&drives.view(now));
        let (requests, inbox) = tokio::sync::mpsc::unbounded_channel();
        let shared = Arc::new(Shared::default());
        let side = ReceiveSide { drives, socket: tx, state: state_in, view: view_in, shared };
        let shared = side.shared.clone();
        let task = runtime.spawn(receive(rx, inbox, side, tap));
        let backend = CanBackend {
            socket,
            estops,
            settings,
            name,
            view: view_out,
            ticker: Ticker::default(),
            armed: false,
            requests,
            state: state_out,
            shared,
            task,
        };
        backend.send(&opening);
        Ok(backend)
    }

    /// Latches an emergency stop that anyone put on the bus for one of our drives since the
    /// last call, and stops both.
    fn take_estops(&mut self) {
        while let Ok(frame) = self.estops.read_frame() {
            if self.view.read().is_estop(&frame)
                && self.shared.fault.latch(ugv_backend::FaultKind::DriveError)
            {
                self.stop_now();
            }
        }
    }

    /// The drives' stop, written once from here and handed to the receive task, which
    /// updates the drives' state and repeats it while the kernel queue is full.
    fn stop_now(&mut self) {
        self.armed = false;
        let frames = self.view.read().stop();
        self.send(&frames);
        self.ask(Request::Stop);
    }

    fn ask(&self, request: Request) {
        // The task ends only with the back end: a send fails only while it is dropped.
        let _ = self.requests.send(request);
    }

    fn send(&self, frames: &Frames) {
        for f in frames.iter() {
            if self.socket.write_frame(f).is_err() {
                self.shared.dropped_commands.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// The receive task's half: the drives and the ends of the slots it fills.
struct ReceiveSide<D: Drives> {
    drives: D,
    /// Non-blocking.
    socket: CanSocket,
    state: Input<Option<StateSample>>,
    view: Input<D::View>,
    shared: Arc<Shared>,
}

impl<D: Drives> ReceiveSide<D> {
    /// One frame (or none, when the read timed out) and the passing time.
    async fn frame(&mut self, frame: Option<(CanFrame, SystemTime)>) {
        let now = Instant::now();
        let d = &mut self.drives;
        let heard = frame
            .map(|(f, received)| d.on_frame(now, kernel_instant(Ok(received), now), &f))
            .unwrap_or_default();
        let polled = d.poll(now);
        if let Some(state) = heard.state {
            self.state.write(Some(state));
        }
        let faults = || [heard.fault, polled.fault].into_iter().flatten();
        for f in faults().filter(|f| !f.fatal) {
            self.shared.fault.raise(f);
        }
        // The drives stop once, when a fatal fault first latches: after that our own stop
        // frames come back to this socket and must not trigger another round.
        let latched =
            faults().filter(|f| f.fatal).fold(false, |l, f| self.shared.fault.latch(f.kind) | l);
        if latched {
            let stop = self.drives.stop();
            send_all(&self.socket, &stop).await;
        }
        if faults().next().is_none() {
            self.shared.fault.clear_transient();
        }
        for f in heard.send.iter().chain(polled.send.iter()) {
            let _ = self.socket.write_frame(f);
        }
    }

    async fn request(&mut self, request: Request) {
        let now = Instant::now();
        let frames = match request {
            Request::Arm => self.drives.arm(now),
            Request::Disarm => self.drives.disarm(now),
            Request::Reset => {
                let frames = self.drives.reset(now);
                // Whatever latched before the drives were reset is the fault being cleared.
                self.shared.fault.clear();
                frames
            }
            Request::Stop => self.drives.stop(),
            Request::Close(_) => Frames::none(),
        };
        send_all(&self.socket, &frames).await;
    }

    /// The drives' view and counters, after every step.
    fn publish(&mut self) {
        self.view.write(self.drives.view(Instant::now()));
        self.shared.counted(self.drives.counters());
    }
}

/// Frames that must not be lost to a full kernel queue (`ENOBUFS`): each is tried again
/// every millisecond, for up to [`SEND_ATTEMPTS`] ms, while the queue drains.
async fn send_all(socket: &CanSocket, frames: &Frames) {
    for frame in frames.iter() {
        for _ in 0..SEND_ATTEMPTS {
            if socket.write_frame(frame).is_ok() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    }
}

/// How often [`send_all`] tries each frame.
const SEND_ATTEMPTS: usize = 20;

/// The receive task polls the drives at least this often.
const POLL_PERIOD: Duration = Duration::from_millis(5);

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
    mut inbox: tokio::sync::mpsc::UnboundedReceiver<Request>,
    mut side: ReceiveSide<D>,
    tap: WireTap,
) {
    loop {
        tokio::select! {
            biased;
            request = inbox.recv() => match request {
                Some(Request::Close(done)) => {
                    let _ = done.send(());
                    return;
                }
                Some(request) => side.request(request).await,
                None => return,
            },
            read = tokio::time::timeout(POLL_PERIOD, rx.read_frame_with_timestamp()) => {
                let frame = read.ok().and_then(Result::ok);
                if let (true, Some((frame, received))) = (tap.is_on(), &frame)
                    && let Some(wire) = wire_frame(frame)
                {
                    tap.record(*received, wire);
                }
                side.frame(frame).await;
            }
        }
        side.publish();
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
            _ if !self.armed => [0.0; 2],
            Some(f) if f.fatal => [0.0; 2],
            _ => {
                self.settings.geometry.motor_torques([command.torques.right, command.torques.left])
            }
        };
        let max = self.settings.max_motor_torque_nm;
        let torques = torques.map(|t| t.clamp(-max, max) as f32);
        let frames = self.ticker.frames(self.view.read(), Instant::now(), torques);
        self.send(&frames);
    }

    fn arm(&mut self) -> Result<(), Fault> {
        if let Some(f) = self.fault().filter(|f| f.fatal) {
            return Err(f);
        }
        self.view.read().readiness().map_err(|kind| Fault { kind, fatal: false })?;
        self.armed = true;
        self.ask(Request::Arm);
        Ok(())
    }

    fn disarm(&mut self) {
        self.armed = false;
        self.ask(Request::Disarm);
    }

    fn fault(&self) -> Option<Fault> {
        self.shared.fault.get()
    }

    fn reset(&mut self) {
        self.ask(Request::Reset);
        // Our own stop frames from the fault being cleared are still queued: not news.
        while self.estops.read_frame().is_ok() {}
        self.shared.fault.clear();
    }

    fn estop(&mut self) {
        self.stop_now();
    }

    fn counters(&self) -> LinkCounters {
        LinkCounters {
            malformed: self.shared.malformed.load(Ordering::Relaxed),
            bad_values: self.shared.bad_values.load(Ordering::Relaxed),
            dropped_commands: self.shared.dropped_commands.load(Ordering::Relaxed),
        }
    }
}

impl<D: Drives> Drop for CanBackend<D> {
    fn drop(&mut self) {
        self.disarm();
        // The disarm's frames go out before the task ends.
        let (done, closed) = std::sync::mpsc::channel();
        self.ask(Request::Close(done));
        let _ = closed.recv_timeout(Duration::from_millis(500));
        self.task.abort();
        let c = self.counters();
        eprintln!(
            "can backend on {}: {} frames not ours or malformed, {} bad values, {} commands dropped on a full queue",
            self.settings.iface, c.malformed, c.bad_values, c.dropped_commands
        );
    }
}
