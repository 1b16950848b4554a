//! An in-process control loop, ticked by the test: over the embedded simulator, or over a
//! scripted back end whose state the test writes.
#![allow(dead_code)] // each test file uses a subset

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::oneshot;
use ugv_backend::{Backend, Command, Fault, StateSample};
use ugv_control::{ControlLaw, Disturbance, Gains, Law, State, Vehicle};
use ugv_embedded_sim::{EmbeddedSim, SimHandle, SimSettings};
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
    pub sim: SimHandle,
    pub last: Option<Telemetry>,
}

impl Rig {
    pub fn new() -> Rig {
        let (backend, sim) = EmbeddedSim::start(SimSettings {
            vehicle: Vehicle::PAPER,
            disturbance: Disturbance::constant([5.0, 5.0]),
            initial: State::default(),
            rate_hz: 1000.0,
            brake_time_constant_s: 0.2,
        });
        let shared = Shared::new();
        let control =
            ControlLoop::new(Box::new(backend), settings(), shared.clone(), Instant::now());
        // Let the simulator publish its first state.
        std::thread::sleep(Duration::from_millis(20));
        Rig { control, shared, sim, last: None }
    }

    /// One tick now, then a pause of one period; returns the tick's telemetry.
    pub fn tick(&mut self) -> Telemetry {
        self.control.tick(Instant::now());
        while let Some(t) = self.shared.telemetry.pop() {
            self.last = Some(t);
        }
        std::thread::sleep(Duration::from_millis(2));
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
    pub state: Arc<Mutex<Option<StateSample>>>,
    pub command: Arc<Mutex<Command>>,
}

impl Backend for Scripted {
    fn name(&self) -> &'static str {
        "scripted"
    }
    fn latest_state(&mut self) -> Option<StateSample> {
        *self.state.lock().unwrap()
    }
    fn command(&mut self, command: Command) {
        *self.command.lock().unwrap() = command;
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
