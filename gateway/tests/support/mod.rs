//! An in-process control loop, ticked by the test on synthetic time — no thread, no sleep:
//! over the embedded simulator's plant stepped to each tick's instant, or over a scripted
//! back end whose state the test writes.
#![allow(dead_code)] // each test file uses a subset

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use tokio::sync::oneshot;
use ugv_backend::{Backend, Command, Fault, Lock, StateSample};
use ugv_control::WheelTorques;
use ugv_control::{ControlLaw, Disturbance, Gains, Law, State, Vehicle};
use ugv_embedded_sim::{Plant, SimSettings};
use ugv_gateway::core::envelope::WatchLimits;
use ugv_gateway::core::handoff::{Request, Shared, Telemetry};
use ugv_gateway::core::runtime::{ControlLoop, Settings};
use ugv_gateway::core::supervisor::Mode;
use ugv_planner::request::{Primitive, Shape};
use ugv_planner::{Bounds, TeleopLimits, TrajectoryRequest};

pub const TIMEOUT_S: f64 = 0.1;

pub fn settings() -> Settings {
    Settings {
        rate_hz: 500.0,
        law: ControlLaw::new(Vehicle::PAPER, Gains::FITTED, Law::ImprovedIi).unwrap(),
        initial_estimate: [10.0, 10.0],
        estimate_bound_nm: [1e4, 1e4],
        max_wheel_torque_nm: 100.0,
        max_torque_slew_nm_per_s: 5000.0,
        state_timeout_s: TIMEOUT_S,
        teleop: TeleopLimits::default(),
        path_speed_mps: 1.0,
        watch: WatchLimits {
            max_speed_mps: 2.0,
            max_yaw_rate_radps: 3.0,
            envelope_grace_s: 0.25,
            max_position_error_m: 1.0,
            max_heading_error_rad: 1.0,
            tracking_grace_s: 1.0,
        },
        max_start_offset_m: 0.5,
        inject: None,
    }
}

pub struct Rig {
    pub control: ControlLoop,
    pub shared: Arc<Shared>,
    pub sim: SimSwitches,
    pub last: Option<Telemetry>,
    /// The instant of simulated time 0.
    origin: Instant,
    /// Ticks so far.
    ticks: u32,
}

/// What a test switches on the stepped simulator, and reads of it.
#[derive(Clone, Default)]
pub struct SimSwitches {
    /// Synthetic now, ns after the rig's origin.
    now_ns: Arc<AtomicU64>,
    silent: Arc<AtomicBool>,
    armed: Arc<AtomicBool>,
}

impl SimSwitches {
    /// Stops (false) or resumes (true) publishing state samples; the vehicle keeps moving.
    pub fn set_publishing(&self, on: bool) {
        self.silent.store(!on, Ordering::Relaxed);
    }

    /// Whether the simulated drives are enabled.
    pub fn armed(&self) -> bool {
        self.armed.load(Ordering::Relaxed)
    }
}

/// The embedded simulator's plant as a back end, stepped up to the rig's synthetic now
/// whenever the loop reads its state.
struct Stepped {
    plant: Plant,
    origin: Instant,
    switches: SimSwitches,
    torques: WheelTorques,
    /// The last sample published (what a latest-value slot keeps while the plant is silent).
    published: Option<StateSample>,
}

impl Backend for Stepped {
    fn name(&self) -> &'static str {
        "stepped-sim"
    }
    fn latest_state(&mut self) -> Option<StateSample> {
        let now_s = self.switches.now_ns.load(Ordering::Relaxed) as f64 * 1e-9;
        self.plant.run_until(now_s, self.switches.armed(), self.torques);
        if !self.switches.silent.load(Ordering::Relaxed) {
            let stamp = self.origin + Duration::from_secs_f64(self.plant.time_s());
            self.published = Some(StateSample { stamp, state: self.plant.state() });
        }
        self.published
    }
    fn command(&mut self, command: Command) {
        self.torques = command.torques;
    }
    fn arm(&mut self) -> Result<(), Fault> {
        self.switches.armed.store(true, Ordering::Relaxed);
        Ok(())
    }
    fn disarm(&mut self) {
        self.torques = WheelTorques { right: 0.0, left: 0.0 };
        self.switches.armed.store(false, Ordering::Relaxed);
    }
    fn fault(&self) -> Option<Fault> {
        None
    }
    fn reset(&mut self) {}
}

impl Rig {
    pub fn new() -> Rig {
        let plant = Plant::new(SimSettings {
            vehicle: Vehicle::PAPER,
            disturbance: Disturbance::constant([5.0, 5.0]),
            initial: State::default(),
            rate_hz: 1000.0,
            brake_time_constant_s: 0.2,
            wheel_friction: ugv_control::WheelFriction::NONE,
        });
        let origin = Instant::now();
        let sim = SimSwitches::default();
        let switches = sim.clone();
        let backend =
            Stepped { plant, origin, switches, torques: WheelTorques::default(), published: None };
        let shared = Shared::new();
        let control = ControlLoop::new(Box::new(backend), settings(), shared.clone(), origin);
        let mut rig = Rig { control, shared, sim, last: None, origin, ticks: 0 };
        // The plant's first state, as a simulator publishes it before the loop starts.
        rig.tick();
        rig
    }

    /// Synthetic now: the instant of the latest tick.
    pub fn now(&self) -> Instant {
        self.origin + Duration::from_secs_f64(f64::from(self.ticks) / settings().rate_hz)
    }

    /// One tick at the next period's instant; returns the tick's telemetry.
    pub fn tick(&mut self) -> Telemetry {
        self.ticks += 1;
        let now = self.now();
        self.sim.now_ns.store(now.duration_since(self.origin).as_nanos() as u64, Ordering::Relaxed);
        self.control.tick(now);
        while let Some(t) = self.shared.telemetry.pop() {
            self.last = Some(t);
        }
        self.last.expect("a tick publishes telemetry")
    }

    pub fn request(&mut self, make: fn(ugv_gateway::core::handoff::Reply) -> Request) -> Mode {
        let (tx, mut rx) = oneshot::channel();
        assert!(self.shared.inbox.push(make(tx)).is_ok());
        self.tick();
        rx.try_recv().expect("answered within the tick").expect("accepted").mode
    }

    pub fn submit_line(&mut self) {
        let req = TrajectoryRequest::Primitive(Primitive {
            shape: Shape::Line,
            speed_mps: Some(0.5),
            amplitude_radps: None,
            frequency_radps: None,
            radius_m: None,
            reading: None,
            duration_s: 60.0,
            start: None,
        });
        let plan = ugv_planner::plan(&req, Some(ugv_control::State::default()), &Bounds::default())
            .unwrap();
        let (reply, _answer) = oneshot::channel();
        let submit = Request::Submit { id: 1, plan: Arc::new(plan), queue: false, reply };
        assert!(self.shared.inbox.push(submit).is_ok());
    }
}

/// A back end that reports whatever the test last wrote, and keeps the last command.
#[derive(Default)]
pub struct Scripted {
    pub state: Arc<Lock<Option<StateSample>>>,
    pub command: Arc<Lock<Command>>,
}

impl Backend for Scripted {
    fn name(&self) -> &'static str {
        "scripted"
    }
    fn latest_state(&mut self) -> Option<StateSample> {
        *self.state.lock()
    }
    fn command(&mut self, command: Command) {
        *self.command.lock() = command;
    }
    fn arm(&mut self) -> Result<(), Fault> {
        Ok(())
    }
    fn disarm(&mut self) {}
    fn fault(&self) -> Option<Fault> {
        None
    }
    fn reset(&mut self) {}
}
