//! Synthetic compatibility models and seeded scenarios (feature `synthetic`): what the tests
//! and benchmarks of this crate associate against, without any estimator.
//!
//! - [`LinearGaussianModel`]: a dense linear-Gaussian state `x ~ N(0, P)`; feature `j`
//!   predicts `m_j + H_j x` (dimension 1 to 3, optional angular rows), observation `i` is a
//!   value `z_i` with noise `R_i`. Innovation `h_ij = z_i − m_j` (angular rows wrapped),
//!   `S_ij = H_j P H_jᵀ + R_i`, cross covariance `H_j P H_lᵀ`. [`random_linear_model`] draws
//!   random correlated problems of mixed dimensions: the property tests' generator.
//! - [`SegmentEkfModel`]: a dense SPMap EKF over the robot pose and map segments
//!   (`p = [p_R (3); p_F1 (2); …]`, full correlated covariance). Innovations and Jacobians come
//!   from [`segslam_geometry::pairing_constraint`] (segments pair modulo π); the geometric
//!   gate is the segment overlap of the paper ([`Segment::overlaps`] of the observation brought
//!   to the world with [`Segment::in_frame`]). [`segment_scenario`] simulates an indoor grid
//!   world, a correlated map covariance, a robot and a scan of partial, noisy wall
//!   observations plus spurious ones: the benchmarks' generator.
//!
//! Everything random takes a seed and uses `ChaCha8Rng`: the same seed gives the same model.

use std::cell::RefCell;

use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Vector2, Vector3};
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use segslam_geometry::{
    FeatureKind, Observation, PairingLinearization, Pose2, Segment, apply_perturbation,
    new_feature_jacobians, pairing_constraint, wrap_angle,
};
use serde::{Deserialize, Serialize};

use crate::{AssociationError, CompatibilityModel, Innovation, Pairing};

fn input(msg: String) -> AssociationError {
    AssociationError::Input(msg)
}

fn check_symmetric(p: &DMatrix<f64>, what: &str) -> Result<(), AssociationError> {
    if !p.is_square() {
        return Err(input(format!("{what} is {}x{}, not square", p.nrows(), p.ncols())));
    }
    if let Some(v) = p.iter().find(|v| !v.is_finite()) {
        return Err(input(format!("{what} has a non-finite entry {v}")));
    }
    let scale = p.amax().max(f64::MIN_POSITIVE);
    for r in 0..p.nrows() {
        for c in 0..r {
            if (p[(r, c)] - p[(c, r)]).abs() > 1e-9 * scale {
                return Err(input(format!("{what} is not symmetric at [{r},{c}]")));
            }
        }
    }
    Ok(())
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

// ---------------------------------------------------------------------------------------------
// Linear-Gaussian model

/// A feature of a [`LinearGaussianModel`]: it predicts `mean + jacobian · x`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearFeature {
    /// Dimension of its measurement (1 to 3); only observations of the same dimension pair.
    pub dim: usize,
    /// Predicted measurement at `x = 0` (padded; angular rows in `(-π, π]`).
    pub mean: Vector3<f64>,
    /// `H_j` (`dim x n`).
    pub jacobian: DMatrix<f64>,
    /// Which rows are angles (wrapped in the innovation).
    pub angular: [bool; 3],
}

/// An observation of a [`LinearGaussianModel`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearObservation {
    /// Dimension (1 to 3).
    pub dim: usize,
    /// The measured value (padded).
    pub value: Vector3<f64>,
    /// Its noise covariance `R` (padded, symmetric positive definite block).
    pub cov: Matrix3<f64>,
    /// The feature it truly is, if any (spurious: `None`).
    pub truth: Option<usize>,
}

/// A dense linear-Gaussian compatibility model; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearGaussianModel {
    p: DMatrix<f64>,
    features: Vec<LinearFeature>,
    observations: Vec<LinearObservation>,
    /// `H_j P`, precomputed.
    hp: Vec<DMatrix<f64>>,
}

impl LinearGaussianModel {
    /// A model over state covariance `p` (`n x n`, symmetric; positive definite is the
    /// caller's promise).
    ///
    /// # Errors
    /// [`AssociationError::Input`] for mismatched sizes, dimensions outside 1..=3, or
    /// non-finite or asymmetric matrices.
    pub fn new(
        p: DMatrix<f64>,
        features: Vec<LinearFeature>,
        observations: Vec<LinearObservation>,
    ) -> Result<Self, AssociationError> {
        check_symmetric(&p, "state covariance")?;
        let n = p.nrows();
        for (j, f) in features.iter().enumerate() {
            if !(1..=3).contains(&f.dim) {
                return Err(input(format!("feature {j}: dimension {}", f.dim)));
            }
            if f.jacobian.shape() != (f.dim, n) {
                return Err(input(format!(
                    "feature {j}: jacobian is {:?}, expected ({}, {n})",
                    f.jacobian.shape(),
                    f.dim
                )));
            }
        }
        for (i, o) in observations.iter().enumerate() {
            if !(1..=3).contains(&o.dim) {
                return Err(input(format!("observation {i}: dimension {}", o.dim)));
            }
            if o.truth.is_some_and(|t| t >= features.len()) {
                return Err(input(format!("observation {i}: true feature out of range")));
            }
        }
        let hp = features.iter().map(|f| &f.jacobian * &p).collect();
        Ok(Self { p, features, observations, hp })
    }

    /// The state covariance.
    #[must_use]
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.p
    }

    /// The features.
    #[must_use]
    pub fn features(&self) -> &[LinearFeature] {
        &self.features
    }

    /// The observations.
    #[must_use]
    pub fn observations(&self) -> &[LinearObservation] {
        &self.observations
    }

    /// The true feature of each observation.
    #[must_use]
    pub fn truth(&self) -> Vec<Option<usize>> {
        self.observations.iter().map(|o| o.truth).collect()
    }
}

impl CompatibilityModel for LinearGaussianModel {
    fn num_observations(&self) -> usize {
        self.observations.len()
    }

    fn num_features(&self) -> usize {
        self.features.len()
    }

    fn innovation(&self, observation: usize, feature: usize) -> Option<Innovation> {
        let (o, f) = (&self.observations[observation], &self.features[feature]);
        if o.dim != f.dim {
            return None;
        }
        let d = f.dim;
        let mut h = Vector3::zeros();
        let mut s = Matrix3::zeros();
        let hph = &self.hp[feature] * f.jacobian.transpose();
        for r in 0..d {
            let v = o.value[r] - f.mean[r];
            h[r] = if f.angular[r] { wrap_angle(v) } else { v };
            for c in 0..d {
                s[(r, c)] =
                    0.5 * (hph[(r, c)] + hph[(c, r)]) + 0.5 * (o.cov[(r, c)] + o.cov[(c, r)]);
            }
        }
        Some(Innovation { dim: d, h, s })
    }

    fn cross_covariance(&self, a: Pairing, b: Pairing) -> Matrix3<f64> {
        let cross = &self.hp[a.feature] * self.features[b.feature].jacobian.transpose();
        let mut out = Matrix3::zeros();
        out.view_mut((0, 0), cross.shape()).copy_from(&cross);
        out
    }

    fn known_feature(&self, observation: usize) -> Option<usize> {
        self.observations[observation].truth
    }
}

/// Parameters of [`random_linear_model`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomLinearConfig {
    /// Number of observations.
    pub num_observations: usize,
    /// Number of map features.
    pub num_features: usize,
    /// Probability that an observation is spurious (no true feature).
    pub spurious_probability: f64,
    /// Features' predicted values are uniform in `[-spread, spread]` per row (angular rows
    /// uniform in `(-π, π]`).
    pub spread: f64,
    /// Scale (standard deviation) of the state uncertainty.
    pub state_sigma: f64,
    /// Scale of the observation noise.
    pub noise_sigma: f64,
    /// Size of the state block every feature depends on (the "robot"); each feature adds its
    /// own block of its dimension.
    pub shared_dim: usize,
}

impl RandomLinearConfig {
    /// Small ambiguous problems for the property tests: 8 observations, 10 features, about 1
    /// in 5 observations spurious, features packed so that an observation has a few
    /// individually compatible candidates.
    #[must_use]
    pub const fn small() -> Self {
        Self {
            num_observations: 8,
            num_features: 10,
            spurious_probability: 0.2,
            spread: 2.0,
            state_sigma: 0.5,
            noise_sigma: 0.2,
            shared_dim: 3,
        }
    }
}

impl Default for RandomLinearConfig {
    fn default() -> Self {
        Self::small()
    }
}

/// A random linear-Gaussian problem: feature dimensions uniform in 1..=3 (the last row of a
/// 3-d feature is an angle), a dense random state covariance `P = σ² (G Gᵀ / n + 0.05 I)`
/// (every feature correlated with every other), Jacobians `H_j = [C_j | I on its own block]`
/// with a random `C_j` on the shared block, a true state drawn from `N(0, P)`, and
/// observations of distinct features drawn from it with random correlated noise, or spurious
/// values.
///
/// # Errors
/// [`AssociationError::Input`] for a non-positive scale or a probability outside `[0, 1]`.
pub fn random_linear_model(
    seed: u64,
    config: &RandomLinearConfig,
) -> Result<LinearGaussianModel, AssociationError> {
    let c = config;
    for (what, v) in
        [("spread", c.spread), ("state_sigma", c.state_sigma), ("noise_sigma", c.noise_sigma)]
    {
        if !(v.is_finite() && v > 0.0) {
            return Err(input(format!("random linear model: {what} = {v} must be positive")));
        }
    }
    if !(0.0..=1.0).contains(&c.spurious_probability) {
        return Err(input(format!(
            "random linear model: spurious_probability = {} is outside [0, 1]",
            c.spurious_probability
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dims: Vec<usize> = (0..c.num_features).map(|_| rng.random_range(1..=3usize)).collect();
    let n = c.shared_dim + dims.iter().sum::<usize>();
    let g = DMatrix::from_fn(n, n, |_, _| normal(&mut rng));
    #[allow(clippy::cast_precision_loss, reason = "n is small")]
    let p = (&g * g.transpose() / n as f64 + DMatrix::identity(n, n) * 0.05)
        * (c.state_sigma * c.state_sigma);
    let p = (&p + p.transpose()) * 0.5;
    let chol = p
        .clone()
        .cholesky()
        .ok_or_else(|| input("random state covariance is not positive definite".into()))?;
    let x_true = chol.l() * DVector::from_fn(n, |_, _| normal(&mut rng));

    let mut features = Vec::with_capacity(c.num_features);
    let mut offset = c.shared_dim;
    for &dim in &dims {
        let mut jac = DMatrix::zeros(dim, n);
        for r in 0..dim {
            for k in 0..c.shared_dim {
                jac[(r, k)] = 0.7 * normal(&mut rng);
            }
            jac[(r, offset + r)] = 1.0;
        }
        offset += dim;
        let angular = [false, false, dim == 3];
        let mut mean = Vector3::zeros();
        for r in 0..dim {
            mean[r] = if angular[r] {
                wrap_angle(rng.random_range(-std::f64::consts::PI..std::f64::consts::PI))
            } else {
                rng.random_range(-c.spread..c.spread)
            };
        }
        features.push(LinearFeature { dim, mean, jacobian: jac, angular });
    }

    let mut unseen: Vec<usize> = (0..c.num_features).collect();
    unseen.shuffle(&mut rng);
    let mut observations = Vec::with_capacity(c.num_observations);
    for _ in 0..c.num_observations {
        let truth = if rng.random_bool(1.0 - c.spurious_probability) { unseen.pop() } else { None };
        let dim = truth.map_or_else(|| rng.random_range(1..=3usize), |j| dims[j]);
        // Correlated noise R = σ² (B Bᵀ / d + 0.3 I).
        let b = Matrix3::from_fn(|r, q| if r < dim && q < dim { normal(&mut rng) } else { 0.0 });
        let mut cov = Matrix3::zeros();
        #[allow(clippy::cast_precision_loss, reason = "dim is 1..=3")]
        let bb = b * b.transpose() / dim as f64;
        for r in 0..dim {
            for q in 0..dim {
                cov[(r, q)] =
                    (bb[(r, q)] + if r == q { 0.3 } else { 0.0 }) * (c.noise_sigma * c.noise_sigma);
            }
        }
        let cov = (cov + cov.transpose()) * 0.5;
        let mut value = Vector3::zeros();
        if let Some(j) = truth {
            let f = &features[j];
            let pred = &f.jacobian * &x_true;
            let l =
                cov.view((0, 0), (dim, dim)).into_owned().cholesky().ok_or_else(|| {
                    input("random noise covariance is not positive definite".into())
                })?;
            let w = DVector::from_fn(dim, |_, _| normal(&mut rng));
            let noise = l.l() * w;
            for r in 0..dim {
                let v = f.mean[r] + pred[r] + noise[r];
                value[r] = if f.angular[r] { wrap_angle(v) } else { v };
            }
        } else {
            for r in 0..dim {
                value[r] = if dim == 3 && r == 2 {
                    wrap_angle(rng.random_range(-std::f64::consts::PI..std::f64::consts::PI))
                } else {
                    rng.random_range(-c.spread..c.spread)
                };
            }
        }
        observations.push(LinearObservation { dim, value, cov, truth });
    }
    LinearGaussianModel::new(p, features, observations)
}

// ---------------------------------------------------------------------------------------------
// Segment EKF model

/// `(H_R, H_F)` of one pairing (padded).
type RobotFeatureJacobians = (Matrix3<f64>, Matrix3<f64>);

/// A dense SPMap EKF over the robot pose and map segments; see the module docs.
///
/// State order: `p_R = (dx, dy, dθ)` of the robot at rows 0..3, then `p_Fj = (dy, dθ)` of map
/// segment `j` at rows `3 + 2j..5 + 2j`.
///
/// Like an estimator would, it keeps the Jacobians `(H_R, H_F)` of the last innovation it
/// computed for each pair, so that the cross covariances the joint test asks for next need no
/// second linearisation.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentEkfModel {
    world_from_robot: Pose2,
    map: Vec<Segment>,
    observations: Vec<Observation>,
    observed_in_world: Vec<Segment>,
    covariance: DMatrix<f64>,
    overlap_margin: f64,
    /// `(H_R, H_F)` per (observation, feature), filled by `innovation`.
    jacobians: RefCell<Vec<Option<RobotFeatureJacobians>>>,
}

impl SegmentEkfModel {
    /// A model: the robot estimate, the map segments (world frame), the observed segments
    /// (robot frame, kind [`FeatureKind::Segment`] with an extent), the covariance of
    /// `[p_R; p_F1; …]` (`3 + 2M` square, symmetric; positive definite is the caller's
    /// promise) and the longitudinal overlap margin of the geometric gate (m).
    ///
    /// # Errors
    /// [`AssociationError::Input`] for a wrong covariance size, non-finite or asymmetric
    /// entries, an observation that is not a segment with an extent, or a negative margin.
    pub fn new(
        world_from_robot: Pose2,
        map: Vec<Segment>,
        observations: Vec<Observation>,
        covariance: DMatrix<f64>,
        overlap_margin: f64,
    ) -> Result<Self, AssociationError> {
        let n = 3 + 2 * map.len();
        if covariance.shape() != (n, n) {
            return Err(input(format!(
                "segment EKF covariance is {:?}, expected ({n}, {n}) for {} segments",
                covariance.shape(),
                map.len()
            )));
        }
        check_symmetric(&covariance, "segment EKF covariance")?;
        if !world_from_robot.is_finite() {
            return Err(input("robot pose is not finite".into()));
        }
        if !(overlap_margin.is_finite() && overlap_margin >= 0.0) {
            return Err(input(format!("overlap margin {overlap_margin} must be >= 0")));
        }
        let mut observed_in_world = Vec::with_capacity(observations.len());
        for (i, o) in observations.iter().enumerate() {
            let seg = (o.kind == FeatureKind::Segment)
                .then(|| o.segment_geometry())
                .flatten()
                .ok_or_else(|| input(format!("observation {i} is not a segment with an extent")))?;
            observed_in_world.push(seg.in_frame(&world_from_robot));
        }
        let jacobians = RefCell::new(vec![None; observations.len() * map.len()]);
        Ok(Self {
            world_from_robot,
            map,
            observations,
            observed_in_world,
            covariance,
            overlap_margin,
            jacobians,
        })
    }

    /// A model whose map is uncorrelated with the robot: block-diagonal covariance from the
    /// robot's 3x3 covariance and one 2x2 covariance of `(dy, dθ)` per map segment.
    ///
    /// # Errors
    /// As [`SegmentEkfModel::new`].
    pub fn uncorrelated(
        world_from_robot: Pose2,
        robot_cov: &Matrix3<f64>,
        map: Vec<(Segment, Matrix2<f64>)>,
        observations: Vec<Observation>,
        overlap_margin: f64,
    ) -> Result<Self, AssociationError> {
        let n = 3 + 2 * map.len();
        let mut p = DMatrix::zeros(n, n);
        p.view_mut((0, 0), (3, 3)).copy_from(robot_cov);
        for (j, (_, c)) in map.iter().enumerate() {
            p.view_mut((3 + 2 * j, 3 + 2 * j), (2, 2)).copy_from(c);
        }
        Self::new(
            world_from_robot,
            map.into_iter().map(|(s, _)| s).collect(),
            observations,
            p,
            overlap_margin,
        )
    }

    /// The robot estimate.
    #[must_use]
    pub fn world_from_robot(&self) -> Pose2 {
        self.world_from_robot
    }

    /// The map segments (world frame).
    #[must_use]
    pub fn map(&self) -> &[Segment] {
        &self.map
    }

    /// The observations (robot frame).
    #[must_use]
    pub fn observations(&self) -> &[Observation] {
        &self.observations
    }

    /// The covariance of `[p_R; p_F1; …]`.
    #[must_use]
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.covariance
    }

    /// The true map feature of each observation (from [`Observation::id`]).
    #[must_use]
    pub fn truth(&self) -> Vec<Option<usize>> {
        (0..self.observations.len()).map(|i| self.known_feature(i)).collect()
    }

    /// The pairing linearisation of observation `i` with map segment `j`.
    #[must_use]
    pub fn linearize(&self, observation: usize, feature: usize) -> Option<PairingLinearization> {
        let o = &self.observations[observation];
        pairing_constraint(
            &self.world_from_robot,
            &o.robot_from_feature,
            o.kind,
            &self.map[feature].frame(),
            FeatureKind::Segment,
        )
        .ok()
    }

    /// Block of the covariance (padded to 3x3): `a`, `b` are `None` for the robot or
    /// `Some(j)` for map segment `j`.
    fn block(&self, a: Option<usize>, b: Option<usize>) -> Matrix3<f64> {
        let span = |x: Option<usize>| x.map_or((0, 3), |j| (3 + 2 * j, 2));
        let ((ra, na), (rb, nb)) = (span(a), span(b));
        let mut out = Matrix3::zeros();
        for r in 0..na {
            for c in 0..nb {
                out[(r, c)] = self.covariance[(ra + r, rb + c)];
            }
        }
        out
    }
}

impl CompatibilityModel for SegmentEkfModel {
    fn num_observations(&self) -> usize {
        self.observations.len()
    }

    fn num_features(&self) -> usize {
        self.map.len()
    }

    #[allow(non_snake_case, reason = "the paper's symbols (Eq. 10)")]
    fn innovation(&self, observation: usize, feature: usize) -> Option<Innovation> {
        let lin = self.linearize(observation, feature)?;
        let (H_R, H_F, H_E) = (lin.wrt_robot, lin.wrt_feature, lin.wrt_observation);
        self.jacobians.borrow_mut()[observation * self.map.len() + feature] = Some((H_R, H_F));
        let P_RR = self.block(None, None);
        let P_RF = self.block(None, Some(feature));
        let P_FF = self.block(Some(feature), Some(feature));
        let R = self.observations[observation].cov;
        let cross = H_R * P_RF * H_F.transpose();
        let s = H_R * P_RR * H_R.transpose()
            + cross
            + cross.transpose()
            + H_F * P_FF * H_F.transpose()
            + H_E * R * H_E.transpose();
        Some(Innovation { dim: lin.rows, h: lin.h, s: (s + s.transpose()) * 0.5 })
    }

    #[allow(non_snake_case, reason = "the paper's symbols")]
    fn cross_covariance(&self, a: Pairing, b: Pairing) -> Matrix3<f64> {
        let jacobians = |p: Pairing| {
            let cached = self.jacobians.borrow()[p.observation * self.map.len() + p.feature];
            cached.or_else(|| {
                self.linearize(p.observation, p.feature).map(|l| (l.wrt_robot, l.wrt_feature))
            })
        };
        let (Some((Ha_R, Ha_F)), Some((Hb_R, Hb_F))) = (jacobians(a), jacobians(b)) else {
            return Matrix3::zeros();
        };
        Ha_R * self.block(None, None) * Hb_R.transpose()
            + Ha_R * self.block(None, Some(b.feature)) * Hb_F.transpose()
            + Ha_F * self.block(Some(a.feature), None) * Hb_R.transpose()
            + Ha_F * self.block(Some(a.feature), Some(b.feature)) * Hb_F.transpose()
    }

    fn geometric_gate(&self, observation: usize, feature: usize) -> bool {
        self.map[feature].overlaps(&self.observed_in_world[observation], self.overlap_margin)
    }

    fn known_feature(&self, observation: usize) -> Option<usize> {
        let id = usize::try_from(self.observations[observation].id?).ok()?;
        (id < self.map.len()).then_some(id)
    }
}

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
