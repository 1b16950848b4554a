//! The trajectory planner: what users send (waypoint paths, timed pose lists, the paper's
//! analytic primitives, raw unicycle inputs, a live teleoperation stream) becomes a
//! reference of the unicycle reference system, eq. (3) — pose (xr, yr, θr) and inputs
//! vr, ωr, v̇r, ω̇r at any instant — that the dual-loop controller can track. No I/O.
//!
//! Entry points: [`plan()`] for a [`TrajectoryRequest`], [`Teleop`] for a setpoint stream.

pub mod envelope;
pub mod error;
pub mod inputs;
pub mod path;
pub mod plan;
pub mod request;
pub mod spline;
pub mod teleop;

pub use envelope::Envelope;
pub use error::{ErrorKind, PlanError};
pub use plan::{Plan, plan};
pub use request::{Bounds, Limits, TrajectoryRequest, Waypoint, WaypointPath};
pub use teleop::{Teleop, TeleopLimits, TeleopSetpoint};
