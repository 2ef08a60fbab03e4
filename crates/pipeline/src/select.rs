//! Choosing the estimator of a run by name: **the seam** between the pipeline and the
//! estimators crate.
//!
//! Everything else in the pipeline (and the xtask) goes through the one enum
//! [`EstimatorChoice`] and the one function [`build_estimator`]. When the estimators crate's
//! own serde `EstimatorConfig` lands (it builds a `Box<dyn Estimator>` by name, shape
//! constraints included), this module is replaced by a re-export of it:
//! `RunConfig::estimator` changes type, `build_estimator` calls its `build`, and
//! `EstimatorChoice::NAMES`/`from_name`/`name` map onto its own.
//!
//! Until then `ekf-shape` (the paper's Section 3.1 shape constraints) answers
//! [`PipelineError::NotBuiltYet`].

use segslam_estimators::{DeadReckoning, EkfConfig, Estimator, GlobalEkf, LocalEkf};
use segslam_geometry::{Gaussian, Pose2};
use serde::{Deserialize, Serialize};

use crate::PipelineError;

/// The estimator of a run, with its configuration. Serialised with a `kind` tag:
/// `{ kind = "ekf", measurement = "implicit", segment_overlap_margin = 0.5 }` in TOML
/// (every field of [`EkfConfig`] is required).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum EstimatorChoice {
    /// [`DeadReckoning`]: odometry only, the baseline (observations are extracted and ignored).
    Odometry,
    /// [`GlobalEkf`]: the standard SPMap EKF-SLAM (paper Section 2.1).
    Ekf(EkfConfig),
    /// [`LocalEkf`]: the reference estimate of the paper's Section 2.3.2 (Eq. 29).
    LocalEkf(EkfConfig),
    /// The EKF with shape constraints (paper Section 3.1, Fig. 9): **not built yet**.
    EkfShape(EkfConfig),
}

impl EstimatorChoice {
    /// The names [`from_name`](Self::from_name) accepts.
    pub const NAMES: [&'static str; 4] = ["odometry", "ekf", "local-ekf", "ekf-shape"];

    /// The estimator called `name`, with the paper's configuration ([`EkfConfig::paper`]).
    ///
    /// # Errors
    /// [`PipelineError::Config`] for an unknown name, listing the choices.
    pub fn from_name(name: &str) -> Result<Self, PipelineError> {
        Ok(match name {
            "odometry" => Self::Odometry,
            "ekf" => Self::Ekf(EkfConfig::paper()),
            "local-ekf" => Self::LocalEkf(EkfConfig::paper()),
            "ekf-shape" => Self::EkfShape(EkfConfig::paper()),
            other => {
                return Err(PipelineError::Config {
                    what: "estimator",
                    value: other.to_string(),
                    why: "unknown name; choose one of odometry, ekf, local-ekf, ekf-shape",
                });
            }
        })
    }

    /// The name ([`NAMES`](Self::NAMES)).
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::Odometry => "odometry",
            Self::Ekf(_) => "ekf",
            Self::LocalEkf(_) => "local-ekf",
            Self::EkfShape(_) => "ekf-shape",
        }
    }

    /// Checks the configuration (without building).
    ///
    /// # Errors
    /// [`PipelineError::Estimator`] for an invalid [`EkfConfig`].
    pub fn validate(&self) -> Result<(), PipelineError> {
        match self {
            Self::Odometry => Ok(()),
            Self::Ekf(c) | Self::LocalEkf(c) | Self::EkfShape(c) => Ok(c.validate()?),
        }
    }
}

impl Default for EstimatorChoice {
    /// The standard EKF with the paper's configuration.
    fn default() -> Self {
        Self::Ekf(EkfConfig::paper())
    }
}

/// Builds the chosen estimator with the robot at `initial` (additive world-frame
/// covariance) and an empty map.
///
/// # Errors
/// [`PipelineError::NotBuiltYet`] for `ekf-shape`; the estimator's error for a bad
/// configuration or initial pose.
pub fn build_estimator(
    choice: &EstimatorChoice,
    initial: &Gaussian<Pose2>,
) -> Result<Box<dyn Estimator>, PipelineError> {
    Ok(match *choice {
        EstimatorChoice::Odometry => Box::new(DeadReckoning::new(initial)?),
        EstimatorChoice::Ekf(c) => Box::new(GlobalEkf::new(c, initial)?),
        EstimatorChoice::LocalEkf(c) => Box::new(LocalEkf::new(c, initial)?),
        EstimatorChoice::EkfShape(_) => {
            return Err(PipelineError::NotBuiltYet {
                what: "estimator `ekf-shape` (shape constraints, paper Section 3.1)".into(),
                why: "it lands in segslam-estimators with issue 7; use `ekf` meanwhile",
            });
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use segslam_geometry::nalgebra::Matrix3;

    #[test]
    fn names_round_trip_and_unknown_names_list_the_choices() {
        let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
        for name in EstimatorChoice::NAMES {
            let c = EstimatorChoice::from_name(name).expect("known");
            assert_eq!(c.name(), name);
            match build_estimator(&c, &start) {
                Ok(e) => assert!(name != "ekf-shape", "{}", e.name()),
                Err(PipelineError::NotBuiltYet { what, .. }) => {
                    assert_eq!(name, "ekf-shape");
                    assert!(what.contains("ekf-shape"));
                }
                Err(other) => panic!("{name}: {other}"),
            }
        }
        let e = EstimatorChoice::from_name("fastslam").expect_err("unknown");
        assert!(e.to_string().contains("odometry, ekf, local-ekf, ekf-shape"), "{e}");
    }

    #[test]
    fn the_choice_is_validated() {
        let bad =
            EstimatorChoice::Ekf(EkfConfig { segment_overlap_margin: -1.0, ..EkfConfig::paper() });
        assert!(matches!(bad.validate(), Err(PipelineError::Estimator(_))));
        let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros()).expect("valid");
        assert!(build_estimator(&bad, &start).is_err());
    }
}
