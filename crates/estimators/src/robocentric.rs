//! Single-map robocentric mapping (Castellanos et al. 2004/2007; the paper's Section 3.3,
//! Fig. 10): the map is kept in the robot's frame and moved to the new robot frame at every
//! motion.

use segslam_geometry::{Gaussian, Pose2};

use crate::filter::{BasePolicy, SpMapFilter};
use crate::{EkfConfig, EstimatorError};

/// Robocentric SPMap EKF-SLAM: the base frame of the state is always the robot's
/// ([`SpMapFilter`] with [`BasePolicy::RobotAfterEveryPrediction`]).
///
/// Each prediction composes the robot with the odometry increment in the current base
/// (robot frame `R_k`), then changes the base to the new robot frame `R_{k+1}` (the
/// stochastic change of base of Eq. 29, every element `x_{R_{k+1}E} = ⊖x̂_{R_kR_{k+1}} ⊕
/// x_{R_kE}` with its perturbation re-expressed): the robot is then the origin with zero
/// covariance, and the motion's uncertainty has moved into every map element and into the
/// old world frame W, kept as a state element that nothing observes. Updates therefore run
/// with no robot uncertainty at all: an observation is linearised only about the feature's
/// estimate in the robot frame, which is what keeps the linearisation errors small.
///
/// The cost is an `O(N²)` pass over the covariance at every prediction, and a side effect
/// the paper reports for segments (Section 3.3, Fig. 10): a loop closure corrects the whole
/// map relative to the robot, and a segment cannot be moved along itself (its longitudinal
/// position carries no stochastic information), so after a large correction the segments'
/// extents are left where they were and the map deforms.
///
/// [`robot`](crate::Estimator::robot) and [`features`](crate::Estimator::features) compose
/// through the world frame element (`x_WE = ⊖x_RW ⊕ x_RE`, first-order covariances), as in
/// [`LocalEkf`](crate::LocalEkf); [`state_dim`](crate::Estimator::state_dim) counts W's 3
/// degrees of freedom. Registered as `robocentric`.
#[derive(Debug, Clone)]
pub struct Robocentric {
    filter: SpMapFilter,
    name: &'static str,
}

impl Robocentric {
    /// A filter with the robot at `initial` (additive world-frame covariance) and no map;
    /// the base is the world until the first prediction. Named `robocentric`.
    ///
    /// # Errors
    /// As [`GlobalEkf::new`](crate::GlobalEkf::new).
    pub fn new(config: EkfConfig, initial: &Gaussian<Pose2>) -> Result<Self, EstimatorError> {
        let filter = SpMapFilter::new(initial, &config, BasePolicy::RobotAfterEveryPrediction)?;
        Ok(Self { filter, name: "robocentric" })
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

    /// How many changes of base were made so far (one per accepted prediction).
    #[must_use]
    pub fn base_changes(&self) -> usize {
        self.filter.base_changes()
    }

    /// The world frame seen from the robot, `x̂_RW`.
    #[must_use]
    pub fn world_in_robot_frame(&self) -> Pose2 {
        self.filter.world_frame_estimate().unwrap_or(Pose2::IDENTITY)
    }
}

impl crate::Estimator for Robocentric {
    spmap_filter_methods!(with_update);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Estimator;
    use nalgebra::Matrix3;
    use segslam_association::KnownCorrespondences;
    use segslam_geometry::Observation;

    #[test]
    fn after_every_prediction_the_robot_is_the_exact_origin_of_the_base() {
        let start =
            Gaussian::new(Pose2::new(1.0, -2.0, 0.4), Matrix3::identity() * 1e-3).expect("valid");
        let mut rc = Robocentric::new(EkfConfig::paper(), &start).expect("builds");
        let q = Matrix3::from_diagonal(&nalgebra::Vector3::new(1e-4, 1e-4, 1e-5));
        let point = Observation::point(
            &nalgebra::Vector2::new(2.0, 0.5),
            &(nalgebra::Matrix2::identity() * 1e-3),
        )
        .expect("valid")
        .with_id(7);
        rc.update(&[point], &KnownCorrespondences).expect("adds");
        assert_eq!(rc.num_features(), 1);
        for k in 1..=5 {
            rc.predict(&Pose2::new(0.3, 0.0, 0.05), &q).expect("predicts");
            assert_eq!(rc.base_changes(), k);
            assert_eq!(rc.filter.robot_estimate(), Pose2::IDENTITY);
            let prr = rc.filter.robot_perturbation_covariance();
            assert!(prr.iter().all(|&v| v == 0.0), "{prr}");
            // The world is where the robot's world pose says it is: x_RW = ⊖x_WR.
            let w = rc.world_in_robot_frame();
            let back = rc.robot().mean.inverse();
            assert!((w.x - back.x).abs() < 1e-12 && (w.y - back.y).abs() < 1e-12);
        }
        // A rejected prediction changes nothing, the base included.
        let bad = Matrix3::from_diagonal(&nalgebra::Vector3::new(-1.0, 1e-4, 1e-5));
        assert!(rc.predict(&Pose2::new(0.3, 0.0, 0.0), &bad).is_err());
        assert_eq!(rc.base_changes(), 5);
    }
}
