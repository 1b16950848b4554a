//! References along a planar path: waypoint paths (a C² quintic spline in the chord-length
//! parameter u, timed by a speed profile that respects every limit) and timed pose lists (a
//! C² quintic spline in time itself).
//!
//! The pose is P(t) = p(u(t)) and the inputs are its exact derivatives by the chain rule:
//! vr = σ u̇, ωr = q u̇, v̇r = (σ′) u̇² + σ ü, ω̇r = q′ u̇² + q ü with σ = |p′|, q = (p′×p″)/σ²
//! (curvature times σ), and θr the tangent angle of p′, unwrapped. So eq. (3) holds exactly:
//! integrating it from the start pose with the planned vr, ωr reproduces the planned pose.

use ugv_control::DemandLimits;
use ugv_control::reference::{Inputs, Pose, Sample};

use crate::error::{ErrorKind, PlanError};
use crate::spline::{Jet, Knot, Spline, V2};

/// How far above a path's requested speed the speed demand may go to catch up with the
/// reference (the envelope still caps it).
pub const CATCH_UP_SPEED: f64 = 1.25;

/// Fewest speed-profile samples per spline segment.
pub const SAMPLES_PER_SEGMENT: usize = 8;
/// Most tangent turning between two profile samples, rad (3°): tight turns get more samples.
pub const TURN_PER_SAMPLE_RAD: f64 = 0.052;
/// The profile plans to this fraction of each limit, so that interpolation between profile
/// samples stays within the limits themselves.
pub const LIMIT_MARGIN: f64 = 0.9;

/// How u depends on time.
#[derive(Debug, Clone, PartialEq)]
enum TimeLaw {
    /// u = t (timed poses).
    Identity,
    /// u(t) is a C² quintic through the profile's knots; `segment_of[j]` is the geometry
    /// segment holding time interval j.
    Profile { times: Vec<f64>, law: Spline<1>, segment_of: Vec<usize> },
}

/// What the reference does after its last instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Ending {
    /// At rest on the last point.
    Stop,
    /// Straight on along the final heading at the final speed.
    Continue,
    /// Laps the closed path forever: times in [start, end) repeat, the heading gaining
    /// `heading_gain` rad per lap.
    Loop {
        /// Start of the periodic lap, s.
        start: f64,
        /// End of the periodic lap, s.
        end: f64,
        /// Heading gained per lap, rad (2π per counter-clockwise turn).
        heading_gain: f64,
    },
}

/// A planned reference along a path.
#[derive(Debug, Clone, PartialEq)]
pub struct PathReference {
    geometry: Spline<2>,
    /// Start parameter of every geometry segment.
    segment_starts: Vec<f64>,
    law: TimeLaw,
    /// Unwrapped heading at the start of every time interval (Profile) or segment (Identity).
    headings: Vec<f64>,
    duration: f64,
    length_m: f64,
    ending: Ending,
    /// Waypoints per lap, and how many leading points the planner added (the rover's pose).
    points_per_lap: usize,
    added_points: usize,
    /// The request's limits (waypoints, or a checked pose list), which bound the tracking loop's demands.
    limits: Option<PathLimits>,
}

fn dot(a: V2, b: V2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn cross(a: V2, b: V2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn wrap(a: f64) -> f64 {
    let two_pi = core::f64::consts::TAU;
    a - two_pi * (a / two_pi).round()
}

/// Arc length of segment `i` of `s` between `u0` and `u1` (3-point Gauss–Legendre).
fn arc_length(s: &Spline<2>, i: usize, u0: f64, u1: f64) -> f64 {
    const X: [f64; 3] = [-0.774_596_669_241_483_4, 0.0, 0.774_596_669_241_483_4];
    const W: [f64; 3] = [5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0];
    let (mid, half) = (0.5 * (u0 + u1), 0.5 * (u1 - u0));
    X.iter().zip(W).map(|(x, w)| w * half * norm(s.jet(i, mid + half * x).d1)).sum()
}

fn norm(a: V2) -> f64 {
    dot(a, a).sqrt()
}

/// Inputs of eq. (3) from the geometry jet `g` at u and the time-law jet (u̇, ü).
#[inline]
fn inputs(g: &Jet<2>, du: f64, ddu: f64) -> Inputs {
    let sigma2 = dot(g.d1, g.d1);
    let sigma = sigma2.sqrt();
    let d = dot(g.d1, g.d2);
    let c = cross(g.d1, g.d2);
    let q = c / sigma2;
    let dq = cross(g.d1, g.d3) / sigma2 - 2.0 * c * d / (sigma2 * sigma2);
    Inputs {
        v: sigma * du,
        omega: q * du,
        dv: d / sigma * du * du + sigma * ddu,
        domega: dq * du * du + q * ddu,
    }
}

/// What the profile needs of one path sample.
struct ProfileSample {
    u: f64,
    segment: usize,
    sigma: f64,
    /// dσ/du = (p′·p″)/σ.
    dsigma: f64,
    /// Speed limit here, m/s.
    v_max: f64,
}

/// Inputs of [`PathReference::waypoints`].
pub struct WaypointInput<'a> {
    /// Points to pass through.
    pub points: &'a [V2],
    /// Requested heading at each point.
    pub headings: &'a [Option<f64>],
    /// Speed cap at each point (applies from there on).
    pub speed_caps: &'a [Option<f64>],
    /// Names each point's field in errors, e.g. `points[3]`.
    pub field: &'a dyn Fn(usize) -> String,
    /// Speed at the first point, m/s (0: from rest; capped by the limits there).
    pub start_speed: f64,
}

/// Limits, already validated positive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathLimits {
    /// m/s.
    pub speed: f64,
    /// m/s².
    pub accel: f64,
    /// rad/s.
    pub angular_rate: f64,
    /// m/s².
    pub lateral_accel: f64,
    /// m.
    pub min_turn_radius: f64,
}

/// Profile samples for segment `seg` (start `u0`, length `h`): enough that the tangent
/// turns at most [`TURN_PER_SAMPLE_RAD`] between two of them.
fn samples_for(geometry: &Spline<2>, seg: usize, u0: f64, h: f64) -> usize {
    const PROBES: usize = 32;
    // The heading change between probes (the angle between their tangents), however
    // sharply it happens in between.
    let tangent = |k: usize| geometry.jet(seg, u0 + h * k as f64 / PROBES as f64).d1;
    let mut previous = tangent(0);
    let mut turning = 0.0;
    for k in 1..=PROBES {
        let t = tangent(k);
        turning += cross(previous, t).atan2(dot(previous, t)).abs();
        previous = t;
    }
    ((turning / TURN_PER_SAMPLE_RAD).ceil() as usize).clamp(SAMPLES_PER_SEGMENT, 1024)
}

/// Most profile refinements before giving up.
const MAX_REFINEMENTS: usize = 30;
/// The checked points must stay within this fraction of every limit, so that the motion
/// between them stays within the limit itself.
const CHECK_TARGET: f64 = 0.99;
/// Points checked inside every profile interval.
const CHECKS_PER_INTERVAL: usize = 8;

/// The speed profile (forward/backward passes with per-interval accelerations `accel`,
/// from `start_speed` (within the first sample's limit), to rest when `at_rest_end`) as knot
/// times and the C² time law u(t).
fn time_law(
    samples: &[ProfileSample],
    ds: &[f64],
    accel: &[f64],
    start_speed: f64,
    at_rest_end: bool,
) -> TimeKnots {
    let m = samples.len();
    let mut v: Vec<f64> = samples.iter().map(|s| s.v_max).collect();
    v[0] = v[0].min(start_speed);
    if at_rest_end {
        v[m - 1] = 0.0;
    }
    for j in 0..m - 1 {
        v[j + 1] = v[j + 1].min((v[j] * v[j] + 2.0 * accel[j] * ds[j]).sqrt());
    }
    for j in (0..m - 1).rev() {
        v[j] = v[j].min((v[j + 1] * v[j + 1] + 2.0 * accel[j] * ds[j]).sqrt());
    }
    let mut times = Vec::with_capacity(m);
    times.push(0.0);
    for j in 0..m - 1 {
        times.push(times[j] + 2.0 * ds[j] / (v[j] + v[j + 1]));
    }
    let a: Vec<f64> =
        (0..m - 1).map(|j| (v[j + 1] * v[j + 1] - v[j] * v[j]) / (2.0 * ds[j])).collect();
    let knot_accel: Vec<f64> = (0..m)
        .map(|j| match j {
            0 => a[0],
            _ if j == m - 1 => a[m - 2],
            _ => 0.5 * (a[j - 1] + a[j]),
        })
        .collect();
    let knots: Vec<Knot<1>> = (0..m)
        .map(|j| {
            let s = &samples[j];
            let du = v[j] / s.sigma;
            Knot {
                u: times[j],
                p: [s.u],
                d1: [du],
                d2: [(knot_accel[j] - s.dsigma * du * du) / s.sigma],
            }
        })
        .collect();
    TimeKnots { law: Spline::from_knots(&knots), times, v, knot_accel }
}

/// A speed profile as a time law, with the knot speeds and accelerations it came from.
struct TimeKnots {
    times: Vec<f64>,
    law: Spline<1>,
    v: Vec<f64>,
    knot_accel: Vec<f64>,
}

/// The largest ratio of speed, tangential and lateral acceleration and yaw rate to their
/// limits at points inside interval `j` of the time law.
fn interval_excess(
    geometry: &Spline<2>,
    tk: &TimeKnots,
    segment: usize,
    j: usize,
    limits: &PathLimits,
) -> f64 {
    let (t0, t1) = (tk.times[j], tk.times[j + 1]);
    // An interval's first point is its predecessor's last (the checked rates are continuous).
    let first = usize::from(j > 0);
    (first..=CHECKS_PER_INTERVAL)
        .map(|k| {
            let t = t0 + (t1 - t0) * k as f64 / CHECKS_PER_INTERVAL as f64;
            let l = tk.law.jet(j, t);
            let u = inputs(&geometry.jet(segment, l.p[0]), l.d1[0], l.d2[0]);
            (u.v.abs() / limits.speed)
                .max(u.dv.abs() / limits.accel)
                .max(u.omega.abs() / limits.angular_rate)
                .max((u.v * u.omega).abs() / limits.lateral_accel)
        })
        .fold(0.0, f64::max)
}

impl PathReference {
    /// Plans a waypoint path: `laps` = None for an open path ending as `stop`, or
    /// Some(n) for a closed path of n points per lap (the input then holds three laps and the
    /// closing point, and the middle lap becomes the periodic one).
    pub fn waypoints(
        input: &WaypointInput,
        limits: PathLimits,
        stop: bool,
        laps: Option<usize>,
        added_points: usize,
    ) -> Result<Self, PlanError> {
        let pts = input.points;
        let n = pts.len();
        let mut u = Vec::with_capacity(n);
        u.push(0.0);
        for k in 1..n {
            u.push(u[k - 1] + norm([pts[k][0] - pts[k - 1][0], pts[k][1] - pts[k - 1][1]]));
        }
        let knots = crate::spline::knots_through(pts, &u, input.headings, true).map_err(|k| {
            PlanError::new(
                ErrorKind::Infeasible,
                (input.field)(k),
                "the path folds back on itself here (its neighbours' chords cancel): add a point beside it",
            )
        })?;
        let geometry = Spline::from_knots(&knots);

        // Profile samples with their speed limits; the curvature at each sample is the
        // largest of its own and the two half-way points beside it.
        let cap = |seg: usize| {
            (0..=seg)
                .rev()
                .find_map(|k| input.speed_caps[k])
                .map_or(limits.speed, |c| c.min(limits.speed))
        };
        let kappa_at = |seg: usize, uu: f64| {
            let g = geometry.jet(seg, uu);
            let sigma = norm(g.d1);
            (g, sigma, cross(g.d1, g.d2).abs() / (sigma * sigma * sigma))
        };
        let mut samples = Vec::with_capacity((n - 1) * SAMPLES_PER_SEGMENT + 1);
        let mut first_sample = Vec::with_capacity(n);
        for seg in 0..n - 1 {
            let h = u[seg + 1] - u[seg];
            let count_here = samples_for(&geometry, seg, u[seg], h);
            let step = h / count_here as f64;
            let last = seg == n - 2;
            let count = if last { count_here + 1 } else { count_here };
            first_sample.push(samples.len());
            for m in 0..count {
                let uu = u[seg] + step * m as f64;
                let (g, sigma, mut kappa) = kappa_at(seg, uu);
                if uu - 0.5 * step > 0.0 {
                    let before = if m == 0 { seg - 1 } else { seg };
                    kappa = kappa.max(kappa_at(before, uu - 0.5 * step).2);
                }
                if !(last && m == count_here) {
                    kappa = kappa.max(kappa_at(seg, uu + 0.5 * step).2);
                }
                if kappa * limits.min_turn_radius > 1.0 {
                    return Err(PlanError::new(
                        ErrorKind::Infeasible,
                        (input.field)(seg + 1),
                        format!(
                            "the path towards this point turns with a radius of {:.3} m, below limits.min_turn_radius_m = {}",
                            1.0 / kappa,
                            limits.min_turn_radius
                        ),
                    ));
                }
                let mut v_max = cap(seg) * LIMIT_MARGIN;
                if m == 0 && seg > 0 {
                    v_max = v_max.min(cap(seg - 1) * LIMIT_MARGIN);
                }
                if kappa > 0.0 {
                    v_max = v_max
                        .min((limits.lateral_accel * LIMIT_MARGIN / kappa).sqrt())
                        .min(limits.angular_rate * LIMIT_MARGIN / kappa);
                }
                samples.push(ProfileSample {
                    u: uu,
                    segment: seg,
                    sigma,
                    dsigma: dot(g.d1, g.d2) / sigma,
                    v_max,
                });
            }
        }
        let ds: Vec<f64> = samples
            .windows(2)
            .map(|w| arc_length(&geometry, w[0].segment, w[0].u, w[1].u))
            .collect();
        let m = samples.len();
        let segment_of: Vec<usize> = samples[..m - 1].iter().map(|s| s.segment).collect();

        // Profile, then check every interval between its knots and slow down where the
        // interpolated motion breaks a limit, until none does.
        let at_rest_end = stop && laps.is_none();
        let mut accel = vec![limits.accel * LIMIT_MARGIN; m - 1];
        let mut rounds = 0;
        let mut tk = time_law(&samples, &ds, &accel, input.start_speed, at_rest_end);
        let mut excess: Vec<f64> = (0..m - 1)
            .map(|j| interval_excess(&geometry, &tk, segment_of[j], j, &limits))
            .collect();
        while excess.iter().any(|&r| r > CHECK_TARGET) {
            rounds += 1;
            if rounds > MAX_REFINEMENTS {
                return Err(PlanError::new(
                    ErrorKind::Infeasible,
                    "points",
                    "no speed profile within the limits was found",
                ));
            }
            for (j, &r) in excess.iter().enumerate() {
                if r > CHECK_TARGET {
                    let slow = 0.97 * CHECK_TARGET / r;
                    samples[j].v_max *= slow;
                    samples[j + 1].v_max *= slow;
                    accel[j] *= slow;
                }
            }
            let next = time_law(&samples, &ds, &accel, input.start_speed, at_rest_end);
            // Only intervals whose knot speeds or accelerations moved need a new check.
            let moved = |i: usize| next.v[i] != tk.v[i] || next.knot_accel[i] != tk.knot_accel[i];
            for j in 0..m - 1 {
                if moved(j) || moved(j + 1) {
                    excess[j] = interval_excess(&geometry, &next, segment_of[j], j, &limits);
                }
            }
            tk = next;
        }
        let TimeKnots { times, law, .. } = tk;

        let mut headings = Vec::with_capacity(m - 1);
        let mut previous = knots[0].d1[1].atan2(knots[0].d1[0]);
        for s in &samples[..m - 1] {
            let g = geometry.jet(s.segment, s.u);
            let heading = previous + wrap(g.d1[1].atan2(g.d1[0]) - previous);
            headings.push(heading);
            previous = heading;
        }
        let duration = times[m - 1];
        let (ending, length_m) = match laps {
            Some(per_lap) => {
                let (i1, i2) = (first_sample[per_lap], first_sample[2 * per_lap]);
                let ending = Ending::Loop {
                    start: times[i1],
                    end: times[i2],
                    heading_gain: headings[i2] - headings[i1],
                };
                (ending, ds[i1..i2].iter().sum())
            }
            None if stop => (Ending::Stop, ds.iter().sum()),
            None => (Ending::Continue, ds.iter().sum()),
        };
        Ok(PathReference {
            segment_starts: u[..n - 1].to_vec(),
            geometry,
            law: TimeLaw::Profile { times, law, segment_of },
            headings,
            duration,
            length_m,
            ending,
            points_per_lap: laps.unwrap_or(n),
            added_points,
            limits: Some(limits),
        })
    }

    /// A timed pose list: the spline runs in time, its knots at the poses' times (shifted so
    /// the first is 0). `headings` fix the tangent direction where given.
    pub fn timed(points: &[V2], times: &[f64], headings: &[Option<f64>]) -> Result<Self, usize> {
        let t0 = times[0];
        let u: Vec<f64> = times.iter().map(|t| t - t0).collect();
        let knots = crate::spline::knots_through(points, &u, headings, false)?;
        let geometry = Spline::from_knots(&knots);
        let n = points.len();
        let mut headings = Vec::with_capacity(n - 1);
        let mut previous = knots[0].d1[1].atan2(knots[0].d1[0]);
        for k in &knots[..n - 1] {
            let heading = previous + wrap(k.d1[1].atan2(k.d1[0]) - previous);
            headings.push(heading);
            previous = heading;
        }
        let length_m = (0..n - 1).map(|i| arc_length(&geometry, i, u[i], u[i + 1])).sum();
        Ok(PathReference {
            segment_starts: u[..n - 1].to_vec(),
            geometry,
            law: TimeLaw::Identity,
            headings,
            duration: u[n - 1],
            length_m,
            ending: Ending::Stop,
            points_per_lap: n,
            added_points: 0,
            limits: None,
        })
    }

    /// The same path, marked as planned within `limits`.
    pub fn within(self, limits: PathLimits) -> Self {
        PathReference { limits: Some(limits), ..self }
    }

    /// The limits the tracking loop's demands keep to ([`DemandLimits`]), where the request
    /// set them: its yaw rate, and its speed with [`CATCH_UP_SPEED`] of headroom. The
    /// reference runs at up to the request's speed; a rover behind it (an offset start, a
    /// slip) needs to go faster than the reference to close the gap, which a demand capped at
    /// that same speed never lets it do while the path cruises at its limit.
    pub fn demand_limits(&self) -> Option<DemandLimits> {
        self.limits.map(|l| DemandLimits {
            speed_mps: l.speed * CATCH_UP_SPEED,
            yaw_rate_radps: l.angular_rate,
        })
    }

    /// Duration of the plan, s (for a loop: up to the end of the first periodic lap).
    pub fn duration(&self) -> f64 {
        match self.ending {
            Ending::Loop { end, .. } => end,
            _ => self.duration,
        }
    }

    /// Path length, m (for a loop: one lap).
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// What happens after the last instant.
    pub fn ending(&self) -> Ending {
        self.ending
    }

    /// Maps `t` into the planned time range: (time on the plan, heading offset of the laps).
    fn fold(&self, t: f64) -> (f64, f64) {
        match self.ending {
            Ending::Loop { start, end, heading_gain } if t >= end => {
                let period = end - start;
                let laps = ((t - start) / period).floor();
                (start + (t - start - laps * period), laps * heading_gain)
            }
            _ => (t.clamp(0.0, self.duration), 0.0),
        }
    }

    /// (geometry segment, interval index, u, u̇, ü) at plan time `t` within [0, duration].
    fn locate(&self, t: f64) -> (usize, usize, f64, f64, f64) {
        match &self.law {
            TimeLaw::Identity => {
                let i = self.segment_starts.partition_point(|&u0| u0 <= t).saturating_sub(1);
                (i, i, t, 1.0, 0.0)
            }
            TimeLaw::Profile { times, law, segment_of } => {
                let j = times
                    .partition_point(|&tj| tj <= t)
                    .saturating_sub(1)
                    .min(segment_of.len() - 1);
                let jet = law.jet(j, t);
                (segment_of[j], j, jet.p[0], jet.d1[0], jet.d2[0])
            }
        }
    }

    /// The reference at time `t`, s, from the start of the plan.
    pub fn sample(&self, t: f64) -> Sample {
        let (tp, heading_offset) = self.fold(t);
        let (seg, interval, u, du, ddu) = self.locate(tp);
        let g = self.geometry.jet(seg, u);
        let base = self.headings[interval];
        let theta = base + wrap(g.d1[1].atan2(g.d1[0]) - base) + heading_offset;
        let mut pose = Pose { x: g.p[0], y: g.p[1], theta };
        let mut u_in = inputs(&g, du, ddu);
        let beyond = t - tp;
        if t < 0.0 || (beyond > 0.0 && self.ending == Ending::Stop) {
            u_in = Inputs::default();
        } else if beyond > 0.0 && self.ending == Ending::Continue {
            let (s, c) = theta.sin_cos();
            pose.x += c * u_in.v * beyond;
            pose.y += s * u_in.v * beyond;
            u_in = Inputs { v: u_in.v, ..Inputs::default() };
        }
        Sample { pose, inputs: u_in }
    }

    /// Index (in the request's points) of the waypoint being approached at time `t`.
    pub fn waypoint_index(&self, t: f64) -> usize {
        let (tp, _) = self.fold(t);
        let (seg, ..) = self.locate(tp);
        let approaching = (seg + 1) % self.points_per_lap.max(1);
        approaching.saturating_sub(self.added_points)
    }
}
