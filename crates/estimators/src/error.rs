//! The error type of the estimators crate.

use segslam_association::AssociationError;
use segslam_geometry::GeometryError;

use crate::FeatureId;

/// Everything that can go wrong in an estimator. Each variant says where and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EstimatorError {
    /// A configuration or constructor argument outside its valid range.
    #[error("estimator config: {what} = {value} is invalid ({why})")]
    Config {
        /// Which parameter.
        what: &'static str,
        /// The offending value, printed.
        value: String,
        /// Why it is refused.
        why: &'static str,
    },
    /// A non-finite number in an input (odometry increment, covariance, observation).
    #[error("{what} must be finite, got {value}")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A covariance that is not symmetric positive (semi-)definite where it must be.
    #[error("{what} is not symmetric positive definite: {why}")]
    NotPositiveDefinite {
        /// Which matrix (e.g. "odometry covariance Q", "innovation covariance S").
        what: &'static str,
        /// Why, in words (smallest eigenvalue, failed Cholesky, asymmetry).
        why: String,
    },
    /// An estimator name that no registry entry has.
    #[error("unknown estimator `{name}`; choose one of {choices}")]
    UnknownEstimator {
        /// The name asked for.
        name: String,
        /// The registered names, comma-separated.
        choices: String,
    },
    /// An estimator configuration that does not parse into the estimator's parameters
    /// (an unknown field, a wrong type), or a registration that breaks the registry's rules.
    #[error("estimator `{estimator}`: {why}")]
    BadConfig {
        /// The estimator's name.
        estimator: String,
        /// What is wrong, in words (the parser's message).
        why: String,
    },
    /// A measurement handed to the EKF core that does not fit the state (a Jacobian block
    /// outside it, a dimension out of range).
    #[error("invalid measurement: {0}")]
    InvalidMeasurement(String),
    /// A feature id that is not (or no longer) in the map.
    #[error("no map feature with id {0:?}")]
    UnknownFeature(FeatureId),
    /// An associator's hypothesis that does not fit the observations and the map.
    #[error("association hypothesis is invalid: {0}")]
    BadHypothesis(String),
    /// Something this estimator does not support (e.g. a feature kind, a measurement form).
    #[error("{estimator} does not support {what}")]
    Unsupported {
        /// The estimator's name.
        estimator: &'static str,
        /// What was asked, in words.
        what: String,
    },
    /// The state became non-finite: numerical breakdown.
    #[error("estimator state became non-finite after {step}")]
    Diverged {
        /// The step that produced it (predict, update, add).
        step: &'static str,
    },
    /// An error from the geometry crate (unsupported pairing, broken symmetry, ...).
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// An error from the associator.
    #[error(transparent)]
    Association(#[from] AssociationError),
}

impl EstimatorError {
    /// The variant in a few words (`not-positive-definite`, `diverged`, ...): what a batch of
    /// runs counts its errors by (`cargo xtask soak`).
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Config { .. } => "config",
            Self::NonFinite { .. } => "non-finite",
            Self::NotPositiveDefinite { .. } => "not-positive-definite",
            Self::UnknownEstimator { .. } => "unknown-estimator",
            Self::BadConfig { .. } => "bad-config",
            Self::InvalidMeasurement(_) => "invalid-measurement",
            Self::UnknownFeature(_) => "unknown-feature",
            Self::BadHypothesis(_) => "bad-hypothesis",
            Self::Unsupported { .. } => "unsupported",
            Self::Diverged { .. } => "diverged",
            Self::Geometry(_) => "geometry",
            Self::Association(_) => "association",
        }
    }
}
