//! Output profiles: how one tick's command becomes a MAVLink setpoint, and what each one
//! lets the gateway control.
//!
//! - `actuator`: SET_ACTUATOR_CONTROL_TARGET (#139), group 0, `controls[0]` = right and
//!   `controls[1]` = left wheel torque normalised by the configured maximum torque (±1). The
//!   gateway runs both loops (eqs. 6 and 21) and the adaptive friction estimate. Accepted by
//!   our sim rover, by custom firmware, and by PX4 before 1.14 in offboard mode (whose mixer
//!   must map those two group-0 channels to the wheels).
//! - `velocity-px4`: for PX4's differential (and Ackermann) rover, which ignores `yaw` and
//!   `yaw_rate` in offboard velocity control and steers towards the velocity's direction
//!   (PX4 user guide, "Offboard Mode (Generic/All Frames)", section MAVLink Offboard Control →
//!   Rover, main branch at PX4-Autopilot 01f63ca, v1.18). SET_POSITION_TARGET_LOCAL_NED (#84)
//!   in MAV_FRAME_BODY_NED with (`vx`, `vy`) = max(vd, 0)·(cos α, −sin α), α = ωd·h: the
//!   direction the rover should face `steering_horizon_s` = h from now. PX4's yaw controller
//!   turns at RO_YAW_P × α, so h = 1/RO_YAW_P gives ωd. Position, acceleration, yaw and yaw
//!   rate are masked. A rover that must turn on the spot (vd = 0) gets no direction, and
//!   reversing is not commanded: PX4 would turn round instead.
//! - `velocity-yaw-rate`: the same message with `vx` = vd and `yaw_rate` = −ωd (vy masked), for
//!   firmware that takes a yaw rate (PX4 mecanum rovers, multicopter-style offboard, custom
//!   firmware).
//!
//!   In both velocity profiles PX4 offboard closes its own speed and heading loops: the
//!   gateway runs only the kinematic loop of eq. (6); the torque law and its estimates idle.
//! - `velocity-ardupilot`: SET_ATTITUDE_TARGET (#82) with `thrust` = vd / cruise speed
//!   (ArduPilot Rover in Guided reads thrust as a fraction of its cruise speed) and
//!   `body_yaw_rate` = −ωd, attitude and roll/pitch rates ignored. Same split as PX4.
//!
//! Yaw rates are negated because MAVLink's body frame is FRD and the core's is FLU.

use mavlink::dialects::common::{
    AttitudeTargetTypemask, MavFrame, MavMessage, PositionTargetTypemask,
    SET_ACTUATOR_CONTROL_TARGET_DATA, SET_ATTITUDE_TARGET_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use std::f64::consts::FRAC_PI_2;

use ugv_backend::{Actuation, Command};

/// The message family the back end streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// Normalised wheel torques (SET_ACTUATOR_CONTROL_TARGET).
    Actuator,
    /// (vd, ωd) for PX4's differential rover: a velocity whose direction steers.
    VelocityPx4,
    /// (vd, ωd) as forward speed and yaw rate (SET_POSITION_TARGET_LOCAL_NED).
    VelocityYawRate,
    /// (vd, ωd) for ArduPilot Rover Guided (SET_ATTITUDE_TARGET).
    VelocityArdupilot,
}

/// Where setpoints go and how they are scaled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoints {
    /// The message family.
    pub profile: Profile,
    /// Torque that maps to ±1 in the actuator profile, N·m.
    pub max_wheel_torque_nm: f64,
    /// Speed that maps to thrust 1 in the ArduPilot profile (its WP_SPEED), m/s.
    pub cruise_speed_mps: f64,
    /// In `velocity-px4`, how far ahead the commanded direction points (1 / PX4's RO_YAW_P), s.
    pub steering_horizon_s: f64,
    /// The vehicle's system id.
    pub target_system: u8,
    /// The vehicle's component id (1 = autopilot).
    pub target_component: u8,
}

impl Profile {
    /// What the vehicle closes its loop on under this profile.
    pub fn actuation(self) -> Actuation {
        match self {
            Profile::Actuator => Actuation::WheelTorque,
            Profile::VelocityPx4 | Profile::VelocityYawRate | Profile::VelocityArdupilot => {
                Actuation::BodyVelocity
            }
        }
    }

    /// The config name (`actuator`, `velocity-px4`, `velocity-yaw-rate`,
    /// `velocity-ardupilot`).
    pub fn parse(name: &str) -> Option<Profile> {
        match name {
            "actuator" => Some(Profile::Actuator),
            "velocity-px4" => Some(Profile::VelocityPx4),
            "velocity-yaw-rate" => Some(Profile::VelocityYawRate),
            "velocity-ardupilot" => Some(Profile::VelocityArdupilot),
            _ => None,
        }
    }
}

/// The velocity type mask: use vx, vy, vz and the yaw rate only.
pub fn velocity_mask() -> PositionTargetTypemask {
    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
}

/// The steering-velocity type mask: vx, vy, vz only (yaw and yaw rate ignored, as PX4's
/// differential rover ignores them anyway).
pub fn steering_mask() -> PositionTargetTypemask {
    velocity_mask() | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
}

/// The thrust-and-yaw-rate type mask: attitude and roll/pitch rates ignored.
pub fn thrust_mask() -> AttitudeTargetTypemask {
    AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
        | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
        | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
}

fn unit(x: f64) -> f32 {
    if x.is_finite() { x.clamp(-1.0, 1.0) as f32 } else { 0.0 }
}

impl Setpoints {
    /// The setpoint message of `command` at `time_us` since our start.
    pub fn message(&self, command: &Command, time_us: u64) -> MavMessage {
        let (target_system, target_component) = (self.target_system, self.target_component);
        let time_boot_ms = (time_us / 1000) as u32;
        match self.profile {
            Profile::Actuator => {
                let mut controls = [0.0; 8];
                controls[0] = unit(command.torques.right / self.max_wheel_torque_nm);
                controls[1] = unit(command.torques.left / self.max_wheel_torque_nm);
                MavMessage::SET_ACTUATOR_CONTROL_TARGET(SET_ACTUATOR_CONTROL_TARGET_DATA {
                    time_usec: time_us,
                    controls,
                    group_mlx: 0,
                    target_system,
                    target_component,
                })
            }
            // PX4 offboard and ArduPilot take body velocities in BODY_NED (deprecated in the
            // XML for BODY_FRD, which neither accepts here).
            #[allow(deprecated)]
            Profile::VelocityPx4 => {
                let speed = if command.v_mps.is_finite() { command.v_mps.max(0.0) } else { 0.0 };
                let ahead = command.omega_radps * self.steering_horizon_s;
                let ahead =
                    if ahead.is_finite() { ahead.clamp(-FRAC_PI_2, FRAC_PI_2) } else { 0.0 };
                MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                    time_boot_ms,
                    vx: (speed * ahead.cos()) as f32,
                    vy: (-speed * ahead.sin()) as f32,
                    type_mask: steering_mask(),
                    target_system,
                    target_component,
                    coordinate_frame: MavFrame::MAV_FRAME_BODY_NED,
                    ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
                })
            }
            #[allow(deprecated)]
            Profile::VelocityYawRate => {
                MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                    time_boot_ms,
                    vx: command.v_mps as f32,
                    yaw_rate: -command.omega_radps as f32,
                    type_mask: velocity_mask(),
                    target_system,
                    target_component,
                    coordinate_frame: MavFrame::MAV_FRAME_BODY_NED,
                    ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
                })
            }
            Profile::VelocityArdupilot => {
                MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                    time_boot_ms,
                    q: [1.0, 0.0, 0.0, 0.0],
                    body_roll_rate: 0.0,
                    body_pitch_rate: 0.0,
                    body_yaw_rate: -command.omega_radps as f32,
                    thrust: unit(command.v_mps / self.cruise_speed_mps),
                    target_system,
                    target_component,
                    type_mask: thrust_mask(),
                    ..SET_ATTITUDE_TARGET_DATA::DEFAULT
                })
            }
        }
    }
}

/// What a vehicle reads back from a setpoint: normalised wheel torques or (v, ω) in FLU.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received {
    /// Right and left, each in [−1, 1].
    Torques([f64; 2]),
    /// Forward speed, m/s, and counter-clockwise yaw rate, rad/s.
    Velocity {
        /// Forward speed, m/s.
        v_mps: f64,
        /// Yaw rate, rad/s.
        omega_radps: f64,
    },
}

/// How a vehicle reads setpoints (the sim rover's settings).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Speed of ArduPilot's thrust 1, m/s.
    pub cruise_speed_mps: f64,
    /// PX4's RO_YAW_P: a differential rover turns at this × the angle to the commanded
    /// direction, 1/s.
    pub yaw_p_per_s: f64,
}

/// Decodes a setpoint as a vehicle would (the sim rover and the tests): a velocity with
/// its yaw rate masked steers as PX4's differential rover does. Other messages give `None`.
#[allow(deprecated)] // BODY_NED, as above
pub fn received(msg: &MavMessage, reading: Reading) -> Option<Received> {
    let steering = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    match msg {
        MavMessage::SET_ACTUATOR_CONTROL_TARGET(m) if m.group_mlx == 0 => {
            Some(Received::Torques([f64::from(m.controls[0]), f64::from(m.controls[1])]))
        }
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(m)
            if m.coordinate_frame == MavFrame::MAV_FRAME_BODY_NED
                && m.type_mask.contains(steering) =>
        {
            let (vx, vy) = (f64::from(m.vx), f64::from(m.vy));
            let ahead = if vx == 0.0 && vy == 0.0 { 0.0 } else { (-vy).atan2(vx) };
            Some(Received::Velocity {
                v_mps: vx.hypot(vy),
                omega_radps: reading.yaw_p_per_s * ahead,
            })
        }
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(m)
            if m.coordinate_frame == MavFrame::MAV_FRAME_BODY_NED =>
        {
            Some(Received::Velocity { v_mps: f64::from(m.vx), omega_radps: -f64::from(m.yaw_rate) })
        }
        MavMessage::SET_ATTITUDE_TARGET(m) => Some(Received::Velocity {
            v_mps: f64::from(m.thrust) * reading.cruise_speed_mps,
            omega_radps: -f64::from(m.body_yaw_rate),
        }),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ugv_control::WheelTorques;

    fn setpoints(profile: Profile) -> Setpoints {
        Setpoints {
            profile,
            max_wheel_torque_nm: 50.0,
            cruise_speed_mps: 2.0,
            steering_horizon_s: 0.5,
            target_system: 1,
            target_component: 1,
        }
    }

    #[test]
    fn torques_are_normalised_and_clamped() {
        let c = Command::torque(WheelTorques { right: 25.0, left: -80.0 });
        let m = setpoints(Profile::Actuator).message(&c, 1234);
        assert_eq!(received(&m, READING), Some(Received::Torques([0.5, -1.0])));
        let MavMessage::SET_ACTUATOR_CONTROL_TARGET(d) = m else { panic!("{m:?}") };
        assert_eq!((d.time_usec, d.target_system), (1234, 1));
    }

    /// A vehicle whose yaw P gain matches the 0.5 s steering horizon.
    const READING: Reading = Reading { cruise_speed_mps: 2.0, yaw_p_per_s: 2.0 };

    #[test]
    fn px4_rovers_get_a_velocity_pointing_where_to_face_half_a_second_ahead() {
        let c = Command { v_mps: 0.8, omega_radps: 0.3, ..Command::STOP };
        let m = setpoints(Profile::VelocityPx4).message(&c, 0);
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = &m else { panic!("{m:?}") };
        assert_eq!(d.type_mask, steering_mask(), "yaw and yaw rate masked: PX4 ignores them");
        // 0.3 rad/s for 0.5 s: 0.15 rad to the left, which is −y in the FRD body frame.
        assert!((f64::from(d.vx) - 0.8 * 0.15f64.cos()).abs() < 1e-6);
        assert!((f64::from(d.vy) + 0.8 * 0.15f64.sin()).abs() < 1e-6);
        let Some(Received::Velocity { v_mps, omega_radps }) = received(&m, READING) else {
            panic!("{m:?}")
        };
        assert!(
            (v_mps - 0.8).abs() < 1e-6 && (omega_radps - 0.3).abs() < 1e-6,
            "{v_mps} {omega_radps}"
        );
        // No reversing (PX4 would turn round), no direction at rest, a bounded angle.
        for (v, w) in [(-0.5, 0.2), (0.0, 1.0), (f64::NAN, 0.0)] {
            let m = setpoints(Profile::VelocityPx4)
                .message(&Command { v_mps: v, omega_radps: w, ..Command::STOP }, 0);
            let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = &m else { panic!() };
            assert_eq!((d.vx, d.vy), (0.0, -0.0), "vd = {v}");
        }
        let sharp = Command { v_mps: 1.0, omega_radps: 10.0, ..Command::STOP };
        let m = setpoints(Profile::VelocityPx4).message(&sharp, 0);
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = &m else { panic!() };
        assert!(d.vx.abs() < 1e-6 && (d.vy + 1.0).abs() < 1e-6, "at most a right angle");
    }

    #[test]
    fn yaw_rate_profiles_send_vd_and_the_frd_yaw_rate() {
        let c = Command { v_mps: 0.8, omega_radps: 0.3, ..Command::STOP };
        let px4 = setpoints(Profile::VelocityYawRate).message(&c, 0);
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = &px4 else { panic!("{px4:?}") };
        assert!((d.yaw_rate + 0.3).abs() < 1e-6, "left turn is negative about down");
        assert_eq!(d.type_mask.bits(), 0b0000_0101_1100_0111);
        let ardu = setpoints(Profile::VelocityArdupilot).message(&c, 0);
        let MavMessage::SET_ATTITUDE_TARGET(a) = &ardu else { panic!("{ardu:?}") };
        assert!((a.thrust - 0.4).abs() < 1e-6, "0.8 m/s of a 2 m/s cruise speed");
        for m in [px4, ardu] {
            let Some(Received::Velocity { v_mps, omega_radps }) = received(&m, READING) else {
                panic!("{m:?}")
            };
            assert!((v_mps - 0.8).abs() < 1e-6 && (omega_radps - 0.3).abs() < 1e-6);
        }
    }

    #[test]
    fn profiles_parse_by_name_and_say_what_they_control() {
        assert_eq!(
            Profile::parse("actuator").map(Profile::actuation),
            Some(Actuation::WheelTorque)
        );
        assert_eq!(
            Profile::parse("velocity-px4").map(Profile::actuation),
            Some(Actuation::BodyVelocity)
        );
        assert_eq!(Profile::parse("velocity-ardupilot"), Some(Profile::VelocityArdupilot));
        assert_eq!(Profile::parse("velocity-yaw-rate"), Some(Profile::VelocityYawRate));
        assert_eq!(Profile::parse("torque"), None);
    }
}
