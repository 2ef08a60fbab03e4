//! The points of a scan with their normals, and a reference (one keyframe or a few) with a
//! k-d tree over its points.
//!
//! **Normals.** Each valid beam's end point gets the normal of the total-least-squares line
//! through it and its valid neighbours in the scan's angular order (up to
//! [`PointsConfig::neighbours`] on each side, no farther than
//! [`PointsConfig::max_neighbour_distance`] plus the beam spacing at that range). A point
//! whose neighbourhood is not a line (RMS distance to the line above
//! [`PointsConfig::line_tolerance`], or fewer than [`PointsConfig::min_neighbours`]
//! neighbours) has no normal and is left out: clutter, corners and isolated returns do not
//! constrain point-to-line matching. Normals point towards the sensor.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::Vector2;
use segslam_geometry::{LaserScan, Pose2};
use serde::{Deserialize, Serialize};

use crate::ScanMatchError;
use crate::error::check;

/// How points and normals are taken from a scan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PointsConfig {
    /// Neighbours on each side in angular order used for a normal.
    pub neighbours: usize,
    /// Neighbours on each side, at most, when the neighbourhood grows along its line (points
    /// within `line_tolerance` of the line of the first `neighbours`).
    pub max_neighbours: usize,
    /// Fewest neighbours (besides the point) for a normal.
    pub min_neighbours: usize,
    /// Largest distance (m) of a neighbour from the point, on top of twice the beam
    /// spacing at the point's range.
    pub max_neighbour_distance: f64,
    /// Largest RMS distance (m) of the neighbourhood from its line for a normal.
    pub line_tolerance: f64,
    /// Ranges beyond this (m) are not used (`None`: the scan's own `range_max`).
    pub max_range: Option<f64>,
}

impl Default for PointsConfig {
    fn default() -> Self {
        Self {
            neighbours: 3,
            max_neighbours: 25,
            min_neighbours: 2,
            max_neighbour_distance: 0.15,
            line_tolerance: 0.03,
            max_range: None,
        }
    }
}

impl PointsConfig {
    /// Checks every parameter.
    ///
    /// # Errors
    /// [`ScanMatchError::Config`] naming the first bad one.
    pub fn validate(&self) -> Result<(), ScanMatchError> {
        check("points.neighbours", self.neighbours as f64, 1.0, 50.0, "[1, 50]")?;
        check(
            "points.max_neighbours",
            self.max_neighbours as f64,
            self.neighbours as f64,
            200.0,
            "[neighbours, 200]",
        )?;
        check(
            "points.min_neighbours",
            self.min_neighbours as f64,
            1.0,
            2.0 * self.neighbours as f64,
            "[1, 2 · neighbours]",
        )?;
        check(
            "points.max_neighbour_distance",
            self.max_neighbour_distance,
            1e-3,
            10.0,
            "[0.001, 10] m",
        )?;
        check("points.line_tolerance", self.line_tolerance, 1e-4, 1.0, "[0.0001, 1] m")?;
        if let Some(r) = self.max_range {
            check("points.max_range", r, 0.1, 1e4, "[0.1, 10000] m")?;
        }
        Ok(())
    }
}

/// The usable points of one scan, in the robot frame, each with a unit normal.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ScanPoints {
    /// End points (robot frame).
    pub points: Vec<Vector2<f64>>,
    /// Unit normals (robot frame), pointing towards the sensor.
    pub normals: Vec<Vector2<f64>>,
    /// Unit beam directions (robot frame), from the sensor to the point: the direction of
    /// the point's range noise.
    pub beams: Vec<Vector2<f64>>,
    /// Each point projected on its neighbourhood's line (robot frame): the point with the
    /// noise across the wall averaged over the neighbourhood. References use these.
    pub on_line: Vec<Vector2<f64>>,
    /// Points in each neighbourhood (the point included).
    pub support: Vec<usize>,
    /// Valid beams of the scan (with or without a normal).
    pub valid_beams: usize,
}

impl ScanPoints {
    /// The points with normals of `scan` (see the module docs). Invalid ranges (NaN,
    /// infinite, out of the scan's limits) are skipped; an empty scan gives no points.
    #[must_use]
    pub fn from_scan(scan: &LaserScan, config: &PointsConfig) -> Self {
        Self::from_moving_scan(scan, config, &Pose2::IDENTITY)
    }

    /// The points with normals of a scan taken while the sensor moved by `sweep` (its motion
    /// from the first beam to the last, in its own frame): beam `i` of `n` was taken at the
    /// fraction `f = i/(n − 1) − ½` of the sweep from its middle, and its point is moved into
    /// the sensor's frame at the middle, `(f x, f y, f θ) ⊕ p` (the motion taken as uniform
    /// over the sweep). A laser that turns with the robot while it sweeps stretches or
    /// compresses the scan in angle by `1 + ω T/π` (`T` the sweep's time, counter-clockwise),
    /// which a match between two such scans reads as the turn `δ` less `δ²T/(πΔt)`: clockwise
    /// whichever way the robot turns, a heading drift on a robot that turns fast
    /// (`docs/scan-matching.md`).
    #[must_use]
    pub fn from_moving_scan(scan: &LaserScan, config: &PointsConfig, sweep: &Pose2) -> Self {
        let max_range = config.max_range.map_or(scan.range_max, |r| r.min(scan.range_max));
        let n = scan.len();
        let valid = |i: usize| scan.point(i).filter(|_| scan.ranges[i] < max_range);
        // Two loops, not one with a branch per beam: the still scan's stays as fast as before
        // (`scanmatch/points/361`: 127 µs, 200 µs through the moving one's closure).
        let sensor: Vec<Option<Vector2<f64>>> = if *sweep == Pose2::IDENTITY || n < 2 {
            (0..n).map(valid).collect()
        } else {
            (0..n)
                .map(|i| {
                    let f = i as f64 / (n - 1) as f64 - 0.5;
                    let at = Pose2::new(f * sweep.x, f * sweep.y, f * sweep.theta);
                    valid(i).map(|p| at.transform_point(&p))
                })
                .collect()
        };
        let spacing = median_spacing(&scan.angles);
        let mut out =
            Self { valid_beams: sensor.iter().filter(|p| p.is_some()).count(), ..Self::default() };
        // The contiguous valid neighbours of beam `i` on one side, from the `from`-th to the
        // `to`-th, that `accept` takes; two refused in a row end the walk (one alone is
        // skipped: noise), as does a gap. Returns how far it got.
        let walk = |i: usize,
                    side: isize,
                    from: usize,
                    to: usize,
                    reach: f64,
                    accept: &dyn Fn(&Vector2<f64>) -> bool,
                    out: &mut Moments| {
            let Some(p) = sensor[i] else { return to };
            let mut last = p;
            let mut refused = 0;
            for k in 1..=to {
                let j = i as isize + side * k as isize;
                if j < 0 || j >= n as isize {
                    return k - 1;
                }
                let Some(q) = sensor[j as usize] else { continue };
                // Contiguous: each step along the chain stays within reach.
                let far = reach * k as f64;
                if (q - last).norm_squared() > reach * reach || (q - p).norm_squared() > far * far {
                    return k - 1;
                }
                last = q;
                if k < from {
                    continue;
                }
                if accept(&q) {
                    refused = 0;
                    out.add(&q);
                } else {
                    refused += 1;
                    if refused == 2 {
                        return k - 2;
                    }
                }
            }
            to
        };
        for (i, (point, range)) in sensor.iter().zip(&scan.ranges).enumerate() {
            let Some(p) = *point else { continue };
            let reach = config.max_neighbour_distance + 2.0 * spacing * range;
            let all = |_: &Vector2<f64>| true;
            let mut reached = [0; 2];
            let mut sides = [Moments::default(); 2];
            for (k, side) in [-1isize, 1].into_iter().enumerate() {
                sides[k].add(&p);
                reached[k] = walk(i, side, 1, config.neighbours, reach, &all, &mut sides[k]);
            }
            // Each side on its own, then both: at a corner one side crosses onto the other
            // wall, and only the side along the point's own wall is kept.
            let fit = |m: &Moments| if m.n >= 3.0 { m.line(config.line_tolerance) } else { None };
            let (left, right) = (fit(&sides[0]), fit(&sides[1]));
            // A corner: one side is not a line, or much less of one than the other.
            let keep = match (left, right) {
                (Some(l), Some(r)) => {
                    let (lo, hi) = (l.2.min(r.2), l.2.max(r.2));
                    (hi > 2.0 * lo + 0.25 * config.line_tolerance).then_some(usize::from(r.2 < l.2))
                }
                (Some(_), None) if sides[1].n >= 3.0 => Some(0),
                (None, Some(_)) if sides[0].n >= 3.0 => Some(1),
                _ => None,
            };
            let (mut neighbourhood, grow) = match keep {
                Some(k) => (sides[k], [k == 0, k == 1]),
                None => (sides[0].merged(&sides[1], &p), [true, true]),
            };
            if neighbourhood.n < (config.min_neighbours + 1) as f64 {
                continue;
            }
            let Some((mut normal, mut centre, rms)) = neighbourhood.line(config.line_tolerance)
            else {
                continue;
            };
            // Grow along the line while the next points stay on it: a longer support, a
            // steadier normal (a tilted normal invents information along the wall).
            if config.max_neighbours > config.neighbours {
                // On the line: within 3 RMS of it (a quarter of the tolerance at least), so
                // that the first points round a corner stay out.
                let limit = (3.0 * rms).clamp(0.25 * config.line_tolerance, config.line_tolerance);
                let on_line = |q: &Vector2<f64>| normal.dot(&(q - centre)).abs() <= limit;
                let before = neighbourhood.n;
                for (k, side) in [-1isize, 1].into_iter().enumerate() {
                    if grow[k] && reached[k] == config.neighbours {
                        walk(
                            i,
                            side,
                            reached[k] + 1,
                            config.max_neighbours,
                            reach,
                            &on_line,
                            &mut neighbourhood,
                        );
                    }
                }
                if neighbourhood.n > before
                    && let Some(refit) = neighbourhood.line(config.line_tolerance)
                {
                    (normal, centre, _) = refit;
                }
            }
            let projected = p - normal * normal.dot(&(p - centre));
            // Towards the sensor (the sensor is the origin of the sensor frame).
            let normal = if normal.dot(&p) > 0.0 { -normal } else { normal };
            let rot = scan.robot_from_sensor;
            let (s, c) = rot.theta.sin_cos();
            let turn = |v: Vector2<f64>| Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y);
            out.points.push(rot.transform_point(&p));
            out.normals.push(turn(normal));
            out.beams.push(turn(p / p.norm()));
            out.on_line.push(rot.transform_point(&projected));
            out.support.push(neighbourhood.n as usize);
        }
        out
    }

    /// Number of points.
    #[must_use]
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True without points.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The points and normals moved by `pose` (a frame change `target_from_this`).
    #[must_use]
    pub fn transformed(&self, pose: &Pose2) -> Self {
        let (s, c) = pose.theta.sin_cos();
        let turn = |v: &Vector2<f64>| Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y);
        Self {
            points: self.points.iter().map(|p| pose.transform_point(p)).collect(),
            normals: self.normals.iter().map(turn).collect(),
            beams: self.beams.iter().map(turn).collect(),
            on_line: self.on_line.iter().map(|p| pose.transform_point(p)).collect(),
            support: self.support.clone(),
            valid_beams: self.valid_beams,
        }
    }
}

/// The median angular spacing of the beams (0 for fewer than two beams).
fn median_spacing(angles: &[f64]) -> f64 {
    let mut d: Vec<f64> = angles.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    if d.is_empty() {
        return 0.0;
    }
    let mid = d.len() / 2;
    let (_, m, _) = d.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// Running sums of points, for total-least-squares lines.
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    n: f64,
    sum: Vector2<f64>,
    xx: f64,
    xy: f64,
    yy: f64,
}

impl Moments {
    fn add(&mut self, p: &Vector2<f64>) {
        self.n += 1.0;
        self.sum += p;
        self.xx += p.x * p.x;
        self.xy += p.x * p.y;
        self.yy += p.y * p.y;
    }

    /// Both sides together, their shared point `p` counted once.
    fn merged(&self, other: &Self, p: &Vector2<f64>) -> Self {
        Self {
            n: self.n + other.n - 1.0,
            sum: self.sum + other.sum - p,
            xx: self.xx + other.xx - p.x * p.x,
            xy: self.xy + other.xy - p.x * p.y,
            yy: self.yy + other.yy - p.y * p.y,
        }
    }

    /// The unit normal, the centroid and the RMS distance of the total-least-squares line,
    /// if that RMS distance is at most `tolerance`.
    fn line(&self, tolerance: f64) -> Option<(Vector2<f64>, Vector2<f64>, f64)> {
        if self.n < 2.0 {
            return None;
        }
        let mean = self.sum / self.n;
        let a = (self.xx / self.n - mean.x * mean.x).max(0.0);
        let b = self.xy / self.n - mean.x * mean.y;
        let c = (self.yy / self.n - mean.y * mean.y).max(0.0);
        let half_trace = 0.5 * (a + c);
        let disc = (0.25 * (a - c).powi(2) + b * b).sqrt();
        let (l_min, l_max) = ((half_trace - disc).max(0.0), half_trace + disc);
        if l_max <= 0.0 || l_min.sqrt() > tolerance {
            return None;
        }
        // Eigenvector of the smallest eigenvalue.
        let v = if b.abs() > 1e-300 {
            Vector2::new(b, l_min - a)
        } else if a <= c {
            Vector2::new(1.0, 0.0)
        } else {
            Vector2::new(0.0, 1.0)
        };
        let norm = v.norm();
        (norm > 0.0 && norm.is_finite()).then(|| (v / norm, mean, l_min.sqrt()))
    }
}

/// What scans are matched against: the points and normals of one keyframe or a few, in the
/// frame of the newest, with a k-d tree over the points.
pub struct Reference {
    points: Vec<Vector2<f64>>,
    normals: Vec<Vector2<f64>>,
    beams: Vec<Vector2<f64>>,
    support: Vec<usize>,
    tree: Option<ImmutableKdTree<f64, 2>>,
}

impl std::fmt::Debug for Reference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reference").field("points", &self.points.len()).finish_non_exhaustive()
    }
}

impl Reference {
    /// A reference from scans, each with its pose in the reference frame.
    #[must_use]
    pub fn new<'a>(scans: impl IntoIterator<Item = (&'a ScanPoints, Pose2)>) -> Self {
        let (mut points, mut normals, mut beams) = (Vec::new(), Vec::new(), Vec::new());
        let mut support = Vec::new();
        for (scan, pose) in scans {
            let moved = scan.transformed(&pose);
            points.extend(moved.on_line);
            normals.extend(moved.normals);
            beams.extend(moved.beams);
            support.extend(moved.support);
        }
        let coords: Vec<[f64; 2]> = points.iter().map(|p| [p.x, p.y]).collect();
        let tree =
            if coords.is_empty() { None } else { ImmutableKdTree::new_from_slice(&coords).ok() };
        Self { points, normals, beams, support, tree }
    }

    /// Number of points.
    #[must_use]
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True without points.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The nearest reference point to `q`: its index and squared distance.
    #[must_use]
    pub fn nearest(&self, q: &Vector2<f64>) -> Option<(usize, f64)> {
        let tree = self.tree.as_ref()?;
        let hit = tree.query(&[q.x, q.y]).nearest_one::<SquaredEuclidean<f64>>().execute();
        let k = usize::try_from(hit.item).ok()?;
        (k < self.points.len()).then_some((k, hit.distance))
    }

    /// Point `k`.
    #[must_use]
    pub fn point(&self, k: usize) -> Vector2<f64> {
        self.points[k]
    }

    /// Normal `k` (unit).
    #[must_use]
    pub fn normal(&self, k: usize) -> Vector2<f64> {
        self.normals[k]
    }

    /// Points in the neighbourhood of point `k` (whose line it lies on).
    #[must_use]
    pub fn support(&self, k: usize) -> usize {
        self.support[k]
    }

    /// Beam direction `k` (unit): the direction of the point's range noise.
    #[must_use]
    pub fn beam(&self, k: usize) -> Vector2<f64> {
        self.beams[k]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall_scan(distance: f64, n: usize) -> LaserScan {
        // A wall x = distance in front of a sensor at the robot's origin.
        let a0 = -0.6f64;
        let inc = 1.2 / (n - 1) as f64;
        let ranges = (0..n).map(|i| distance / (a0 + i as f64 * inc).cos()).collect();
        LaserScan::uniform(0.0, a0, inc, ranges, 0.05, 30.0, Pose2::IDENTITY).expect("valid")
    }

    #[test]
    fn a_scan_taken_while_turning_is_moved_back_onto_the_walls() {
        use crate::test_scans::room_scan_moving;
        // A robot turning at 90°/s and driving at 0.5 m/s; the sweep takes 1/150 s.
        let pose = Pose2::new(0.3, -0.2, 0.4);
        let sweep = Pose2::new(0.5 / 150.0, 0.0, std::f64::consts::FRAC_PI_2 / 150.0);
        let scan = room_scan_moving(&pose, &sweep, 4.0, 3.0);
        // Distance of a point (in the frame of `pose`) from the room's walls.
        let off_walls = |p: &Vector2<f64>| {
            let w = pose.transform_point(p);
            (w.x.abs() - 4.0).abs().min((w.y.abs() - 3.0).abs())
        };
        let config = PointsConfig::default();
        let worst = |pts: &ScanPoints| pts.points.iter().map(off_walls).fold(0.0, f64::max);
        let straight = ScanPoints::from_moving_scan(&scan, &config, &sweep);
        let skewed = ScanPoints::from_scan(&scan, &config);
        assert!(straight.len() > 300 && skewed.len() > 300);
        assert!(worst(&straight) < 1e-9, "{}", worst(&straight));
        // Without: half the sweep's 0.6° is 2-3 cm at 4-5 m, and half its drive 2 mm.
        assert!(worst(&skewed) > 0.01, "{}", worst(&skewed));
        // And no motion is the plain scan.
        let still = ScanPoints::from_moving_scan(&scan, &config, &Pose2::IDENTITY);
        assert_eq!(still.points, skewed.points);
    }

    #[test]
    fn a_wall_gives_normals_towards_the_sensor() {
        let pts = ScanPoints::from_scan(&wall_scan(3.0, 101), &PointsConfig::default());
        assert_eq!(pts.valid_beams, 101);
        assert_eq!(pts.len(), 101, "every point of a straight wall has a normal");
        for n in &pts.normals {
            assert!((n - Vector2::new(-1.0, 0.0)).norm() < 1e-9, "{n}");
        }
    }

    #[test]
    fn invalid_and_isolated_ranges_have_no_points() {
        let mut scan = wall_scan(3.0, 21);
        scan.ranges[5] = f64::NAN;
        scan.ranges[6] = f64::INFINITY;
        scan.ranges[7] = 0.0;
        scan.ranges[15] = 10.0; // an isolated return far behind the wall
        let pts = ScanPoints::from_scan(&scan, &PointsConfig::default());
        assert_eq!(pts.valid_beams, 18);
        assert!(pts.points.iter().all(|p| p.x < 3.5), "the isolated return is left out");
        let empty = LaserScan::new(0.0, vec![], vec![], 0.0, 1.0, Pose2::IDENTITY).expect("ok");
        assert!(ScanPoints::from_scan(&empty, &PointsConfig::default()).is_empty());
        assert!(
            Reference::new([(&ScanPoints::default(), Pose2::IDENTITY)])
                .nearest(&Vector2::zeros())
                .is_none()
        );
    }

    #[test]
    fn the_reference_finds_the_nearest_point_after_a_frame_change() {
        let pts = ScanPoints::from_scan(&wall_scan(3.0, 101), &PointsConfig::default());
        let pose = Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        let reference = Reference::new([(&pts, pose)]);
        // The wall x = 3 in the scan frame is y = 5 in the reference frame.
        let (k, d2) = reference.nearest(&Vector2::new(1.0, 4.9)).expect("a point");
        let (p, n) = (reference.point(k), reference.normal(k));
        assert!((reference.beam(k).norm() - 1.0).abs() < 1e-12);
        assert!((p.y - 5.0).abs() < 1e-9 && d2 < 0.05, "{p} {d2}");
        assert!((n - Vector2::new(0.0, -1.0)).norm() < 1e-9, "{n}");
    }

    #[test]
    fn bad_configs_are_refused() {
        let bad = PointsConfig { line_tolerance: f64::NAN, ..PointsConfig::default() };
        assert!(bad.validate().is_err());
        let bad = PointsConfig { min_neighbours: 9, ..PointsConfig::default() };
        assert!(bad.validate().is_err());
        PointsConfig::default().validate().expect("the default is valid");
    }
}
