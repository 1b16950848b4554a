//! The embedded simulator back end: the plant of eq. (1) integrated in real time on its own
//! thread (RK4 at a fixed rate, default 1 kHz), under the newest wheel-torque command held
//! over each step, with a configurable true uncertainty (τd1, τd2), optionally stepping, and
//! the wheels' friction (Coulomb and viscous, [`WheelFriction`]).
//! Simulated time follows the wall clock: a thread woken late catches up step by step, and
//! each sample is stamped with the instant it describes, so dt from stamps is the plant's dt.
//!
//! The paper's lumped τd acts while the drives are enabled. A disarmed vehicle has no drive
//! torque and brakes to rest (v and ω decay with a time constant), as drives that idle with
//! their brakes on would: a rover that loses its inputs stops.
//!
//! State and commands cross threads through lock-free triple buffers (latest value wins).
//! The vehicle itself is [`Plant`], with no thread and no clock: tests step it on synthetic
//! time.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use triple_buffer::{Input, Output, triple_buffer};
use ugv_backend::{Backend, Command, Fault, StateSample};
use ugv_control::integrate::{Ode, rk4_step};
use ugv_control::plant::HeldInputs;
use ugv_control::{Disturbance, State, Vehicle, WheelFriction, WheelTorques};

/// Settings of the simulated vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSettings {
    /// The true vehicle (the controller may be configured with other nominal values).
    pub vehicle: Vehicle,
    /// The true uncertainty (τd1, τd2), N·m.
    pub disturbance: Disturbance,
    /// The wheels' true friction.
    pub wheel_friction: WheelFriction,
    /// Where the vehicle starts.
    pub initial: State,
    /// Integration and state-publication rate, Hz.
    pub rate_hz: f64,
    /// Time constant of the brakes of a disarmed vehicle, s.
    pub brake_time_constant_s: f64,
}

/// The longest stall the simulation replays step by step, s; past it, time skips ahead.
const MAX_CATCH_UP_S: f64 = 0.5;

/// Switches shared with the simulation thread.
#[derive(Debug, Default)]
struct Switches {
    armed: AtomicBool,
    publishing: AtomicBool,
    stop: AtomicBool,
}

/// A handle on the running simulation for tests and the operator: pause the state stream
/// (to exercise the gateway's watchdog) and read the ground truth.
#[derive(Debug, Clone)]
pub struct SimHandle {
    switches: Arc<Switches>,
}

impl SimHandle {
    /// Stops (false) or resumes (true) publishing state samples; the vehicle keeps moving.
    pub fn set_publishing(&self, on: bool) {
        self.switches.publishing.store(on, Ordering::Release);
    }

    /// Whether the simulated drives are enabled.
    pub fn armed(&self) -> bool {
        self.switches.armed.load(Ordering::Acquire)
    }
}

/// The simulated vehicle as a [`Backend`].
pub struct EmbeddedSim {
    state: Output<Option<StateSample>>,
    commands: Input<WheelTorques>,
    switches: Arc<Switches>,
    thread: Option<JoinHandle<()>>,
}

struct Braking {
    tau: f64,
}

/// The simulated vehicle, sans thread and clock: eq. (1) under a held command while armed,
/// braking to rest while not, one RK4 step of `1 / rate_hz` at a time.
#[derive(Debug, Clone)]
pub struct Plant {
    settings: SimSettings,
    y: [f64; 5],
    t: f64,
}

impl Plant {
    /// The vehicle of `settings` at its initial state, at time 0.
    pub fn new(settings: SimSettings) -> Self {
        Plant { settings, y: settings.initial.to_array(), t: 0.0 }
    }

    /// One step, with the drives enabled (`armed`, under `torques`) or braking.
    pub fn step(&mut self, armed: bool, torques: WheelTorques) {
        let dt = self.step_s();
        self.y = if armed {
            let tau = Vehicle::generalised_inputs(torques);
            let tau_d = self.settings.disturbance.at(self.t);
            rk4_step(
                &HeldInputs {
                    vehicle: self.settings.vehicle,
                    tau,
                    tau_d,
                    wheel_friction: self.settings.wheel_friction,
                },
                self.t,
                &self.y,
                dt,
            )
        } else {
            rk4_step(&Braking { tau: self.settings.brake_time_constant_s }, self.t, &self.y, dt)
        };
        self.t += dt;
    }

    /// Steps until the next step would pass `t_s`.
    pub fn run_until(&mut self, t_s: f64, armed: bool, torques: WheelTorques) {
        while self.t + self.step_s() <= t_s {
            self.step(armed, torques);
        }
    }

    /// The simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.t
    }

    /// The state now.
    pub fn state(&self) -> State {
        State::from_array(self.y)
    }

    fn step_s(&self) -> f64 {
        1.0 / self.settings.rate_hz
    }
}

impl Ode<5> for Braking {
    fn rate(&self, _t: f64, y: &[f64; 5]) -> [f64; 5] {
        let (s, c) = y[2].sin_cos();
        [y[3] * c, y[3] * s, y[4], -y[3] / self.tau, -y[4] / self.tau]
    }
}

impl EmbeddedSim {
    /// Starts the simulation thread.
    pub fn start(settings: SimSettings) -> (Self, SimHandle) {
        let (state_in, state_out) = triple_buffer(&None);
        let (cmd_in, cmd_out) = triple_buffer(&WheelTorques { right: 0.0, left: 0.0 });
        let switches = Arc::new(Switches::default());
        switches.publishing.store(true, Ordering::Release);
        let thread = {
            let switches = switches.clone();
            std::thread::Builder::new()
                .name("embedded-sim".into())
                .spawn(move || simulate(settings, state_in, cmd_out, &switches))
                .expect("spawning the simulator thread")
        };
        let handle = SimHandle { switches: switches.clone() };
        (EmbeddedSim { state: state_out, commands: cmd_in, switches, thread: Some(thread) }, handle)
    }
}

fn simulate(
    settings: SimSettings,
    mut state_in: Input<Option<StateSample>>,
    mut cmd_out: Output<WheelTorques>,
    switches: &Switches,
) {
    let dt = 1.0 / settings.rate_hz;
    // The wall instant of simulated time 0: the state at simulated time t is the vehicle's
    // state at `origin + t`, which is the stamp it is published with.
    let mut origin = Instant::now();
    let mut plant = Plant::new(settings);
    while !switches.stop.load(Ordering::Acquire) {
        ugv_backend::inject_panic("embedded-sim");
        let behind = origin.elapsed().as_secs_f64() - plant.time_s();
        if behind > MAX_CATCH_UP_S {
            // Stalled far too long (a debugger, a suspended process): resume from now
            // rather than replay the gap.
            origin += Duration::from_secs_f64(behind - dt);
        }
        // Catch up with the wall clock in fixed steps under the newest command: a thread
        // woken late still simulates every millisecond that passed.
        let armed = switches.armed.load(Ordering::Acquire);
        plant.run_until(origin.elapsed().as_secs_f64(), armed, *cmd_out.read());
        let stamp = origin + Duration::from_secs_f64(plant.time_s());
        if switches.publishing.load(Ordering::Acquire) {
            state_in.write(Some(StateSample { stamp, state: plant.state() }));
        }
        let next = stamp + Duration::from_secs_f64(dt);
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
}

impl Backend for EmbeddedSim {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn latest_state(&mut self) -> Option<StateSample> {
        *self.state.read()
    }

    fn command(&mut self, command: Command) {
        self.commands.write(command.torques);
    }

    fn arm(&mut self) -> Result<(), Fault> {
        self.switches.armed.store(true, Ordering::Release);
        Ok(())
    }

    fn disarm(&mut self) {
        self.commands.write(WheelTorques { right: 0.0, left: 0.0 });
        self.switches.armed.store(false, Ordering::Release);
    }

    fn fault(&self) -> Option<Fault> {
        None
    }

    fn reset(&mut self) {}
}

impl Drop for EmbeddedSim {
    fn drop(&mut self) {
        self.switches.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
