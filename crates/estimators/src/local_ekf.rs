//! The reference "local EKF" of the paper's Section 2.3.2: a stochastic change of base to the
//! robot (Eq. 29) before every new feature.

use nalgebra::Matrix3;
use segslam_geometry::{Gaussian, Pose2};

use crate::filter::{BasePolicy, SpMapFilter};
use crate::{EkfConfig, EstimatorError};

/// The paper's reference estimate for the moving robot (Section 2.3.2, Fig. 5):
/// [`SpMapFilter`] with [`BasePolicy::RobotBeforeNewFeatures`].
///
/// The filter works in a base frame B, at first the world. Before new features are added,
/// the base moves to the robot's (true) frame: every element is re-expressed as
/// `x_B'E = ⊖x_BR ⊕ x_BE` with its perturbation `p'_E = p_E − B_E J_{x̂_B'E} d_R`, and the
/// robot becomes the origin with zero covariance (Eq. 29). The old world frame stays in the
/// state as an element of the new base, "frozen": nothing observes it, so it is corrected
/// only through its correlations. New features then start with the covariance of the
/// observation alone, and the EKF updates run with the smallest robot angular covariance,
/// which keeps linearisation errors small.
///
/// [`robot`](crate::Estimator::robot) and [`features`](crate::Estimator::features) compose
/// through the old world frame (`x_WE = ⊖x_BW ⊕ x_BE`) with first-order covariances, so that
/// they are in the world frame like every estimator's.
/// [`state_dim`](crate::Estimator::state_dim) counts the old world frame's 3 degrees of
/// freedom. Registered as `local-ekf`.
#[derive(Debug, Clone)]
pub struct LocalEkf {
    filter: SpMapFilter,
    name: &'static str,
}

impl LocalEkf {
    /// A filter with the robot at `initial` (additive world-frame covariance) and no map,
    /// named `local-ekf`.
    ///
    /// # Errors
    /// As [`GlobalEkf::new`](crate::GlobalEkf::new).
    pub fn new(config: EkfConfig, initial: &Gaussian<Pose2>) -> Result<Self, EstimatorError> {
        let filter = SpMapFilter::new(initial, &config, BasePolicy::RobotBeforeNewFeatures)?;
        Ok(Self { filter, name: "local-ekf" })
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

    /// How many changes of base were made so far.
    #[must_use]
    pub fn base_changes(&self) -> usize {
        self.filter.base_changes()
    }

    /// The robot in the current base frame, with its perturbation covariance.
    #[must_use]
    pub fn robot_in_base(&self) -> (Pose2, Matrix3<f64>) {
        (self.filter.robot_estimate(), self.filter.robot_perturbation_covariance())
    }
}

impl crate::Estimator for LocalEkf {
    spmap_filter_methods!(with_update);
}
