//! The dense linear-Gaussian model ([`LinearGaussianModel`]) and its seeded generator of
//! random correlated problems of mixed dimensions ([`random_linear_model`]), the property
//! tests' generator.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use segslam_geometry::wrap_angle;
use serde::{Deserialize, Serialize};

use super::{check_symmetric, input, normal};
use crate::{AssociationError, CompatibilityModel, Innovation, Pairing};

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
