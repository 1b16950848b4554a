//! References driven by inputs vr(t), ωr(t): the paper's analytic primitives (with their
//! parameters) and raw unicycle-input samples (C¹ cubic Hermite with Bessel slopes, so
//! v̇r, ω̇r exist). The pose integrates eq. (3) from the start pose with RK4 on a 10 ms
//! grid, and a sample between grid points takes one RK4 step from the one before.

use ugv_control::integrate::rk4_step;
use ugv_control::reference::{
    Inputs, PaperReference, Pose, ReferenceInputs, ReferenceSystem, Sample, SpiralReading,
};

/// Spacing of the stored pose grid, s.
pub const GRID_DT: f64 = 0.01;

/// The input functions.
#[derive(Debug, Clone, PartialEq)]
pub enum InputSource {
    /// vr = v, ωr = 0.
    Line {
        /// m/s.
        speed: f64,
    },
    /// vr = v, ωr = A sin(f t).
    Sine {
        /// m/s.
        speed: f64,
        /// rad/s.
        amplitude: f64,
        /// rad/s.
        frequency: f64,
    },
    /// vr = v, ωr = v / radius.
    Circle {
        /// m/s.
        speed: f64,
        /// m.
        radius: f64,
    },
    /// The paper's spiral.
    Spiral(SpiralReading),
    /// Samples (t, vr, ωr), times strictly increasing from 0.
    Samples(Vec<[f64; 3]>),
}

/// Cubic Hermite value and slope on [t0, t1] with values y and slopes m at both ends.
fn hermite(t: f64, t0: f64, t1: f64, y: [f64; 2], m: [f64; 2]) -> (f64, f64) {
    let h = t1 - t0;
    let s = (t - t0) / h;
    let (s2, s3) = (s * s, s * s * s);
    let value = (2.0 * s3 - 3.0 * s2 + 1.0) * y[0]
        + (s3 - 2.0 * s2 + s) * h * m[0]
        + (-2.0 * s3 + 3.0 * s2) * y[1]
        + (s3 - s2) * h * m[1];
    let slope = (6.0 * s2 - 6.0 * s) / h * y[0]
        + (3.0 * s2 - 4.0 * s + 1.0) * m[0]
        + (-6.0 * s2 + 6.0 * s) / h * y[1]
        + (3.0 * s2 - 2.0 * s) * m[1];
    (value, slope)
}

/// Bessel slope of column `c` at sample `k`.
fn bessel(samples: &[[f64; 3]], k: usize, c: usize) -> f64 {
    let chord =
        |i: usize| (samples[i + 1][c] - samples[i][c]) / (samples[i + 1][0] - samples[i][0]);
    let n = samples.len();
    if k == 0 {
        chord(0)
    } else if k == n - 1 {
        chord(n - 2)
    } else {
        let (h0, h1) = (samples[k][0] - samples[k - 1][0], samples[k + 1][0] - samples[k][0]);
        (h1 * chord(k - 1) + h0 * chord(k)) / (h0 + h1)
    }
}

impl ReferenceInputs for InputSource {
    fn inputs(&self, t: f64) -> Inputs {
        match self {
            InputSource::Line { speed } => Inputs { v: *speed, ..Inputs::default() },
            InputSource::Sine { speed, amplitude, frequency } => {
                let (s, c) = (frequency * t).sin_cos();
                Inputs {
                    v: *speed,
                    omega: amplitude * s,
                    dv: 0.0,
                    domega: amplitude * frequency * c,
                }
            }
            InputSource::Circle { speed, radius } => {
                Inputs { v: *speed, omega: speed / radius, ..Inputs::default() }
            }
            InputSource::Spiral(r) => PaperReference::Spiral(*r).inputs(t),
            InputSource::Samples(s) => {
                let k = s.partition_point(|p| p[0] <= t).clamp(1, s.len() - 1) - 1;
                let ends =
                    |c: usize| ([s[k][c], s[k + 1][c]], [bessel(s, k, c), bessel(s, k + 1, c)]);
                let ((vy, vm), (wy, wm)) = (ends(1), ends(2));
                let (v, dv) = hermite(t, s[k][0], s[k + 1][0], vy, vm);
                let (omega, domega) = hermite(t, s[k][0], s[k + 1][0], wy, wm);
                Inputs { v, omega, dv, domega }
            }
        }
    }
}

/// An input-driven reference over [0, duration]; at rest on its final pose after that.
#[derive(Debug, Clone, PartialEq)]
pub struct InputReference {
    source: InputSource,
    duration: f64,
    grid: Vec<[f64; 3]>,
}

impl InputReference {
    /// Integrates `source` from `start` over `duration` seconds.
    pub fn new(source: InputSource, start: Pose, duration: f64) -> Self {
        let steps = (duration / GRID_DT).ceil() as usize;
        let mut grid = Vec::with_capacity(steps + 1);
        let mut p = [start.x, start.y, start.theta];
        grid.push(p);
        for k in 0..steps {
            p = rk4_step(&ReferenceSystem(&source), k as f64 * GRID_DT, &p, GRID_DT);
            grid.push(p);
        }
        InputReference { source, duration, grid }
    }

    /// Duration, s.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// The reference at `t`, s.
    pub fn sample(&self, t: f64) -> Sample {
        let tc = t.clamp(0.0, self.duration);
        let k = ((tc / GRID_DT).floor() as usize).min(self.grid.len() - 1);
        let t_k = k as f64 * GRID_DT;
        let p = rk4_step(&ReferenceSystem(&self.source), t_k, &self.grid[k], tc - t_k);
        let inputs =
            if t < 0.0 || t > self.duration { Inputs::default() } else { self.source.inputs(tc) };
        Sample { pose: Pose { x: p[0], y: p[1], theta: p[2] }, inputs }
    }

    /// Path length travelled, m (∫|vr| dt on the grid).
    pub fn length_m(&self) -> f64 {
        self.grid.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
    }
}
