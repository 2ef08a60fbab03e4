//! Dead reckoning: odometry only, the baseline every SLAM estimator is compared with.

use nalgebra::Matrix3;
use segslam_association::Associator;
use segslam_geometry::{Gaussian, Observation, Pose2};

use crate::checks::{
    additive_to_perturbation, check_increment, check_initial, check_observation,
    perturbation_to_additive, symmetrize3,
};
use crate::{CovarianceHealth, Estimator, EstimatorError, FeatureId, MapFeature, UpdateReport};

/// Odometry integration with first-order covariance propagation; observations are checked,
/// then ignored, and the map stays empty. Registered as `odometry`.
///
/// Same propagation as the EKFs' prediction (SPMap perturbations, paper Eqs. 5-6):
/// `x̂ ← x̂ ⊕ û`, `P ← J_û P J_ûᵀ + J2⊕{⊖û, 0} Q J2⊕ᵀ`.
#[derive(Debug, Clone)]
pub struct DeadReckoning {
    name: &'static str,
    robot: Pose2,
    /// Covariance of the robot's perturbation (robot frame).
    cov: Matrix3<f64>,
}

impl DeadReckoning {
    /// Starts at `initial` (additive world-frame covariance).
    ///
    /// # Errors
    /// [`EstimatorError::NonFinite`] or [`EstimatorError::NotPositiveDefinite`] for a bad
    /// initial pose or covariance.
    pub fn new(initial: &Gaussian<Pose2>) -> Result<Self, EstimatorError> {
        check_initial(initial)?;
        Ok(Self {
            name: "odometry",
            robot: initial.mean,
            cov: additive_to_perturbation(&initial.mean, &initial.cov),
        })
    }

    /// The same estimator under another name (see
    /// [`GlobalEkf::named`](crate::GlobalEkf::named)).
    #[must_use]
    pub fn named(mut self, name: &'static str) -> Self {
        self.name = name;
        self
    }
}

impl Estimator for DeadReckoning {
    fn name(&self) -> &'static str {
        self.name
    }

    fn predict(&mut self, increment: &Pose2, q: &Matrix3<f64>) -> Result<(), EstimatorError> {
        check_increment(increment, q)?;
        let j = increment.j_transfer();
        let rot = increment.inverse().j_compose_wrt_second();
        let cov = symmetrize3(&(j * self.cov * j.transpose() + rot * q * rot.transpose()));
        let robot = self.robot.compose(increment);
        if !(robot.is_finite() && cov.iter().all(|v| v.is_finite())) {
            return Err(EstimatorError::Diverged { step: "predict" });
        }
        self.robot = robot;
        self.cov = cov;
        Ok(())
    }

    fn update(
        &mut self,
        observations: &[Observation],
        _associator: &dyn Associator,
    ) -> Result<UpdateReport, EstimatorError> {
        // Ignored, but still checked: bad input is an error for every estimator.
        for obs in observations {
            check_observation(obs)?;
        }
        Ok(UpdateReport { ignored: (0..observations.len()).collect(), ..UpdateReport::default() })
    }

    fn robot(&self) -> Gaussian<Pose2> {
        Gaussian { mean: self.robot, cov: perturbation_to_additive(&self.robot, &self.cov) }
    }

    fn features(&self) -> Vec<MapFeature> {
        Vec::new()
    }

    fn state_dim(&self) -> usize {
        3
    }

    fn remove_feature(&mut self, id: FeatureId) -> Result<(), EstimatorError> {
        Err(EstimatorError::UnknownFeature(id))
    }

    fn num_features(&self) -> usize {
        0
    }

    fn covariance_health(&self) -> CovarianceHealth {
        CovarianceHealth::of_matrix3(&self.cov)
    }
}
