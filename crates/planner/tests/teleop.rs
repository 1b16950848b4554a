//! The teleoperation stream: rate-limited towards the newest setpoint, a controlled stop
//! past the deadline, and bad setpoints rejected without effect.

#![allow(clippy::unwrap_used)] // tests fail loudly

use ugv_control::reference::Pose;
use ugv_planner::{Teleop, TeleopLimits, TeleopSetpoint};

const DT: f64 = 0.002;

fn sp(v: f64, w: f64) -> TeleopSetpoint {
    TeleopSetpoint { v_mps: v, omega_radps: w }
}

#[test]
fn follows_setpoints_within_the_rate_limits_and_stops_past_the_deadline() {
    let limits = TeleopLimits::default();
    let mut t = Teleop::new(Pose::default(), 0.0, limits);
    let mut previous = t.sample();
    let mut last_setpoint_tick = 0;
    // 20 Hz setpoints for 3 s, then silence.
    for tick in 0..5000 {
        let now = tick as f64 * DT;
        if now < 3.0 && tick % 25 == 0 {
            t.setpoint(now, sp(0.8, 0.4)).unwrap();
            last_setpoint_tick = tick;
        }
        t.advance(DT);
        let s = t.sample();
        let dv = (s.inputs.v - previous.inputs.v) / DT;
        let dw = (s.inputs.omega - previous.inputs.omega) / DT;
        assert!(dv.abs() <= limits.max_accel_mps2 + 1e-9, "tick {tick}: v̇ = {dv}");
        assert!(dw.abs() <= limits.max_angular_accel_radps2 + 1e-9, "tick {tick}: ω̇ = {dw}");
        assert!((s.inputs.dv - dv).abs() < 1e-9, "reported v̇r is the applied rate");
        if (2.5..3.0).contains(&now) {
            assert!((s.inputs.v - 0.8).abs() < 1e-12 && (s.inputs.omega - 0.4).abs() < 1e-12);
        }
        previous = s;
    }
    let deadline = last_setpoint_tick as f64 * DT + limits.deadline_s;
    assert!(t.expired() && t.stopped(), "at rest after the deadline");
    // It holds still once stopped.
    let rest = t.sample().pose;
    for _ in 0..500 {
        t.advance(DT);
    }
    assert_eq!(t.sample().pose, rest);
    assert!(t.time() > deadline + 0.8 / limits.max_accel_mps2);
}

#[test]
fn the_stop_takes_exactly_as_long_as_the_deceleration_limit_allows() {
    let limits = TeleopLimits::default();
    let mut t = Teleop::new(Pose::default(), 0.0, limits);
    t.setpoint(0.0, sp(1.0, 0.0)).unwrap();
    let mut stopped_at = None;
    for tick in 1..3000 {
        t.advance(DT);
        if t.sample().inputs.v == 0.0 && tick > 10 && stopped_at.is_none() {
            stopped_at = Some(tick as f64 * DT);
        }
    }
    // Full speed is reached at 2 s, the deadline passes at 0.5 s: it decelerates from the
    // speed reached then (0.25 m/s) at 0.5 m/s², stopping 0.5 s later.
    let stop = stopped_at.unwrap();
    assert!((stop - 1.0).abs() < 2.0 * DT, "stopped at {stop} s");
}

#[test]
fn bad_or_excessive_setpoints() {
    let limits = TeleopLimits::default();
    let mut t = Teleop::new(Pose::default(), 0.0, limits);
    let err = t.setpoint(0.0, sp(f64::NAN, 0.0)).unwrap_err();
    assert_eq!(err.field, "v_mps");
    let err = t.setpoint(0.0, sp(0.1, f64::INFINITY)).unwrap_err();
    assert_eq!(err.field, "omega_radps");
    for _ in 0..100 {
        t.advance(DT);
    }
    assert_eq!(t.sample().inputs.v, 0.0, "a rejected setpoint changes nothing");
    t.setpoint(0.2, sp(50.0, -50.0)).unwrap();
    for _ in 0..2000 {
        t.advance(DT);
        if t.expired() {
            break;
        }
    }
    let s = t.sample().inputs;
    assert!(s.v <= limits.max_speed_mps && s.omega >= -limits.max_angular_rate_radps);
    let bad = TeleopLimits { deadline_s: 0.0, ..limits };
    assert_eq!(bad.validate().unwrap_err().field, "deadline_s");
}
