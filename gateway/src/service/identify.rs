//! Identification of the rover (`ugv-gateway identify`, `POST /v1/identify`): the manoeuvre of
//! `ugv_identify::manoeuvre`, driven by the controller as a `unicycle` trajectory from where
//! the rover stands, supervised state by state, then fitted (`docs/control.md`, "Identifying
//! the vehicle").
//!
//! [`Session`] is the supervision, with no clock and no I/O: it refuses to start unless the
//! rover is armed, at rest and given room for a manoeuvre worth fitting, records each state
//! sample of its own trajectory once (the control loop may tick several times on one) with
//! the mean torque of the ticks that held it, and aborts on a fault, an e-stop, a disarm, a
//! stop, another
//! trajectory or teleop taking over, or the rover leaving its room. [`Service::identify`]
//! runs it on the telemetry stream and stops the rover on an abort.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use ugv_control::WheelTorques;
use ugv_identify::manoeuvre::{Bounds, Manoeuvre};
use ugv_identify::recording::{self, Recorded};
use ugv_identify::{Identified, IdentifyError};
use ugv_planner::TrajectoryRequest;
use ugv_planner::request::{InputSample, UnicycleSamples};

use crate::core::supervisor::Mode;
use crate::service::telemetry::StateReport;
use crate::service::{Service, ServiceError, SubmitMode};

/// Below these the rover is at rest: m/s, rad/s.
const AT_REST: (f64, f64) = (0.02, 0.05);

/// The least peak speed worth a manoeuvre, m/s: slower, friction is all the fit would see.
const MIN_PEAK_SPEED_MPS: f64 = 0.2;

/// The reference samples' spacing, s (the planner interpolates C¹ between them).
const SAMPLE_SPACING_S: f64 = 0.05;

/// How far past its room the rover may stray before the manoeuvre is aborted, m.
const ROOM_MARGIN_M: f64 = 0.25;

/// Intervals with a wheel slower than this are left out of the fit (stiction), rad/s.
const MIN_WHEEL_SPEED_RADPS: f64 = 0.4;

/// Speeds each side of an interval the accelerations are fitted over.
const HALF_WINDOW: usize = 5;

/// The smoothing of the Coulomb sign in the fit, rad/s (friction changes sign sharply).
const SIGN_SMOOTHING_RADPS: f64 = 0.01;

/// What an identification may ask of the rover.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct IdentifyRequest {
    /// Free room around the rover: it stays within this distance of where it starts, m.
    pub room_m: f64,
    /// Largest speed, m/s (at most the envelope's).
    #[serde(default = "default_speed")]
    pub max_speed_mps: f64,
    /// Largest yaw rate, rad/s (at most the envelope's).
    #[serde(default = "default_yaw_rate")]
    pub max_yaw_rate_radps: f64,
    /// Largest acceleration, m/s² (at most the envelope's).
    #[serde(default = "default_accel")]
    pub max_accel_mps2: f64,
}

fn default_speed() -> f64 {
    0.8
}
fn default_yaw_rate() -> f64 {
    1.5
}
fn default_accel() -> f64 {
    0.5
}

/// Why an identification does not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NotReady {
    /// Not armed (or already driving).
    #[error("the rover is {0:?}: arm it, and let it stand, before identifying")]
    NotArmed(Mode),
    /// Moving.
    #[error(
        "the rover moves ({v_mps:.3} m/s, {omega_radps:.3} rad/s): identification starts at rest \
         (below {} m/s and {} rad/s)",
        AT_REST.0,
        AT_REST.1
    )]
    Moving {
        /// Speed, m/s.
        v_mps: f64,
        /// Yaw rate, rad/s.
        omega_radps: f64,
    },
    /// A bound that is not a positive number.
    #[error("{0} must be finite and > 0")]
    BadBound(&'static str),
    /// Too little room (or speed) for a manoeuvre worth fitting.
    #[error(
        "room_m = {room_m} m with max_accel_mps2 = {accel} allows a peak speed of {speed:.2} m/s; \
         identification needs {MIN_PEAK_SPEED_MPS} m/s: give it more room (or speed)"
    )]
    NoRoom {
        /// The room given, m.
        room_m: f64,
        /// The acceleration bound, m/s².
        accel: f64,
        /// The peak speed they allow, m/s.
        speed: f64,
    },
}

/// Why a running identification stopped short (the rover is brought to rest).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Aborted {
    /// A fault, an e-stop or a disarm.
    #[error("the rover went {0:?}")]
    Mode(Mode),
    /// A stop brought it to rest before the end.
    #[error("the manoeuvre was stopped")]
    Stopped,
    /// Another trajectory or the teleop stream took over.
    #[error("trajectory {0} took over")]
    Replaced(u64),
    /// The rover strayed out of its room.
    #[error("the rover is {distance_m:.2} m from its start, past room_m = {room_m} m")]
    LeftRoom {
        /// How far it is, m.
        distance_m: f64,
        /// Its room, m.
        room_m: f64,
    },
}

/// What one state did to a running session.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Still driving.
    Running,
    /// The manoeuvre ended: what it recorded.
    Done(Vec<Recorded>),
    /// It stopped short.
    Aborted(Aborted),
}

/// The manoeuvre `request` allows from `report`, or why it cannot start.
pub fn ready(report: &StateReport, request: &IdentifyRequest) -> Result<Manoeuvre, NotReady> {
    let bounds = [
        ("room_m", request.room_m),
        ("max_speed_mps", request.max_speed_mps),
        ("max_yaw_rate_radps", request.max_yaw_rate_radps),
        ("max_accel_mps2", request.max_accel_mps2),
    ];
    if let Some((name, _)) = bounds.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        return Err(NotReady::BadBound(name));
    }
    if report.mode != Mode::Armed {
        return Err(NotReady::NotArmed(report.mode));
    }
    if report.v_mps.abs() >= AT_REST.0 || report.omega_radps.abs() >= AT_REST.1 {
        return Err(NotReady::Moving { v_mps: report.v_mps, omega_radps: report.omega_radps });
    }
    let manoeuvre = Manoeuvre::new(&Bounds {
        max_speed_mps: request.max_speed_mps,
        max_yaw_rate_radps: request.max_yaw_rate_radps,
        max_accel_mps2: request.max_accel_mps2,
        room_m: request.room_m,
    });
    if manoeuvre.peak_speed_mps() < MIN_PEAK_SPEED_MPS {
        return Err(NotReady::NoRoom {
            room_m: request.room_m,
            accel: request.max_accel_mps2,
            speed: manoeuvre.peak_speed_mps(),
        });
    }
    Ok(manoeuvre)
}

/// The manoeuvre as a trajectory from the rover's pose.
pub fn trajectory(manoeuvre: &Manoeuvre) -> TrajectoryRequest {
    let samples = manoeuvre
        .samples(SAMPLE_SPACING_S)
        .into_iter()
        .map(|i| InputSample { t_s: i.t_s, v_mps: i.v_mps, omega_radps: i.omega_radps })
        .collect();
    TrajectoryRequest::Unicycle(UnicycleSamples { samples, start: None })
}

/// A state sample being held by the control loop's ticks, and their torques so far.
#[derive(Debug, Clone, PartialEq)]
struct Held {
    sample: Recorded,
    position: (f64, f64),
    torque_sum: [f64; 2],
    ticks: u32,
}

impl Held {
    fn recorded(&self) -> Recorded {
        let n = f64::from(self.ticks);
        let torques = WheelTorques { right: self.torque_sum[0] / n, left: self.torque_sum[1] / n };
        Recorded { torques, ..self.sample }
    }
}

/// A running identification: trajectory `id`, started at `start`.
#[derive(Debug, Clone, PartialEq)]
pub struct Session {
    id: u64,
    start: (f64, f64),
    room_m: f64,
    recorded: Vec<Recorded>,
    held: Option<Held>,
}

impl Session {
    /// Supervises trajectory `id`, which started from `start`, in `room_m`.
    pub fn new(id: u64, start: &StateReport, room_m: f64) -> Session {
        Session { id, start: (start.x_m, start.y_m), room_m, recorded: Vec::new(), held: None }
    }

    /// What was recorded, the sample still held included.
    fn finish(&mut self) -> Vec<Recorded> {
        let mut recorded = std::mem::take(&mut self.recorded);
        recorded.extend(self.held.take().map(|h| h.recorded()));
        recorded
    }

    /// Takes one state.
    pub fn on_state(&mut self, s: &StateReport) -> Step {
        let seen = self.held.is_some();
        match s.mode {
            Mode::Fault | Mode::EStopped | Mode::Disarmed => {
                return Step::Aborted(Aborted::Mode(s.mode));
            }
            Mode::Finished if seen => return Step::Done(self.finish()),
            Mode::Armed if seen => return Step::Aborted(Aborted::Stopped),
            _ => {}
        }
        if s.trajectory_id != 0 && s.trajectory_id != self.id {
            return Step::Aborted(Aborted::Replaced(s.trajectory_id));
        }
        let distance_m = (s.x_m - self.start.0).hypot(s.y_m - self.start.1);
        if distance_m > self.room_m + ROOM_MARGIN_M {
            return Step::Aborted(Aborted::LeftRoom { distance_m, room_m: self.room_m });
        }
        if s.mode == Mode::Tracking && s.trajectory_id == self.id {
            let sample = Recorded {
                t_s: s.t_s,
                v_mps: s.v_mps,
                omega_radps: s.omega_radps,
                heading_rad: s.theta_rad,
                torques: WheelTorques::default(),
            };
            let position = (s.x_m, s.y_m);
            let same = |h: &Held| {
                let a = h.sample;
                (a.v_mps, a.omega_radps, a.heading_rad, h.position)
                    == (sample.v_mps, sample.omega_radps, sample.heading_rad, position)
            };
            match &mut self.held {
                Some(h) if same(h) => {}
                held => {
                    self.recorded.extend(held.take().map(|h| h.recorded()));
                    *held = Some(Held { sample, position, torque_sum: [0.0; 2], ticks: 0 });
                }
            }
            if let Some(h) = &mut self.held {
                h.torque_sum[0] += s.torque_nm[0];
                h.torque_sum[1] += s.torque_nm[1];
                h.ticks += 1;
            }
        }
        Step::Running
    }
}

/// Why `identify` gave no vehicle.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyFailure {
    /// It did not start.
    #[error("identification did not start: {0}")]
    NotReady(#[from] NotReady),
    /// The trajectory was refused.
    #[error("identification did not start: {0}")]
    Refused(#[from] ServiceError),
    /// It stopped short; the rover was stopped.
    #[error("identification aborted: {0}")]
    Aborted(#[from] Aborted),
    /// The telemetry stream went quiet.
    #[error("identification aborted: no state for {} s", SILENCE.as_secs())]
    Silent,
    /// The fit failed.
    #[error("the fit failed: {0}")]
    Fit(#[from] IdentifyError),
}

/// A fitted value with its standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Measured {
    /// The value.
    pub value: f64,
    /// Its standard deviation (same unit).
    pub std_dev: f64,
}

impl From<ugv_identify::Estimate> for Measured {
    fn from(e: ugv_identify::Estimate) -> Self {
        Measured { value: e.value, std_dev: e.std_dev }
    }
}

/// What an identification found (`POST /v1/identify`).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct IdentifyReport {
    /// Mass m, kg.
    pub mass_kg: Measured,
    /// Yaw inertia J, kg·m².
    pub inertia_kg_m2: Measured,
    /// Coulomb friction of the [right, left] wheel, N·m.
    pub coulomb_nm: [Measured; 2],
    /// Viscous friction of the [right, left] wheel, N·m per rad/s.
    pub viscous_nm_s_per_rad: [Measured; 2],
    /// State intervals fitted.
    pub samples: usize,
    /// The `[vehicle]` section for the config file: the identified m and J with the
    /// configured wheel radius and track, each value's standard deviation and the friction
    /// in comments.
    pub vehicle_toml: String,
}

impl IdentifyReport {
    /// The report of `fitted` for a rover of `geometry` (its r and R).
    pub fn new(fitted: &Identified, geometry: &ugv_control::Vehicle) -> IdentifyReport {
        let (m, j) = (fitted.mass_kg, fitted.inertia_kg_m2);
        let (r, l) = (fitted.right, fitted.left);
        let vehicle_toml = format!(
            "# Identified by ugv-gateway identify from {} state intervals.\n\
             # Wheel friction: right {:.3} ± {:.3} N·m + {:.4} ± {:.4} N·m·s/rad, \
             left {:.3} ± {:.3} N·m + {:.4} ± {:.4} N·m·s/rad.\n\
             [vehicle]\n\
             mass_kg = {:?}                 # ± {:.3}\n\
             inertia_kg_m2 = {:?}           # ± {:.4}\n\
             wheel_radius_m = {:?}\n\
             half_wheelbase_m = {:?}\n",
            fitted.samples,
            r.coulomb_nm.value,
            r.coulomb_nm.std_dev,
            r.viscous_nm_s_per_rad.value,
            r.viscous_nm_s_per_rad.std_dev,
            l.coulomb_nm.value,
            l.coulomb_nm.std_dev,
            l.viscous_nm_s_per_rad.value,
            l.viscous_nm_s_per_rad.std_dev,
            round(m.value, m.std_dev),
            m.std_dev,
            round(j.value, j.std_dev),
            j.std_dev,
            geometry.wheel_radius_m,
            geometry.half_wheelbase_m,
        );
        IdentifyReport {
            mass_kg: m.into(),
            inertia_kg_m2: j.into(),
            coulomb_nm: [r.coulomb_nm.into(), l.coulomb_nm.into()],
            viscous_nm_s_per_rad: [r.viscous_nm_s_per_rad.into(), l.viscous_nm_s_per_rad.into()],
            samples: fitted.samples,
            vehicle_toml,
        }
    }
}

/// `value` to the decimal digit its standard deviation leaves meaningful, and one more.
fn round(value: f64, std_dev: f64) -> f64 {
    let digits = (-(std_dev.max(1e-12)).log10().floor() + 1.0).clamp(0.0, 12.0) as i32;
    let scale = 10f64.powi(digits);
    (value * scale).round() / scale
}

/// `value` as an identification request, or the field that does not fit.
pub fn parse_request(value: serde_json::Value) -> Result<IdentifyRequest, ServiceError> {
    crate::service::from_value(value)
}

/// How long the state stream may stay quiet during a manoeuvre.
const SILENCE: Duration = Duration::from_secs(2);

impl Service {
    /// Drives the identification manoeuvre and fits what it recorded to a rover of the
    /// configured wheel radius and track (`geometry`). On an abort the rover is stopped.
    pub async fn identify(
        &self,
        request: &IdentifyRequest,
        geometry: &ugv_control::Vehicle,
    ) -> Result<Identified, IdentifyFailure> {
        let now = (*self.hub.latest.borrow())
            .map(|t| StateReport::from(&t))
            .ok_or(NotReady::NotArmed(Mode::Disarmed))?;
        let manoeuvre = ready(&now, request)?;
        let mut ticks = self.hub.ticks.subscribe();
        let info = self.submit(&trajectory(&manoeuvre), SubmitMode::Replace).await?;
        tracing::info!(id = info.id, duration_s = manoeuvre.duration_s(), "identification started");
        let mut session = Session::new(info.id, &now, request.room_m);
        let recorded = loop {
            let tick = match tokio::time::timeout(SILENCE, ticks.recv()).await {
                Ok(Ok(t)) => t,
                Ok(Err(tokio::sync::broadcast::error::RecvError::Lagged(_))) => continue,
                _ => {
                    let _ = self.stop();
                    return Err(IdentifyFailure::Silent);
                }
            };
            match session.on_state(&StateReport::from(&tick)) {
                Step::Running => {}
                Step::Done(recorded) => break recorded,
                Step::Aborted(why) => {
                    let _ = self.stop();
                    tracing::warn!(%why, "identification aborted");
                    return Err(why.into());
                }
            }
        };
        let samples = recording::samples(&recorded, geometry, HALF_WINDOW, MIN_WHEEL_SPEED_RADPS);
        let fitted = ugv_identify::fit(&samples, geometry, SIGN_SMOOTHING_RADPS)?;
        tracing::info!(
            mass_kg = fitted.mass_kg.value,
            inertia_kg_m2 = fitted.inertia_kg_m2.value,
            "identified"
        );
        Ok(fitted)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::handoff::Telemetry;
    use ugv_control::State;

    const REQUEST: IdentifyRequest = IdentifyRequest {
        room_m: 1.5,
        max_speed_mps: 0.8,
        max_yaw_rate_radps: 1.5,
        max_accel_mps2: 0.5,
    };

    fn report(mode: Mode, state: State, trajectory_id: u64) -> StateReport {
        StateReport::from(&Telemetry {
            mode,
            state,
            trajectory_id,
            torque: WheelTorques { right: 1.0, left: -1.0 },
            ..Telemetry::default()
        })
    }

    #[test]
    fn it_starts_only_armed_at_rest_and_with_room() {
        let rest = State { x: 3.0, ..State::default() };
        let m = ready(&report(Mode::Armed, rest, 0), &REQUEST).unwrap();
        assert!(m.duration_s() <= 30.0 && m.peak_speed_mps() > 0.6, "{m:?}");
        for mode in [Mode::Disarmed, Mode::Tracking, Mode::Fault, Mode::EStopped] {
            let err = ready(&report(mode, rest, 0), &REQUEST).unwrap_err();
            assert_eq!(err, NotReady::NotArmed(mode));
        }
        let rolling = State { v: 0.1, ..rest };
        let err = ready(&report(Mode::Armed, rolling, 0), &REQUEST).unwrap_err();
        assert!(err.to_string().contains("starts at rest"), "{err}");
        let cramped = IdentifyRequest { room_m: 0.02, ..REQUEST };
        let err = ready(&report(Mode::Armed, rest, 0), &cramped).unwrap_err();
        assert!(matches!(err, NotReady::NoRoom { .. }), "{err}");
        assert!(err.to_string().contains("room_m = 0.02"), "{err}");
        let bad = IdentifyRequest { max_accel_mps2: f64::NAN, ..REQUEST };
        assert_eq!(
            ready(&report(Mode::Armed, rest, 0), &bad),
            Err(NotReady::BadBound("max_accel_mps2"))
        );
    }

    #[test]
    fn the_trajectory_is_the_manoeuvre_and_the_planner_takes_it() {
        let m = ready(&report(Mode::Armed, State::default(), 0), &REQUEST).unwrap();
        let plan =
            ugv_planner::plan(&trajectory(&m), Some(Default::default()), &Default::default())
                .unwrap();
        assert!((plan.duration() - m.duration_s()).abs() < SAMPLE_SPACING_S, "{}", plan.duration());
    }

    #[test]
    fn a_session_records_its_own_trajectory_and_ends_with_it() {
        let start = report(Mode::Armed, State::default(), 0);
        let mut s = Session::new(7, &start, 1.5);
        // Before the control loop shows it, and while it drives.
        assert_eq!(s.on_state(&start), Step::Running);
        // Ten state samples, each held by three ticks whose torques differ.
        for k in 0..10 {
            let moving = State { x: 0.1 * k as f64, v: 0.5, ..State::default() };
            for tick in 0..3 {
                let mut r = report(Mode::Tracking, moving, 7);
                r.torque_nm = [tick as f64, -2.0 * tick as f64];
                assert_eq!(s.on_state(&r), Step::Running);
            }
        }
        match s.on_state(&report(Mode::Finished, State { x: 0.9, ..State::default() }, 0)) {
            Step::Done(recorded) => {
                assert_eq!(recorded.len(), 10, "one per state sample");
                assert_eq!(recorded[3].v_mps, 0.5);
                let mean = WheelTorques { right: 1.0, left: -2.0 };
                assert_eq!(recorded[3].torques, mean, "the mean of the ticks that held it");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_session_aborts_on_a_fault_a_takeover_a_stop_or_leaving_its_room() {
        let start = report(Mode::Armed, State::default(), 0);
        let driving = report(Mode::Tracking, State::default(), 7);
        let cases = [
            (report(Mode::Fault, State::default(), 7), Aborted::Mode(Mode::Fault)),
            (report(Mode::EStopped, State::default(), 0), Aborted::Mode(Mode::EStopped)),
            (report(Mode::Disarmed, State::default(), 0), Aborted::Mode(Mode::Disarmed)),
            (report(Mode::Tracking, State::default(), 8), Aborted::Replaced(8)),
            (report(Mode::Armed, State::default(), 0), Aborted::Stopped),
            (
                report(Mode::Tracking, State { y: 2.0, ..State::default() }, 7),
                Aborted::LeftRoom { distance_m: 2.0, room_m: 1.5 },
            ),
        ];
        for (state, why) in cases {
            let mut s = Session::new(7, &start, 1.5);
            assert_eq!(s.on_state(&driving), Step::Running);
            assert_eq!(s.on_state(&state), Step::Aborted(why));
        }
        // A finish or an arm before its trajectory showed is not its own end.
        let mut s = Session::new(7, &start, 1.5);
        assert_eq!(s.on_state(&report(Mode::Finished, State::default(), 0)), Step::Running);
    }
}
