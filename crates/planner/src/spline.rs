//! A C² quintic Hermite spline p(u) in D dimensions (D = 2 for planar paths, D = 1 for
//! time laws): each segment interpolates position, first and second derivative at both
//! knots, so position, tangent and curvature are continuous by construction. For planar
//! paths the knot derivatives come from the neighbours (Bessel tangents, averaged
//! cubic-Hermite second derivatives), or from a requested heading.

/// A 2-vector (x, y).
pub type V2 = [f64; 2];

/// Position and derivatives of the spline at one parameter value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jet<const D: usize> {
    /// p(u).
    pub p: [f64; D],
    /// p'(u).
    pub d1: [f64; D],
    /// p''(u).
    pub d2: [f64; D],
    /// p'''(u).
    pub d3: [f64; D],
}

/// Data of one knot: parameter, position, first and second derivative.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Knot<const D: usize> {
    /// Parameter value u.
    pub u: f64,
    /// Position.
    pub p: [f64; D],
    /// First derivative dp/du.
    pub d1: [f64; D],
    /// Second derivative d²p/du².
    pub d2: [f64; D],
}

#[derive(Debug, Clone, PartialEq)]
struct Segment<const D: usize> {
    u0: f64,
    inv_h: f64,
    /// Monomial coefficients in τ = (u − u0)/h, per coordinate.
    c: [[f64; 6]; D],
}

/// A C² quintic Hermite spline through knots.
#[derive(Debug, Clone, PartialEq)]
pub struct Spline<const D: usize> {
    segments: Vec<Segment<D>>,
}

fn sub(a: V2, b: V2) -> V2 {
    [a[0] - b[0], a[1] - b[1]]
}

fn norm(a: V2) -> f64 {
    a[0].hypot(a[1])
}

impl<const D: usize> Spline<D> {
    /// The spline through `knots` (parameters strictly increasing, at least two knots).
    pub fn from_knots(knots: &[Knot<D>]) -> Self {
        let segments = knots
            .windows(2)
            .map(|w| {
                let (k0, k1) = (&w[0], &w[1]);
                let h = k1.u - k0.u;
                let c = core::array::from_fn(|i| {
                    let (p0, p1) = (k0.p[i], k1.p[i]);
                    let (v0, v1) = (h * k0.d1[i], h * k1.d1[i]);
                    let (a0, a1) = (h * h * k0.d2[i], h * h * k1.d2[i]);
                    [
                        p0,
                        v0,
                        0.5 * a0,
                        10.0 * (p1 - p0) - 6.0 * v0 - 4.0 * v1 - 1.5 * a0 + 0.5 * a1,
                        -15.0 * (p1 - p0) + 8.0 * v0 + 7.0 * v1 + 1.5 * a0 - a1,
                        6.0 * (p1 - p0) - 3.0 * (v0 + v1) - 0.5 * a0 + 0.5 * a1,
                    ]
                });
                Segment { u0: k0.u, inv_h: 1.0 / h, c }
            })
            .collect();
        Spline { segments }
    }

    /// Number of segments.
    pub fn len(&self) -> usize {
        self.segments.len()
    }

    /// True when the spline has no segment.
    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }

    /// Start of segment `i`'s parameter range.
    pub fn segment_start(&self, i: usize) -> f64 {
        self.segments[i].u0
    }

    /// Position and derivatives at `u`, evaluated on segment `i`.
    #[inline]
    pub fn jet(&self, i: usize, u: f64) -> Jet<D> {
        let s = &self.segments[i];
        let inv = s.inv_h;
        let tau = (u - s.u0) * inv;
        let mut jet = Jet { p: [0.0; D], d1: [0.0; D], d2: [0.0; D], d3: [0.0; D] };
        for k in 0..D {
            let c = &s.c[k];
            jet.p[k] =
                c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))));
            let d1 = c[1]
                + tau * (2.0 * c[2] + tau * (3.0 * c[3] + tau * (4.0 * c[4] + tau * 5.0 * c[5])));
            let d2 = 2.0 * c[2] + tau * (6.0 * c[3] + tau * (12.0 * c[4] + tau * 20.0 * c[5]));
            let d3 = 6.0 * c[3] + tau * (24.0 * c[4] + tau * 60.0 * c[5]);
            jet.d1[k] = d1 * inv;
            jet.d2[k] = d2 * inv * inv;
            jet.d3[k] = d3 * inv * inv * inv;
        }
        jet
    }
}

/// Knots through `points` with parameters `u` (strictly increasing). Tangents: the Bessel
/// tangent (the derivative of the parabola through each point and its neighbours; the chord
/// at the ends), turned to `headings[k]` where given, and scaled to unit length when
/// `unit_speed` (a chord-length parameter) or kept at the Bessel length (a time parameter).
/// Second derivatives are averaged from the cubic Hermite segments on either side. Returns
/// the index of a point whose neighbours' chords cancel (the path folds back on itself
/// there), which has no tangent.
pub fn knots_through(
    points: &[V2],
    u: &[f64],
    headings: &[Option<f64>],
    unit_speed: bool,
) -> Result<Vec<Knot<2>>, usize> {
    let n = points.len();
    let chord = |k: usize| {
        let h = u[k + 1] - u[k];
        let d = sub(points[k + 1], points[k]);
        [d[0] / h, d[1] / h]
    };
    let mut tangents = Vec::with_capacity(n);
    for k in 0..n {
        let bessel = if k == 0 {
            chord(0)
        } else if k == n - 1 {
            chord(n - 2)
        } else {
            let (h0, h1) = (u[k] - u[k - 1], u[k + 1] - u[k]);
            let (d0, d1) = (chord(k - 1), chord(k));
            [(h1 * d0[0] + h0 * d1[0]) / (h0 + h1), (h1 * d0[1] + h0 * d1[1]) / (h0 + h1)]
        };
        let len = norm(bessel);
        if len.is_nan() || len <= 1e-9 {
            return Err(k);
        }
        let dir = match headings[k] {
            Some(psi) => [psi.cos(), psi.sin()],
            None => [bessel[0] / len, bessel[1] / len],
        };
        let speed = if unit_speed { 1.0 } else { len };
        tangents.push([dir[0] * speed, dir[1] * speed]);
    }
    let second = |k: usize| -> V2 {
        // Cubic Hermite second derivative at the end of segment k−1 and start of segment k.
        let left = (k > 0).then(|| {
            let h = u[k] - u[k - 1];
            let dp = sub(points[k], points[k - 1]);
            let (m0, m1) = (tangents[k - 1], tangents[k]);
            core::array::from_fn(|i| (-6.0 * dp[i] + h * (2.0 * m0[i] + 4.0 * m1[i])) / (h * h))
        });
        let right = (k + 1 < n).then(|| {
            let h = u[k + 1] - u[k];
            let dp = sub(points[k + 1], points[k]);
            let (m0, m1) = (tangents[k], tangents[k + 1]);
            core::array::from_fn(|i| (6.0 * dp[i] - h * (4.0 * m0[i] + 2.0 * m1[i])) / (h * h))
        });
        match (left, right) {
            (Some(l), Some(r)) => {
                let (h0, h1) = (u[k] - u[k - 1], u[k + 1] - u[k]);
                core::array::from_fn(|i: usize| (h1 * l[i] + h0 * r[i]) / (h0 + h1))
            }
            (Some(l), None) => l,
            (None, Some(r)) => r,
            (None, None) => [0.0; 2],
        }
    };
    Ok((0..n).map(|k| Knot { u: u[k], p: points[k], d1: tangents[k], d2: second(k) }).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_interpolate_their_knot_data() {
        let k0 = Knot { u: 1.0, p: [0.0, 1.0], d1: [1.0, 0.5], d2: [0.2, -0.3] };
        let k1 = Knot { u: 3.5, p: [2.0, 0.0], d1: [0.0, -1.0], d2: [-0.4, 0.1] };
        let s = Spline::from_knots(&[k0, k1]);
        for (k, u) in [(k0, 1.0), (k1, 3.5)] {
            let s: &Spline<2> = &s;
            let j = s.jet(0, u);
            for i in 0..2 {
                assert!((j.p[i] - k.p[i]).abs() < 1e-12);
                assert!((j.d1[i] - k.d1[i]).abs() < 1e-12);
                assert!((j.d2[i] - k.d2[i]).abs() < 1e-12);
            }
        }
        // d3 is the derivative of d2.
        let h = 1e-6;
        let (a, b) = (s.jet(0, 2.0 + h), s.jet(0, 2.0 - h));
        let fd = (a.d2[0] - b.d2[0]) / (2.0 * h);
        assert!((s.jet(0, 2.0).d3[0] - fd).abs() < 1e-6);
    }

    #[test]
    fn collinear_points_give_a_straight_line() {
        let pts = [[0.0, 0.0], [1.0, 1.0], [3.0, 3.0]];
        let u = [0.0, 2f64.sqrt(), 3.0 * 2f64.sqrt()];
        let knots = knots_through(&pts, &u, &[None; 3], true).unwrap();
        let s = Spline::from_knots(&knots);
        for (i, (u0, u1)) in [(u[0], u[1]), (u[1], u[2])].into_iter().enumerate() {
            for f in [0.1, 0.5, 0.9] {
                let j = s.jet(i, u0 + f * (u1 - u0));
                assert!((j.p[0] - j.p[1]).abs() < 1e-12, "off the line at {j:?}");
                assert!((j.d1[0] * j.d2[1] - j.d1[1] * j.d2[0]).abs() < 1e-12, "curved");
            }
        }
    }

    #[test]
    fn a_fold_back_has_no_tangent() {
        let pts = [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]];
        assert_eq!(knots_through(&pts, &[0.0, 1.0, 2.0], &[None; 3], true), Err(1));
    }
}
