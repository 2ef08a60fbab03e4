//! The standard EKF with shape constraints (paper Section 3.1, Fig. 9).

use faer::MatRef;
use nalgebra::Matrix3;
use segslam_association::Associator;
use segslam_geometry::{FeatureKind, Gaussian, Observation, Pose2};

use crate::filter::{BasePolicy, SpMapFilter};
use crate::shape::ShapeGates;
use crate::{EstimatorError, FeatureId, ShapeEkfConfig, UpdateReport};

/// The paper's Section 3.1 (Fig. 9): the standard SPMap EKF of
/// [`GlobalEkf`](crate::GlobalEkf), and every time segments are added to the map, each new
/// segment is related by nearest neighbour to a map segment of at least
/// [`ShapeConfig::min_length`](crate::ShapeConfig::min_length) (parallel, orthogonal,
/// colinear; the relation of minimum Mahalanobis distance that passes a chi-square test),
/// and the chosen relations are applied together as perfect measurements (`R = 0`, no added
/// noise), dropping the rows that are already enforced (see [`crate::shape`] for the math).
///
/// What was constrained is in [`UpdateReport::constraints`]. Registered as `ekf-shape`
/// ([`Registry`](crate::Registry)).
#[derive(Debug, Clone)]
pub struct ShapeEkf {
    filter: SpMapFilter,
    name: &'static str,
    gates: ShapeGates,
    /// Constraints applied so far (at least one row each).
    applied: usize,
}

impl ShapeEkf {
    /// A filter with the robot at `initial` (additive world-frame covariance) and no map.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] for a bad configuration, `NonFinite` or
    /// `NotPositiveDefinite` for a bad initial pose or covariance.
    pub fn new(config: ShapeEkfConfig, initial: &Gaussian<Pose2>) -> Result<Self, EstimatorError> {
        let gates = ShapeGates::new(config.shape)?;
        let filter = SpMapFilter::new(initial, &config.ekf, BasePolicy::World)?;
        Ok(Self { filter, name: "ekf-shape", gates, applied: 0 })
    }

    /// The same filter under another name (see [`GlobalEkf::named`](crate::GlobalEkf::named)).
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

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> ShapeEkfConfig {
        ShapeEkfConfig { ekf: *self.filter.config(), shape: *self.gates.config() }
    }

    /// The full covariance of the stacked perturbations `[p_R, p_F1, ...]`, as
    /// [`GlobalEkf::covariance`](crate::GlobalEkf::covariance).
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

    /// The number of shape constraints applied so far (with at least one row).
    #[must_use]
    pub fn constraints_applied(&self) -> usize {
        self.applied
    }

    /// The robot's perturbation covariance (robot frame), the block `P_RR`.
    #[must_use]
    pub fn robot_perturbation_covariance(&self) -> Matrix3<f64> {
        self.filter.robot_perturbation_covariance()
    }
}

impl crate::Estimator for ShapeEkf {
    fn update(
        &mut self,
        observations: &[Observation],
        associator: &dyn Associator,
    ) -> Result<UpdateReport, EstimatorError> {
        let mut report = self.filter.update(observations, associator)?;
        if !report.added.is_empty() {
            let new: Vec<usize> =
                report.added.iter().filter_map(|(_, id)| self.filter.element_index(*id)).collect();
            report.constraints = self.filter.constrain(&new, &self.gates)?;
            self.applied += report.constraints.iter().filter(|c| c.rows_applied > 0).count();
        }
        Ok(report)
    }

    spmap_filter_methods!();
}
