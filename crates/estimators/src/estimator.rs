//! The [`Estimator`] trait, the project's central contract, and the types it speaks.

use nalgebra::Matrix3;
use segslam_association::Associator;
use segslam_geometry::{FeatureKind, Gaussian, Observation, Pose2};
use serde::{Deserialize, Serialize};

use crate::{CovarianceHealth, EstimatorError, ShapeConstraint};

/// The identity of a map feature, assigned by the estimator when the feature is added and
/// stable for the estimator's life (never reused, also after deletions).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct FeatureId(pub u64);

/// A map feature as an estimator reports it: in the **world** frame, with its marginal
/// covariance.
///
/// The covariance follows the SPMap convention: it is the covariance of the feature's
/// perturbation `p_F` (`x_WF = x̂_WF ⊕ B_Fᵀ p_F`), expressed in the feature's own frame, a
/// padded `dof x dof` block (see [`FeatureKind::dof`]). For a segment it is the covariance of
/// `(dy, dθ)` across the line; use [`MapFeature::world_covariance`] for the additive
/// `(x, y, θ)` covariance in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MapFeature {
    /// The estimator's id of the feature.
    pub id: FeatureId,
    /// Its kind (what its perturbation holds).
    pub kind: FeatureKind,
    /// `x̂_WF`: the feature's frame in the world.
    pub world_from_feature: Pose2,
    /// Marginal covariance of the perturbation `p_F` (padded `dof x dof`).
    pub cov: Matrix3<f64>,
    /// For segments, the extent `(start, end)` along the feature frame's x axis (m).
    pub extent: Option<(f64, f64)>,
    /// The [`Observation::id`] of the observation that created the feature, if it had one
    /// (simulation ground truth): what known-correspondence association and evaluation use.
    pub label: Option<u64>,
}

impl MapFeature {
    /// The additive covariance of `(x, y, θ)` in world coordinates,
    /// `J2⊕{x̂_WF, 0} B_Fᵀ P_F B_F J2⊕ᵀ`: singular for points and segments (the
    /// symmetric directions carry no information).
    #[must_use]
    pub fn world_covariance(&self) -> Matrix3<f64> {
        // Bᵀ P_F B: the dof block of `cov` placed at the bound rows and columns.
        let mut d = Matrix3::zeros();
        let rows = self.kind.binding_rows();
        for (i, &ri) in rows.iter().enumerate() {
            for (j, &rj) in rows.iter().enumerate() {
                d[(ri, rj)] = self.cov[(i, j)];
            }
        }
        let rot = self.world_from_feature.j_compose_wrt_second();
        let c = rot * d * rot.transpose();
        0.5 * (c + c.transpose())
    }
}

/// What one call of [`Estimator::update`] did.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct UpdateReport {
    /// Observations used in the EKF correction: `(observation index, map feature)`.
    pub paired: Vec<(usize, FeatureId)>,
    /// Observations added to the map as new features: `(observation index, new feature)`.
    pub added: Vec<(usize, FeatureId)>,
    /// Observations neither paired nor added (an estimator without a map ignores them all).
    pub ignored: Vec<usize>,
    /// Normalised innovation squared `hᵀ S⁻¹ h` of all pairings together (0 without pairings).
    pub nis: f64,
    /// Dimension of the stacked innovation (the chi-square degrees of freedom of `nis`).
    pub nis_dof: usize,
    /// Whether the estimator changed its base frame in this call (the local EKF, Eq. 29).
    pub base_changed: bool,
    /// The shape constraints chosen for the features added in this call (paper Section 3.1;
    /// [`ShapeEkf`](crate::ShapeEkf) and the local maps make them), with what the perfect
    /// update did with each.
    #[serde(default)]
    pub constraints: Vec<ShapeConstraint>,
    /// Features merged into others by this call: `(merged feature, the feature it became)`
    /// (map joining fuses a local map's copy of a wall with the global map's: a pairing of
    /// map features, which loop closing is made of).
    #[serde(default)]
    pub fused: Vec<(FeatureId, FeatureId)>,
}

/// One step of input, for [`Estimator::step`]: odometry, features to forget, observations.
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    /// The odometry increment `û` (robot frame at the start of the step) and the covariance
    /// `Q` of its components; `None` when the robot did not report a motion.
    pub odometry: Option<(&'a Pose2, &'a Matrix3<f64>)>,
    /// Labels ([`MapFeature::label`]) of features to delete before the update, e.g. features
    /// that left the sensor range for good (the paper's Section 2.3.2, after its ref. 10).
    /// Labels not in the map are skipped.
    pub forget: &'a [u64],
    /// The features observed at this step (robot frame).
    pub observations: &'a [Observation],
}

/// A SLAM estimator: a robot pose and a map of SPMap features, updated by odometry and by
/// observed features. Object-safe: a runner holds `Box<dyn Estimator>`.
///
/// # Contract
/// - **Frames.** Inputs are in the robot frame (odometry increments, observations). Outputs
///   ([`robot`](Estimator::robot), [`features`](Estimator::features)) are in the world frame,
///   whatever frame the estimator works in internally (a local base, the robot, a tree of
///   frames).
/// - **Data association** is not the estimator's business: [`update`](Estimator::update)
///   exposes the estimator to the `associator` through a
///   [`segslam_association::CompatibilityModel`] view over the observations and the map;
///   known correspondences come through [`Observation::id`] and
///   [`CompatibilityModel::known_feature`](segslam_association::CompatibilityModel::known_feature).
///   Observations left unpaired become new features.
/// - **Determinism.** Given its configuration and its inputs, an estimator always produces
///   the same bytes. It never reads files or draws random numbers.
/// - **Errors, not panics.** Non-finite or non-positive-definite inputs and numerical
///   breakdown come back as [`EstimatorError`]; an input rejected by
///   [`predict`](Estimator::predict) or [`update`](Estimator::update) leaves the state
///   unchanged.
///
/// Seven methods are required; the rest have defaults built on them.
pub trait Estimator {
    /// The name the estimator is registered under (`odometry`, `ekf`, `ekf-shape`, ...; see
    /// [`Registry`](crate::Registry)): what run summaries and configurations call it.
    fn name(&self) -> &'static str;

    /// Moves the robot by the odometry increment `increment` (`û`, in the robot frame at
    /// the start of the motion: `x_WR ← x_WR ⊕ u`), whose components have covariance `q`
    /// (`u = û + e`, `e ~ N(0, Q)`; e.g. [`OdometryNoise::covariance`](segslam_geometry::OdometryNoise::covariance)).
    ///
    /// # Errors
    /// [`EstimatorError::NonFinite`] for a non-finite increment or `q`,
    /// [`EstimatorError::NotPositiveDefinite`] if `q` is not symmetric positive
    /// semi-definite.
    fn predict(&mut self, increment: &Pose2, q: &Matrix3<f64>) -> Result<(), EstimatorError>;

    /// Corrects the estimate with the observations of one scan: the associator decides which
    /// map feature each observation pairs with; paired observations update the state (and,
    /// for segments, the extents); unpaired ones become new map features.
    ///
    /// # Errors
    /// Bad observations, an invalid hypothesis, an innovation covariance that is not
    /// positive definite, or numerical breakdown.
    fn update(
        &mut self,
        observations: &[Observation],
        associator: &dyn Associator,
    ) -> Result<UpdateReport, EstimatorError>;

    /// The robot pose in the world frame, with its additive `(x, y, θ)` covariance (the
    /// convention of [`Gaussian<Pose2>`]: `x_WR ≈ mean + e`, `e ~ N(0, cov)`).
    fn robot(&self) -> Gaussian<Pose2>;

    /// The map features in the world frame, with their marginal covariances, in the
    /// estimator's order.
    fn features(&self) -> Vec<MapFeature>;

    /// The dimension of the estimator's stochastic state (robot, features and any auxiliary
    /// frames it keeps).
    fn state_dim(&self) -> usize;

    /// Deletes a map feature (marginalises it out of the state).
    ///
    /// # Errors
    /// [`EstimatorError::UnknownFeature`] if no feature has this id.
    fn remove_feature(&mut self, id: FeatureId) -> Result<(), EstimatorError>;

    /// The number of map features.
    fn num_features(&self) -> usize {
        self.features().len()
    }

    /// One map feature by id.
    fn feature(&self, id: FeatureId) -> Option<MapFeature> {
        self.features().into_iter().find(|f| f.id == id)
    }

    /// The feature created from an observation with this [`Observation::id`], if any.
    fn find_labelled(&self, label: u64) -> Option<FeatureId> {
        self.features().into_iter().find(|f| f.label == Some(label)).map(|f| f.id)
    }

    /// Deletes the feature with this label; `Ok(false)` if there is none.
    ///
    /// # Errors
    /// As [`remove_feature`](Estimator::remove_feature).
    fn remove_labelled(&mut self, label: u64) -> Result<bool, EstimatorError> {
        match self.find_labelled(label) {
            Some(id) => self.remove_feature(id).map(|()| true),
            None => Ok(false),
        }
    }

    /// One step of a run: predict with the odometry (if any), forget the listed features,
    /// then update with the observations.
    ///
    /// # Errors
    /// As [`predict`](Estimator::predict), [`remove_feature`](Estimator::remove_feature)
    /// and [`update`](Estimator::update).
    fn step(
        &mut self,
        input: &StepInput<'_>,
        associator: &dyn Associator,
    ) -> Result<UpdateReport, EstimatorError> {
        if let Some((u, q)) = input.odometry {
            self.predict(u, q)?;
        }
        for &label in input.forget {
            self.remove_labelled(label)?;
        }
        self.update(input.observations, associator)
    }

    /// Called once at the end of a run, for estimators that defer work (e.g. joining the
    /// last local map, which associates its features with the global map through
    /// `associator`, the run's). Calling it again does nothing more. Returns what the
    /// deferred work did, as an update would report it (for a join: the features
    /// [`fused`](UpdateReport::fused) and `base_changed`), so that a run's evaluation can
    /// credit a loop closed by the last join. Defaults to nothing (an empty report).
    ///
    /// # Errors
    /// Whatever the deferred work reports.
    fn finish(&mut self, associator: &dyn Associator) -> Result<UpdateReport, EstimatorError> {
        let _ = associator;
        Ok(UpdateReport::default())
    }

    /// The health of the estimator's whole state covariance (symmetry, smallest eigenvalue,
    /// finiteness). `O(N³)` in the state dimension: for the end of a run, or every few
    /// hundred steps (see [`CovarianceHealth`]). Defaults to the check of the diagonal blocks
    /// visible through the trait ([`CovarianceHealth::of_diagonal_blocks`]); an estimator
    /// that keeps a joint covariance reports that instead.
    fn covariance_health(&self) -> CovarianceHealth {
        CovarianceHealth::of_diagonal_blocks(self)
    }
}
