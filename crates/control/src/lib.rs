//! Control core of the UGV gateway: the dual-loop adaptive tracking controller of
//! Zhang et al., "Adaptive Asymptotic Tracking Control for the Dynamic Models of
//! Differential-Drive Unmanned Ground Vehicles Under Parametric Uncertainties"
//! (Drones 2026, 10, 465), with the signs restored in `docs/control.md`.
//!
//! The crate reads no clock and opens no socket: time and step sizes are arguments. It is
//! `#![no_std]` (math from `libm`, whose `sincos` is also faster here than std's `sin_cos`)
//! and allocates nothing, so the same law can run on a motor controller.
//!
//! Data flow of one control tick:
//! measured [`State`] + [`reference::Sample`] → [`kinematic`] loop (eqs. 4–6, vd, ωd) →
//! [`adaptive`] dynamic loop (eqs. 13, 28, 31 or Sontag's formula) → (τ1, τ2), which
//! [`Vehicle::wheel_torques`] splits into wheel torques. On a vehicle, [`sampled`] runs that
//! law once per state sample, stable at any sample period; [`stability`] checks a vehicle,
//! gains and state rate together, and [`tuning`] derives the gains from loop bandwidths.
#![no_std]

#[cfg(test)]
extern crate std;

pub mod adaptive;
pub mod closed_loop;
pub mod demand;
pub mod integrate;
pub mod kinematic;
pub mod lyapunov;
pub mod metrics;
pub mod plant;
pub mod reference;
pub mod sampled;
pub mod sampled_run;
pub mod simulate;
pub mod stability;
pub mod tuning;
pub mod vehicle;
pub mod wheel_friction;

pub use adaptive::{ControlLaw, FrictionGains, Gains, Law, Output};
pub use demand::DemandLimits;
pub use plant::{Disturbance, State};
pub use sampled::Controller;
pub use tuning::Tuning;
pub use vehicle::{ParamError, Vehicle, WheelTorques};
pub use wheel_friction::WheelFriction;
