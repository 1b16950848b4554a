//! A planned trajectory as a map draws it: the reference of eqs. (3)–(4) sampled every
//! [`SAMPLE_S`] (at most [`MAX_POINTS`] points, a loop for one lap) and the waypoints it was
//! asked to pass through.

use serde::Serialize;
use ugv_planner::{Plan, TrajectoryRequest};

/// Sampling interval, s.
pub const SAMPLE_S: f64 = 0.05;

/// The most points a polyline has (longer plans are sampled more coarsely).
pub const MAX_POINTS: usize = 2000;

/// The planned path (ENU, m).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct PlanPath {
    /// Planned duration, s.
    pub duration_s: f64,
    /// Planned length, m.
    pub length_m: f64,
    /// The reference positions `[x_m, y_m]`, from the start to the end.
    pub points: Vec<[f64; 2]>,
    /// The requested waypoints or poses `[x_m, y_m]` (none for primitives and input samples).
    pub waypoints: Vec<[f64; 2]>,
}

impl PlanPath {
    /// The path of `plan`, planned from `request`.
    pub fn of(plan: &Plan, request: &TrajectoryRequest) -> Self {
        let duration = plan.duration();
        let n = ((duration / SAMPLE_S).ceil() as usize).clamp(1, MAX_POINTS - 1);
        let points = (0..=n)
            .map(|k| {
                let p = plan.sample(duration * k as f64 / n as f64).pose;
                [p.x, p.y]
            })
            .collect();
        let waypoints = match request {
            TrajectoryRequest::Waypoints(w) => w.points.iter().map(|p| [p.x_m, p.y_m]).collect(),
            TrajectoryRequest::TimedPoses(t) => t.poses.iter().map(|p| [p.x_m, p.y_m]).collect(),
            TrajectoryRequest::Primitive(_) | TrajectoryRequest::Unicycle(_) => Vec::new(),
        };
        PlanPath { duration_s: duration, length_m: plan.length_m(), points, waypoints }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_path_runs_from_its_start_to_its_last_waypoint_in_bounded_points() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/paths/square.json"
        ))
        .unwrap();
        let request: TrajectoryRequest = serde_json::from_str(&text).unwrap();
        let plan = ugv_planner::plan(&request, None, &ugv_planner::Bounds::default()).unwrap();
        let path = PlanPath::of(&plan, &request);
        assert_eq!(path.waypoints.len(), 9);
        assert!(
            path.points.len() <= MAX_POINTS && path.points.len() > 100,
            "{}",
            path.points.len()
        );
        let (first, last) = (path.points[0], *path.points.last().unwrap());
        assert!(first[0].hypot(first[1]) < 1e-9, "{first:?}");
        assert!((last[0] - 0.0).hypot(last[1] - 0.5) < 1e-6, "ends at the last waypoint: {last:?}");
        let step = path.points.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]));
        assert!(step.fold(0.0, f64::max) < 1.0 * SAMPLE_S + 1e-9, "at most 1 m/s × the interval");
    }
}
