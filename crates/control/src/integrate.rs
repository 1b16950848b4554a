//! Fixed-step classical Runge–Kutta (RK4) for any ODE ẏ = f(t, y) of fixed dimension N.
//! Local error O(dt⁵), global error O(dt⁴): halving dt divides the error by about 16.

/// An ordinary differential equation ẏ = f(t, y) with an N-dimensional state.
pub trait Ode<const N: usize> {
    /// f(t, y): the time derivative of `y` at time `t`.
    fn rate(&self, t: f64, y: &[f64; N]) -> [f64; N];
}

/// y + h·k, component-wise.
pub fn axpy<const N: usize>(y: &[f64; N], h: f64, k: &[f64; N]) -> [f64; N] {
    core::array::from_fn(|i| y[i] + h * k[i])
}

/// One RK4 step of size `dt` from (t, y), given k1 = f(t, y) already evaluated
/// (callers that need the output at the start of the step compute it once).
pub fn rk4_step_from<const N: usize>(
    ode: &impl Ode<N>,
    t: f64,
    y: &[f64; N],
    dt: f64,
    k1: &[f64; N],
) -> [f64; N] {
    let half = 0.5 * dt;
    let k2 = ode.rate(t + half, &axpy(y, half, k1));
    let k3 = ode.rate(t + half, &axpy(y, half, &k2));
    let k4 = ode.rate(t + dt, &axpy(y, dt, &k3));
    core::array::from_fn(|i| y[i] + dt / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]))
}

/// One RK4 step of size `dt` from (t, y).
pub fn rk4_step<const N: usize>(ode: &impl Ode<N>, t: f64, y: &[f64; N], dt: f64) -> [f64; N] {
    rk4_step_from(ode, t, y, dt, &ode.rate(t, y))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ẏ = −y + sin t, whose solution from y(0) = 0 is (sin t − cos t + e^−t)/2.
    struct Forced;
    impl Ode<1> for Forced {
        fn rate(&self, t: f64, y: &[f64; 1]) -> [f64; 1] {
            [-y[0] + t.sin()]
        }
    }

    fn error_at_one(dt: f64) -> f64 {
        let n = (1.0 / dt).round() as usize;
        let mut y = [0.0];
        for i in 0..n {
            y = rk4_step(&Forced, i as f64 * dt, &y, dt);
        }
        let exact = 0.5 * (1f64.sin() - 1f64.cos() + (-1f64).exp());
        (y[0] - exact).abs()
    }

    #[test]
    fn rk4_is_fourth_order_on_a_forced_linear_ode() {
        let ratio = error_at_one(0.05) / error_at_one(0.025);
        assert!((14.0..18.0).contains(&ratio), "error ratio {ratio}");
    }
}
