//! Output profiles: how one tick's command becomes a MAVLink setpoint, and what each one
//! lets the gateway control.
//!
//! - `actuator`: SET_ACTUATOR_CONTROL_TARGET (#139), group 0, `controls[0]` = right and
//!   `controls[1]` = left wheel torque normalised by the configured maximum torque (±1). The
//!   gateway runs both loops (eqs. 6 and 21) and the adaptive friction estimate. Accepted by
//!   our sim rover, by custom firmware, and by PX4 before 1.14 in offboard mode (whose mixer
//!   must map those two group-0 channels to the wheels).
//! - `velocity-px4`: SET_POSITION_TARGET_LOCAL_NED (#84) in MAV_FRAME_BODY_NED with only
//!   `vx` = vd and `yaw_rate` = −ωd used (type mask ignores position, acceleration, yaw). PX4
//!   offboard closes its own speed and yaw-rate loops: the gateway runs only the kinematic
//!   loop of eq. (6); the torque law and its estimates are idle.
//! - `velocity-ardupilot`: SET_ATTITUDE_TARGET (#82) with `thrust` = vd / cruise speed
//!   (ArduPilot Rover in Guided reads thrust as a fraction of its cruise speed) and
//!   `body_yaw_rate` = −ωd, attitude and roll/pitch rates ignored. Same split as PX4.
//!
//! Yaw rates are negated because MAVLink's body frame is FRD and the core's is FLU.

use mavlink::dialects::common::{
    AttitudeTargetTypemask, MavFrame, MavMessage, PositionTargetTypemask,
    SET_ACTUATOR_CONTROL_TARGET_DATA, SET_ATTITUDE_TARGET_DATA, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use ugv_backend::{Actuation, Command};

/// The message family the back end streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// Normalised wheel torques (SET_ACTUATOR_CONTROL_TARGET).
    Actuator,
    /// (vd, ωd) for PX4 offboard (SET_POSITION_TARGET_LOCAL_NED).
    VelocityPx4,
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
            Profile::VelocityPx4 | Profile::VelocityArdupilot => Actuation::BodyVelocity,
        }
    }

    /// The config name (`actuator`, `velocity-px4`, `velocity-ardupilot`).
    pub fn parse(name: &str) -> Option<Profile> {
        match name {
            "actuator" => Some(Profile::Actuator),
            "velocity-px4" => Some(Profile::VelocityPx4),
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

/// Decodes a setpoint as a vehicle would (the sim rover and the tests); `cruise_speed_mps`
/// scales ArduPilot's thrust. Other messages give `None`.
#[allow(deprecated)] // BODY_NED, as above
pub fn received(msg: &MavMessage, cruise_speed_mps: f64) -> Option<Received> {
    match msg {
        MavMessage::SET_ACTUATOR_CONTROL_TARGET(m) if m.group_mlx == 0 => {
            Some(Received::Torques([f64::from(m.controls[0]), f64::from(m.controls[1])]))
        }
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(m)
            if m.coordinate_frame == MavFrame::MAV_FRAME_BODY_NED =>
        {
            Some(Received::Velocity { v_mps: f64::from(m.vx), omega_radps: -f64::from(m.yaw_rate) })
        }
        MavMessage::SET_ATTITUDE_TARGET(m) => Some(Received::Velocity {
            v_mps: f64::from(m.thrust) * cruise_speed_mps,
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
            target_system: 1,
            target_component: 1,
        }
    }

    #[test]
    fn torques_are_normalised_and_clamped() {
        let c = Command::torque(WheelTorques { right: 25.0, left: -80.0 });
        let m = setpoints(Profile::Actuator).message(&c, 1234);
        assert_eq!(received(&m, 2.0), Some(Received::Torques([0.5, -1.0])));
        let MavMessage::SET_ACTUATOR_CONTROL_TARGET(d) = m else { panic!("{m:?}") };
        assert_eq!((d.time_usec, d.target_system), (1234, 1));
    }

    #[test]
    fn velocity_profiles_send_vd_and_the_frd_yaw_rate() {
        let c = Command { v_mps: 0.8, omega_radps: 0.3, ..Command::STOP };
        let px4 = setpoints(Profile::VelocityPx4).message(&c, 0);
        let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = &px4 else { panic!("{px4:?}") };
        assert!((d.yaw_rate + 0.3).abs() < 1e-6, "left turn is negative about down");
        assert_eq!(d.type_mask.bits(), 0b0000_0101_1100_0111);
        let ardu = setpoints(Profile::VelocityArdupilot).message(&c, 0);
        let MavMessage::SET_ATTITUDE_TARGET(a) = &ardu else { panic!("{ardu:?}") };
        assert!((a.thrust - 0.4).abs() < 1e-6, "0.8 m/s of a 2 m/s cruise speed");
        for m in [px4, ardu] {
            let Some(Received::Velocity { v_mps, omega_radps }) = received(&m, 2.0) else {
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
        assert_eq!(Profile::parse("torque"), None);
    }
}
