//! Robot trajectories: a route of waypoints turned into ground-truth poses at a fixed rate.
//!
//! The robot starts at the first waypoint facing the second and drives each leg in a straight
//! line at [`TrajectoryConfig::linear_speed`]. At a waypoint it turns either on a circular arc
//! tangent to both legs (turns up to [`TrajectoryConfig::max_arc_turn`], radius
//! [`TrajectoryConfig::corner_radius`], shrunk when a leg is too short), at a speed that keeps
//! the turn rate within [`TrajectoryConfig::angular_speed`], or, for sharper turns (turning
//! round at the end of a corridor), on the spot at that angular speed. The motion is a
//! deterministic function of the route and the configuration; it is sampled every
//! `1 / rate_hz` seconds.

use nalgebra::Vector2;
use segslam_geometry::{Pose2, angle_diff};
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::error::{check_positive, check_range};

/// How the robot drives along a route.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// Forward speed on straight legs (m/s).
    pub linear_speed: f64,
    /// Largest turn rate (rad/s): the rate of turns on the spot and the cap on arcs.
    pub angular_speed: f64,
    /// Rate of the ground-truth (and odometry) samples (Hz).
    pub rate_hz: f64,
    /// Radius of the arcs that round the corners (m); 0 turns every corner on the spot.
    pub corner_radius: f64,
    /// Largest turn taken on an arc (rad); sharper turns are made on the spot.
    pub max_arc_turn: f64,
}

impl TrajectoryConfig {
    /// An indoor research robot (Pioneer / B21r class, as in the paper's experiments): 0.5 m/s,
    /// at most 0.5 rad/s (about 29°/s), ground truth and odometry at 20 Hz, corners rounded with
    /// a 0.6 m radius up to 135°, sharper turns on the spot.
    #[must_use]
    pub fn indoor() -> Self {
        Self {
            linear_speed: 0.5,
            angular_speed: 0.5,
            rate_hz: 20.0,
            corner_radius: 0.6,
            max_arc_turn: 135f64.to_radians(),
        }
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`SimError::Config`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), SimError> {
        check_positive("trajectory linear_speed", self.linear_speed)?;
        check_positive("trajectory angular_speed", self.angular_speed)?;
        check_positive("trajectory rate_hz", self.rate_hz)?;
        check_range("trajectory corner_radius", self.corner_radius, 0.0, f64::MAX, "[0, ∞)")?;
        check_range(
            "trajectory max_arc_turn",
            self.max_arc_turn,
            0.0,
            std::f64::consts::PI,
            "[0, π]",
        )
    }
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self::indoor()
    }
}

/// A pose with its time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimedPose {
    /// Time (s).
    pub timestamp: f64,
    /// The pose (for ground truth: `world_from_robot`).
    pub pose: Pose2,
}

/// Ground-truth poses `world_from_robot` at a fixed rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// The samples, one every `1 / rate_hz` seconds from the start time.
    pub poses: Vec<TimedPose>,
}

impl Trajectory {
    /// Number of samples.
    #[must_use]
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// True without samples (never for a trajectory from [`follow_route`]).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Length of the path (sum of the distances between consecutive samples, m).
    #[must_use]
    pub fn path_length(&self) -> f64 {
        self.poses
            .windows(2)
            .map(|w| (w[1].pose.translation() - w[0].pose.translation()).norm())
            .sum()
    }
}

/// One piece of motion.
#[derive(Debug, Clone, Copy)]
enum Motion {
    Line { from: Vector2<f64>, to: Vector2<f64>, heading: f64 },
    Turn { at: Vector2<f64>, heading: f64, delta: f64 },
    Arc { center: Vector2<f64>, radius: f64, start_angle: f64, heading: f64, delta: f64 },
}

impl Motion {
    fn duration(&self, config: &TrajectoryConfig) -> f64 {
        match *self {
            Self::Line { from, to, .. } => (to - from).norm() / config.linear_speed,
            Self::Turn { delta, .. } => delta.abs() / config.angular_speed,
            Self::Arc { radius, delta, .. } => {
                let speed = config.linear_speed.min(config.angular_speed * radius);
                radius * delta.abs() / speed
            }
        }
    }

    /// The pose at fraction `s ∈ [0, 1]` of the motion.
    fn at(&self, s: f64) -> Pose2 {
        match *self {
            Self::Line { from, to, heading } => {
                let p = from + (to - from) * s;
                Pose2::new(p.x, p.y, heading)
            }
            Self::Turn { at, heading, delta } => Pose2::new(at.x, at.y, heading + delta * s),
            Self::Arc { center, radius, start_angle, heading, delta } => {
                let phi = start_angle + delta * s;
                Pose2::new(
                    center.x + radius * phi.cos(),
                    center.y + radius * phi.sin(),
                    heading + delta * s,
                )
            }
        }
    }
}

fn heading_of(d: &Vector2<f64>) -> f64 {
    d.y.atan2(d.x)
}

/// The motions that drive along `route`.
fn plan(route: &[Vector2<f64>], config: &TrajectoryConfig) -> Vec<Motion> {
    let n = route.len();
    let legs: Vec<Vector2<f64>> = route.windows(2).map(|w| w[1] - w[0]).collect();
    // Turn at each interior waypoint, and the length each corner's arc takes from its legs.
    let turn: Vec<f64> =
        (1..n - 1).map(|i| angle_diff(heading_of(&legs[i]), heading_of(&legs[i - 1]))).collect();
    let arc_turn = |delta: f64| {
        delta.abs() > 1e-12 && delta.abs() <= config.max_arc_turn && config.corner_radius > 0.0
    };
    let tangent: Vec<f64> = (1..n - 1)
        .map(|i| {
            let delta = turn[i - 1];
            if !arc_turn(delta) {
                return 0.0;
            }
            let half = (0.5 * delta.abs()).tan();
            (config.corner_radius * half).min(0.5 * legs[i - 1].norm()).min(0.5 * legs[i].norm())
        })
        .collect();
    let mut motions = Vec::new();
    for (k, leg) in legs.iter().enumerate() {
        let length = leg.norm();
        let dir = leg / length;
        let heading = heading_of(leg);
        let cut_start = if k > 0 { tangent[k - 1] } else { 0.0 };
        let cut_end = if k + 1 < n - 1 { tangent[k] } else { 0.0 };
        let from = route[k] + dir * cut_start;
        let to = route[k + 1] - dir * cut_end;
        if (to - from).norm() > 1e-12 {
            motions.push(Motion::Line { from, to, heading });
        }
        if k + 1 < n - 1 {
            let delta = turn[k];
            if delta.abs() <= 1e-12 {
                continue;
            }
            if arc_turn(delta) {
                let radius = cut_end / (0.5 * delta.abs()).tan();
                let left = Vector2::new(-dir.y, dir.x) * delta.signum();
                let center = to + left * radius;
                let r = to - center;
                motions.push(Motion::Arc {
                    center,
                    radius,
                    start_angle: r.y.atan2(r.x),
                    heading,
                    delta,
                });
            } else {
                motions.push(Motion::Turn { at: route[k + 1], heading, delta });
            }
        }
    }
    motions
}

/// Drives along `route` (world frame) and samples the ground truth at `config.rate_hz`,
/// starting at `start_time`. Consecutive duplicate waypoints are dropped.
///
/// # Errors
/// [`SimError::Config`] for a bad configuration; [`SimError::InvalidRoute`] for fewer than two
/// distinct waypoints or a non-finite one.
pub fn follow_route(
    route: &[Vector2<f64>],
    config: &TrajectoryConfig,
    start_time: f64,
) -> Result<Trajectory, SimError> {
    config.validate()?;
    if !start_time.is_finite() {
        return Err(SimError::Config { what: "start_time", value: start_time, range: "finite" });
    }
    if let Some(p) = route.iter().find(|p| !(p.x.is_finite() && p.y.is_finite())) {
        return Err(SimError::InvalidRoute(format!("non-finite waypoint ({}, {})", p.x, p.y)));
    }
    let mut points: Vec<Vector2<f64>> = Vec::with_capacity(route.len());
    for p in route {
        if points.last().is_none_or(|q: &Vector2<f64>| (p - q).norm() > 1e-9) {
            points.push(*p);
        }
    }
    if points.len() < 2 {
        return Err(SimError::InvalidRoute(format!(
            "needs at least two distinct waypoints, got {}",
            points.len()
        )));
    }
    let motions = plan(&points, config);
    let durations: Vec<f64> = motions.iter().map(|m| m.duration(config)).collect();
    let total: f64 = durations.iter().sum();
    let dt = 1.0 / config.rate_hz;
    let count = (total / dt + 1e-9).floor() as usize + 1;
    let mut poses = Vec::with_capacity(count);
    let (mut k, mut begin) = (0, 0.0);
    for i in 0..count {
        let t = i as f64 * dt;
        while k + 1 < motions.len() && t > begin + durations[k] {
            begin += durations[k];
            k += 1;
        }
        let s = if durations[k] > 0.0 { ((t - begin) / durations[k]).clamp(0.0, 1.0) } else { 1.0 };
        poses.push(TimedPose { timestamp: start_time + t, pose: motions[k].at(s) });
    }
    Ok(Trajectory { poses })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vector2<f64> {
        Vector2::new(x, y)
    }

    #[test]
    fn straight_leg_at_the_configured_speed_and_rate() {
        let config = TrajectoryConfig::indoor();
        let t = follow_route(&[v(0.0, 0.0), v(10.0, 0.0)], &config, 5.0).expect("ok");
        assert_eq!(t.len(), 401);
        assert!((t.poses[0].timestamp - 5.0).abs() < 1e-12);
        for w in t.poses.windows(2) {
            assert!((w[1].timestamp - w[0].timestamp - 0.05).abs() < 1e-9);
            assert!((w[1].pose.x - w[0].pose.x - 0.025).abs() < 1e-9);
            assert!(w[1].pose.y.abs() < 1e-12 && w[1].pose.theta.abs() < 1e-12);
        }
        assert!((t.poses[400].pose.x - 10.0).abs() < 1e-9);
    }

    #[test]
    fn corners_are_arcs_and_reversals_turn_on_the_spot() {
        let config = TrajectoryConfig::indoor();
        let route = [v(0.0, 0.0), v(5.0, 0.0), v(5.0, 5.0), v(5.0, 1.0)];
        let t = follow_route(&route, &config, 0.0).expect("ok");
        let dt = 1.0 / config.rate_hz;
        let mut max_rate: f64 = 0.0;
        let mut max_speed: f64 = 0.0;
        for w in t.poses.windows(2) {
            let u = w[0].pose.between(&w[1].pose);
            max_rate = max_rate.max(u.theta.abs() / dt);
            max_speed = max_speed.max(u.translation().norm() / dt);
            // Unicycle: no sideways motion (up to the chord of an arc step).
            assert!(u.y.abs() < 1e-3, "sideways {u}");
        }
        assert!(max_rate <= config.angular_speed + 1e-6, "turn rate {max_rate}");
        assert!(max_speed <= config.linear_speed + 1e-6, "speed {max_speed}");
        // The 90° corner is rounded: the robot never reaches the waypoint (5, 0) itself.
        let closest = t.poses.iter().map(|p| (p.pose.translation() - v(5.0, 0.0)).norm());
        let closest = closest.fold(f64::INFINITY, f64::min);
        let expected = 0.6 * (2f64.sqrt() - 1.0);
        assert!((closest - expected).abs() < 0.02, "closest {closest} vs {expected}");
        // The reversal at (5, 5) turns on the spot: some samples sit exactly there.
        let at_top = t.poses.iter().filter(|p| (p.pose.translation() - v(5.0, 5.0)).norm() < 1e-9);
        assert!(at_top.count() as f64 >= (std::f64::consts::PI / 0.5 / dt).floor() - 1.0);
        let last = t.poses.last().expect("samples").pose;
        assert!((last.translation() - v(5.0, 1.0)).norm() < 0.03);
        assert!((last.theta + std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }

    #[test]
    fn bad_routes_and_configs_are_refused() {
        let config = TrajectoryConfig::indoor();
        let e = follow_route(&[v(1.0, 1.0), v(1.0, 1.0)], &config, 0.0).expect_err("one point");
        assert!(matches!(e, SimError::InvalidRoute(_)));
        let e = follow_route(&[v(f64::NAN, 1.0), v(2.0, 1.0)], &config, 0.0).expect_err("nan");
        assert!(matches!(e, SimError::InvalidRoute(_)));
        let bad = TrajectoryConfig { rate_hz: 0.0, ..config };
        let e = follow_route(&[v(0.0, 0.0), v(1.0, 0.0)], &bad, 0.0).expect_err("rate");
        assert!(matches!(e, SimError::Config { what: "trajectory rate_hz", .. }));
    }
}
