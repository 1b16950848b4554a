//! What a ground station needs to show the vehicle, built from one tick of telemetry: its
//! place on the map (GLOBAL_POSITION_INT from the local pose and the configured home, the
//! same flat earth as missions; HOME_POSITION, GPS_GLOBAL_ORIGIN), its health (SYS_STATUS
//! with the load from the tick's compute time and the battery unknown, as the spec says;
//! EXTENDED_SYS_STATE on the ground), its guidance (NAV_CONTROLLER_OUTPUT: cross-track
//! error ye of eq. (4), the bearing and distance to the next waypoint) and what it can do
//! (AUTOPILOT_VERSION with only the capabilities we implement; PROTOCOL_VERSION: MAVLink 2).

use mavlink::dialects::common::{
    AUTOPILOT_VERSION_DATA, EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA,
    GPS_GLOBAL_ORIGIN_DATA, HOME_POSITION_DATA, MavLandedState, MavProtocolCapability,
    MavSysStatusSensor, MavSysStatusSensorExtended, NAV_CONTROLLER_OUTPUT_DATA,
    PROTOCOL_VERSION_DATA, SYS_STATUS_DATA,
};
use ugv_mavlink::mission::Home;

use crate::core::handoff::Telemetry;
use crate::core::supervisor::Mode;

/// Compass heading in degrees (0 north, clockwise) of an ENU angle (0 east, anticlockwise).
fn compass_deg(theta_rad: f64) -> f64 {
    (90.0 - theta_rad.to_degrees()).rem_euclid(360.0)
}

fn deg_e7(deg: f64) -> i32 {
    (deg * 1e7).round() as i32
}

/// GLOBAL_POSITION_INT of the rover `time_boot_ms` after start.
pub fn global_position(t: &Telemetry, home: Home, time_boot_ms: u32) -> GLOBAL_POSITION_INT_DATA {
    let s = &t.state;
    let (lat, lon) = home.lat_lon(s.x, s.y);
    let (north, east) = (s.v * s.theta.sin(), s.v * s.theta.cos());
    GLOBAL_POSITION_INT_DATA {
        time_boot_ms,
        lat: deg_e7(lat),
        lon: deg_e7(lon),
        alt: 0,
        relative_alt: 0,
        vx: (north * 100.0).round() as i16,
        vy: (east * 100.0).round() as i16,
        vz: 0,
        hdg: (compass_deg(s.theta) * 100.0).round() as u16 % 36_000,
    }
}

/// HOME_POSITION: home, at the local origin.
pub fn home_position(home: Home) -> HOME_POSITION_DATA {
    HOME_POSITION_DATA {
        latitude: deg_e7(home.lat_deg),
        longitude: deg_e7(home.lon_deg),
        q: [1.0, 0.0, 0.0, 0.0],
        ..HOME_POSITION_DATA::DEFAULT
    }
}

/// GPS_GLOBAL_ORIGIN: the local frame's origin is home.
pub fn origin(home: Home) -> GPS_GLOBAL_ORIGIN_DATA {
    GPS_GLOBAL_ORIGIN_DATA {
        latitude: deg_e7(home.lat_deg),
        longitude: deg_e7(home.lon_deg),
        ..GPS_GLOBAL_ORIGIN_DATA::DEFAULT
    }
}

/// SYS_STATUS: rate, heading and position control and the motor outputs are ours; enabled
/// while driving; unhealthy in a fault. Load is the tick's compute time over its period.
pub fn sys_status(t: &Telemetry, rate_hz: f64) -> SYS_STATUS_DATA {
    let ours = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_YAW_POSITION
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
    let enabled = if t.mode.driving() { ours } else { MavSysStatusSensor::empty() };
    // The geofence health bit says "not breached" (ArduPilot's meaning; we have no fence),
    // so ground stations do not announce a breach.
    let health = if matches!(t.mode, Mode::Fault) {
        MavSysStatusSensor::empty()
    } else {
        ours | MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE
    };
    let load = (t.stats.compute_s * rate_hz * 1000.0).clamp(0.0, 1000.0);
    SYS_STATUS_DATA {
        onboard_control_sensors_present: ours,
        onboard_control_sensors_enabled: enabled,
        onboard_control_sensors_health: health,
        load: load.round() as u16,
        voltage_battery: u16::MAX,
        current_battery: -1,
        battery_remaining: -1,
        // The crate's DEFAULT sets the first flag of these; we have none of them.
        onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
        onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
        ..SYS_STATUS_DATA::DEFAULT
    }
}

/// EXTENDED_SYS_STATE: a rover is on the ground.
pub fn extended_sys_state() -> EXTENDED_SYS_STATE_DATA {
    EXTENDED_SYS_STATE_DATA {
        landed_state: MavLandedState::MAV_LANDED_STATE_ON_GROUND,
        ..EXTENDED_SYS_STATE_DATA::DEFAULT
    }
}

/// NAV_CONTROLLER_OUTPUT: the reference heading, the bearing and distance to `next` (the
/// waypoint being approached, or the reference point), the cross-track error.
pub fn nav_controller(t: &Telemetry, next: Option<(f64, f64)>) -> NAV_CONTROLLER_OUTPUT_DATA {
    let (x, y) = (t.state.x, t.state.y);
    let r = &t.reference.pose;
    let (tx, ty) = next.unwrap_or((r.x, r.y));
    let (dx, dy) = (tx - x, ty - y);
    NAV_CONTROLLER_OUTPUT_DATA {
        nav_bearing: compass_deg(r.theta).round() as i16,
        target_bearing: compass_deg(dy.atan2(dx)).round() as i16,
        wp_dist: dx.hypot(dy).round().min(f64::from(u16::MAX)) as u16,
        xtrack_error: t.output.kinematic.ye as f32,
        ..NAV_CONTROLLER_OUTPUT_DATA::DEFAULT
    }
}

/// AUTOPILOT_VERSION: the capabilities we implement, our version as
/// major.minor.patch (MAVLink's flight_sw_version layout, type "dev").
pub fn autopilot_version(uid: u64) -> AUTOPILOT_VERSION_DATA {
    let v = |s: &str| s.parse::<u32>().unwrap_or(0);
    let version = (v(env!("CARGO_PKG_VERSION_MAJOR")) << 24)
        | (v(env!("CARGO_PKG_VERSION_MINOR")) << 16)
        | (v(env!("CARGO_PKG_VERSION_PATCH")) << 8);
    AUTOPILOT_VERSION_DATA {
        capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        uid,
        flight_sw_version: version,
        ..AUTOPILOT_VERSION_DATA::DEFAULT
    }
}

/// PROTOCOL_VERSION: we speak MAVLink 2 only (version × 100; no git hashes to give).
pub fn protocol_version() -> PROTOCOL_VERSION_DATA {
    PROTOCOL_VERSION_DATA {
        version: 200,
        min_version: 200,
        max_version: 200,
        ..PROTOCOL_VERSION_DATA::DEFAULT
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compass_headings_from_enu_angles() {
        assert_eq!(compass_deg(0.0), 90.0, "east");
        assert!((compass_deg(std::f64::consts::FRAC_PI_2) - 0.0).abs() < 1e-9, "north");
        assert!((compass_deg(std::f64::consts::PI) - 270.0).abs() < 1e-9, "west");
        assert!((compass_deg(-std::f64::consts::FRAC_PI_2) - 180.0).abs() < 1e-9, "south");
    }
}
