//! The control thread: one tick of the control law (`docs/control.md`) per period
//! (default 500 Hz) on a dedicated OS thread. Each tick takes the newest state from the back
//! end (dt from its timestamps), the reference from the active source (held pose, planned
//! trajectory sampled at the state's stamp, teleop stream or a controlled stop), runs the
//! dual-loop law (eqs. 4–6, then 13, 15–19 or 31) once per new state sample and holds its
//! command in between, passes the torque through the supervisor and hands it to the back end.
//! No allocation, lock or await in the steady-state tick: inputs arrive through lock-free
//! queues, telemetry leaves through drop-oldest ones, and replaced plans are handed back to
//! be freed elsewhere.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ugv_backend::{Actuation, Backend, Command};
use ugv_control::kinematic::KinematicGains;
use ugv_control::reference::{Inputs, Pose, Sample};
use ugv_control::{ControlLaw, Controller, DemandLimits, Output, State, Vehicle};
use ugv_planner::path::Ending;
use ugv_planner::{Plan, Teleop, TeleopLimits};

use crate::core::divergence::{Divergence, Plausible};
use crate::core::envelope::{TrackingErrors, Watch, WatchLimits};
use crate::core::handoff::{
    Answer, JITTER_BUCKETS_S, Rejection, Request, Shared, Telemetry, TickStats,
};
use crate::core::refusal::{Action, Refusal};
use crate::core::supervisor::{Mode, Reason, Supervisor, TorqueLimiter, Transition};
use crate::core::tunables::{RetuneError, Tunables, check_live};

/// Most trajectories waiting behind the active one.
pub const QUEUE_CAPACITY: usize = 16;

/// What the control thread needs to run.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// Tick rate, Hz.
    pub rate_hz: f64,
    /// The control law.
    pub law: ControlLaw,
    /// Initial adaptive states, N·m.
    pub initial_estimate: [f64; 2],
    /// Per-wheel torque limit, N·m.
    pub max_wheel_torque_nm: f64,
    /// Per-wheel slew limit, N·m/s.
    pub max_torque_slew_nm_per_s: f64,
    /// State staleness timeout, s.
    pub state_timeout_s: f64,
    /// Teleop limits, also the controlled stop's deceleration.
    pub teleop: TeleopLimits,
    /// The speed of a path whose source names none, m/s: not used by the loop, held so its
    /// copy of the parameters is whole.
    pub path_speed_mps: f64,
    /// The envelope and tracking limits the supervisor watches.
    pub watch: WatchLimits,
    /// Bounds of the adaptive estimates (projection), N·m: reaching one is divergence.
    pub estimate_bound_nm: [f64; 2],
    /// A trajectory about to become active must start this close to the rover, m.
    pub max_start_offset_m: f64,
    /// A failure to inject for tests of the supervision around the thread.
    pub inject: Option<Injection>,
}

/// A failure of the control thread, injected after a delay (a test hook: `--inject`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Injection {
    /// The thread stops ticking (it waits until shutdown), `after_s` after the start.
    Stall {
        /// Delay, s.
        after_s: f64,
    },
    /// The thread panics `after_s` after the start.
    Panic {
        /// Delay, s.
        after_s: f64,
    },
}

impl Settings {
    /// The kinematic loop's demands within the envelope: a shaped demand stays under
    /// [`ENVELOPE_SHARE`] of it, so the dynamic loop's transient on top cannot trip it.
    fn envelope_demands(&self) -> DemandLimits {
        DemandLimits::under(DemandLimits {
            speed_mps: ENVELOPE_SHARE * self.watch.max_speed_mps,
            yaw_rate_radps: ENVELOPE_SHARE * self.watch.max_yaw_rate_radps,
        })
    }

    /// What motion the vehicle can have between two state samples.
    pub fn plausible(&self) -> Plausible {
        Plausible {
            max_speed_mps: self.watch.max_speed_mps,
            max_yaw_rate_radps: self.watch.max_yaw_rate_radps,
        }
    }
}

/// Where the reference comes from.
enum Source {
    /// Hold a pose, at rest.
    Hold(Pose),
    /// A planned trajectory, started at `t0` (None until the drives are on).
    Plan { id: u64, plan: Arc<Plan>, t0: Option<Instant> },
    /// The live teleop stream.
    Teleop(Teleop),
    /// Braking to rest from where the reference was.
    Stopping(Teleop),
    /// A limit was exceeded: the wheel speeds damped to rest without the adaptive law
    /// (which may be what failed), started at `since` s.
    Braking { since: f64 },
}

/// A braking stop that has not come to rest by then ends in its fault anyway, s.
const BRAKING_TIMEOUT_S: f64 = 5.0;
/// The share of the envelope that shaped demands may reach.
const ENVELOPE_SHARE: f64 = 0.9;
/// At rest, for a braking stop: |v| in m/s and |ω| in rad/s below this.
const AT_REST: f64 = 0.02;

/// The control loop: its state between ticks. [`spawn`] runs it on its own thread; tests
/// may drive [`ControlLoop::tick`] themselves.
pub struct ControlLoop {
    backend: Box<dyn Backend>,
    settings: Settings,
    controller: Controller,
    kinematic: KinematicGains,
    supervisor: Supervisor,
    limiter: TorqueLimiter,
    source: Source,
    queue: VecDeque<(u64, Arc<Plan>)>,
    shared: Arc<Shared>,
    stats: TickStats,
    start: Instant,
    last_tick: Option<Instant>,
    last_stamp: Option<Instant>,
    state: State,
    have_state: bool,
    reference: Sample,
    output: Output,
    /// The command of the newest state sample, held until the next one.
    held: Option<Command>,
    /// The envelope and tracking limits.
    watch: Watch,
    /// Signs of a diverging loop, and whether this sample's torque asked for more than the
    /// motors have.
    divergence: Divergence,
    saturated: bool,
    /// The sample a driving state must be reachable from (none right after an arm).
    plausible_from: Option<State>,
    /// A limit was exceeded: the controlled stop under way ends in this fault.
    stopping_for: Option<Reason>,
    /// The parameters in force, and how many changes were applied.
    tunables: Tunables,
    param_changes: u64,
}

/// Starts the control thread. It ends with an error when the loop panicked: the drives
/// were then sent zero torque and disarmed, and the panic was logged.
pub fn spawn(
    backend: Box<dyn Backend>,
    settings: Settings,
    shared: Arc<Shared>,
) -> std::io::Result<JoinHandle<Result<(), String>>> {
    std::thread::Builder::new().name("control".into()).spawn(move || {
        let mut l = ControlLoop::new(backend, settings, shared, Instant::now());
        let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| l.run()));
        run.map_err(|panic| {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic".into());
            // The back end may be mid-call: zero torque and disarm as far as it still can.
            let stopped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                l.backend.command(Command::STOP);
                l.backend.disarm();
            }));
            tracing::error!(
                panic = %what,
                zero_torque_sent = stopped.is_ok(),
                "the control thread panicked"
            );
            what
        })
    })
}

/// Puts the control thread on SCHED_FIFO at `priority` (1–99), ahead of every normal
/// thread, so a loaded machine delays its ticks less.
pub fn make_realtime<T>(control: &JoinHandle<T>, priority: u8) -> Result<(), String> {
    use std::os::unix::thread::JoinHandleExt;
    use thread_priority::{RealtimeThreadSchedulePolicy, ThreadPriority, ThreadSchedulePolicy};
    let priority = ThreadPriority::try_from(priority).map_err(|e| e.to_string())?;
    let fifo = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
    thread_priority::set_thread_priority_and_policy(control.as_pthread_t(), priority, fifo)
        .map_err(|e| format!("{e:?}"))
}

/// Why a back end that answered "not ready" refused to arm, for the operator.
fn seconds(a: Instant, b: Instant) -> f64 {
    a.saturating_duration_since(b).as_secs_f64()
}

impl ControlLoop {
    /// A loop over `backend`, taking requests from and publishing to `shared`, started at
    /// `now` (every instant it sees comes from its caller: tests drive it on a synthetic clock).
    pub fn new(
        backend: Box<dyn Backend>,
        settings: Settings,
        shared: Arc<Shared>,
        now: Instant,
    ) -> Self {
        shared.set_tick_rate(settings.rate_hz);
        ControlLoop {
            backend,
            controller: Controller::new(settings.law, settings.initial_estimate)
                .with_bounds(settings.estimate_bound_nm),
            kinematic: settings.law.gains().kinematic(),
            supervisor: Supervisor::default(),
            limiter: TorqueLimiter::new(
                settings.max_wheel_torque_nm,
                settings.max_torque_slew_nm_per_s,
            ),
            source: Source::Hold(Pose::default()),
            queue: VecDeque::with_capacity(QUEUE_CAPACITY),
            shared,
            stats: TickStats::default(),
            start: now,
            last_tick: None,
            last_stamp: None,
            state: State::default(),
            have_state: false,
            reference: Sample::default(),
            output: Output::default(),
            held: None,
            watch: Watch::new(settings.watch),
            divergence: Divergence::default(),
            saturated: false,
            plausible_from: None,
            stopping_for: None,
            tunables: Tunables {
                gains: *settings.law.gains(),
                max_wheel_torque_nm: settings.max_wheel_torque_nm,
                max_torque_slew_nm_per_s: settings.max_torque_slew_nm_per_s,
                teleop: settings.teleop,
                path_speed_mps: settings.path_speed_mps,
            },
            param_changes: 0,
            settings,
        }
    }

    fn run(&mut self) {
        let period = Duration::from_secs_f64(1.0 / self.settings.rate_hz);
        let mut next = Instant::now();
        while self.shared.running.load(Ordering::Acquire) {
            let now = Instant::now();
            self.inject(now);
            self.tick(now);
            self.stats.compute_s = seconds(Instant::now(), now);
            self.shared.beat(Instant::now());
            next += period;
            let after = Instant::now();
            if next > after {
                std::thread::sleep(next - after);
            } else {
                // Missed a deadline: skip the lost ticks rather than bursting to catch up.
                self.stats.overruns += 1;
                next = after;
            }
        }
        self.limiter.zero();
        self.backend.command(Command::STOP);
        self.backend.disarm();
        if self.supervisor.mode().driving() {
            let t =
                self.supervisor.disarm().ok().map(|t| Transition { reason: Reason::Shutdown, ..t });
            self.publish(t);
        }
        self.push_telemetry(Instant::now());
    }

    fn inject(&self, now: Instant) {
        match self.settings.inject {
            Some(Injection::Stall { after_s }) if seconds(now, self.start) > after_s => {
                tracing::warn!("injected stall: the control thread stops ticking");
                while self.shared.running.load(Ordering::Acquire) {
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
            Some(Injection::Panic { after_s }) if seconds(now, self.start) > after_s => {
                panic!("injected panic (--inject panic)");
            }
            _ => {}
        }
    }

    fn publish(&self, t: Option<Transition>) {
        if let Some(t) = t {
            let _ = self.shared.transitions.force_push(t);
        }
    }

    fn retire(&self, plan: Arc<Plan>) {
        // If the queue is full the plan is freed here: rare, and only on a replacement.
        let _ = self.shared.retired.push(plan);
    }

    fn current_pose(&self) -> Pose {
        Pose { x: self.state.x, y: self.state.y, theta: self.state.theta }
    }

    fn zero_and_disarm(&mut self) {
        self.limiter.zero();
        self.backend.command(Command::STOP);
        self.backend.disarm();
        self.release_source();
    }

    /// Drops the active source and the queue (their plans go back to be freed).
    fn release_source(&mut self) {
        let hold = Source::Hold(self.current_pose());
        if let Source::Plan { plan, .. } = std::mem::replace(&mut self.source, hold) {
            self.retire(plan);
        }
        while let Some((_, plan)) = self.queue.pop_front() {
            self.retire(plan);
        }
    }

    fn fault(&mut self, reason: Reason, kind: Option<ugv_backend::FaultKind>) {
        let t = self.supervisor.fault(reason, kind);
        if t.is_some() {
            self.zero_and_disarm();
            self.reset_estimates();
        }
        self.publish(t);
    }

    /// Whether `plan` starts within `limits.max_start_offset_m` of the rover.
    fn starts_near(&self, plan: &Plan) -> bool {
        let start = plan.start_pose();
        (start.x - self.state.x).hypot(start.y - self.state.y) <= self.settings.max_start_offset_m
    }

    /// The adaptive estimates back to their initial values: no wind-up of one run (a
    /// blocked wheel, torque into an idle axis) survives into the next.
    fn reset_estimates(&mut self) {
        self.controller = Controller::new(self.settings.law, self.settings.initial_estimate)
            .with_bounds(self.settings.estimate_bound_nm);
        self.divergence = Divergence::default();
    }

    fn handle(&mut self, request: Request, now: Instant) {
        match request {
            Request::Arm(reply) => {
                let stale =
                    self.last_stamp.is_none_or(|s| seconds(now, s) > self.settings.state_timeout_s);
                if stale && self.supervisor.mode() == Mode::Disarmed {
                    let _ = reply.send(Err(Refusal::NoFreshState));
                    return;
                }
                let result = self.supervisor.arm();
                if let Ok(t) = result {
                    self.publish(Some(t));
                    // A new run: nothing learnt, exceeded or pending carries over.
                    self.reset_estimates();
                    self.watch.clear();
                    self.stopping_for = None;
                    if let Err(f) = self.backend.arm() {
                        if f.fatal {
                            self.fault(Reason::Backend, Some(f.kind));
                        } else {
                            // Not ready (no link yet): refuse without latching anything.
                            self.backend.disarm();
                            let t = self
                                .supervisor
                                .disarm()
                                .ok()
                                .map(|t| Transition { reason: Reason::NotReady, ..t });
                            self.publish(t);
                            let _ = reply.send(Err(Refusal::NotReady(f.kind)));
                            return;
                        }
                    } else if let Source::Plan { plan, .. } = &self.source
                        && !self.starts_near(plan)
                    {
                        // Posted while disarmed, and the rover was moved since: armed, holding.
                        tracing::warn!(
                            max_start_offset_m = self.settings.max_start_offset_m,
                            "the loaded trajectory starts too far from the rover: dropped"
                        );
                        self.release_source();
                    } else if let Source::Plan { t0, .. } = &mut self.source {
                        // Started at once, or when the vehicle confirms the arm.
                        *t0 = (!self.backend.arm_pending()).then_some(now);
                        let t = self.supervisor.follow(Mode::Tracking, Reason::TrajectoryStarted);
                        self.publish(t);
                    } else {
                        self.source = Source::Hold(self.current_pose());
                    }
                }
                let result = result.and_then(|_| match self.supervisor.mode() {
                    Mode::Fault => Err(Refusal::BackendFault),
                    mode => Ok(self.answer(mode)),
                });
                let _ = reply.send(result);
            }
            Request::Disarm(reply) => {
                let result = self.supervisor.disarm();
                if result.is_ok() {
                    self.zero_and_disarm();
                }
                self.publish(result.ok());
                let _ = reply.send(result.map(|t| self.answer(t.to)));
            }
            Request::Reset(reply) => {
                let result = self.supervisor.reset();
                if result.is_ok() {
                    self.backend.reset();
                    self.reset_estimates();
                    self.source = Source::Hold(self.current_pose());
                }
                self.publish(result.ok());
                let _ = reply.send(result.map(|t| self.answer(t.to)));
            }
            Request::Submit { id, plan, queue, reply } => {
                let mode = self.supervisor.mode();
                let busy = matches!(self.source, Source::Plan { .. } | Source::Teleop(_));
                let rejection = if matches!(mode, Mode::Fault | Mode::EStopped) {
                    Some(Rejection::Mode(Refusal::Latched {
                        action: Action::AcceptTrajectory,
                        mode,
                    }))
                } else if self.stopping_for.is_some() {
                    // A limit was exceeded: nothing may cancel the stop and its fault.
                    Some(Rejection::Mode(Refusal::Stopping(Action::AcceptTrajectory)))
                } else {
                    (queue && busy && self.queue.len() >= QUEUE_CAPACITY)
                        .then_some(Rejection::QueueFull)
                };
                if let Some(r) = rejection {
                    self.retire(plan);
                    let _ = reply.send(Err(r));
                    return;
                }
                let _ = reply.send(Ok(self.stats.ticks));
                if queue && busy {
                    self.queue.push_back((id, plan));
                } else {
                    self.release_source();
                    let go = self.supervisor.mode().driving() && !self.backend.arm_pending();
                    self.source = Source::Plan { id, plan, t0: go.then_some(now) };
                    let t = self.supervisor.follow(Mode::Tracking, Reason::TrajectoryStarted);
                    self.publish(t);
                }
            }
            // Already stopping for an exceeded limit: that stop and its fault stand.
            Request::Stop if self.stopping_for.is_some() => {}
            Request::Stop => self.begin_stop(now),
            Request::Retune { tunables, reply } => {
                let _ = reply.send(self.retune(&tunables).map(|()| self.stats.ticks));
            }
        }
    }

    /// A mode request taken by this tick.
    fn answer(&self, mode: Mode) -> Answer {
        Answer { mode, tick: self.stats.ticks }
    }

    /// New gains and limits from the next tick on, unless unsafe in this mode; the adaptive
    /// estimates carry over (a gain change is not a new run).
    fn retune(&mut self, t: &Tunables) -> Result<(), RetuneError> {
        check_live(&self.tunables, t, self.supervisor.mode())?;
        let law = self.settings.law.with_gains(t.gains)?;
        self.settings.law = law;
        self.controller.retune(law);
        self.kinematic = t.gains.kinematic();
        self.limiter.set_limits(t.max_wheel_torque_nm, t.max_torque_slew_nm_per_s);
        self.settings.teleop = t.teleop;
        self.tunables = *t;
        self.param_changes += 1;
        Ok(())
    }

    /// The latched e-stop: zero torque now, the drives' own e-stop where they have one
    /// (latched until reset), the trajectory and queue dropped.
    fn estop(&mut self) {
        let t = self.supervisor.estop();
        self.limiter.zero();
        self.backend.command(Command::STOP);
        self.backend.estop();
        self.release_source();
        self.publish(Some(t));
    }

    fn begin_stop(&mut self, now: Instant) {
        let r = self.reference;
        let t = seconds(now, self.start);
        self.release_source();
        if self.supervisor.mode().driving() {
            self.source = Source::Stopping(Teleop::stopping(
                r.pose,
                r.inputs.v,
                r.inputs.omega,
                t,
                self.settings.teleop,
            ));
        }
    }

    /// The reference for this tick, advancing the active source; `tick_dt` is the tick's
    /// own period (teleop integrates in real time).
    /// The instant a plan is sampled at: when the newest state was measured, so the
    /// tracking errors of eq. (5) compare the pose with the reference of the same instant,
    /// however late the tick that computes them runs.
    fn plan_clock(&self, now: Instant) -> Instant {
        self.last_stamp.unwrap_or(now)
    }

    fn reference(&mut self, now: Instant, tick_dt: f64) -> Sample {
        let clock = self.plan_clock(now);
        // A plan waits at its start while the vehicle has not confirmed the arm.
        let go = self.supervisor.mode().driving() && !self.backend.arm_pending();
        loop {
            match &mut self.source {
                Source::Hold(p) => return Sample { pose: *p, inputs: Inputs::default() },
                Source::Braking { .. } => {
                    return Sample { pose: self.current_pose(), inputs: Inputs::default() };
                }
                Source::Plan { plan, t0, .. } => {
                    if t0.is_none() && go {
                        *t0 = Some(clock);
                    }
                    let Some(t0) = *t0 else { return plan.sample(0.0) };
                    let t = seconds(clock, t0);
                    let looped = matches!(plan.as_ref(), Plan::Path(p) if matches!(p.ending(), Ending::Loop { .. }));
                    if looped || t <= plan.duration() {
                        return plan.sample(t);
                    }
                    let end = plan.sample(t);
                    let continues =
                        matches!(plan.as_ref(), Plan::Path(p) if p.ending() == Ending::Continue);
                    if let Some((id, next)) = self.queue.pop_front() {
                        if self.starts_near(&next) {
                            self.replace_source(Source::Plan { id, plan: next, t0: Some(clock) });
                        } else {
                            self.retire(next);
                            self.release_source();
                            self.replace_source(Source::Hold(end.pose));
                            let t = self.supervisor.follow(Mode::Finished, Reason::StartTooFar);
                            self.publish(t);
                        }
                    } else if continues {
                        let tt = seconds(now, self.start);
                        let stop = Teleop::stopping(
                            end.pose,
                            end.inputs.v,
                            end.inputs.omega,
                            tt,
                            self.settings.teleop,
                        );
                        self.replace_source(Source::Stopping(stop));
                    } else {
                        self.replace_source(Source::Hold(end.pose));
                        let t = self.supervisor.follow(Mode::Finished, Reason::TrajectoryFinished);
                        self.publish(t);
                    }
                }
                Source::Teleop(tp) | Source::Stopping(tp) => {
                    tp.advance(tick_dt);
                    let s = tp.sample();
                    if tp.stopped() {
                        self.replace_source(Source::Hold(s.pose));
                        if let Some(reason) = self.stopping_for.take() {
                            self.fault(reason, None);
                        } else {
                            let t = self.supervisor.follow(Mode::Armed, Reason::Stopped);
                            self.publish(t);
                        }
                    }
                    return s;
                }
            }
        }
    }

    fn replace_source(&mut self, next: Source) {
        if let Source::Plan { plan, .. } = std::mem::replace(&mut self.source, next) {
            self.retire(plan);
        }
    }

    fn take_teleop(&mut self, now: Instant) {
        while let Some(msg) = self.shared.teleop.pop() {
            if !self.supervisor.mode().driving() || self.stopping_for.is_some() {
                continue;
            }
            let at = seconds(msg.at, self.start);
            if !matches!(self.source, Source::Teleop(_)) {
                let t = seconds(now, self.start);
                self.release_source();
                self.source =
                    Source::Teleop(Teleop::new(self.current_pose(), t, self.settings.teleop));
                let tr = self.supervisor.follow(Mode::Tracking, Reason::TrajectoryStarted);
                self.publish(tr);
            }
            if let Source::Teleop(tp) = &mut self.source {
                // Non-finite setpoints were rejected by the API; a refusal here changes nothing.
                let _ = tp.setpoint(at, msg.setpoint);
            }
        }
    }

    /// One control tick at time `now`.
    pub fn tick(&mut self, now: Instant) {
        let tick_dt = self.last_tick.map_or(0.0, |last| seconds(now, last));
        self.last_tick = Some(now);
        self.stats.ticks += 1;
        if self.stats.ticks > 1 {
            let jitter = (tick_dt - 1.0 / self.settings.rate_hz).abs();
            self.stats.period_s = tick_dt;
            self.stats.max_jitter_s = self.stats.max_jitter_s.max(jitter);
            let bucket = JITTER_BUCKETS_S
                .iter()
                .position(|&b| jitter <= b)
                .unwrap_or(JITTER_BUCKETS_S.len() - 1);
            self.stats.jitter_histogram[bucket] += 1;
        }

        // An e-stop first, before anything else this tick can do.
        if let Some(n) = self.shared.pending_estop() {
            self.estop();
            self.shared.estops_handled(n);
        }

        // State: fresh, finite, from a healthy back end.
        let mut dt = 0.0;
        let mut fresh = false;
        let driving = self.supervisor.mode().driving();
        match self.backend.latest_state() {
            Some(sample) => {
                if !sample.state.is_finite() {
                    self.fault(Reason::NotFinite, None);
                } else {
                    if let Some(last) = self.last_stamp {
                        dt = seconds(sample.stamp, last);
                        if sample.stamp < last {
                            dt = -seconds(last, sample.stamp);
                        }
                    }
                    fresh = self.last_stamp != Some(sample.stamp);
                    // Sample to sample while driving; the first sample after an arm or a reset
                    // starts afresh (a back end may zero its odometry there).
                    let previous = self.plausible_from.filter(|_| fresh && driving);
                    if fresh {
                        self.plausible_from = driving.then_some(sample.state);
                    }
                    if previous
                        .is_some_and(|p| !self.settings.plausible().step(&p, &sample.state, dt))
                    {
                        tracing::warn!(previous = ?self.state, next = ?sample.state, dt, "a state the vehicle cannot have reached");
                        self.fault(
                            Reason::ImplausibleState,
                            Some(ugv_backend::FaultKind::BadValue),
                        );
                    }
                    self.last_stamp = Some(sample.stamp);
                    self.state = sample.state;
                    self.have_state = true;
                }
                if seconds(now, sample.stamp) > self.settings.state_timeout_s && driving {
                    self.fault(Reason::StaleState, None);
                }
            }
            // A disarmed vehicle that is silent (not up yet, rebooting) moves nothing: arming
            // is refused until it reports, but nothing latches.
            None if seconds(now, self.start) > self.settings.state_timeout_s && driving => {
                self.fault(Reason::StaleState, None);
            }
            None => {}
        }
        if let Some(f) = self.backend.fault().filter(|f| f.fatal) {
            self.fault(Reason::Backend, Some(f.kind));
        }

        // Requests see the newest state (arming needs a fresh one).
        while let Some(r) = self.shared.inbox.pop() {
            self.handle(r, now);
        }
        self.take_teleop(now);

        self.reference = self.reference(now, tick_dt);
        // The loops run once per state sample: between samples the command is held, so the
        // adaptive law integrates over exactly the interval its torque acted (a vehicle that
        // reports at 100 Hz under a 500 Hz tick is controlled at 100 Hz, not fed stale states).
        let command = match self.held {
            Some(held) if !fresh && self.supervisor.mode().driving() => held,
            _ if self.supervisor.mode().driving()
                && matches!(self.source, Source::Braking { .. }) =>
            {
                self.brake(now, dt)
            }
            _ if self.supervisor.mode().driving() && self.have_state => self.drive(dt),
            _ => {
                self.output = Output::default();
                self.limiter.zero();
                Command::STOP
            }
        };
        if fresh && self.supervisor.mode().driving() {
            self.watch_limits(now, dt);
        }
        let command = if self.supervisor.mode().driving() { command } else { Command::STOP };
        self.held = self.supervisor.mode().driving().then_some(command);
        self.backend.command(command);
        self.push_telemetry(now);
    }

    /// The envelope and tracking limits, once per state sample: exceeded, they start a
    /// controlled stop that ends in a latched fault.
    fn watch_limits(&mut self, now: Instant, dt: f64) {
        if self.stopping_for.is_some() {
            return;
        }
        let k = &self.output.kinematic;
        let errors = (!matches!(self.source, Source::Teleop(_))).then_some(TrackingErrors {
            xe: k.xe,
            ye: k.ye,
            theta_e: k.theta_e,
        });
        let t = seconds(now, self.start);
        let diverged = self.divergence.check(dt, self.saturated, self.controller.at_bound());
        let exceeded = diverged.then_some(Reason::Diverged);
        if let Some(reason) = exceeded.or_else(|| self.watch.check(t, &self.state, errors)) {
            tracing::warn!(?reason, state = ?self.state, ?errors, estimate = ?self.controller.estimate(), saturated_share = self.divergence.saturated_share(), "limit exceeded: braking to rest, then a latched fault");
            self.stopping_for = Some(reason);
            self.release_source();
            self.source = Source::Braking { since: t };
        }
    }

    /// The braking stop after an exceeded limit: each loop's velocity damped at its own
    /// bandwidth (v̇ = −k4 v, ω̇ = −k5 ω through the nominal model of eq. 1), within the
    /// torque limit, with no estimate and no reference: nothing in it can diverge. At rest,
    /// or after [`BRAKING_TIMEOUT_S`], the fault latches.
    fn brake(&mut self, now: Instant, dt: f64) -> Command {
        let Source::Braking { since } = self.source else { return Command::STOP };
        let at_rest = self.state.v.abs() < AT_REST && self.state.omega.abs() < AT_REST;
        if at_rest || seconds(now, self.start) - since > BRAKING_TIMEOUT_S {
            self.replace_source(Source::Hold(self.current_pose()));
            let reason = self.stopping_for.take().unwrap_or(Reason::Diverged);
            self.fault(reason, None);
            return Command::STOP;
        }
        let (g, d) = (self.settings.law.gains(), self.settings.law.dynamics());
        let tau = [-g.k4 * self.state.v * d.inv_a, -g.k5 * self.state.omega * d.inv_b];
        self.output = Output { tau, ..Output::default() };
        Command::torque(self.limiter.apply(Vehicle::wheel_torques(tau), dt))
    }

    /// The limits the kinematic loop's demands keep to: a waypoint path's own, the teleop
    /// limits while the reference is a pose or the operator's stream, always within the
    /// envelope (alone for a controlled stop, which starts at the stopped path's speed). The
    /// paper's primitives run unshaped, as the paper's law (the envelope still watches).
    fn demand_limits(&self) -> DemandLimits {
        let teleop = DemandLimits {
            speed_mps: self.settings.teleop.max_speed_mps,
            yaw_rate_radps: self.settings.teleop.max_angular_rate_radps,
        };
        let envelope = self.settings.envelope_demands();
        match &self.source {
            Source::Plan { plan, .. } => {
                plan.demand_limits().map_or(DemandLimits::NONE, |l| l.min(envelope))
            }
            Source::Hold(_) | Source::Teleop(_) => teleop.min(envelope),
            Source::Stopping(_) | Source::Braking { .. } => envelope,
        }
    }

    /// The command of a driving tick: both loops for a torque-driven vehicle, the kinematic
    /// loop (eq. 6) alone for one that closes its own velocity loop.
    fn drive(&mut self, dt: f64) -> Command {
        let command = match self.backend.actuation() {
            Actuation::WheelTorque => {
                self.controller.limit_demands(self.demand_limits());
                let out = self.controller.tick(&self.state, &self.reference, dt);
                self.output = out;
                out.is_finite().then(|| {
                    // The slew limit spans the interval since the last command: one sample.
                    let wanted = Vehicle::wheel_torques(out.tau);
                    let applied = self.limiter.apply(wanted, dt);
                    // Saturated: a wheel asked for more than its motor has (the slew limit
                    // shapes a step, it is not saturation).
                    let limit = self.tunables.max_wheel_torque_nm;
                    self.saturated = wanted.right.abs() > limit || wanted.left.abs() > limit;
                    // The estimators learn from what acted, not from what was asked.
                    self.controller.applied(Vehicle::generalised_inputs(applied));
                    Command::torque(applied)
                })
            }
            Actuation::BodyVelocity => {
                let k = self
                    .demand_limits()
                    .shape(self.kinematic.evaluate(&self.state, &self.reference));
                self.output = Output { kinematic: k, ..Output::default() };
                (k.vd.is_finite() && k.omega_d.is_finite()).then_some(Command {
                    v_mps: k.vd,
                    omega_radps: k.omega_d,
                    ..Command::STOP
                })
            }
        };
        command.unwrap_or_else(|| {
            self.fault(Reason::NotFinite, None);
            // Nothing non-finite reaches telemetry: this tick commanded nothing.
            self.output = Output::default();
            self.limiter.zero();
            Command::STOP
        })
    }

    fn push_telemetry(&self, now: Instant) {
        let (id, elapsed, index) = match &self.source {
            Source::Plan { id, plan, t0 } => {
                let e = t0.map_or(0.0, |t0| seconds(self.plan_clock(now), t0));
                (*id, e, plan.waypoint_index(e))
            }
            _ => (0, 0.0, 0),
        };
        let _ = self.shared.telemetry.force_push(Telemetry {
            seq: self.stats.ticks,
            t_s: seconds(now, self.start),
            mode: self.supervisor.mode(),
            latched: self.supervisor.latched(),
            backend: self.backend.name(),
            arm_pending: self.supervisor.mode().driving() && self.backend.arm_pending(),
            param_changes: self.param_changes,
            vehicle_mode: self.backend.vehicle_mode(),
            state: self.state,
            reference: self.reference,
            output: self.output,
            torque: self.limiter.last(),
            trajectory_id: id,
            queued: self.queue.len(),
            trajectory_elapsed_s: elapsed,
            waypoint_index: index,
            stats: self.stats,
            link: self.backend.counters(),
        });
    }
}
