//! Which estimator a run uses, with its configuration: what a run configuration or a command
//! line holds, resolved against a [`Registry`].

use segslam_geometry::{Gaussian, Pose2};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::{Estimator, EstimatorError, EstimatorParams, Registry};

/// An estimator by name with its parameters, serialised with a `kind` tag and the
/// parameters beside it:
///
/// ```toml
/// [estimator]
/// kind = "ekf-shape"
/// ekf = { segment_overlap_margin = 0.5 }
/// shape = { min_length = 2.0, colinear = false }
/// ```
///
/// Reading one does not need to know the estimators: the parameters stay a table until a
/// [`Registry`] resolves them ([`Registry::normalize`] fills the missing fields with the
/// defaults and refuses unknown ones; [`Registry::build`] builds). The shortcuts
/// [`from_name`](Self::from_name), [`validate`](Self::validate), [`build`](Self::build) and
/// [`with_kind`](Self::with_kind) use [`Registry::builtin`].
///
/// ```
/// use segslam_estimators::{EstimatorConfig, Registry, ShapeEkfConfig};
/// use segslam_geometry::{nalgebra::Matrix3, Gaussian, Pose2};
///
/// let config: EstimatorConfig = serde_json::from_str(r#"{"kind": "ekf-shape"}"#)?;
/// let registry = Registry::builtin();
/// let full = registry.normalize(&config)?;
/// assert_eq!(full.params_as::<ShapeEkfConfig>()?, ShapeEkfConfig::robust());
/// assert_eq!(full, EstimatorConfig::from_name("ekf-shape")?);
/// let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros())?;
/// let estimator = registry.build(&config, &start)?;
/// assert_eq!(estimator.name(), "ekf-shape");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimatorConfig {
    kind: String,
    #[serde(flatten)]
    params: Map<String, Value>,
}

impl EstimatorConfig {
    /// The estimator `kind` with the parameters `params` (validated first).
    ///
    /// # Errors
    /// The parameters' validation error, or [`EstimatorError::BadConfig`] when they do not
    /// serialise to a table.
    pub fn new<C: EstimatorParams>(
        kind: impl Into<String>,
        params: &C,
    ) -> Result<Self, EstimatorError> {
        let kind = kind.into();
        params.validate()?;
        match serde_json::to_value(params) {
            Ok(Value::Object(params)) => Ok(Self { kind, params }),
            Ok(other) => Err(EstimatorError::BadConfig {
                estimator: kind,
                why: format!("parameters must serialise to a table, not {other}"),
            }),
            Err(e) => Err(EstimatorError::BadConfig { estimator: kind, why: e.to_string() }),
        }
    }

    /// The estimator `kind` with no parameters given: its defaults, once resolved.
    #[must_use]
    pub fn named(kind: impl Into<String>) -> Self {
        Self { kind: kind.into(), params: Map::new() }
    }

    pub(crate) fn from_parts(kind: &str, params: Map<String, Value>) -> Self {
        Self { kind: kind.into(), params }
    }

    /// The estimator's registered name (the `kind` tag).
    #[must_use]
    pub fn kind(&self) -> &str {
        &self.kind
    }

    /// The same as [`kind`](Self::kind).
    #[must_use]
    pub fn name(&self) -> &str {
        &self.kind
    }

    /// The parameters as given (after [`Registry::normalize`], every field).
    #[must_use]
    pub fn params(&self) -> &Map<String, Value> {
        &self.params
    }

    /// The parameters read as `C` (missing fields take `C`'s defaults if it has
    /// `#[serde(default)]`).
    ///
    /// # Errors
    /// [`EstimatorError::BadConfig`] when they do not parse as `C`.
    pub fn params_as<C: DeserializeOwned>(&self) -> Result<C, EstimatorError> {
        serde_json::from_value(Value::Object(self.params.clone())).map_err(|e| {
            EstimatorError::BadConfig { estimator: self.kind.clone(), why: e.to_string() }
        })
    }

    /// The default configuration of the built-in estimator `name` ([`Registry::builtin`]).
    ///
    /// # Errors
    /// [`EstimatorError::UnknownEstimator`], listing the choices.
    pub fn from_name(name: &str) -> Result<Self, EstimatorError> {
        Registry::builtin().config(name)
    }

    /// [`Registry::with_kind`] of the built-in registry.
    ///
    /// # Errors
    /// As [`Registry::with_kind`].
    pub fn with_kind(&self, name: &str) -> Result<Self, EstimatorError> {
        Registry::builtin().with_kind(self, name)
    }

    /// [`Registry::validate`] of the built-in registry.
    ///
    /// # Errors
    /// As [`Registry::validate`].
    pub fn validate(&self) -> Result<(), EstimatorError> {
        Registry::builtin().validate(self)
    }

    /// [`Registry::build`] of the built-in registry.
    ///
    /// # Errors
    /// As [`Registry::build`].
    pub fn build(&self, initial: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
        Registry::builtin().build(self, initial)
    }
}

impl Default for EstimatorConfig {
    /// `ekf-shape` with its defaults ([`ShapeEkfConfig::robust`](crate::ShapeEkfConfig::robust)):
    /// the estimator the paper recommends for real-time use.
    fn default() -> Self {
        Registry::builtin().config("ekf-shape").unwrap_or_else(|_| Self::named("ekf-shape"))
    }
}
