//! The one place where MAVLink's frames meet the core's: MAVLink is local NED (x north,
//! y east, z down) with FRD bodies (forward, right, down) and yaw ψ clockwise from north;
//! the core's state ζ = (x, y, θ, v, ω) of eq. (1) is ENU (x east, y north) with an FLU body
//! and θ counter-clockwise from east. So x_enu = y_ned, y_enu = x_ned, θ = π/2 − ψ and a
//! yaw rate ω about up is −r about down. Nothing else in the workspace converts frames.

use mavlink::dialects::common::{ATTITUDE_DATA, LOCAL_POSITION_NED_DATA, MavFrame, ODOMETRY_DATA};
use ugv_control::State;

use core::f64::consts::{FRAC_PI_2, PI};

/// A message whose frames or values we cannot use.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// ODOMETRY in a frame we do not convert.
    #[error(
        "ODOMETRY in frame {frame:?} / child frame {child:?}: expected LOCAL_NED or LOCAL_FRD with BODY_FRD, BODY_NED or LOCAL_NED velocities"
    )]
    UnsupportedFrame {
        /// `frame_id`.
        frame: MavFrame,
        /// `child_frame_id`.
        child: MavFrame,
    },
    /// NaN or infinity in a field.
    #[error("a non-finite value in the vehicle state")]
    NotFinite,
    /// A value no ground vehicle reports (beyond the `MAX_PLAUSIBLE_*` bounds).
    #[error("a physically implausible value in the vehicle state")]
    Implausible,
}

/// Fastest |v| an autopilot may report for a ground vehicle, m/s.
pub const MAX_PLAUSIBLE_SPEED_MPS: f64 = 100.0;
/// Fastest |ω|, rad/s.
pub const MAX_PLAUSIBLE_YAW_RATE_RADPS: f64 = 100.0;
/// Farthest |x|, |y| from the local origin, m.
pub const MAX_PLAUSIBLE_POSITION_M: f64 = 1e7;

/// Wraps an angle into (−π, π].
pub fn wrap(angle: f64) -> f64 {
    let a = (angle + PI).rem_euclid(2.0 * PI) - PI;
    if a <= -PI { a + 2.0 * PI } else { a }
}

/// NED yaw ψ (clockwise from north) → ENU heading θ (counter-clockwise from east).
pub fn heading_from_yaw(yaw_ned: f64) -> f64 {
    wrap(FRAC_PI_2 - yaw_ned)
}

/// ENU heading θ → NED yaw ψ (the same map: it is its own inverse).
pub fn yaw_from_heading(theta_enu: f64) -> f64 {
    wrap(FRAC_PI_2 - theta_enu)
}

/// NED (north, east) → ENU (east, north).
pub fn enu_from_ned(north: f64, east: f64) -> (f64, f64) {
    (east, north)
}

/// ENU (east, north) → NED (north, east).
pub fn ned_from_enu(east: f64, north: f64) -> (f64, f64) {
    (north, east)
}

/// Yaw of a MAVLink quaternion [w, x, y, z] (body FRD → local NED), rad.
pub fn yaw_from_quaternion(q: [f32; 4]) -> f64 {
    let [w, x, y, z] = q.map(f64::from);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// The level quaternion [w, x, y, z] with yaw ψ.
pub fn quaternion_from_yaw(yaw_ned: f64) -> [f32; 4] {
    let (s, c) = (yaw_ned / 2.0).sin_cos();
    [c as f32, 0.0, 0.0, s as f32]
}

/// `s` unless a field is non-finite or beyond what a ground vehicle can report.
fn plausible(s: State) -> Result<State, FrameError> {
    if !s.is_finite() {
        Err(FrameError::NotFinite)
    } else if s.v.abs() > MAX_PLAUSIBLE_SPEED_MPS
        || s.omega.abs() > MAX_PLAUSIBLE_YAW_RATE_RADPS
        || s.x.abs().max(s.y.abs()) > MAX_PLAUSIBLE_POSITION_M
    {
        Err(FrameError::Implausible)
    } else {
        Ok(s)
    }
}

/// The core's state from ODOMETRY (#331). Pose in LOCAL_NED or LOCAL_FRD; velocity in the
/// body (BODY_FRD, BODY_NED = body-aligned) or in the local frame (projected on the heading).
pub fn state_from_odometry(o: &ODOMETRY_DATA) -> Result<State, FrameError> {
    use MavFrame::*;
    if !matches!(o.frame_id, MAV_FRAME_LOCAL_NED | MAV_FRAME_LOCAL_FRD) {
        return Err(FrameError::UnsupportedFrame { frame: o.frame_id, child: o.child_frame_id });
    }
    let yaw = yaw_from_quaternion(o.q);
    // BODY_NED is deprecated for BODY_FRD, but PX4 and ArduPilot still send and take it.
    #[allow(deprecated)]
    let v = match o.child_frame_id {
        MAV_FRAME_BODY_FRD | MAV_FRAME_BODY_NED => f64::from(o.vx),
        MAV_FRAME_LOCAL_NED | MAV_FRAME_LOCAL_FRD => {
            f64::from(o.vx) * yaw.cos() + f64::from(o.vy) * yaw.sin()
        }
        child => return Err(FrameError::UnsupportedFrame { frame: o.frame_id, child }),
    };
    let (x, y) = enu_from_ned(f64::from(o.x), f64::from(o.y));
    plausible(State { x, y, theta: heading_from_yaw(yaw), v, omega: -f64::from(o.yawspeed) })
}

/// The core's state from LOCAL_POSITION_NED (pose, NED velocity) and ATTITUDE (yaw, rates).
pub fn state_from_position_attitude(
    p: &LOCAL_POSITION_NED_DATA,
    a: &ATTITUDE_DATA,
) -> Result<State, FrameError> {
    let yaw = f64::from(a.yaw);
    let (x, y) = enu_from_ned(f64::from(p.x), f64::from(p.y));
    let v = f64::from(p.vx) * yaw.cos() + f64::from(p.vy) * yaw.sin();
    plausible(State { x, y, theta: heading_from_yaw(yaw), v, omega: -f64::from(a.yawspeed) })
}

/// ODOMETRY of a state: LOCAL_NED pose, BODY_FRD velocities, unknown covariances (NaN).
pub fn odometry_from_state(s: &State, time_usec: u64) -> ODOMETRY_DATA {
    let (north, east) = ned_from_enu(s.x, s.y);
    ODOMETRY_DATA {
        time_usec,
        x: north as f32,
        y: east as f32,
        z: 0.0,
        q: quaternion_from_yaw(yaw_from_heading(s.theta)),
        vx: s.v as f32,
        vy: 0.0,
        vz: 0.0,
        rollspeed: 0.0,
        pitchspeed: 0.0,
        yawspeed: -s.omega as f32,
        pose_covariance: [f32::NAN; 21],
        velocity_covariance: [f32::NAN; 21],
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        ..ODOMETRY_DATA::DEFAULT
    }
}

/// LOCAL_POSITION_NED and ATTITUDE of a state.
pub fn position_attitude_from_state(
    s: &State,
    time_boot_ms: u32,
) -> (LOCAL_POSITION_NED_DATA, ATTITUDE_DATA) {
    let (north, east) = ned_from_enu(s.x, s.y);
    let yaw = yaw_from_heading(s.theta);
    let p = LOCAL_POSITION_NED_DATA {
        time_boot_ms,
        x: north as f32,
        y: east as f32,
        z: 0.0,
        vx: (s.v * yaw.cos()) as f32,
        vy: (s.v * yaw.sin()) as f32,
        vz: 0.0,
    };
    let a = ATTITUDE_DATA {
        time_boot_ms,
        roll: 0.0,
        pitch: 0.0,
        yaw: yaw as f32,
        rollspeed: 0.0,
        pitchspeed: 0.0,
        yawspeed: -s.omega as f32,
    };
    (p, a)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol || (wrap(a - b)).abs() <= tol
    }

    #[test]
    fn a_rover_heading_north_at_one_metre_east() {
        // ENU: 1 m east, 2 m north, heading north, moving forward, turning left.
        let s = State { x: 1.0, y: 2.0, theta: FRAC_PI_2, v: 0.5, omega: 0.2 };
        let o = odometry_from_state(&s, 0);
        assert_eq!((o.x, o.y), (2.0, 1.0), "NED: 2 m north, 1 m east");
        assert!(yaw_from_quaternion(o.q).abs() < 1e-6, "yaw 0 = facing north");
        assert!((o.yawspeed + 0.2).abs() < 1e-6, "turning left is negative about down");
        let (p, a) = position_attitude_from_state(&s, 0);
        assert!((p.vx - 0.5).abs() < 1e-6 && p.vy.abs() < 1e-6, "moving north");
        assert!(a.yaw.abs() < 1e-6);
    }

    #[test]
    fn east_in_enu_is_yaw_ninety_degrees_in_ned() {
        assert!(close(yaw_from_heading(0.0), FRAC_PI_2, 1e-12));
        assert!(close(heading_from_yaw(FRAC_PI_2), 0.0, 1e-12));
        assert!(close(heading_from_yaw(PI), -FRAC_PI_2, 1e-12), "south");
    }

    #[test]
    fn both_ways_round_trip_over_many_states() {
        for i in 0..500 {
            let f = f64::from(i);
            let s = State {
                x: (f * 0.37).sin() * 50.0,
                y: (f * 0.11).cos() * 30.0,
                theta: wrap(f * 0.7),
                v: (f * 0.3).sin(),
                omega: (f * 0.9).cos(),
            };
            let back = state_from_odometry(&odometry_from_state(&s, 0)).expect("our own frames");
            let (p, a) = position_attitude_from_state(&s, 0);
            let back2 = state_from_position_attitude(&p, &a).expect("finite");
            for b in [back, back2] {
                assert!(close(b.x, s.x, 1e-5) && close(b.y, s.y, 1e-5), "{s:?} → {b:?}");
                assert!(close(b.theta, s.theta, 1e-6), "{s:?} → {b:?}");
                assert!(close(b.v, s.v, 1e-6) && close(b.omega, s.omega, 1e-6), "{s:?} → {b:?}");
            }
            let (n, e) = ned_from_enu(s.x, s.y);
            assert_eq!(enu_from_ned(n, e), (s.x, s.y));
            assert!(close(heading_from_yaw(yaw_from_heading(s.theta)), s.theta, 1e-12));
        }
    }

    #[test]
    fn local_frame_velocities_are_projected_on_the_heading() {
        let mut o = odometry_from_state(&State { theta: 0.0, ..State::default() }, 0);
        // Facing east (ψ = 90°), moving east at 1 m/s in NED.
        (o.vx, o.vy, o.child_frame_id) = (0.0, 1.0, MavFrame::MAV_FRAME_LOCAL_NED);
        let s = state_from_odometry(&o).expect("supported");
        assert!((s.v - 1.0).abs() < 1e-6);
    }

    #[test]
    fn unsupported_frames_and_nan_are_refused() {
        let mut o = odometry_from_state(&State::default(), 0);
        o.frame_id = MavFrame::MAV_FRAME_GLOBAL;
        assert!(matches!(state_from_odometry(&o), Err(FrameError::UnsupportedFrame { .. })));
        let mut o = odometry_from_state(&State::default(), 0);
        o.x = f32::NAN;
        assert_eq!(state_from_odometry(&o), Err(FrameError::NotFinite));
        let mut o = odometry_from_state(&State::default(), 0);
        o.vx = 1e6;
        assert_eq!(state_from_odometry(&o), Err(FrameError::Implausible));
        let mut o = odometry_from_state(&State::default(), 0);
        o.yawspeed = -150.0;
        assert_eq!(state_from_odometry(&o), Err(FrameError::Implausible));
    }
}
