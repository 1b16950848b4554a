//! The kinematic loop's demands keep to the path's limits, on a synthetic clock: the control
//! loop ticked by hand at 100 Hz over a scripted back end whose state is eq. (1) for a rover
//! of real proportions (16 kg, J 0.7 kg·m², 8 N·m motors). The issue's case: at rest facing
//! east, a path to a point 1 m to its north with `max_angular_rate_radps` 1.5. Eq. (6) alone
//! asks for k2 = 6 rad/s at the start, past the envelope's 3 rad/s.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod support;

use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::oneshot;
use ugv_backend::StateSample;
use ugv_control::integrate::rk4_step;
use ugv_control::plant::HeldInputs;
use ugv_control::{ControlLaw, Law, State, Tuning, Vehicle};
use ugv_gateway::core::handoff::{Request, Shared};
use ugv_gateway::core::runtime::{ControlLoop, Settings};
use ugv_gateway::core::supervisor::Mode;
use ugv_planner::{Bounds, TrajectoryRequest};

const ROVER: Vehicle =
    Vehicle { mass_kg: 16.0, inertia_kg_m2: 0.7, wheel_radius_m: 0.127, half_wheelbase_m: 0.25 };
const PERIOD: Duration = Duration::from_millis(10);

fn settings() -> Settings {
    let tuning = Tuning {
        kinematic_bandwidth_radps: 3.0,
        design_speed_mps: 1.0,
        velocity_bandwidth_radps: 20.0,
        estimator_time_constant_s: 0.25,
    };
    Settings {
        rate_hz: 100.0,
        law: ControlLaw::new(ROVER, tuning.gains(&ROVER), Law::ImprovedIi).unwrap(),
        initial_estimate: [0.0, 0.0],
        estimate_bound_nm: [200.0, 50.0],
        max_wheel_torque_nm: 8.0,
        ..support::settings()
    }
}

/// What a run did.
struct Run {
    /// The largest |ω| the rover reached and the largest |ωd| asked for, rad/s.
    max_omega: f64,
    max_demand: f64,
    /// Its last mode, and where it ended.
    mode: Mode,
    end: State,
}

fn drive_sideways() -> Run {
    let backend = support::Scripted::default();
    let (state_slot, command) = (backend.state.clone(), backend.command.clone());
    let shared = Shared::new();
    let t0 = Instant::now();
    let mut control = ControlLoop::new(Box::new(backend), settings(), shared.clone(), t0);
    let mut state = State::default();
    let mut mode = Mode::Disarmed;
    let (mut max_omega, mut max_demand) = (0.0f64, 0.0f64);
    for k in 0..600u32 {
        let at = t0 + PERIOD * k;
        *state_slot.lock() = Some(StateSample { stamp: at, state });
        match k {
            1 => {
                let (tx, _) = oneshot::channel();
                assert!(shared.inbox.push(Request::Arm(tx)).is_ok());
            }
            2 => {
                let request: TrajectoryRequest = serde_json::from_str(
                    r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 0, "y_m": 1}],
                        "limits": {"max_angular_rate_radps": 1.5}}"#,
                )
                .unwrap();
                let plan = ugv_planner::plan(&request, Some(state), &Bounds::default()).unwrap();
                let (reply, _) = oneshot::channel();
                let submit = Request::Submit { id: 1, plan: Arc::new(plan), queue: false, reply };
                assert!(shared.inbox.push(submit).is_ok());
            }
            _ => {}
        }
        control.tick(at);
        while let Some(t) = shared.transitions.pop() {
            mode = t.to;
        }
        let torques = command.lock().torques;
        let held = HeldInputs {
            vehicle: ROVER,
            tau: Vehicle::generalised_inputs(torques),
            tau_d: [0.0, 0.0],
            wheel_friction: ugv_control::WheelFriction::NONE,
        };
        let mut y = state.to_array();
        for _ in 0..10 {
            y = rk4_step(&held, 0.0, &y, 1e-3);
        }
        state = State::from_array(y);
        max_omega = max_omega.max(state.omega.abs());
        while let Some(t) = shared.telemetry.pop() {
            max_demand = max_demand.max(t.output.kinematic.omega_d.abs());
        }
    }
    Run { max_omega, max_demand, mode, end: state }
}

#[test]
fn a_path_that_starts_across_the_rover_turns_it_within_the_paths_yaw_rate() {
    let run = drive_sideways();
    // The demand passes the path's limit by at most its headroom (10 %); the rover by a
    // transient of the dynamic loop more, far from the 6 rad/s of eq. (6) alone.
    assert!(run.max_demand <= 1.5 * 1.1 + 1e-9, "|ωd| reached {} rad/s", run.max_demand);
    assert!(run.max_demand > 1.5, "the demand was shaped, not removed: {}", run.max_demand);
    assert!(run.max_omega < 1.9, "|ω| reached {} rad/s", run.max_omega);
    assert_eq!(run.mode, Mode::Finished);
    // A unicycle at rest cannot close a lateral error: the turn leaves a few cm of it.
    assert!(run.end.x.hypot(run.end.y - 1.0) < 0.1, "ended at {:?}", run.end);
}
