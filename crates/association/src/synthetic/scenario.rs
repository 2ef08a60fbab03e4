//! The simulated indoor scenario ([`segment_scenario`]): a seeded grid world of walls, a
//! correlated map covariance, a robot and a scan of partial, noisy wall observations plus
//! spurious ones, with the ground truth; the benchmarks' generator.

use nalgebra::{DMatrix, Matrix2, Matrix3, Vector2, Vector3};
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use segslam_geometry::{
    FeatureKind, Observation, Pose2, Segment, apply_perturbation, new_feature_jacobians,
};
use serde::{Deserialize, Serialize};

use super::segment_model::SegmentEkfModel;
use super::{input, normal};
use crate::AssociationError;

/// Parameters of [`segment_scenario`]. Lengths in metres, angles in radians, sigmas are
/// standard deviations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentScenarioConfig {
    /// Map segments.
    pub num_features: usize,
    /// Observations in the scan, spurious included.
    pub num_observations: usize,
    /// Of which spurious (not in the map).
    pub num_spurious: usize,
    /// Side of the grid cells whose walls make the world.
    pub cell_size: f64,
    /// Spacing of the keyframes from which the map was built.
    pub keyframe_spacing: f64,
    /// Random-walk step between consecutive keyframes: position.
    pub step_sigma_xy: f64,
    /// Random-walk step between consecutive keyframes: heading.
    pub step_sigma_theta: f64,
    /// Robot error since its nearest keyframe: position.
    pub robot_sigma_xy: f64,
    /// Robot error since its nearest keyframe: heading.
    pub robot_sigma_theta: f64,
    /// A map segment's own error when it was added: offset.
    pub feature_sigma_y: f64,
    /// A map segment's own error when it was added: angle.
    pub feature_sigma_theta: f64,
    /// Walls farther than this from the robot are not observed.
    pub max_range: f64,
    /// Longitudinal overlap margin of the geometric gate.
    pub overlap_margin: f64,
}

impl SegmentScenarioConfig {
    /// A scan of `num_observations` (one in ten spurious, at least one when there are 5 or
    /// more) against a map of `num_features` walls on a 3 m grid with doorways and clutter:
    /// keyframes every 6 m, 5 cm / 0.01 rad random-walk steps between them (a few keyframes of
    /// drift give the robot a few decimetres and a few degrees of uncertainty near the map's
    /// centre), walls mapped with 2 cm / 0.01 rad own error, laser segments within 8 m with
    /// 1 cm + 0.3 % of range offset noise, gate margin 0.5 m.
    #[must_use]
    pub fn indoor(num_observations: usize, num_features: usize) -> Self {
        Self {
            num_features,
            num_observations,
            num_spurious: num_observations / 10,
            cell_size: 3.0,
            keyframe_spacing: 6.0,
            step_sigma_xy: 0.05,
            step_sigma_theta: 0.01,
            robot_sigma_xy: 0.05,
            robot_sigma_theta: 0.02,
            feature_sigma_y: 0.02,
            feature_sigma_theta: 0.01,
            max_range: 8.0,
            overlap_margin: 0.5,
        }
    }
}

impl Default for SegmentScenarioConfig {
    fn default() -> Self {
        Self::indoor(20, 200)
    }
}

/// A simulated scan against a simulated map, with the ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentScenario {
    /// The compatibility model at the estimate.
    pub model: SegmentEkfModel,
    /// Where the robot truly is.
    pub true_world_from_robot: Pose2,
    /// Where the map segments truly are.
    pub true_map: Vec<Segment>,
    /// The true map segment of each observation (`None`: spurious).
    pub truth: Vec<Option<usize>>,
}

/// Grid cells in rings of growing Chebyshev radius around the origin.
fn spiral_cells() -> impl Iterator<Item = (i32, i32)> {
    (0i32..).flat_map(|r| {
        let ring: Vec<(i32, i32)> = (-r..=r)
            .flat_map(|x| (-r..=r).map(move |y| (x, y)))
            .filter(|&(x, y)| x.abs().max(y.abs()) == r)
            .collect();
        ring.into_iter()
    })
}

fn segment_from(a: Vector2<f64>, b: Vector2<f64>, rng: &mut ChaCha8Rng) -> Option<Segment> {
    let (a, b) = if rng.random_bool(0.5) { (a, b) } else { (b, a) };
    Segment::from_endpoints(a, b).ok()
}

/// The walls of an indoor grid world: for each cell (in rings around the origin) its bottom
/// and left walls with probability 0.8 each, covering 40 to 100 % of the cell side (doorways),
/// and with probability 0.2 a piece of clutter (0.5 to 1.5 m, any angle) inside the cell.
fn grid_world(num: usize, cell: f64, rng: &mut ChaCha8Rng) -> Vec<Segment> {
    let mut walls = Vec::with_capacity(num);
    for (cx, cy) in spiral_cells() {
        if walls.len() >= num {
            break;
        }
        let (x0, y0) = (f64::from(cx) * cell, f64::from(cy) * cell);
        for horizontal in [true, false] {
            if walls.len() < num && rng.random_bool(0.8) {
                let len = rng.random_range(0.4..1.0) * cell;
                let a = rng.random_range(0.0..(cell - len).max(1e-9));
                let (p, q) = if horizontal {
                    (Vector2::new(x0 + a, y0), Vector2::new(x0 + a + len, y0))
                } else {
                    (Vector2::new(x0, y0 + a), Vector2::new(x0, y0 + a + len))
                };
                walls.extend(segment_from(p, q, rng));
            }
        }
        if walls.len() < num && rng.random_bool(0.2) {
            let c = Vector2::new(
                x0 + rng.random_range(0.3..0.7) * cell,
                y0 + rng.random_range(0.3..0.7) * cell,
            );
            let t: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let half = 0.5 * rng.random_range(0.5..1.5);
            let d = Vector2::new(t.cos(), t.sin()) * half;
            walls.extend(segment_from(c - d, c + d, rng));
        }
    }
    walls
}

/// A simulated scan against a simulated map (see [`SegmentScenarioConfig`]).
///
/// The covariance is that of a generative model, positive definite by construction: keyframe
/// errors `e_k` follow a random walk along a serpentine path over the world
/// (`cov(e_a, e_b) = (min(a, b) + 1) Q`); segment `j`, mapped from its nearest keyframe `k_j`,
/// has `p_Fj = G_j e_kj + n_j` (`G_j` from [`new_feature_jacobians`], `n_j` its own error); the
/// robot, near keyframe `k*`, has `p_R = e_k* + w_R`. The truth is one draw of that model: the
/// estimate perturbed (`x = x̂ ⊕ Bᵀ p`). The scan observes the nearest true walls within range
/// (40 to 100 % of each, in the true robot frame, recentred, with offset and angle noise, frame
/// flipped at random since segments face either way) and spurious segments in free space,
/// shuffled.
///
/// # Errors
/// [`AssociationError::Input`] for inconsistent counts or non-positive sizes.
#[allow(clippy::too_many_lines, reason = "one generative story, told in order")]
pub fn segment_scenario(
    seed: u64,
    config: &SegmentScenarioConfig,
) -> Result<SegmentScenario, AssociationError> {
    let c = config;
    if c.num_spurious > c.num_observations {
        return Err(input("more spurious observations than observations".into()));
    }
    for (what, v) in [
        ("cell_size", c.cell_size),
        ("keyframe_spacing", c.keyframe_spacing),
        ("max_range", c.max_range),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(input(format!("segment scenario: {what} = {v} must be positive")));
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let map = grid_world(c.num_features, c.cell_size, &mut rng);
    let m = map.len();

    // Keyframes on a serpentine over the world's bounding box.
    let (mut lo, mut hi) = (Vector2::new(0.0, 0.0), Vector2::new(c.cell_size, c.cell_size));
    for s in &map {
        for p in s.endpoints() {
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
    }
    let cols = ((hi.x - lo.x) / c.keyframe_spacing).ceil().max(1.0);
    let rows = ((hi.y - lo.y) / c.keyframe_spacing).ceil().max(1.0);
    let mut keyframes = Vec::new();
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss, reason = "small counts")]
    for r in 0..rows as usize {
        for k in 0..cols as usize {
            let k = if r % 2 == 0 { k } else { cols as usize - 1 - k };
            #[allow(clippy::cast_precision_loss, reason = "small counts")]
            let (x, y) = (
                lo.x + (k as f64 + 0.5) * c.keyframe_spacing,
                lo.y + (r as f64 + 0.5) * c.keyframe_spacing,
            );
            let t: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            keyframes.push(Pose2::new(x, y, t));
        }
    }
    let nearest = |p: Vector2<f64>| {
        keyframes
            .iter()
            .enumerate()
            .min_by(|a, b| {
                (a.1.translation() - p).norm().total_cmp(&(b.1.translation() - p).norm())
            })
            .map_or(0, |(k, _)| k)
    };

    // The robot estimate: inside the central cell, any heading.
    let robot = Pose2::new(
        rng.random_range(0.3..0.7) * c.cell_size,
        rng.random_range(0.3..0.7) * c.cell_size,
        rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
    );
    let k_robot = nearest(robot.translation());
    let kf: Vec<usize> = map.iter().map(|s| nearest(s.frame().translation())).collect();
    let g: Vec<Matrix3<f64>> = map
        .iter()
        .zip(&kf)
        .map(|(s, &k)| {
            let kp = keyframes[k];
            new_feature_jacobians(
                &kp,
                &kp.between(&s.frame()),
                FeatureKind::Segment,
                FeatureKind::Segment,
            )
            .map(|j| j.wrt_robot)
            .map_err(|e| input(format!("new feature jacobian: {e}")))
        })
        .collect::<Result<_, _>>()?;
    let q = Matrix3::from_diagonal(&Vector3::new(
        c.step_sigma_xy.powi(2),
        c.step_sigma_xy.powi(2),
        c.step_sigma_theta.powi(2),
    ));
    let q_robot = Matrix3::from_diagonal(&Vector3::new(
        c.robot_sigma_xy.powi(2),
        c.robot_sigma_xy.powi(2),
        c.robot_sigma_theta.powi(2),
    ));
    let own = Matrix3::from_diagonal(&Vector3::new(
        c.feature_sigma_y.powi(2),
        c.feature_sigma_theta.powi(2),
        0.0,
    ));
    #[allow(clippy::cast_precision_loss, reason = "small counts")]
    let walk = |a: usize, b: usize| q * (a.min(b) + 1) as f64;
    let n = 3 + 2 * m;
    let mut p = DMatrix::zeros(n, n);
    let put =
        |p: &mut DMatrix<f64>, r: usize, cc: usize, blk: &Matrix3<f64>, nr: usize, nc: usize| {
            for i in 0..nr {
                for j in 0..nc {
                    p[(r + i, cc + j)] = blk[(i, j)];
                }
            }
        };
    put(&mut p, 0, 0, &(walk(k_robot, k_robot) + q_robot), 3, 3);
    for j in 0..m {
        let rf = walk(k_robot, kf[j]) * g[j].transpose();
        put(&mut p, 0, 3 + 2 * j, &rf, 3, 2);
        put(&mut p, 3 + 2 * j, 0, &rf.transpose(), 2, 3);
        for l in 0..=j {
            let mut ff = g[l] * walk(kf[l], kf[j]) * g[j].transpose();
            if l == j {
                ff += own;
            }
            put(&mut p, 3 + 2 * l, 3 + 2 * j, &ff, 2, 2);
            put(&mut p, 3 + 2 * j, 3 + 2 * l, &ff.transpose(), 2, 2);
        }
    }

    // One draw of the generative model: the truth.
    let mut e = Vec::with_capacity(keyframes.len());
    let mut acc = Vector3::zeros();
    for _ in 0..keyframes.len() {
        acc += Vector3::new(
            c.step_sigma_xy * normal(&mut rng),
            c.step_sigma_xy * normal(&mut rng),
            c.step_sigma_theta * normal(&mut rng),
        );
        e.push(acc);
    }
    let p_r = e[k_robot]
        + Vector3::new(
            c.robot_sigma_xy * normal(&mut rng),
            c.robot_sigma_xy * normal(&mut rng),
            c.robot_sigma_theta * normal(&mut rng),
        );
    let true_robot = apply_perturbation(&robot, FeatureKind::Robot, p_r.as_slice())
        .map_err(|e| input(format!("robot perturbation: {e}")))?;
    let mut true_map = Vec::with_capacity(m);
    for (j, s) in map.iter().enumerate() {
        let pf = g[j] * e[kf[j]]
            + Vector3::new(
                c.feature_sigma_y * normal(&mut rng),
                c.feature_sigma_theta * normal(&mut rng),
                0.0,
            );
        let frame = apply_perturbation(&s.frame(), FeatureKind::Segment, &pf.as_slice()[..2])
            .map_err(|e| input(format!("segment perturbation: {e}")))?;
        true_map.push(Segment::new(frame, s.start(), s.end()).map_err(|e| input(e.to_string()))?);
    }

    // The scan.
    let robot_from_world = true_robot.inverse();
    let mut by_range: Vec<(f64, usize)> = true_map
        .iter()
        .enumerate()
        .map(|(j, s)| (s.distance_to_point(&true_robot.translation()), j))
        .filter(|(d, _)| *d <= c.max_range)
        .collect();
    by_range.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let num_true = c.num_observations - c.num_spurious;
    let mut observations = Vec::with_capacity(c.num_observations);
    let noise = |range: f64, length: f64| {
        let sy = 0.01 + 0.003 * range;
        let st = 0.005 + 0.02 / length.max(0.1);
        Matrix2::new(sy * sy, 0.0, 0.0, st * st)
    };
    let mut observe =
        |seg: Segment, id: Option<u64>, rng: &mut ChaCha8Rng| -> Result<(), AssociationError> {
            let (local, _) = seg.in_frame(&robot_from_world).recentered();
            let range = local.frame().translation().norm();
            let cov = noise(range, local.length());
            let d = [cov[(0, 0)].sqrt() * normal(rng), cov[(1, 1)].sqrt() * normal(rng)];
            let frame = apply_perturbation(&local.frame(), FeatureKind::Segment, &d)
                .map_err(|e| input(format!("observation noise: {e}")))?;
            let noisy = Segment::new(frame, local.start(), local.end())
                .map_err(|e| input(e.to_string()))?;
            let mut o = Observation::segment(&noisy, &cov).map_err(|e| input(e.to_string()))?;
            if rng.random_bool(0.5) {
                o = o.flipped();
            }
            o.id = id;
            observations.push(o);
            Ok(())
        };
    for &(_, j) in by_range.iter().take(num_true) {
        let s = true_map[j];
        let frac = rng.random_range(0.4..=1.0);
        let len = s.length() * frac;
        let a = s.start() + rng.random_range(0.0..=(s.length() - len).max(0.0));
        let seen = Segment::new(s.frame(), a, a + len).map_err(|e| input(e.to_string()))?;
        observe(seen, Some(j as u64), &mut rng)?;
    }
    for _ in 0..c.num_spurious {
        let r = rng.random_range(1.0..c.max_range);
        let b: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let centre = true_robot.transform_point(&Vector2::new(r * b.cos(), r * b.sin()));
        let t: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let half = 0.5 * rng.random_range(0.5..2.0);
        let frame = Pose2::new(centre.x, centre.y, t);
        let seg = Segment::new(frame, -half, half).map_err(|e| input(e.to_string()))?;
        observe(seg, None, &mut rng)?;
    }
    observations.shuffle(&mut rng);
    let model = SegmentEkfModel::new(robot, map, observations, p, c.overlap_margin)?;
    let truth = model.truth();
    Ok(SegmentScenario { model, true_world_from_robot: true_robot, true_map, truth })
}
