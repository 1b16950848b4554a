//! The async side of telemetry: a task drains the control thread's drop-oldest queues,
//! keeps the newest tick for `GET /v1/state`, fans ticks and mode transitions out to
//! subscribers (a slow subscriber only loses its own oldest messages), logs every
//! transition, counts faults for `/metrics`, and frees the plans the tick let go of.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use serde::Serialize;
use tokio::sync::{broadcast, watch};

use crate::core::failsafe::{FailsafeCounts, FailsafeSource};
use crate::core::handoff::{JITTER_BUCKETS_S, Shared, Telemetry};
use crate::core::supervisor::{Latched, Mode, Reason, Transition};
use crate::service::parts::Parts;
use crate::service::refused_inputs::{Door, RefusedInputs};

/// The back end's link counters since start.
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct LinkReport {
    /// Frames or messages that were malformed or not ours.
    pub malformed: u64,
    /// Values rejected as non-finite or implausible.
    pub bad_values: u64,
    /// Commands the link could not send.
    pub dropped_commands: u64,
}

/// Law E's estimates of the wheels' friction, at the wheel.
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct WheelFrictionReport {
    /// Coulomb friction of the [right, left] wheel, N·m.
    pub coulomb_nm: [f64; 2],
    /// Viscous friction of the [right, left] wheel, N·m per rad/s of wheel speed.
    pub viscous_nm_s_per_rad: [f64; 2],
}

/// The state of the rover as the API reports it (`GET /v1/state`, the SSE stream).
#[derive(Debug, Clone, Copy, Serialize, utoipa::ToSchema)]
pub struct StateReport {
    /// Tick number.
    pub seq: u64,
    /// Seconds since the gateway started.
    pub t_s: f64,
    /// Supervisor mode.
    pub mode: Mode,
    /// The back end (`sim`, `odrive-can`, `mavlink`).
    pub backend: &'static str,
    /// What the back end counted on its link.
    pub link: LinkReport,
    /// Why Fault or EStopped latched (null in the other modes).
    pub latched: Option<Latched>,
    /// Armed, but the vehicle has not yet confirmed the arm (an autopilot being asked):
    /// the rover holds until it has.
    pub arm_pending: bool,
    /// Parameter changes applied since start (`GET /v1/params` has the values).
    pub param_changes: u64,
    /// The autopilot's own mode (its HEARTBEAT `custom_mode`) with the MAVLink back end;
    /// null for back ends without one.
    pub vehicle_mode: Option<u32>,
    /// Position east, m.
    pub x_m: f64,
    /// Position north, m.
    pub y_m: f64,
    /// Heading, rad (continuous).
    pub theta_rad: f64,
    /// Speed, m/s.
    pub v_mps: f64,
    /// Yaw rate, rad/s.
    pub omega_radps: f64,
    /// Reference pose and inputs.
    pub xr_m: f64,
    /// Reference north, m.
    pub yr_m: f64,
    /// Reference heading, rad.
    pub thetar_rad: f64,
    /// Reference speed, m/s.
    pub vr_mps: f64,
    /// Reference yaw rate, rad/s.
    pub omegar_radps: f64,
    /// Along-track error xe, m.
    pub xe_m: f64,
    /// Cross-track error ye, m.
    pub ye_m: f64,
    /// Heading error θe, rad.
    pub thetae_rad: f64,
    /// Speed error ve, m/s.
    pub ve_mps: f64,
    /// Yaw-rate error ωe, rad/s.
    pub omegae_radps: f64,
    /// Estimates of the lumped uncertainty (τd1, τd2), N·m.
    pub estimate_nm: [f64; 2],
    /// Estimates of each wheel's friction (law `wheel-friction`; null with the paper's laws).
    pub wheel_friction: Option<WheelFrictionReport>,
    /// Right and left wheel torque sent, N·m.
    pub torque_nm: [f64; 2],
    /// Active trajectory id (0: none).
    pub trajectory_id: u64,
    /// Seconds into it.
    pub trajectory_elapsed_s: f64,
    /// Waypoint being approached.
    pub waypoint_index: usize,
    /// Trajectories queued behind it.
    pub queued: usize,
    /// Control ticks so far.
    pub ticks: u64,
    /// Ticks that overran their period.
    pub overruns: u64,
    /// Last tick period, s.
    pub period_s: f64,
    /// Largest period jitter so far, s.
    pub max_jitter_s: f64,
    /// Last tick's compute time, s.
    pub compute_s: f64,
}

impl StateReport {
    /// The measured vehicle state of eq. (1).
    pub fn vehicle_state(&self) -> ugv_control::State {
        ugv_control::State {
            x: self.x_m,
            y: self.y_m,
            theta: self.theta_rad,
            v: self.v_mps,
            omega: self.omega_radps,
        }
    }
}

impl From<&Telemetry> for StateReport {
    fn from(t: &Telemetry) -> Self {
        let (s, r, o) = (&t.state, &t.reference, &t.output);
        StateReport {
            seq: t.seq,
            t_s: t.t_s,
            mode: t.mode,
            backend: t.backend,
            link: LinkReport {
                malformed: t.link.malformed,
                bad_values: t.link.bad_values,
                dropped_commands: t.link.dropped_commands,
            },
            latched: t.latched,
            arm_pending: t.arm_pending,
            param_changes: t.param_changes,
            vehicle_mode: t.vehicle_mode,
            x_m: s.x,
            y_m: s.y,
            theta_rad: s.theta,
            v_mps: s.v,
            omega_radps: s.omega,
            xr_m: r.pose.x,
            yr_m: r.pose.y,
            thetar_rad: r.pose.theta,
            vr_mps: r.inputs.v,
            omegar_radps: r.inputs.omega,
            xe_m: o.kinematic.xe,
            ye_m: o.kinematic.ye,
            thetae_rad: o.kinematic.theta_e,
            ve_mps: o.ve,
            omegae_radps: o.omega_e,
            estimate_nm: o.estimate,
            wheel_friction: o.wheel_friction.map(|w| WheelFrictionReport {
                coulomb_nm: w.coulomb_nm,
                viscous_nm_s_per_rad: w.viscous_nm_s_per_rad,
            }),
            torque_nm: [t.torque.right, t.torque.left],
            trajectory_id: t.trajectory_id,
            trajectory_elapsed_s: t.trajectory_elapsed_s,
            waypoint_index: t.waypoint_index,
            queued: t.queued,
            ticks: t.stats.ticks,
            overruns: t.stats.overruns,
            period_s: t.stats.period_s,
            max_jitter_s: t.stats.max_jitter_s,
            compute_s: t.stats.compute_s,
        }
    }
}

/// Fault counters by reason, for `/metrics`.
#[derive(Debug, Default)]
pub struct FaultCounts {
    stale_state: AtomicU64,
    not_finite: AtomicU64,
    backend: AtomicU64,
    estop: AtomicU64,
    envelope: AtomicU64,
    tracking_error: AtomicU64,
    diverged: AtomicU64,
    implausible_state: AtomicU64,
}

/// What the drain task offers the rest of the gateway.
#[derive(Clone)]
pub struct Hub {
    /// The control loop's tick rate, Hz (what subscribers decimate from).
    pub control_hz: f64,
    /// The newest tick.
    pub latest: watch::Receiver<Option<Telemetry>>,
    /// Every tick.
    pub ticks: broadcast::Sender<Telemetry>,
    /// Every mode transition.
    pub transitions: broadcast::Sender<Transition>,
    /// Fault counters.
    pub faults: Arc<FaultCounts>,
    /// What the service took, from any source.
    pub events: broadcast::Sender<crate::service::events::ServiceEvent>,
    /// The recorder's counters (zero while not recording).
    pub recording: Arc<RecordingCounts>,
    /// How often each operator failsafe tripped.
    pub failsafes: Arc<FailsafeCounts>,
    /// The supervised parts beside the control loop, and their health.
    pub parts: Arc<Parts>,
    /// What the ground-station link received, and what the kernel dropped before it could.
    pub ground_station: Arc<GroundStationCounts>,
    /// The inputs each door refused.
    pub refused: Arc<RefusedInputs>,
}

/// The ground-station link's input counters (for `/metrics`).
#[derive(Debug, Default)]
pub struct GroundStationCounts {
    /// Messages read off the link (decoded or an unknown command).
    pub messages: AtomicU64,
    /// Datagrams the kernel dropped on the link's socket (a `udpin:` link's), as last read.
    pub kernel_drops: AtomicU64,
}

impl Hub {
    /// A new subscription to the ticks at `rate_hz`.
    pub fn ticks_at(&self, rate_hz: f64) -> crate::service::decimation::DecimatedTicks {
        crate::service::decimation::DecimatedTicks::new(
            self.ticks.subscribe(),
            rate_hz,
            self.control_hz,
        )
    }
}

/// Starts the drain task; `parts` is the registry of supervised parts the hub carries.
pub fn spawn(shared: Arc<Shared>, control_hz: f64, parts: Arc<Parts>) -> Hub {
    let (latest_tx, latest) = watch::channel(None);
    let (ticks, _) = broadcast::channel(1024);
    let (transitions, _) = broadcast::channel(256);
    let faults = Arc::new(FaultCounts::default());
    let hub = Hub {
        control_hz,
        latest,
        ticks: ticks.clone(),
        transitions: transitions.clone(),
        faults: faults.clone(),
        events: broadcast::channel(256).0,
        failsafes: Arc::default(),
        parts,
        ground_station: Arc::default(),
        refused: Arc::default(),
        recording: Arc::default(),
    };
    tokio::spawn(async move {
        let mut interval = tokio::time::interval(Duration::from_millis(2));
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        loop {
            interval.tick().await;
            while let Some(t) = shared.transitions.pop() {
                let counter = match t.reason {
                    Reason::StaleState => Some(&faults.stale_state),
                    Reason::NotFinite => Some(&faults.not_finite),
                    Reason::Backend => Some(&faults.backend),
                    Reason::EStop => Some(&faults.estop),
                    Reason::Envelope => Some(&faults.envelope),
                    Reason::TrackingError => Some(&faults.tracking_error),
                    Reason::Diverged => Some(&faults.diverged),
                    Reason::ImplausibleState => Some(&faults.implausible_state),
                    _ => None,
                };
                if let Some(c) = counter {
                    c.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(from = ?t.from, to = ?t.to, reason = ?t.reason, fault = ?t.fault, "mode change");
                } else {
                    tracing::info!(from = ?t.from, to = ?t.to, reason = ?t.reason, "mode change");
                }
                let _ = transitions.send(t);
            }
            let mut newest = None;
            while let Some(t) = shared.telemetry.pop() {
                let _ = ticks.send(t);
                newest = Some(t);
            }
            if newest.is_some() {
                latest_tx.send_replace(newest);
            }
            while shared.retired.pop().is_some() {}
            if latest_tx.is_closed()
                && ticks.receiver_count() == 0
                && !shared.running.load(Ordering::Acquire)
            {
                break;
            }
        }
    });
    hub
}

/// The Prometheus text exposition of the newest tick and the counters.
pub fn metrics_text(t: Option<&Telemetry>, hub: &Hub) -> String {
    let (faults, recording) = (&hub.faults, &hub.recording);
    use std::fmt::Write;
    let mut s = String::new();
    let mut gauge = |name: &str, help: &str, v: f64| {
        let _ = writeln!(s, "# HELP {name} {help}\n# TYPE {name} gauge\n{name} {v}");
    };
    if let Some(t) = t {
        gauge(
            "ugv_mode",
            "Supervisor mode (0 disarmed, 1 armed, 2 tracking, 3 finished, 4 fault, 5 estopped)",
            t.mode.code() as f64,
        );
        gauge("ugv_tick_period_seconds", "Last control tick period", t.stats.period_s);
        gauge("ugv_tick_compute_seconds", "Compute time of the last tick", t.stats.compute_s);
        gauge("ugv_tick_jitter_max_seconds", "Largest period jitter so far", t.stats.max_jitter_s);
        let k = &t.output.kinematic;
        gauge("ugv_tracking_error_xe_meters", "Along-track error", k.xe);
        gauge("ugv_tracking_error_ye_meters", "Cross-track error", k.ye);
        gauge("ugv_tracking_error_thetae_radians", "Heading error", k.theta_e);
        gauge("ugv_estimate_tau_d1_newton_meters", "Estimate of tau_d1", t.output.estimate[0]);
        gauge("ugv_estimate_tau_d2_newton_meters", "Estimate of tau_d2", t.output.estimate[1]);
        if let Some(w) = t.output.wheel_friction {
            for (i, wheel) in ["right", "left"].iter().enumerate() {
                gauge(
                    &format!("ugv_estimate_coulomb_{wheel}_newton_meters"),
                    &format!("Estimate of the {wheel} wheel's Coulomb friction"),
                    w.coulomb_nm[i],
                );
                gauge(
                    &format!("ugv_estimate_viscous_{wheel}_newton_meter_seconds_per_radian"),
                    &format!("Estimate of the {wheel} wheel's viscous friction"),
                    w.viscous_nm_s_per_rad[i],
                );
            }
        }
    }
    let mut counter = |name: &str, help: &str, labels: &str, v: u64| {
        let _ = writeln!(s, "# HELP {name} {help}\n# TYPE {name} counter\n{name}{labels} {v}");
    };
    if let Some(t) = t {
        counter("ugv_ticks_total", "Control ticks run", "", t.stats.ticks);
        counter("ugv_tick_overruns_total", "Ticks that overran their period", "", t.stats.overruns);
        counter(
            "ugv_link_malformed_frames_total",
            "Frames or messages from the vehicle link that were malformed or not ours",
            "",
            t.link.malformed,
        );
        counter(
            "ugv_link_bad_values_total",
            "Values rejected at the decoder as non-finite or implausible",
            "",
            t.link.bad_values,
        );
        counter(
            "ugv_link_dropped_commands_total",
            "Commands dropped because the link's send queue was full",
            "",
            t.link.dropped_commands,
        );
    }
    let load = |c: &AtomicU64| c.load(Ordering::Relaxed);
    counter("ugv_recording_written_total", "Records written to MCAP", "", load(&recording.written));
    counter(
        "ugv_recording_dropped_total",
        "Records the recorder missed (it fell behind, or its queue was full)",
        "",
        load(&recording.dropped),
    );
    counter("ugv_recording_files_total", "MCAP files finished", "", load(&recording.files));
    let gcs = &hub.ground_station;
    counter(
        "ugv_gcs_messages_total",
        "Messages the ground-station link read",
        "",
        load(&gcs.messages),
    );
    counter(
        "ugv_gcs_kernel_drops_total",
        "Datagrams the kernel dropped on the ground-station socket (udpin links) before it read them",
        "",
        load(&gcs.kernel_drops),
    );
    let _ = writeln!(
        s,
        "# HELP ugv_faults_total Faults and e-stops latched, by reason\n# TYPE ugv_faults_total counter"
    );
    for (reason, c) in [
        ("stale_state", &faults.stale_state),
        ("not_finite", &faults.not_finite),
        ("backend", &faults.backend),
        ("estop", &faults.estop),
        ("envelope", &faults.envelope),
        ("tracking_error", &faults.tracking_error),
        ("diverged", &faults.diverged),
        ("implausible_state", &faults.implausible_state),
    ] {
        let _ =
            writeln!(s, "ugv_faults_total{{reason=\"{reason}\"}} {}", c.load(Ordering::Relaxed));
    }
    let _ = writeln!(
        s,
        "# HELP ugv_part_failures_total Panics and early exits of the gateway's parts, by part\n# TYPE ugv_part_failures_total counter"
    );
    for (name, health) in hub.parts.snapshot() {
        let _ = writeln!(s, "ugv_part_failures_total{{part=\"{name}\"}} {}", health.failures);
    }
    let _ = writeln!(
        s,
        "# HELP ugv_failsafes_total Operator failsafes tripped, by whose silence\n# TYPE ugv_failsafes_total counter"
    );
    for (source, name) in
        [(FailsafeSource::GroundStation, "ground_station"), (FailsafeSource::Operator, "operator")]
    {
        let _ =
            writeln!(s, "ugv_failsafes_total{{source=\"{name}\"}} {}", hub.failsafes.get(source));
    }
    let _ = writeln!(
        s,
        "# HELP ugv_refused_inputs_total Inputs refused (undecodable, out of range, too large, or not possible now), by door\n# TYPE ugv_refused_inputs_total counter"
    );
    for door in Door::ALL {
        let _ = writeln!(
            s,
            "ugv_refused_inputs_total{{door=\"{}\"}} {}",
            door.label(),
            hub.refused.get(door)
        );
    }
    if let Some(t) = t {
        let _ = writeln!(
            s,
            "# HELP ugv_tick_jitter_seconds Period jitter of the control tick\n# TYPE ugv_tick_jitter_seconds histogram"
        );
        let mut cumulative = 0;
        for (bound, n) in JITTER_BUCKETS_S.iter().zip(t.stats.jitter_histogram) {
            cumulative += n;
            let le = if bound.is_infinite() { "+Inf".to_string() } else { bound.to_string() };
            let _ = writeln!(s, "ugv_tick_jitter_seconds_bucket{{le=\"{le}\"}} {cumulative}");
        }
        let _ = writeln!(s, "ugv_tick_jitter_seconds_count {cumulative}");
    }
    s
}

/// (upper bound, cumulative count) of the tick-jitter histogram in a `/metrics` text.
pub fn jitter_buckets(metrics: &str) -> Vec<(f64, u64)> {
    metrics
        .lines()
        .filter_map(|l| l.strip_prefix("ugv_tick_jitter_seconds_bucket{le=\""))
        .filter_map(|rest| {
            let (le, n) = rest.split_once("\"} ")?;
            let bound = if le == "+Inf" { f64::INFINITY } else { le.parse().ok()? };
            Some((bound, n.parse().ok()?))
        })
        .collect()
}

/// The upper bound of the bucket holding quantile `p` of a cumulative histogram.
pub fn bucket_quantile(buckets: &[(f64, u64)], p: f64) -> f64 {
    let total = buckets.last().map_or(0, |b| b.1) as f64;
    buckets.iter().find(|b| b.1 as f64 >= p * total).map_or(f64::NAN, |b| b.0)
}

/// The value of an unlabelled metric in a `/metrics` text (NaN when absent).
pub fn metric(metrics: &str, name: &str) -> f64 {
    metrics
        .lines()
        .find_map(|l| l.strip_prefix(name).and_then(|v| v.trim().parse().ok()))
        .unwrap_or(f64::NAN)
}

/// What the recorder counts (`/metrics`).
#[derive(Debug, Default)]
pub struct RecordingCounts {
    /// Records written.
    pub written: AtomicU64,
    /// Records lost: the recorder fell behind the telemetry fan-out, or its queue was full.
    pub dropped: AtomicU64,
    /// Files finished.
    pub files: AtomicU64,
}
