//! Checking a route: whether the robot can drive a world's route with a clearance from its
//! walls and obstacles ([`World::check_route`]), and reading a world file with that check
//! ([`World::from_world_file`]).

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use super::{Obstacle, SegmentSource, World, v};
use crate::SimError;
use crate::error::check_range;
use crate::trajectory::{Trajectory, TrajectoryConfig, follow_route};

/// The clearance (m) every built-in world's route keeps from walls and obstacles, on the
/// trajectory the robot actually drives: the default of [`RouteCheck`].
pub const ROUTE_CLEARANCE: f64 = 0.3;

/// How [`World::check_route`] checks a route: the clearance to keep and how the robot drives
/// (the corners it rounds depend on it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouteCheck {
    /// Smallest distance (m) allowed between the robot's centre and any wall or obstacle,
    /// anywhere on the sampled trajectory.
    pub clearance: f64,
    /// How the robot follows the route (use the simulated log's
    /// [`LogConfig::trajectory`](crate::LogConfig::trajectory)).
    pub trajectory: TrajectoryConfig,
}

impl RouteCheck {
    /// [`ROUTE_CLEARANCE`] (0.3 m) along [`TrajectoryConfig::indoor`]: what the built-in
    /// worlds pass.
    #[must_use]
    pub fn standard() -> Self {
        Self { clearance: ROUTE_CLEARANCE, trajectory: TrajectoryConfig::indoor() }
    }

    /// [`ROUTE_CLEARANCE`] along `trajectory`.
    #[must_use]
    pub fn along(trajectory: TrajectoryConfig) -> Self {
        Self { clearance: ROUTE_CLEARANCE, trajectory }
    }
}

impl Default for RouteCheck {
    fn default() -> Self {
        Self::standard()
    }
}

/// The closest approach of a route that passed [`World::check_route`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteClearance {
    /// Smallest distance from the robot to a wall or obstacle (m).
    pub distance: f64,
    /// Where the robot is then (world frame, m).
    pub at: Vector2<f64>,
    /// Time since the start of the route (s).
    pub time: f64,
    /// The nearest segment there ([`World::segments`] index).
    pub segment: usize,
    /// Length of the sampled trajectory (m).
    pub path_length: f64,
}

/// `(x, y)` as written in a world file.
fn pt(p: &Vector2<f64>) -> String {
    format!("({}, {})", p.x, p.y)
}

/// `(x, y)` of a computed point, to the millimetre.
fn ptf(p: &Vector2<f64>) -> String {
    format!("({:.3}, {:.3})", p.x, p.y)
}

/// Distance from `p` to the segment `a`–`b`.
fn distance_to_leg(p: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    let d = b - a;
    let len2 = d.norm_squared();
    let s = if len2 > 0.0 { ((p - a).dot(&d) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (p - (a + d * s)).norm()
}

/// Whether `p` lies strictly inside the polygon `vertices` (even-odd rule).
fn inside_polygon(p: &Vector2<f64>, vertices: &[Vector2<f64>]) -> bool {
    let n = vertices.len();
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (vertices[i], vertices[(i + n - 1) % n]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
    }
    inside
}

impl World {
    /// Segment `index` in words: `wall polyline 3 edge 0 from (4, 4) to (8, 4)` or
    /// `obstacle 2 (box centred at (1, 2)) edge 1 from (..) to (..)`.
    #[must_use]
    pub fn describe_segment(&self, index: usize) -> String {
        let Some(s) = self.segments.get(index) else {
            return format!("segment {index} (the world has {})", self.segments.len());
        };
        let [a, b] = s.endpoints;
        match s.source {
            SegmentSource::Wall { .. } => {
                format!("{} from {} to {}", s.source, ptf(&a), ptf(&b))
            }
            SegmentSource::Obstacle { obstacle, edge } => {
                let what = match self.spec.obstacles.get(obstacle) {
                    Some(Obstacle::Box { center, .. }) => {
                        format!("box centred at {}", pt(&v(*center)))
                    }
                    Some(Obstacle::Pillar { center, .. }) => {
                        format!("pillar centred at {}", pt(&v(*center)))
                    }
                    None => "unknown".into(),
                };
                format!("obstacle {obstacle} ({what}) edge {edge} from {} to {}", ptf(&a), ptf(&b))
            }
        }
    }

    /// The nearest segment to `p` and its distance (m); `None` only for a world without
    /// segments, which [`World::new`] refuses. A linear scan: for reports, not for inner loops.
    #[must_use]
    pub fn nearest_segment(&self, p: &Vector2<f64>) -> Option<(usize, f64)> {
        self.segments
            .iter()
            .enumerate()
            .map(|(k, s)| (k, s.segment.distance_to_point(p)))
            .min_by(|x, y| x.1.total_cmp(&y.1))
    }

    /// Checks that the robot can drive the world's route: at least two distinct waypoints, no
    /// waypoint inside an obstacle, no leg (straight line between consecutive waypoints)
    /// crossing or touching a wall or an obstacle, and the trajectory actually driven
    /// ([`follow_route`] with `check.trajectory`: straight legs, corners rounded on arcs,
    /// sampled at its rate) never closer than `check.clearance` to any segment.
    ///
    /// Returns the closest approach. Every built-in world passes [`RouteCheck::standard`].
    ///
    /// # Errors
    /// [`SimError::Config`] for a negative or non-finite clearance or a bad trajectory
    /// configuration; [`SimError::RouteRefused`] naming the waypoint or leg (indices into the
    /// route), its coordinates and the wall or obstacle ([`SegmentSource`]) in the way, or,
    /// for a pass too close, the closest point of the trajectory, its distance and the
    /// segment.
    pub fn check_route(&self, check: &RouteCheck) -> Result<RouteClearance, SimError> {
        check_range("route check clearance", check.clearance, 0.0, f64::MAX, "[0, ∞)")?;
        check.trajectory.validate()?;
        let refuse = |why: String| SimError::RouteRefused { world: self.spec.name.clone(), why };
        let route = self.route();
        // As follow_route: consecutive duplicates are dropped.
        let distinct = 1 + route.windows(2).filter(|w| (w[1] - w[0]).norm() > 1e-9).count();
        if route.len() < 2 || distinct < 2 {
            let points: Vec<String> = route.iter().map(pt).collect();
            return Err(refuse(format!(
                "it has {} waypoint(s) [{}] ({} distinct); it needs at least two distinct ones",
                route.len(),
                points.join(", "),
                if route.is_empty() { 0 } else { distinct }
            )));
        }
        for (i, p) in route.iter().enumerate() {
            for (k, obstacle) in self.spec.obstacles.iter().enumerate() {
                if inside_polygon(p, &obstacle.vertices()) {
                    let shape = match obstacle {
                        Obstacle::Box { .. } => "a box",
                        Obstacle::Pillar { .. } => "a pillar",
                    };
                    return Err(refuse(format!(
                        "waypoint {i} {} is inside obstacle {k} ({shape})",
                        pt(p)
                    )));
                }
            }
        }
        for (i, w) in route.windows(2).enumerate() {
            let (a, b) = (w[0], w[1]);
            let d = b - a;
            let length = d.norm();
            if length <= 1e-9 {
                continue;
            }
            if let Some(hit) = self.cast_ray(&a, d.y.atan2(d.x), length) {
                let at = a + d * (hit.range / length);
                return Err(refuse(format!(
                    "leg {i} from waypoint {i} {} to waypoint {} {} crosses {} at {}",
                    pt(&a),
                    i + 1,
                    pt(&b),
                    self.describe_segment(hit.segment),
                    ptf(&at)
                )));
            }
        }
        let trajectory = follow_route(&route, &check.trajectory, 0.0)?;
        let mut closest: Option<(f64, usize)> = None;
        for (k, sample) in trajectory.poses.iter().enumerate() {
            let d = self.distance_to_nearest(&sample.pose.translation());
            if closest.is_none_or(|(best, _)| d < best) {
                closest = Some((d, k));
            }
        }
        let Some((distance, k)) = closest else {
            return Err(refuse("the trajectory has no samples".into()));
        };
        let sample = trajectory.poses[k];
        let at = sample.pose.translation();
        let segment = self.nearest_segment(&at).map_or(0, |(s, _)| s);
        let path_length = trajectory.path_length();
        if distance < check.clearance {
            let along = Trajectory { poses: trajectory.poses[..=k].to_vec() }.path_length();
            let leg = route
                .windows(2)
                .enumerate()
                .map(|(i, w)| (i, distance_to_leg(&at, &w[0], &w[1])))
                .min_by(|x, y| x.1.total_cmp(&y.1))
                .map_or(0, |(i, _)| i);
            return Err(refuse(format!(
                "the robot passes {distance:.3} m from {} at {} ({along:.1} m along the route, \
                 t = {:.2} s, by leg {leg} from waypoint {leg} {} to waypoint {} {}); it must keep \
                 {} m clear",
                self.describe_segment(segment),
                ptf(&at),
                sample.timestamp,
                pt(&route[leg]),
                leg + 1,
                pt(&route[leg + 1]),
                check.clearance
            )));
        }
        Ok(RouteClearance { distance, at, time: sample.timestamp, segment, path_length })
    }

    /// Reads and validates the text of a world file (the caller reads the file: this crate
    /// never touches the filesystem): parses it ([`World::from_json_str`]), builds the world
    /// ([`World::new`]) and checks its route ([`World::check_route`]).
    ///
    /// # Errors
    /// [`SimError::WorldFile`] naming `file`, holding [`SimError::Json`] (serde's message with
    /// line and column) for malformed JSON, an unknown field, a missing field or a wrong type;
    /// [`SimError::InvalidWorld`] for a world that parses but cannot be built;
    /// [`SimError::RouteRefused`] or [`SimError::Config`] from the route check.
    pub fn from_world_file(file: &str, text: &str, check: &RouteCheck) -> Result<Self, SimError> {
        let wrap =
            |error: SimError| SimError::WorldFile { file: file.to_owned(), error: Box::new(error) };
        let world = Self::from_json_str(text).map_err(wrap)?;
        world.check_route(check).map_err(wrap)?;
        Ok(world)
    }
}
