//! What a registered estimator is configured by ([`EstimatorParams`], with the built-in
//! parameter types) and what it can do ([`Capabilities`]).

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::{EkfConfig, EstimatorError, LocalMapsConfig, ShapeEkfConfig, TreeConfig};

/// The parameters of a registered estimator: a serde configuration (every field optional
/// with `#[serde(default)]`, unknown fields refused with `#[serde(deny_unknown_fields)]`, as
/// the built-in ones do), with its validation and, for estimators built on the EKF core, the
/// [`EkfConfig`] part that carries over when a command line changes the estimator
/// ([`Registry::with_kind`](crate::Registry::with_kind)).
pub trait EstimatorParams:
    Serialize + DeserializeOwned + Clone + std::fmt::Debug + Send + Sync + 'static
{
    /// Checks every field.
    ///
    /// # Errors
    /// [`EstimatorError::Config`] naming the bad field.
    fn validate(&self) -> Result<(), EstimatorError> {
        Ok(())
    }

    /// The EKF core's configuration, if the estimator has one.
    fn ekf(&self) -> Option<EkfConfig> {
        None
    }

    /// Replaces the EKF core's configuration (nothing for an estimator without one). The
    /// built-in ones keep their own [`EkfConfig::linearization`]: it is what makes `ekf-fej`
    /// and `ekf-oc` what they are, not a setting that carries over to another estimator.
    fn set_ekf(&mut self, ekf: EkfConfig) {
        let _ = ekf;
    }
}

impl EstimatorParams for EkfConfig {
    fn validate(&self) -> Result<(), EstimatorError> {
        EkfConfig::validate(self)
    }

    fn ekf(&self) -> Option<EkfConfig> {
        Some(*self)
    }

    fn set_ekf(&mut self, ekf: EkfConfig) {
        *self = EkfConfig { linearization: self.linearization, ..ekf };
    }
}

impl EstimatorParams for ShapeEkfConfig {
    fn validate(&self) -> Result<(), EstimatorError> {
        ShapeEkfConfig::validate(self)
    }

    fn ekf(&self) -> Option<EkfConfig> {
        Some(self.ekf)
    }

    fn set_ekf(&mut self, ekf: EkfConfig) {
        self.ekf = EkfConfig { linearization: self.ekf.linearization, ..ekf };
    }
}

impl EstimatorParams for TreeConfig {
    fn validate(&self) -> Result<(), EstimatorError> {
        TreeConfig::validate(self)
    }

    fn ekf(&self) -> Option<EkfConfig> {
        Some(self.ekf)
    }

    fn set_ekf(&mut self, ekf: EkfConfig) {
        self.ekf = EkfConfig { linearization: self.ekf.linearization, ..ekf };
    }
}

impl EstimatorParams for LocalMapsConfig {
    fn validate(&self) -> Result<(), EstimatorError> {
        LocalMapsConfig::validate(self)
    }

    fn ekf(&self) -> Option<EkfConfig> {
        Some(self.ekf)
    }

    fn set_ekf(&mut self, ekf: EkfConfig) {
        self.ekf = EkfConfig { linearization: self.ekf.linearization, ..ekf };
    }
}

/// The parameters of an estimator that has none (dead reckoning): an empty table, unknown
/// fields refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

impl EstimatorParams for NoParams {}

/// What an estimator can do: what the conformance suite runs it on, and what a runner may
/// ask of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Capabilities {
    /// It keeps a map of features (dead reckoning does not).
    pub map: bool,
    /// It maps segment features (walls).
    pub segments: bool,
    /// It maps point features (e.g. range-bearing landmarks).
    pub points: bool,
    /// It maps oriented points (corners with a direction).
    pub oriented_points: bool,
    /// It applies shape constraints (and reports them in `UpdateReport::constraints`).
    pub shape_constraints: bool,
    /// It defers work to [`Estimator::finish`](crate::Estimator::finish) (e.g. joining the last local map): its robot
    /// and map are complete only after it.
    pub deferred_work: bool,
    /// Its [`Estimator::covariance_health`](crate::Estimator::covariance_health) checks its full joint covariance.
    pub joint_covariance: bool,
    /// Its covariance is an approximation by design (the optimistic tree of
    /// transformations drops the correlations between frames): the conformance suite holds
    /// its robot's ANEES only to "finite, within ten times the band's upper bound" and its
    /// world features' to "finite", not to the band.
    pub approximate_covariance: bool,
}

impl Capabilities {
    /// Nothing: odometry only, health of the diagonal blocks.
    pub const NONE: Self = Self {
        map: false,
        segments: false,
        points: false,
        oriented_points: false,
        shape_constraints: false,
        deferred_work: false,
        joint_covariance: false,
        approximate_covariance: false,
    };

    /// What the EKF core gives an estimator built on it: every feature kind, the full joint
    /// covariance.
    pub const SPMAP_EKF: Self = Self {
        map: true,
        segments: true,
        points: true,
        oriented_points: true,
        shape_constraints: false,
        deferred_work: false,
        joint_covariance: true,
        approximate_covariance: false,
    };

    /// The EKF core on the paper's additive state form
    /// ([`StateForm::Additive`](crate::StateForm::Additive)): points and oriented points, no
    /// segments.
    pub const ADDITIVE_EKF: Self = Self { segments: false, ..Self::SPMAP_EKF };

    /// The same with shape constraints.
    #[must_use]
    pub const fn with_shape_constraints(self) -> Self {
        Self { shape_constraints: true, ..self }
    }

    /// The same with an approximate covariance.
    #[must_use]
    pub const fn with_approximate_covariance(self) -> Self {
        Self { approximate_covariance: true, ..self }
    }

    /// The same with deferred work.
    #[must_use]
    pub const fn with_deferred_work(self) -> Self {
        Self { deferred_work: true, ..self }
    }

    /// The feature kinds it maps, in words (`segments, points`), or `none`.
    #[must_use]
    pub fn kinds(&self) -> String {
        let kinds: Vec<&str> = [
            (self.segments, "segments"),
            (self.oriented_points, "oriented points"),
            (self.points, "points"),
        ]
        .into_iter()
        .filter_map(|(on, name)| (on && self.map).then_some(name))
        .collect();
        if kinds.is_empty() { "none".into() } else { kinds.join(", ") }
    }
}
