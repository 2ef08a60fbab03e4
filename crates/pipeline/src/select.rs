//! Choosing the estimator of a run by name: the estimators crate's own
//! [`EstimatorConfig`], re-exported, and the one function
//! the loop calls to build it.

use segslam_estimators::Estimator;
pub use segslam_estimators::EstimatorConfig;
use segslam_geometry::{Gaussian, Pose2};

use crate::PipelineError;

/// Builds the chosen estimator with the robot at `initial` (additive world-frame
/// covariance) and an empty map.
///
/// # Errors
/// [`PipelineError::Estimator`] for a bad configuration or initial pose.
pub fn build_estimator(
    choice: &EstimatorConfig,
    initial: &Gaussian<Pose2>,
) -> Result<Box<dyn Estimator>, PipelineError> {
    Ok(choice.build(initial)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use segslam_estimators::EkfConfig;
    use segslam_geometry::nalgebra::Matrix3;

    #[test]
    fn every_name_builds_and_unknown_names_list_the_choices() {
        let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
        for name in EstimatorConfig::NAMES {
            let c = EstimatorConfig::from_name(name).expect("known");
            assert_eq!(c.name(), name);
            let e = build_estimator(&c, &start).expect("builds");
            assert!(e.features().is_empty(), "{name}: an empty map");
        }
        let e = EstimatorConfig::from_name("fastslam").expect_err("unknown");
        assert!(e.to_string().contains("ekf-shape"), "{e}");
    }

    #[test]
    fn the_choice_is_validated() {
        let bad =
            EstimatorConfig::Ekf(EkfConfig { segment_overlap_margin: -1.0, ..EkfConfig::paper() });
        assert!(bad.validate().is_err());
        let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
        assert!(matches!(build_estimator(&bad, &start), Err(PipelineError::Estimator(_))));
    }
}
