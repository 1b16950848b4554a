//! The manoeuvre driven by the controller on rovers from J = 0.2 to 10 kg·m² (sampled as on
//! a vehicle: 100 Hz state with noise, torque held, clipped and lagging 10 ms), whose wheels
//! lose Coulomb and viscous torque, and the fit of what it recorded: m and J within 10 %,
//! each wheel's Coulomb friction within 20 %, in at most 30 s and 1.5 m of the start.
#![allow(clippy::unwrap_used)] // tests fail loudly

use ugv_control::reference::{Generator, Inputs, Pose};
use ugv_control::sampled_run::{self, Rover};
use ugv_control::{
    ControlLaw, Controller, Disturbance, Law, State, Tuning, Vehicle, WheelFriction,
};
use ugv_identify::manoeuvre::{Bounds, Manoeuvre};
use ugv_identify::recording::{Recorded, samples};
use ugv_identify::{Identified, fit};

const BOUNDS: Bounds =
    Bounds { max_speed_mps: 0.8, max_yaw_rate_radps: 1.5, max_accel_mps2: 0.5, room_m: 1.5 };

/// Slower wheels are left out of the fit (about ten times the speed noise at the wheel).
const MIN_WHEEL_SPEED_RADPS: f64 = 0.4;

const TUNING: Tuning = Tuning {
    kinematic_bandwidth_radps: 3.0,
    design_speed_mps: 0.9,
    velocity_bandwidth_radps: 20.0,
    estimator_time_constant_s: 0.25,
};

/// A small deterministic noise source, uniform in [−1, 1].
struct Noise(u64);
impl Noise {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        2.0 * (self.0 >> 11) as f64 / (1u64 << 53) as f64 - 1.0
    }
}

/// Drives the manoeuvre on `truth` with a controller whose model is 20 % off, and fits.
fn identify(truth: Vehicle, torque: f64, friction: WheelFriction) -> (Identified, f64) {
    let rover = Rover {
        vehicle: truth,
        disturbance: Disturbance::constant([0.0, 0.0]),
        max_wheel_torque_nm: torque,
        motor_lag_s: 0.01,
        wheel_friction: friction,
        wheel_friction_step: None,
    };
    let model =
        Vehicle { mass_kg: 1.2 * truth.mass_kg, inertia_kg_m2: 0.8 * truth.inertia_kg_m2, ..truth };
    let law = ControlLaw::new(model, TUNING.gains(&model), Law::ImprovedIi).unwrap();
    let mut controller = Controller::new(law, [0.0, 0.0]);
    let m = Manoeuvre::new(&BOUNDS);
    let h = 1e-4;
    let inputs = |t: f64| {
        let (a, b, c) = (m.at(t - h), m.at(t), m.at(t + h));
        Inputs {
            v: b.v_mps,
            omega: b.omega_radps,
            dv: (c.v_mps - a.v_mps) / (2.0 * h),
            domega: (c.omega_radps - a.omega_radps) / (2.0 * h),
        }
    };
    let mut reference = Generator::new(inputs, 0.0, Pose::default());
    let (mut recorded, mut noise, mut far) = (Vec::new(), Noise(0x1d3), 0.0f64);
    let limit = torque;
    sampled_run::run(
        &mut controller,
        &rover,
        &mut reference,
        State::default(),
        0.01,
        m.duration_s(),
        |s| {
            let wanted = Vehicle::wheel_torques(s.output.tau);
            let torques = ugv_control::WheelTorques {
                right: wanted.right.clamp(-limit, limit),
                left: wanted.left.clamp(-limit, limit),
            };
            far = far.max(s.state.x.hypot(s.state.y));
            recorded.push(Recorded {
                t_s: s.t,
                v_mps: s.state.v + 0.005 * noise.next(),
                omega_radps: s.state.omega + 0.005 * noise.next(),
                heading_rad: s.state.theta,
                torques,
            });
        },
    );
    let fitted = fit(&samples(&recorded, &truth, 5, MIN_WHEEL_SPEED_RADPS), &truth, 0.01).unwrap();
    (fitted, far)
}

#[test]
fn the_manoeuvre_identifies_rovers_from_light_to_heavy() {
    assert!(Manoeuvre::new(&BOUNDS).duration_s() <= 30.0);
    for (mass, inertia, torque) in
        [(5.0, 0.2, 3.0), (16.0, 0.7, 8.0), (60.0, 3.0, 30.0), (120.0, 10.0, 60.0)]
    {
        let truth = Vehicle { mass_kg: mass, inertia_kg_m2: inertia, ..Vehicle::PAPER };
        let friction = WheelFriction {
            coulomb_nm: [0.04 * torque, 0.06 * torque],
            viscous_nm_s_per_rad: [0.004 * torque, 0.003 * torque],
        };
        let (f, far) = identify(truth, torque, friction);
        let case = format!("{mass} kg, {inertia} kg·m²");
        println!(
            "{case}: m {:.2} ± {:.2} kg, J {:.3} ± {:.3} kg·m², Coulomb R {:.3} L {:.3} (truth {:?}), \
             viscous R {:.4} L {:.4} (truth {:?}); {far:.2} m from the start",
            f.mass_kg.value,
            f.mass_kg.std_dev,
            f.inertia_kg_m2.value,
            f.inertia_kg_m2.std_dev,
            f.right.coulomb_nm.value,
            f.left.coulomb_nm.value,
            friction.coulomb_nm,
            f.right.viscous_nm_s_per_rad.value,
            f.left.viscous_nm_s_per_rad.value,
            friction.viscous_nm_s_per_rad,
        );
        assert!(far <= BOUNDS.room_m + 0.1, "{case}: {far} m from the start");
        assert!((f.mass_kg.value / mass - 1.0).abs() < 0.1, "{case}: m = {:?}", f.mass_kg);
        assert!(
            (f.inertia_kg_m2.value / inertia - 1.0).abs() < 0.1,
            "{case}: J = {:?}",
            f.inertia_kg_m2
        );
        for (got, truth) in [
            (f.right.coulomb_nm.value, friction.coulomb_nm[0]),
            (f.left.coulomb_nm.value, friction.coulomb_nm[1]),
        ] {
            assert!((got / truth - 1.0).abs() < 0.2, "{case}: Coulomb {got} against {truth}");
        }
    }
}
