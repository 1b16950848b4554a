//! Every arming recorded to one MCAP file (`[recording]`), for Foxglove and scripts:
//!
//! - `/telemetry`: every control tick's `GET /v1/state` JSON — the state of eq. (1), the
//!   reference of eqs. (3)–(4), the errors of eq. (5), the estimates τ̂d and the torques;
//! - `/transitions`: every supervisor transition with its reason and back-end fault;
//! - `/events`: every reference accepted, mode command and teleop setpoint, from any source
//!   (the last [`CARRIED`] taken while disarmed open the next file);
//!
//! each a JSON channel whose JSON Schema comes from the API's own OpenAPI types; with
//! `[ros2]`, also the odometry topic (`nav_msgs/msg/Odometry` in CDR with its `ros2msg`
//! schema, at `ros2.rate_hz`), as a ROS 2 bag would hold it; and the back end's raw traffic
//! ([`crate::sinks::wire_json`]): `/can`, every frame on the bus with its kernel receive time, or
//! `/mavlink`, every packet on the rover link, each channel added with its first record. A file opens
//! when the rover arms and is finished (summary, footer, and the drop count as metadata)
//! [`CLOSE_GRACE`] after it leaves the driving modes (so it holds the command that ended the
//! run), or when the gateway stops. The tick itself does nothing new: it
//! already pushes into the bounded lock-free telemetry queue; the recorder subscribes to what
//! that queue fans out and hands each record to a writer thread through a bounded queue of
//! its own, counting what it misses (`ugv_recording_dropped_total`); the back end's I/O
//! threads likewise push into a bounded wire tap the writer drains. The writer ends a chunk
//! every second, so a killed gateway leaves a file readable up to its last second. The
//! directory is bounded: at most `max_files` files of at most `max_bytes / max_files` each
//! (a longer arming continues in a new file), the oldest deleted first.

use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::BufWriter;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use tokio::sync::broadcast::error::RecvError;
use ugv_backend::{WireInbox, inject_panic};

use crate::config::Ros2Config;
use crate::config::sinks::RecordingConfig;
use crate::core::handoff::Telemetry;
use crate::core::supervisor::Transition;
use crate::ros2_wire::messages::{Odometry, RosMessage, Time, to_cdr};
use crate::service::decimation::Decimator;
use crate::service::events::ServiceEvent;
use crate::service::parts::{self, Parts};
use crate::service::telemetry::{Hub, RecordingCounts, StateReport};
use crate::sinks::schemas::{Schemas, transition_json};
use crate::sinks::wire_json::{self, WireChannel};

/// Records between the fan-out and the writer thread: two seconds of ticks at 500 Hz.
const QUEUE: usize = 1000;

/// Events taken while disarmed that the next file starts with.
const CARRIED: usize = 16;

/// A run's file stays open this long after the run ends, for the events that ended it (a
/// mode command's event reaches the recorder a moment after its transition) and the stop's
/// own traffic; ticks are no longer written.
const CLOSE_GRACE: Duration = Duration::from_millis(100);

/// The writer takes the wire tap's records at least this often.
const WIRE_POLL: Duration = Duration::from_millis(20);

/// Raw-traffic records between the back end and the writer: a second of a busy CAN bus.
pub const WIRE_QUEUE: usize = 8192;

/// A chunk ends (and reaches the disk) at least this often.
const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// Room kept in each file for its summary and footer besides the schemas it repeats, bytes.
const SUMMARY_ROOM: u64 = 64 << 10;

/// One record with the system time it was taken at.
enum Entry {
    Tick(u64, Box<Telemetry>),
    Transition(u64, Transition),
    Event(u64, ServiceEvent),
    /// The gateway stops: finish the file.
    Stop,
}

/// The running recorder; dropping it finishes the open file.
pub struct Recorder {
    queue: Option<SyncSender<Entry>>,
    task: tokio::task::JoinHandle<()>,
    writer: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.task.abort();
        if let Some(q) = self.queue.take() {
            let _ = q.send(Entry::Stop);
        }
        if let Some(w) = self.writer.take() {
            let _ = w.join();
        }
    }
}

/// Starts recording `hub`'s ticks, transitions and events, and the back end's traffic from
/// `wire`, to `cfg.dir`, each channel with its JSON Schema from `schemas`.
pub fn start(
    cfg: &RecordingConfig,
    robot_id: &str,
    ros2: Option<&Ros2Config>,
    hub: &Hub,
    wire: Option<WireInbox>,
    schemas: Schemas,
) -> anyhow::Result<Recorder> {
    std::fs::create_dir_all(&cfg.dir)
        .with_context(|| format!("recording.dir {}: cannot create it", cfg.dir.display()))?;
    let (queue, inbox) = sync_channel(QUEUE);
    let counts = hub.recording.clone();
    let odometry = ros2.map(|r| RosOdometry {
        topic: crate::ros2_wire::graph::resolve(&r.namespace, &r.topics.odom),
        frames: (r.odom_frame.clone(), r.base_frame.clone()),
        decimator: Decimator::new(r.rate_hz, hub.control_hz),
    });
    let files = Files::new(cfg, robot_id, counts.clone(), schemas, odometry);
    let parts = hub.parts.clone();
    parts.started("recorder");
    let writer = std::thread::Builder::new()
        .name("recorder".into())
        .spawn(move || write_all(files, inbox, wire, &parts))
        .context("starting the recorder thread")?;
    let (hub, sender) = (hub.clone(), queue.clone());
    let task = parts::task(&hub.parts.clone(), "recording", move || {
        let (sender, counts) = (sender.clone(), counts.clone());
        let (mut ticks, mut transitions, mut events) =
            (hub.ticks.subscribe(), hub.transitions.subscribe(), hub.events.subscribe());
        async move {
            let push = |e: Entry| match sender.try_send(e) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) => {
                    counts.dropped.fetch_add(1, Ordering::Relaxed);
                    true
                }
                Err(TrySendError::Disconnected(_)) => false,
            };
            loop {
                let entry = tokio::select! {
                    t = ticks.recv() => t.map(|t| Entry::Tick(now_ns(), Box::new(t))),
                    t = transitions.recv() => t.map(|t| Entry::Transition(now_ns(), t)),
                    e = events.recv() => e.map(|e| Entry::Event(now_ns(), e)),
                };
                match entry {
                    Ok(e) => {
                        if !push(e) {
                            break;
                        }
                    }
                    Err(RecvError::Lagged(n)) => {
                        counts.dropped.fetch_add(n, Ordering::Relaxed);
                    }
                    Err(RecvError::Closed) => break,
                }
            }
        }
    });
    Ok(Recorder { queue: Some(queue), task, writer: Some(writer) })
}

fn now_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// The writer thread: every entry until the queue closes, then the open file finished. An
/// entry whose writing panics costs the open file (closed as far as it still can be, or
/// dropped) and is counted against the `recorder` part; the next arming records again.
fn write_all(mut files: Files, inbox: Receiver<Entry>, wire: Option<WireInbox>, parts: &Parts) {
    loop {
        match inbox.recv_timeout(WIRE_POLL) {
            Ok(Entry::Stop) => break,
            Ok(entry) => {
                let took = std::panic::catch_unwind(AssertUnwindSafe(|| {
                    inject_panic("recorder");
                    files.take(entry);
                }));
                // The panic hook counted it against this thread, the `recorder` part.
                if took.is_err() {
                    let closed = std::panic::catch_unwind(AssertUnwindSafe(|| {
                        files.close("the recorder failed");
                    }));
                    if closed.is_err() {
                        let open = files.open.take();
                        let _ = std::panic::catch_unwind(AssertUnwindSafe(|| drop(open)));
                    }
                    tracing::warn!("recorder: an entry failed; the open file was closed");
                    parts.started("recorder");
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => files.flush_if_due(),
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if let Some(wire) = &wire {
            files.take_wire(wire);
        }
        files.close_if_ended(Instant::now());
    }
    files.close("the gateway stopped");
}

/// The ROS 2 odometry topic, recorded as the ROS node publishes it.
struct RosOdometry {
    topic: String,
    frames: (String, String),
    decimator: Decimator,
}

/// One open file.
struct Open {
    writer: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    channels: [u16; 4],
    /// `/can` and `/mavlink`, once their first record came.
    wire_channels: [Option<u16>; 2],
    /// Bytes on disk at the last flush, and written since.
    flushed_bytes: u64,
    pending_bytes: u64,
    /// Kept free for the summary: the schemas again, and room.
    reserve: u64,
    last_flush: Instant,
    sequence: u32,
    /// Records lost before this file was opened (the count goes in its metadata as a delta).
    dropped_at_open: u64,
    /// The run ended: finished at this instant, for this reason.
    ended: Option<(Instant, String)>,
}

/// The directory and the file being written.
struct Files {
    dir: PathBuf,
    robot_id: String,
    max_files: usize,
    file_cap: u64,
    counts: Arc<RecordingCounts>,
    schemas: Schemas,
    open: Option<Open>,
    carried: VecDeque<(u64, ServiceEvent)>,
    odometry: Option<RosOdometry>,
}

const TELEMETRY: usize = 0;
const TRANSITIONS: usize = 1;
const EVENTS: usize = 2;
const ODOMETRY: usize = 3;

impl Files {
    fn new(
        cfg: &RecordingConfig,
        robot_id: &str,
        counts: Arc<RecordingCounts>,
        schemas: Schemas,
        odometry: Option<RosOdometry>,
    ) -> Self {
        Files {
            dir: cfg.dir.clone(),
            robot_id: robot_id.into(),
            max_files: cfg.max_files,
            file_cap: cfg.max_bytes / cfg.max_files as u64,
            counts,
            schemas,
            open: None,
            carried: VecDeque::new(),
            odometry,
        }
    }

    fn take(&mut self, entry: Entry) {
        match entry {
            Entry::Tick(at, t) => {
                if self.recording_a_run() {
                    let report = StateReport::from(&*t);
                    let json = serde_json::to_vec(&report).unwrap_or_default();
                    self.write(TELEMETRY, at, &json);
                    let odometry = self.odometry.as_mut().and_then(|o| {
                        let stamp = Time::from_ns(at as i64);
                        o.decimator.keep(t.seq).then(|| {
                            to_cdr(&crate::ros2_wire::odometry(
                                &report.vehicle_state(),
                                stamp,
                                &o.frames,
                            ))
                        })
                    });
                    if let Some(cdr) = odometry {
                        self.write(ODOMETRY, at, &cdr);
                    }
                }
            }
            Entry::Transition(at, t) => {
                if t.to.driving() && !self.recording_a_run() {
                    self.close("a new run");
                    self.open_new();
                }
                let json = transition_json(&t);
                self.write(TRANSITIONS, at, &json);
                if let Some(open) = self.open.as_mut().filter(|_| !t.to.driving()) {
                    open.ended.get_or_insert((Instant::now() + CLOSE_GRACE, format!("{:?}", t.to)));
                }
            }
            Entry::Event(at, e) => {
                if self.open.is_some() {
                    let json = serde_json::to_vec(&e).unwrap_or_default();
                    self.write(EVENTS, at, &json);
                } else {
                    if self.carried.len() == CARRIED {
                        self.carried.pop_front();
                    }
                    self.carried.push_back((at, e));
                }
            }
            Entry::Stop => {}
        }
    }

    /// Whether a file is open and its run has not ended.
    fn recording_a_run(&self) -> bool {
        self.open.as_ref().is_some_and(|o| o.ended.is_none())
    }

    /// Finishes the file of an ended run once its grace is over.
    fn close_if_ended(&mut self, now: Instant) {
        if self.open.as_ref().and_then(|o| o.ended.as_ref()).is_some_and(|(at, _)| now >= *at) {
            self.close("the run ended");
        }
    }

    /// The back end's traffic since the last call, into the open file (dropped unseen when
    /// none is open: only armings are recorded).
    fn take_wire(&mut self, wire: &WireInbox) {
        self.counts.dropped.fetch_add(wire.take_missed(), Ordering::Relaxed);
        while let Some(record) = wire.next() {
            let Some(open) = &mut self.open else { continue };
            let (channel, json) = wire_json::to_json(&record);
            let slot = channel as usize;
            let id = match open.wire_channels[slot] {
                Some(id) => id,
                None => match add_wire_channel(&mut open.writer, channel) {
                    Ok(id) => {
                        open.reserve += channel.schema().len() as u64;
                        open.wire_channels[slot] = Some(id);
                        id
                    }
                    Err(e) => {
                        tracing::error!("recording {}: {e}", channel.topic());
                        continue;
                    }
                },
            };
            self.write_to(id, record.at_ns, &json);
        }
    }

    fn write(&mut self, channel: usize, at: u64, data: &[u8]) {
        let Some(open) = &self.open else { return };
        self.write_to(open.channels[channel], at, data);
    }

    fn write_to(&mut self, channel_id: u16, at: u64, data: &[u8]) {
        let Some(open) = &mut self.open else { return };
        open.sequence += 1;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: open.sequence,
            log_time: at,
            publish_time: at,
        };
        if let Err(e) = open.writer.write_to_known_channel(&header, data) {
            tracing::error!("recording to {}: {e}; closing it", open.path.display());
            self.open = None;
            return;
        }
        self.counts.written.fetch_add(1, Ordering::Relaxed);
        // The message record: opcode, length, header (22 B) and the data.
        open.pending_bytes += 9 + 22 + data.len() as u64;
        if open.flushed_bytes + open.pending_bytes + open.reserve >= self.file_cap {
            let ended = open.ended.is_some();
            self.close("the file reached its share of recording.max_bytes");
            if !ended {
                self.open_new();
            }
        } else {
            self.flush_if_due();
        }
    }

    fn flush_if_due(&mut self) {
        let Some(open) = &mut self.open else { return };
        if open.last_flush.elapsed() < FLUSH_EVERY {
            return;
        }
        open.last_flush = Instant::now();
        if let Err(e) = open.writer.flush() {
            tracing::error!("recording to {}: {e}", open.path.display());
        }
        open.flushed_bytes = std::fs::metadata(&open.path).map_or(0, |m| m.len());
        open.pending_bytes = 0;
    }

    fn open_new(&mut self) {
        self.prune();
        let path = self.dir.join(file_name(&self.robot_id, SystemTime::now()));
        match self.create(&path) {
            Ok(open) => {
                tracing::info!(file = %path.display(), "recording");
                self.open = Some(open);
                for (at, e) in std::mem::take(&mut self.carried) {
                    let json = serde_json::to_vec(&e).unwrap_or_default();
                    self.write(EVENTS, at, &json);
                }
            }
            Err(e) => tracing::error!("recording to {}: {e:#}; not recording", path.display()),
        }
    }

    fn create(&self, path: &Path) -> anyhow::Result<Open> {
        let file = File::create(path)?;
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library(concat!("ugv-gateway ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))?;
        let none = BTreeMap::new();
        let mut channel = |name: &str, schema: &str, topic: &str| -> anyhow::Result<u16> {
            let id = writer.add_schema(name, "jsonschema", schema.as_bytes())?;
            Ok(writer.add_channel(id, topic, "json", &none)?)
        };
        let mut channels = [
            channel("ugv.StateReport", &self.schemas.telemetry, "/telemetry")?,
            channel("ugv.Transition", &self.schemas.transition, "/transitions")?,
            channel("ugv.ServiceEvent", &self.schemas.event, "/events")?,
            0,
        ];
        if let Some(o) = &self.odometry {
            let def = crate::ros2_wire::ODOMETRY_MSGDEF.as_bytes();
            let schema = writer.add_schema(Odometry::NAME, "ros2msg", def)?;
            channels[ODOMETRY] = writer.add_channel(schema, &o.topic, "cdr", &none)?;
        }
        let s = &self.schemas;
        let schema_bytes = (s.telemetry.len() + s.transition.len() + s.event.len()) as u64;
        Ok(Open {
            writer,
            path: path.to_path_buf(),
            channels,
            wire_channels: [None; 2],
            flushed_bytes: 0,
            pending_bytes: schema_bytes + 1024,
            reserve: schema_bytes + SUMMARY_ROOM,
            last_flush: Instant::now(),
            sequence: 0,
            dropped_at_open: self.counts.dropped.load(Ordering::Relaxed),
            ended: None,
        })
    }

    /// Finishes the open file, if any: the drop count as metadata, then summary and footer;
    /// the reason is the run's end where it ended (a mode), `why` otherwise.
    fn close(&mut self, why: &str) {
        let Some(mut open) = self.open.take() else { return };
        let why = open.ended.take().map_or(why.to_string(), |(_, mode)| mode);
        let dropped = self.counts.dropped.load(Ordering::Relaxed) - open.dropped_at_open;
        let metadata = mcap::records::Metadata {
            name: "ugv-gateway".into(),
            metadata: BTreeMap::from([
                ("robot_id".to_string(), self.robot_id.clone()),
                ("dropped_records".to_string(), dropped.to_string()),
                ("closed_because".to_string(), why.to_string()),
            ]),
        };
        let finished = open.writer.write_metadata(&metadata).and_then(|()| open.writer.finish());
        match finished {
            Ok(_) => {
                self.counts.files.fetch_add(1, Ordering::Relaxed);
                tracing::info!(file = %open.path.display(), dropped, "recording finished: {why}");
            }
            Err(e) => tracing::error!("finishing {}: {e}", open.path.display()),
        }
    }

    /// Deletes the oldest recordings until one more file fits in the bound.
    fn prune(&self) {
        let mut files = recordings(&self.dir);
        while files.len() >= self.max_files {
            let oldest = files.remove(0);
            if let Err(e) = std::fs::remove_file(&oldest) {
                tracing::error!("deleting the old recording {}: {e}", oldest.display());
                return;
            }
        }
    }
}

/// A `/can` or `/mavlink` channel with its JSON Schema.
fn add_wire_channel(
    writer: &mut mcap::Writer<BufWriter<File>>,
    channel: WireChannel,
) -> mcap::McapResult<u16> {
    let schema =
        writer.add_schema(channel.schema_name(), "jsonschema", channel.schema().as_bytes())?;
    writer.add_channel(schema, channel.topic(), "json", &BTreeMap::new())
}

/// The recordings in `dir`, oldest first (their names sort by start time).
pub fn recordings(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    files
}

/// `<robot>-<UTC start, ms>.mcap`, with `-` for `:` (names that sort by time and copy
/// anywhere).
fn file_name(robot_id: &str, at: SystemTime) -> String {
    let stamp = humantime::format_rfc3339_millis(at).to_string().replace(':', "-");
    format!("{robot_id}-{stamp}.mcap")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::supervisor::{Mode, Reason};

    #[test]
    fn file_names_sort_by_start_time() {
        let t0 = UNIX_EPOCH + Duration::from_millis(1_765_800_000_123);
        let a = file_name("rover1", t0);
        assert_eq!(a, "rover1-2025-12-15T12-00-00.123Z.mcap");
        let b = file_name("rover1", t0 + Duration::from_secs(3600));
        assert!(a < b);
    }

    /// The disarm's event reaches the writer after the disarm's transition (the service
    /// records it once answered, the drain forwards the transition on its own): the run's
    /// file still takes it, and no tick after the run's end.
    #[test]
    fn the_command_that_ended_a_run_is_in_its_file() {
        let dir = std::env::temp_dir().join(format!("ugv-recording-unit-{}", std::process::id()));
        let cfg =
            RecordingConfig { enabled: true, dir: dir.clone(), max_bytes: 1 << 30, max_files: 4 };
        std::fs::create_dir_all(&dir).unwrap();
        let mut files = Files::new(
            &cfg,
            "rover1",
            Arc::default(),
            Schemas::of_api_document(&serde_json::Value::Null),
            None,
        );
        let change = |from, to, reason| Transition { from, to, reason, fault: None };
        let tick = |seq, mode| Box::new(Telemetry { seq, mode, ..Telemetry::default() });
        let disarm = ServiceEvent::Command { command: "disarm", result: "ok: Disarmed".into() };
        files.take(Entry::Transition(1, change(Mode::Disarmed, Mode::Armed, Reason::ArmRequested)));
        files.take(Entry::Tick(2, tick(1, Mode::Armed)));
        files.take(Entry::Transition(
            3,
            change(Mode::Armed, Mode::Disarmed, Reason::DisarmRequested),
        ));
        files.take(Entry::Tick(4, tick(2, Mode::Disarmed)));
        files.take(Entry::Event(5, disarm));
        files.close_if_ended(Instant::now());
        assert!(files.open.is_some(), "closed before its grace");
        files.close_if_ended(Instant::now() + CLOSE_GRACE);
        assert!(files.open.is_none(), "still open after its grace");

        let file = recordings(&dir).pop().unwrap();
        let bytes = std::fs::read(&file).unwrap();
        let messages: Vec<(String, u64)> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .map(|m| (m.channel.topic.clone(), m.log_time))
            .collect();
        let expected =
            [("/transitions", 1), ("/telemetry", 2), ("/transitions", 3), ("/events", 5)];
        assert_eq!(messages, expected.map(|(topic, at)| (topic.to_string(), at)));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
