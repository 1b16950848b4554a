//! The closed-form Lyapunov derivatives of eqs. (8), (14) and (33) equal the directional
//! derivative of V along the implemented closed-loop vector field, at random states.
//!
//! The directional derivative is computed independently of the controller's own error
//! dynamics: V is rebuilt from eq. (4), (6) and the estimate definitions on dual numbers
//! (value + ε·derivative) seeded with t + ε and y + ε·f(t, y), so only the vector field f
//! comes from the code under test.
#![allow(clippy::unwrap_used)] // tests fail loudly on a broken invariant

use std::ops::{Add, Mul, Neg, Sub};

use proptest::prelude::*;
use ugv_control::closed_loop::ClosedLoop;
use ugv_control::reference::{Inputs, PaperReference, Pose, ReferenceInputs, SpiralReading};
use ugv_control::{ControlLaw, Disturbance, Gains, Law, State, Vehicle, lyapunov};

/// A first-order dual number a + b·ε with ε² = 0.
#[derive(Clone, Copy, Debug)]
struct D(f64, f64);

impl Add for D {
    type Output = D;
    fn add(self, o: D) -> D {
        D(self.0 + o.0, self.1 + o.1)
    }
}
impl Sub for D {
    type Output = D;
    fn sub(self, o: D) -> D {
        D(self.0 - o.0, self.1 - o.1)
    }
}
impl Mul for D {
    type Output = D;
    fn mul(self, o: D) -> D {
        D(self.0 * o.0, self.0 * o.1 + self.1 * o.0)
    }
}
impl Mul<D> for f64 {
    type Output = D;
    fn mul(self, o: D) -> D {
        D(self * o.0, self * o.1)
    }
}
impl Neg for D {
    type Output = D;
    fn neg(self) -> D {
        D(-self.0, -self.1)
    }
}
impl D {
    fn c(v: f64) -> D {
        D(v, 0.0)
    }
    fn sin(self) -> D {
        D(self.0.sin(), self.1 * self.0.cos())
    }
    fn cos(self) -> D {
        D(self.0.cos(), -self.1 * self.0.sin())
    }
    fn sq(self) -> D {
        self * self
    }
}

/// The pieces of V on dual numbers: each term's value and derivative.
struct Terms {
    /// ½xe², ½ye², (1 − cos θe)/k3, ½ve², ½ωe², and the estimate terms.
    parts: Vec<D>,
}

impl Terms {
    fn derivative(&self) -> f64 {
        self.parts.iter().map(|p| p.1).sum()
    }
    /// Size of the summed derivatives, for a relative tolerance.
    fn scale(&self) -> f64 {
        self.parts.iter().map(|p| p.1.abs()).sum::<f64>().max(1e-300)
    }
}

/// Pose errors (eq. 4) and the virtual control (eq. 6) on duals.
fn errors(g: &Gains, p: [D; 3], r: [D; 3], vr: D, wr: D) -> (D, D, D, D, D) {
    let (dx, dy) = (r[0] - p[0], r[1] - p[1]);
    let (c, s) = (p[2].cos(), p[2].sin());
    let xe = c * dx + s * dy;
    let ye = -s * dx + c * dy;
    let te = r[2] - p[2];
    let vd = g.k1 * xe + vr * te.cos();
    let wd = wr + g.k3 * ye * vr + g.k2 * te.sin();
    (xe, ye, te, vd, wd)
}

fn kinematic_parts(g: &Gains, xe: D, ye: D, te: D) -> Vec<D> {
    vec![0.5 * xe.sq(), 0.5 * ye.sq(), (1.0 / g.k3) * (D::c(1.0) - te.cos())]
}

/// Seeds duals at (t, y) moving along `f`.
fn seed(y: &[f64; 10], f: &[f64; 10]) -> [D; 10] {
    std::array::from_fn(|i| D(y[i], f[i]))
}

fn inputs_dual(u: Inputs) -> (D, D) {
    (D(u.v, u.dv), D(u.omega, u.domega))
}

/// V of the law along the closed loop: VL for law A, VD for laws C, on duals.
fn v_along_loop(sys: &ClosedLoop<PaperReference>, t: f64, y: &[f64; 10]) -> Terms {
    let (_, f) = sys.evaluate(t, y);
    let z = seed(y, &f);
    let (vr, wr) = inputs_dual(sys.reference.inputs(t));
    let g = sys.law.gains();
    let veh = sys.law.vehicle();
    let (xe, ye, te, vd, wd) = errors(g, [z[0], z[1], z[2]], [z[5], z[6], z[7]], vr, wr);
    let (v, w) = (z[3], z[4]);
    let mut parts = kinematic_parts(g, xe, ye, te);
    parts.push(0.5 * (vd - v).sq());
    parts.push(0.5 * (wd - w).sq());
    let tau_d = sys.disturbance.at(t);
    match sys.law.law() {
        Law::Lyapunov => {
            parts.push((0.5 / g.gamma1) * (D::c(tau_d[0]) - z[8]).sq());
            parts.push((0.5 / g.gamma2) * (D::c(tau_d[1]) - z[9]).sq());
        }
        Law::Ii | Law::ImprovedIi => {
            let est1 = z[8] + (g.sigma1 * g.rho1 / veh.mass_kg) * v * z[2].cos();
            let est2 = z[9] + (g.sigma2 * g.rho2 / veh.inertia_kg_m2) * w;
            parts.push((0.5 / g.mu1) * (est1 - D::c(tau_d[0])).sq());
            parts.push((0.5 / g.mu2) * (est2 - D::c(tau_d[1])).sq());
        }
        Law::Sontag | Law::WheelFriction => {}
    }
    Terms { parts }
}

fn system(
    law: Law,
    gains: Gains,
    reference: PaperReference,
    tau_d: [f64; 2],
) -> ClosedLoop<PaperReference> {
    ClosedLoop {
        law: ControlLaw::new(Vehicle::PAPER, gains, law).unwrap(),
        reference,
        disturbance: Disturbance::constant(tau_d),
    }
}

fn closed_form(sys: &ClosedLoop<PaperReference>, t: f64, y: &[f64; 10]) -> f64 {
    let (out, _) = sys.evaluate(t, y);
    let g = sys.law.gains();
    match sys.law.law() {
        Law::Lyapunov => lyapunov::vl_rate(&out, g),
        Law::Ii | Law::ImprovedIi => {
            lyapunov::vd_rate(&out, g, sys.law.vehicle(), y[2].cos(), sys.disturbance.at(t))
        }
        Law::Sontag | Law::WheelFriction => {
            unreachable!("no closed form here (law E's is checked in its module)")
        }
    }
}

fn assert_close(numeric: f64, closed: f64, scale: f64) -> Result<(), TestCaseError> {
    let err = (numeric - closed).abs() / scale;
    prop_assert!(err < 1e-9, "directional {numeric} vs closed form {closed} (relative {err:e})");
    Ok(())
}

prop_compose! {
    fn loop_state()(
        p in prop::array::uniform3(-3.0..3.0f64),
        theta in -4.0..4.0f64,
        v in -2.0..2.0f64,
        w in -3.0..3.0f64,
        r in prop::array::uniform3(-3.0..3.0f64),
        est in prop::array::uniform2(-20.0..70.0f64),
    ) -> [f64; 10] {
        [p[0], p[1], theta, v, w, r[0], r[1], r[2], est[0], est[1]]
    }
}

fn any_reference() -> impl Strategy<Value = PaperReference> {
    prop_oneof![
        Just(PaperReference::Line),
        Just(PaperReference::Sine),
        Just(PaperReference::Circle),
        Just(PaperReference::Spiral(SpiralReading::S3)),
        Just(PaperReference::Spiral(SpiralReading::S2)),
    ]
}

fn any_gains() -> impl Strategy<Value = Gains> {
    (0.5..20.0f64, 0.5..20.0f64, 0.5..20.0f64, 1.0..50.0f64, 1.0..50.0f64, 0.5..30.0f64).prop_map(
        |(k1, k2, k3, k4, k5, gamma)| Gains {
            k1,
            k2,
            k3,
            k4,
            k5,
            gamma1: gamma,
            gamma2: 2.0 * gamma,
            ..Gains::PAPER_TABLE2
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Eq. (8): along the kinematic model (v = vd, ω = ωd), V̇k = −k1 xe² − (k2/k3) sin²θe.
    #[test]
    fn eq8_kinematic_loop(y in loop_state(), t in 0.0..50.0f64, r in any_reference(), g in any_gains()) {
        let state = State::from_array([y[0], y[1], y[2], y[3], y[4]]);
        let pose = Pose { x: y[5], y: y[6], theta: y[7] };
        let u = r.inputs(t);
        let k = g.kinematic().evaluate(&state, &ugv_control::reference::Sample { pose, inputs: u });
        let f = [
            k.vd * y[2].cos(), k.vd * y[2].sin(), k.omega_d, 0.0, 0.0,
            u.v * y[7].cos(), u.v * y[7].sin(), u.omega, 0.0, 0.0,
        ];
        let z = seed(&y, &f);
        let (vr, wr) = inputs_dual(u);
        let (xe, ye, te, _, _) = errors(&g, [z[0], z[1], z[2]], [z[5], z[6], z[7]], vr, wr);
        let terms = Terms { parts: kinematic_parts(&g, xe, ye, te) };
        assert_close(terms.derivative(), lyapunov::vk_rate(&k, &g), terms.scale())?;
    }

    /// Eq. (14): law A makes V̇L = −k1 xe² − (k2/k3) sin²θe − k4 ve² − k5 ωe².
    #[test]
    fn eq14_traditional_law(y in loop_state(), t in 0.0..50.0f64, r in any_reference(),
                            g in any_gains(), tau_d in prop::array::uniform2(0.0..60.0f64)) {
        let sys = system(Law::Lyapunov, g, r, tau_d);
        let terms = v_along_loop(&sys, t, &y);
        assert_close(terms.derivative(), closed_form(&sys, t, &y), terms.scale())?;
    }

    /// Eq. (33): the improved I&I law makes V̇D = V̇L − σ1ρ1cos²θ/m² ξ1² − σ2ρ2/J² ξ2².
    #[test]
    fn eq33_improved_ii_law(y in loop_state(), t in 0.0..50.0f64, r in any_reference(),
                            g in any_gains(), tau_d in prop::array::uniform2(0.0..60.0f64)) {
        let sys = system(Law::ImprovedIi, g, r, tau_d);
        let terms = v_along_loop(&sys, t, &y);
        assert_close(terms.derivative(), closed_form(&sys, t, &y), terms.scale())?;
    }

    /// The paper's literal "+ xe" in τ2 adds exactly the indefinite cross term −xe ωe to V̇D,
    /// which is why it is off by default.
    #[test]
    fn paper_literal_adds_the_cross_term(y in loop_state(), t in 0.0..50.0f64, r in any_reference(),
                                         tau_d in prop::array::uniform2(0.0..60.0f64)) {
        let gains = Gains { paper_literal: true, ..Gains::FITTED };
        let sys = system(Law::ImprovedIi, gains, r, tau_d);
        let terms = v_along_loop(&sys, t, &y);
        let (out, _) = sys.evaluate(t, &y);
        let cross = -out.kinematic.xe * out.omega_e;
        assert_close(terms.derivative(), closed_form(&sys, t, &y) + cross, terms.scale())?;
    }

    /// Law B (plain I&I) does not satisfy eq. (33): it leaves the cross terms
    /// ve φ1 ξ1 + ωe φ2 ξ2 that the improved law's extra terms cancel. This also shows the
    /// harness can tell the two laws apart.
    #[test]
    fn plain_ii_leaves_the_cross_terms(y in loop_state(), t in 0.0..50.0f64, r in any_reference(),
                                       tau_d in prop::array::uniform2(0.0..60.0f64)) {
        let sys = system(Law::Ii, Gains::FITTED, r, tau_d);
        let terms = v_along_loop(&sys, t, &y);
        let (out, _) = sys.evaluate(t, &y);
        let xi = out.estimation_error(tau_d);
        let veh = sys.law.vehicle();
        let (phi1, phi2) = (y[2].cos() / veh.mass_kg, 1.0 / veh.inertia_kg_m2);
        let cross = out.ve * phi1 * xi[0] + out.omega_e * phi2 * xi[1];
        prop_assume!(cross.abs() > 1e-6 * terms.scale());
        assert_close(terms.derivative(), closed_form(&sys, t, &y) + cross, terms.scale())?;
    }

    /// Sontag's formula with exact estimates (τ̂d = τd) gives V̇ = −√(LfV² + |β|⁴) < 0 for
    /// V = Vk + ½ve² + ½ωe².
    #[test]
    fn sontag_formula_decreases_v(y in loop_state(), t in 0.0..50.0f64, r in any_reference(),
                                  tau_d in prop::array::uniform2(0.0..60.0f64)) {
        let sys = system(Law::Sontag, Gains::FITTED, r, tau_d);
        let mut y = y;
        y[8] = tau_d[0];
        y[9] = tau_d[1];
        let terms = v_along_loop(&sys, t, &y);
        let (out, _) = sys.evaluate(t, &y);
        let veh = sys.law.vehicle();
        let g = sys.law.gains();
        let k = &out.kinematic;
        let f1 = k.dvd - y[2].cos() / veh.mass_kg * tau_d[0];
        let f2 = k.domega_d - tau_d[1] / veh.inertia_kg_m2;
        let lfv = lyapunov::vk_rate(k, g) + out.ve * (k.xe + f1)
            + out.omega_e * (k.sin_theta_e / g.k3 + f2);
        let a = 1.0 / (veh.wheel_radius_m * veh.mass_kg);
        let b = veh.half_wheelbase_m / (veh.wheel_radius_m * veh.inertia_kg_m2);
        let beta2 = (a * out.ve).powi(2) + (b * out.omega_e).powi(2);
        assert_close(terms.derivative(), -(lfv * lfv + beta2 * beta2).sqrt(), terms.scale())?;
    }
}
