//! Choosing an estimator by configuration: what a run configuration or a command line holds.

use segslam_geometry::{Gaussian, Pose2};
use serde::{Deserialize, Serialize};

use crate::{
    DeadReckoning, EkfConfig, Estimator, EstimatorError, GlobalEkf, LocalEkf, Robocentric,
    ShapeEkf, ShapeEkfConfig,
};

/// Which estimator a run uses, with its configuration. Serialised with a `kind` tag; every
/// other field is optional (missing fields take the [`robust`](EkfConfig::robust) and
/// [`ShapeConfig::paper`](crate::ShapeConfig::paper) values, what
/// [`from_name`](Self::from_name) builds):
///
/// ```toml
/// [estimator]
/// kind = "ekf-shape"
/// ekf = { segment_overlap_margin = 0.5 }
/// shape = { min_length = 2.0, colinear = false }
/// ```
///
/// ```
/// use segslam_estimators::{EstimatorConfig, ShapeEkfConfig};
/// use segslam_geometry::{nalgebra::Matrix3, Gaussian, Pose2};
///
/// let config: EstimatorConfig = serde_json::from_str(r#"{"kind": "ekf-shape"}"#)?;
/// assert_eq!(config, EstimatorConfig::EkfShape(ShapeEkfConfig::robust()));
/// assert_eq!(config, EstimatorConfig::from_name("ekf-shape")?);
/// let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros())?;
/// let estimator = config.build(&start)?;
/// assert_eq!(estimator.name(), "shape_ekf");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
#[non_exhaustive]
pub enum EstimatorConfig {
    /// [`DeadReckoning`]: odometry only.
    Odometry,
    /// [`GlobalEkf`]: the standard SPMap EKF-SLAM (Section 2.1).
    Ekf(EkfConfig),
    /// [`ShapeEkf`]: the standard EKF with shape constraints (Section 3.1).
    EkfShape(ShapeEkfConfig),
    /// [`LocalEkf`]: the reference estimate of Section 2.3.2 (change of base to the robot
    /// before new features).
    LocalEkf(EkfConfig),
    /// [`Robocentric`]: single-map robocentric mapping (Section 3.3), the map moved to the
    /// robot's frame at every prediction.
    Robocentric(EkfConfig),
}

impl EstimatorConfig {
    /// The names [`from_name`](Self::from_name) accepts (the `kind` tags).
    pub const NAMES: [&'static str; 5] =
        ["odometry", "ekf", "ekf-shape", "local-ekf", "robocentric"];

    /// The estimator called `name` with its default configuration: `odometry`, `ekf`
    /// ([`EkfConfig::robust`]), `ekf-shape` ([`ShapeEkfConfig::robust`]), `local-ekf` and
    /// `robocentric` ([`EkfConfig::robust`]). The paper's exact rules are [`EkfConfig::paper`] and
    /// [`ShapeEkfConfig::paper`].
    ///
    /// # Errors
    /// [`EstimatorError::Config`] for an unknown name, listing the choices.
    pub fn from_name(name: &str) -> Result<Self, EstimatorError> {
        Ok(match name {
            "odometry" => Self::Odometry,
            "ekf" => Self::Ekf(EkfConfig::robust()),
            "ekf-shape" => Self::EkfShape(ShapeEkfConfig::robust()),
            "local-ekf" => Self::LocalEkf(EkfConfig::robust()),
            "robocentric" => Self::Robocentric(EkfConfig::robust()),
            other => {
                return Err(EstimatorError::Config {
                    what: "estimator",
                    value: other.to_owned(),
                    why: "unknown estimator; choose one of odometry, ekf, ekf-shape, local-ekf, \
                          robocentric",
                });
            }
        })
    }

    /// The `kind` tag of this configuration (one of [`NAMES`](Self::NAMES)).
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::Odometry => "odometry",
            Self::Ekf(_) => "ekf",
            Self::EkfShape(_) => "ekf-shape",
            Self::LocalEkf(_) => "local-ekf",
            Self::Robocentric(_) => "robocentric",
        }
    }

    /// The estimator called `name`, keeping this configuration's parameters where they
    /// carry over: the EKF part of `ekf`, `ekf-shape`, `local-ekf` and `robocentric` passes
    /// from one to the
    /// other, and `ekf-shape` keeps its shape part if this already is `ekf-shape` (else
    /// [`ShapeConfig::paper`](crate::ShapeConfig::paper)). What a command line's
    /// `--estimator` does to a configuration file.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] for an unknown name.
    pub fn with_kind(&self, name: &str) -> Result<Self, EstimatorError> {
        let fresh = Self::from_name(name)?;
        let ekf = match self {
            Self::Odometry => return Ok(fresh),
            Self::Ekf(c) | Self::LocalEkf(c) | Self::Robocentric(c) => *c,
            Self::EkfShape(c) => c.ekf,
        };
        Ok(match fresh {
            Self::Odometry => Self::Odometry,
            Self::Ekf(_) => Self::Ekf(ekf),
            Self::LocalEkf(_) => Self::LocalEkf(ekf),
            Self::Robocentric(_) => Self::Robocentric(ekf),
            Self::EkfShape(s) => {
                let shape = if let Self::EkfShape(c) = self { c.shape } else { s.shape };
                Self::EkfShape(ShapeEkfConfig { ekf, shape })
            }
        })
    }

    /// Checks the configuration without building anything.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        match self {
            Self::Odometry => Ok(()),
            Self::Ekf(c) | Self::LocalEkf(c) | Self::Robocentric(c) => c.validate(),
            Self::EkfShape(c) => c.validate(),
        }
    }

    /// Builds the estimator with the robot at `initial` (additive world-frame covariance).
    ///
    /// # Errors
    /// [`EstimatorError::Config`] for an invalid configuration; `NonFinite` or
    /// `NotPositiveDefinite` for a bad initial pose or covariance.
    pub fn build(&self, initial: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
        Ok(match *self {
            Self::Odometry => Box::new(DeadReckoning::new(initial)?),
            Self::Ekf(c) => Box::new(GlobalEkf::new(c, initial)?),
            Self::EkfShape(c) => Box::new(ShapeEkf::new(c, initial)?),
            Self::LocalEkf(c) => Box::new(LocalEkf::new(c, initial)?),
            Self::Robocentric(c) => Box::new(Robocentric::new(c, initial)?),
        })
    }
}

impl Default for EstimatorConfig {
    /// `ekf-shape` ([`ShapeEkfConfig::robust`]): the estimator the paper recommends for
    /// real-time use.
    fn default() -> Self {
        Self::EkfShape(ShapeEkfConfig::robust())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{RelationChoice, ShapeConfig};
    use nalgebra::Matrix3;

    fn start() -> Gaussian<Pose2> {
        Gaussian::new(Pose2::new(1.0, 2.0, 0.3), Matrix3::identity() * 1e-4).expect("valid")
    }

    #[test]
    fn names_build_what_they_say() {
        let expected = ["odometry", "global_ekf", "shape_ekf", "local_ekf", "robocentric"];
        for (name, built_name) in EstimatorConfig::NAMES.iter().zip(expected) {
            let c = EstimatorConfig::from_name(name).expect("known");
            assert_eq!(c.name(), *name);
            let e = c.build(&start()).expect("builds");
            assert_eq!(e.name(), built_name);
            assert_eq!(e.robot().mean, start().mean);
            let back: EstimatorConfig =
                serde_json::from_str(&serde_json::to_string(&c).expect("ser")).expect("de");
            assert_eq!(back, c);
        }
        let e = EstimatorConfig::from_name("fastslam").expect_err("unknown");
        assert!(e.to_string().contains("ekf-shape"), "{e}");
    }

    #[test]
    fn kind_tagged_with_optional_fields_and_typos_refused() {
        let c: EstimatorConfig =
            serde_json::from_str(r#"{"kind": "ekf", "segment_overlap_margin": 0.8}"#).expect("ok");
        assert_eq!(
            c,
            EstimatorConfig::Ekf(EkfConfig { segment_overlap_margin: 0.8, ..EkfConfig::robust() })
        );
        let c: EstimatorConfig = serde_json::from_str(
            r#"{"kind": "ekf-shape", "shape": {"colinear": false, "choice": "minimum-distance"}}"#,
        )
        .expect("ok");
        let want = ShapeEkfConfig {
            shape: ShapeConfig {
                colinear: false,
                choice: RelationChoice::MinimumDistance,
                ..ShapeConfig::paper()
            },
            ..ShapeEkfConfig::robust()
        };
        assert_eq!(c, EstimatorConfig::EkfShape(want));
        let c: EstimatorConfig =
            serde_json::from_str(r#"{"kind": "local-ekf", "recenter_distance": null}"#)
                .expect("ok");
        assert_eq!(
            c,
            EstimatorConfig::LocalEkf(EkfConfig { recenter_distance: None, ..EkfConfig::robust() })
        );
        // The paper's rule, spelt out.
        let c: EstimatorConfig =
            serde_json::from_str(r#"{"kind": "ekf", "new_feature_confidence": null}"#).expect("ok");
        assert_eq!(c, EstimatorConfig::Ekf(EkfConfig::paper()));
        assert!(
            serde_json::from_str::<EstimatorConfig>(r#"{"kind": "ekf", "margin": 1}"#).is_err()
        );
        assert!(
            serde_json::from_str::<EstimatorConfig>(
                r#"{"kind": "ekf-shape", "shape": {"len": 1}}"#
            )
            .is_err()
        );
        assert!(serde_json::from_str::<EstimatorConfig>(r#"{"kind": "ukf"}"#).is_err());
        assert_eq!(
            serde_json::from_str::<EstimatorConfig>(r#"{"kind": "odometry"}"#).expect("ok"),
            EstimatorConfig::Odometry
        );
    }

    #[test]
    fn with_kind_keeps_the_ekf_parameters() {
        let tuned = EkfConfig { segment_model_noise: [0.05, 0.02], ..EkfConfig::robust() };
        let shape = ShapeConfig { colinear: false, ..ShapeConfig::paper() };
        let c = EstimatorConfig::EkfShape(ShapeEkfConfig { ekf: tuned, shape });
        assert_eq!(c.with_kind("ekf").expect("known"), EstimatorConfig::Ekf(tuned));
        assert_eq!(c.with_kind("local-ekf").expect("known"), EstimatorConfig::LocalEkf(tuned));
        assert_eq!(c.with_kind("robocentric").expect("known"), EstimatorConfig::Robocentric(tuned));
        assert_eq!(c.with_kind("ekf-shape").expect("known"), c);
        let back = EstimatorConfig::Ekf(tuned).with_kind("ekf-shape").expect("known");
        assert_eq!(
            back,
            EstimatorConfig::EkfShape(ShapeEkfConfig { ekf: tuned, shape: ShapeConfig::paper() })
        );
        assert_eq!(c.with_kind("odometry").expect("known"), EstimatorConfig::Odometry);
        assert_eq!(
            EstimatorConfig::Odometry.with_kind("ekf").expect("known"),
            EstimatorConfig::from_name("ekf").expect("known")
        );
        assert!(c.with_kind("ukf").is_err());
    }

    #[test]
    fn invalid_configurations_are_refused_when_built() {
        let bad = EstimatorConfig::EkfShape(ShapeEkfConfig {
            shape: ShapeConfig { confidence: 1.5, ..ShapeConfig::paper() },
            ..ShapeEkfConfig::paper()
        });
        assert!(matches!(
            bad.build(&start()),
            Err(EstimatorError::Config { what: "shape.confidence", .. })
        ));
        assert!(bad.validate().is_err());
        let bad =
            EstimatorConfig::Ekf(EkfConfig { recenter_distance: Some(0.0), ..EkfConfig::paper() });
        assert!(matches!(
            bad.build(&start()),
            Err(EstimatorError::Config { what: "recenter_distance", .. })
        ));
        let bad = EstimatorConfig::LocalEkf(EkfConfig {
            segment_overlap_sigmas: -1.0,
            ..EkfConfig::paper()
        });
        assert!(bad.validate().is_err());
        assert!(EstimatorConfig::default().validate().is_ok());
    }
}
