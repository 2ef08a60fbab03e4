//! The standard global SPMap EKF-SLAM of the paper's Section 2.1 (Eqs. 5-14).

use faer::MatRef;
use nalgebra::Matrix3;
use segslam_geometry::{FeatureKind, Gaussian, Observation, Pose2};

use crate::filter::{BasePolicy, SpMapFilter};
use crate::{EkfConfig, EstimatorError, FeatureId};

/// The standard EKF-SLAM: robot and features in the world frame, one full covariance
/// ([`SpMapFilter`] with [`BasePolicy::World`]).
///
/// - prediction (Eqs. 5-6) with SPMap perturbations;
/// - update (Eqs. 8-12) with the implicit pairing constraint, or the explicit form
///   ([`EkfConfig::measurement`]), all pairings of a scan stacked into one correction;
/// - new features (Eqs. 13-14) for the unpaired observations;
/// - feature deletion (marginalisation), as the paper does after its ref. 10.
///
/// Outside the first few updates with angular uncertainty this filter is inconsistent:
/// that is what the paper's Section 2 shows and what `cargo xtask reproduce` reproduces.
/// Registered as `ekf`.
#[derive(Debug, Clone)]
pub struct GlobalEkf {
    filter: SpMapFilter,
    name: &'static str,
}

impl GlobalEkf {
    /// A filter with the robot at `initial` (additive world-frame covariance) and no map,
    /// named `ekf`.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] for a bad configuration, `NonFinite` or
    /// `NotPositiveDefinite` for a bad initial pose or covariance.
    pub fn new(config: EkfConfig, initial: &Gaussian<Pose2>) -> Result<Self, EstimatorError> {
        Ok(Self { filter: SpMapFilter::new(initial, &config, BasePolicy::World)?, name: "ekf" })
    }

    /// The same filter under another name ([`Estimator::name`](crate::Estimator::name)): what
    /// a [`Registration`](crate::Registration) of a variant (another configuration of this
    /// filter) builds.
    #[must_use]
    pub fn named(mut self, name: &'static str) -> Self {
        self.name = name;
        self
    }

    /// The EKF core.
    #[must_use]
    pub fn filter(&self) -> &SpMapFilter {
        &self.filter
    }

    /// The full covariance of the stacked perturbations `[p_R, p_F1, ...]` (robot
    /// perturbation in the robot frame, each feature's in its own frame).
    #[must_use]
    pub fn covariance(&self) -> MatRef<'_, f64> {
        self.filter.covariance()
    }

    /// Where each feature's perturbation starts in [`covariance`](Self::covariance), with
    /// its kind, in map order.
    #[must_use]
    pub fn layout(&self) -> Vec<(FeatureId, usize, FeatureKind)> {
        self.filter.elements().iter().map(|e| (e.id, e.offset, e.kind)).collect()
    }

    /// The robot rows of the Kalman gain that pairing `observation` with feature `id` would
    /// use, `W_R = (P_RR H_Rᵀ + P_RF H_Fᵀ) S⁻¹` (padded `3 x dim h`). For a static robot, a
    /// non-zero heading row (row 2) is a spurious correction: the paper's Eq. 20 condition.
    ///
    /// # Errors
    /// [`EstimatorError::UnknownFeature`], a bad observation, an unsupported pairing, or an
    /// innovation covariance that is not positive definite.
    pub fn robot_gain(
        &self,
        observation: &Observation,
        id: FeatureId,
    ) -> Result<Matrix3<f64>, EstimatorError> {
        let e = self.filter.element_index(id).ok_or(EstimatorError::UnknownFeature(id))?;
        self.filter.robot_gain(observation, e)
    }

    /// The robot's perturbation covariance (robot frame), the block `P_RR`.
    #[must_use]
    pub fn robot_perturbation_covariance(&self) -> Matrix3<f64> {
        self.filter.robot_perturbation_covariance()
    }
}

impl crate::Estimator for GlobalEkf {
    spmap_filter_methods!(with_update);
}
