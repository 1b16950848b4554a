//! `ugv-mav-rover`: the MAVLink sim rover (see `ugv_mavlink::rover`) as a process. It
//! listens on `udpin:127.0.0.1:14541` by default, so the gateway's MAVLink back end with
//! `address = "udpout:127.0.0.1:14541"` (configs/mavlink.toml) drives it.

use std::sync::atomic::Ordering;

use anyhow::Context;
use clap::Parser;
use ugv_control::{Disturbance, State, Vehicle};
use ugv_embedded_sim::SimSettings;
use ugv_mavlink::link::{LinkSettings, Signing, parse_key};
use ugv_mavlink::rover::{RoverHandle, RoverSettings, run};

/// The environment variable that may hold the signing key instead of `--signing-key`.
const KEY_ENV: &str = "UGV_MAVLINK_KEY";

#[derive(Parser)]
#[command(about = "A simulated differential-drive rover speaking MAVLink 2 (GROUND_ROVER)")]
struct Args {
    /// Connection string.
    #[arg(long, default_value = "udpin:127.0.0.1:14541")]
    link: String,
    /// Our system id.
    #[arg(long, default_value_t = 1)]
    system_id: u8,
    /// Our component id (1 = autopilot).
    #[arg(long, default_value_t = 1)]
    component_id: u8,
    /// ODOMETRY rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    odometry_hz: f64,
    /// Integration rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    physics_hz: f64,
    /// True (τd1, τd2), N·m, as A,B.
    #[arg(long, default_value = "5,5", value_parser = pair)]
    tau_d: (f64, f64),
    /// Optional step T:A,B of the true τd at T seconds.
    #[arg(long, value_parser = step)]
    step: Option<(f64, (f64, f64))>,
    /// Start pose X,Y,THETA (ENU, m and rad).
    #[arg(long, default_value = "0,0,0", allow_hyphen_values = true)]
    start: String,
    /// Wheel torque of actuator control ±1, N·m (configs/mavlink.toml's rover).
    #[arg(long, default_value_t = 15.0)]
    max_wheel_torque: f64,
    /// Mass m, kg (the paper's wheels and track, r = 0.127 m, R = 0.25 m).
    #[arg(long, default_value_t = Vehicle::ROVER.mass_kg)]
    mass: f64,
    /// Yaw inertia J, kg·m² (the paper's Table 1 has 15).
    #[arg(long, default_value_t = Vehicle::ROVER.inertia_kg_m2)]
    inertia: f64,
    /// Speed of thrust 1 (ArduPilot-style SET_ATTITUDE_TARGET), m/s.
    #[arg(long, default_value_t = 2.0)]
    cruise_speed: f64,
    /// Turn rate per radian to a steering velocity's direction (PX4's RO_YAW_P), 1/s.
    #[arg(long, default_value_t = 2.0)]
    yaw_p: f64,
    /// Setpoints older than this are lost (zero torque), s.
    #[arg(long, default_value_t = 0.5)]
    setpoint_timeout: f64,
    /// Sign outgoing messages and accept only signed ones with this key (64 hex digits; or
    /// set UGV_MAVLINK_KEY).
    #[arg(long)]
    signing_key: Option<String>,
    /// Refuse every arm request.
    #[arg(long)]
    refuse_arm: bool,
    /// Answer mode and arm requests TEMPORARILY_REJECTED for this long after start, as an
    /// autopilot still coming up does, s.
    #[arg(long, default_value_t = 0.0)]
    ready_after: f64,
}

fn pair(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s.split_once(',').ok_or_else(|| format!("{s:?}: expected A,B"))?;
    let p = |v: &str| v.trim().parse::<f64>().map_err(|_| format!("{v:?} is not a number"));
    Ok((p(a)?, p(b)?))
}

fn step(s: &str) -> Result<(f64, (f64, f64)), String> {
    let (t, ab) = s.split_once(':').ok_or_else(|| format!("{s:?}: expected T:A,B"))?;
    Ok((t.trim().parse().map_err(|_| format!("{t:?} is not a time"))?, pair(ab)?))
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let start: Vec<f64> = a
        .start
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .context("--start: expected X,Y,THETA")?;
    let [x, y, theta] = start[..] else { anyhow::bail!("--start: expected X,Y,THETA") };
    let key = a.signing_key.or_else(|| std::env::var(KEY_ENV).ok());
    let signing = key
        .map(|k| parse_key(&k).map_err(|e| anyhow::anyhow!("--signing-key: {e}")))
        .transpose()?
        .map(|key| Signing { key, link_id: 0, allow_unsigned: false });
    let settings = RoverSettings {
        link: LinkSettings {
            address: a.link.clone(),
            system_id: a.system_id,
            component_id: a.component_id,
            signing,
        },
        sim: SimSettings {
            vehicle: Vehicle { mass_kg: a.mass, inertia_kg_m2: a.inertia, ..Vehicle::ROVER },
            disturbance: Disturbance {
                before: [a.tau_d.0, a.tau_d.1],
                step: a.step.map(|(t, (p, q))| (t, [p, q])),
            },
            initial: State { x, y, theta, v: 0.0, omega: 0.0 },
            rate_hz: a.physics_hz,
            brake_time_constant_s: 0.2,
            wheel_friction: ugv_control::WheelFriction::NONE,
        },
        odometry_hz: a.odometry_hz,
        max_wheel_torque_nm: a.max_wheel_torque,
        cruise_speed_mps: a.cruise_speed,
        yaw_p_per_s: a.yaw_p,
        velocity_gains: [20.0, 100.0],
        setpoint_timeout_s: a.setpoint_timeout,
        ready_after_s: a.ready_after,
    };
    for (name, v, lo, hi) in [
        ("--odometry-hz", a.odometry_hz, 1.0, 10_000.0),
        ("--physics-hz", a.physics_hz, 50.0, 20_000.0),
        ("--max-wheel-torque", a.max_wheel_torque, 1e-3, 1e5),
        ("--mass", a.mass, 1e-2, 1e4),
        ("--inertia", a.inertia, 1e-4, 1e4),
        ("--cruise-speed", a.cruise_speed, 1e-3, 100.0),
        ("--yaw-p", a.yaw_p, 1e-3, 1000.0),
        ("--setpoint-timeout", a.setpoint_timeout, 1e-3, 60.0),
        ("--ready-after", a.ready_after, 0.0, 3600.0),
    ] {
        anyhow::ensure!(
            v.is_finite() && (lo..=hi).contains(&v),
            "{name} = {v}: must be in [{lo}, {hi}]"
        );
    }
    let handle = RoverHandle { refuse_arm: a.refuse_arm.into(), ..RoverHandle::default() };
    eprintln!("ugv-mav-rover: MAVLink 2 rover (system {}) on {}", a.system_id, a.link);
    run(&settings, &handle).with_context(|| format!("opening {}", a.link))?;
    eprintln!(
        "ugv-mav-rover: {} setpoints, {} malformed messages",
        handle.setpoints.load(Ordering::Relaxed),
        handle.malformed.load(Ordering::Relaxed)
    );
    Ok(())
}
