//! One registered estimator: [`Registration`], the builder's [`BuildContext`], the default
//! and variant [`Params`], and the type erasure that lets one registry hold estimators
//! configured by different types.

use std::sync::Arc;

use segslam_geometry::{Gaussian, Pose2};
use serde_json::{Map, Value};

use super::{Capabilities, EstimatorParams};
use crate::{EkfConfig, Estimator, EstimatorConfig, EstimatorError};

/// What a builder gets besides the configuration.
#[derive(Debug, Clone, Copy)]
pub struct BuildContext<'a> {
    /// The registered name: what the built estimator's [`Estimator::name`] must return.
    pub name: &'static str,
    /// The robot's initial pose, with its additive world-frame covariance.
    pub initial: &'a Gaussian<Pose2>,
}

/// A default configuration and the named variants the conformance suite also runs (e.g.
/// the paper's exact rules, another measurement form).
#[derive(Debug, Clone)]
pub struct Params<C> {
    /// What a name alone builds.
    pub default: C,
    /// Other configurations worth checking, each with a short label and, when they can do
    /// less (or more) than the registration says, their own capabilities.
    pub variants: Vec<(&'static str, C, Option<Capabilities>)>,
}

impl<C> Params<C> {
    /// `default` and no variants.
    pub fn new(default: C) -> Self {
        Self { default, variants: Vec::new() }
    }

    /// Adds a variant labelled `label`, with the registration's capabilities.
    #[must_use]
    pub fn variant(mut self, label: &'static str, params: C) -> Self {
        self.variants.push((label, params, None));
        self
    }

    /// Adds a variant labelled `label` that can do what `capabilities` says (e.g. a state
    /// form that maps no segments).
    #[must_use]
    pub fn variant_with(
        mut self,
        label: &'static str,
        params: C,
        capabilities: Capabilities,
    ) -> Self {
        self.variants.push((label, params, Some(capabilities)));
        self
    }
}

/// One variant of a registration, resolved: what the conformance suite runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    /// Its label.
    pub label: &'static str,
    /// Its configuration, every field written out.
    pub config: EstimatorConfig,
    /// What it can do.
    pub capabilities: Capabilities,
}

/// A configuration's parameters as a table.
pub(super) type Table = Map<String, Value>;

/// The type-erased side of a registration.
pub(super) trait Erased: Send + Sync {
    fn default_map(&self) -> Result<Map<String, Value>, EstimatorError>;
    #[allow(clippy::type_complexity)] // reason: private, named at its two uses
    fn variant_maps(
        &self,
    ) -> Vec<(&'static str, Result<Table, EstimatorError>, Option<Capabilities>)>;
    fn normalize(&self, params: &Map<String, Value>) -> Result<Map<String, Value>, EstimatorError>;
    fn build(
        &self,
        params: &Map<String, Value>,
        ctx: &BuildContext<'_>,
    ) -> Result<Box<dyn Estimator>, EstimatorError>;
    fn ekf(&self, params: &Map<String, Value>) -> Result<Option<EkfConfig>, EstimatorError>;
    fn set_ekf(
        &self,
        params: &Map<String, Value>,
        ekf: EkfConfig,
    ) -> Result<Map<String, Value>, EstimatorError>;
}

type Builder<C> =
    dyn Fn(&C, &BuildContext<'_>) -> Result<Box<dyn Estimator>, EstimatorError> + Send + Sync;

struct Typed<C> {
    name: &'static str,
    params: Params<C>,
    build: Box<Builder<C>>,
}

impl<C: EstimatorParams> Typed<C> {
    /// `params` over the registration's default: a field it leaves out (at any depth) takes
    /// this estimator's default, not its type's (`tree-optimistic` stays optimistic,
    /// `ekf-fej` keeps its Jacobians, `robocentric-maps` robocentric).
    fn parse(&self, params: &Map<String, Value>) -> Result<C, EstimatorError> {
        let mut merged = self.to_map(&self.params.default)?;
        merge(&mut merged, params);
        let c: C = serde_json::from_value(Value::Object(merged)).map_err(|e| {
            EstimatorError::BadConfig { estimator: self.name.into(), why: e.to_string() }
        })?;
        c.validate()?;
        Ok(c)
    }

    fn to_map(&self, c: &C) -> Result<Map<String, Value>, EstimatorError> {
        c.validate()?;
        match serde_json::to_value(c) {
            Ok(Value::Object(map)) => Ok(map),
            Ok(other) => Err(EstimatorError::BadConfig {
                estimator: self.name.into(),
                why: format!("its parameters must serialise to a table, not {other}"),
            }),
            Err(e) => {
                Err(EstimatorError::BadConfig { estimator: self.name.into(), why: e.to_string() })
            }
        }
    }
}

/// Writes `over` into `base`, table into table (a value that is not a table replaces).
fn merge(base: &mut Map<String, Value>, over: &Map<String, Value>) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(Value::Object(b)), Value::Object(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

impl<C: EstimatorParams> Erased for Typed<C> {
    fn default_map(&self) -> Result<Map<String, Value>, EstimatorError> {
        self.to_map(&self.params.default)
    }

    fn variant_maps(
        &self,
    ) -> Vec<(&'static str, Result<Table, EstimatorError>, Option<Capabilities>)> {
        self.params
            .variants
            .iter()
            .map(|(label, c, caps)| (*label, self.to_map(c), *caps))
            .collect()
    }

    fn normalize(&self, params: &Map<String, Value>) -> Result<Map<String, Value>, EstimatorError> {
        self.to_map(&self.parse(params)?)
    }

    fn build(
        &self,
        params: &Map<String, Value>,
        ctx: &BuildContext<'_>,
    ) -> Result<Box<dyn Estimator>, EstimatorError> {
        (self.build)(&self.parse(params)?, ctx)
    }

    fn ekf(&self, params: &Map<String, Value>) -> Result<Option<EkfConfig>, EstimatorError> {
        Ok(self.parse(params)?.ekf())
    }

    fn set_ekf(
        &self,
        params: &Map<String, Value>,
        ekf: EkfConfig,
    ) -> Result<Map<String, Value>, EstimatorError> {
        let mut c = self.parse(params)?;
        c.set_ekf(ekf);
        self.to_map(&c)
    }
}

/// One registered estimator: name, description, capabilities, default configuration (and
/// variants), builder. Cheap to clone.
#[derive(Clone)]
pub struct Registration {
    pub(super) name: &'static str,
    pub(super) description: &'static str,
    pub(super) capabilities: Capabilities,
    pub(super) erased: Arc<dyn Erased>,
}

impl std::fmt::Debug for Registration {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Registration")
            .field("name", &self.name)
            .field("description", &self.description)
            .field("capabilities", &self.capabilities)
            .finish_non_exhaustive()
    }
}

impl Registration {
    /// An estimator called `name` (lower case, digits and `-`), described in one line,
    /// configured by `C` (`params.default` when a configuration names it alone), built by
    /// `build`. The builder must give the estimator the name in its [`BuildContext`]
    /// ([`Registry::build`](crate::Registry::build) checks it).
    pub fn new<C, F>(
        name: &'static str,
        description: &'static str,
        capabilities: Capabilities,
        params: Params<C>,
        build: F,
    ) -> Self
    where
        C: EstimatorParams,
        F: Fn(&C, &BuildContext<'_>) -> Result<Box<dyn Estimator>, EstimatorError>
            + Send
            + Sync
            + 'static,
    {
        let erased = Typed { name, params, build: Box::new(build) };
        Self { name, description, capabilities, erased: Arc::new(erased) }
    }

    /// The registered name.
    #[must_use]
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// The one-line description.
    #[must_use]
    pub fn description(&self) -> &'static str {
        self.description
    }

    /// What the estimator can do.
    #[must_use]
    pub fn capabilities(&self) -> Capabilities {
        self.capabilities
    }

    /// The default configuration, every field written out.
    ///
    /// # Errors
    /// [`EstimatorError::BadConfig`] or `Config` if the registered default does not
    /// validate or serialise.
    pub fn default_config(&self) -> Result<EstimatorConfig, EstimatorError> {
        Ok(EstimatorConfig::from_parts(self.name, self.erased.default_map()?))
    }

    /// The variants the conformance suite runs besides the default.
    ///
    /// # Errors
    /// As [`default_config`](Self::default_config), for the first variant that fails.
    pub fn variants(&self) -> Result<Vec<Variant>, EstimatorError> {
        self.erased
            .variant_maps()
            .into_iter()
            .map(|(label, m, caps)| {
                Ok(Variant {
                    label,
                    config: EstimatorConfig::from_parts(self.name, m?),
                    capabilities: caps.unwrap_or(self.capabilities),
                })
            })
            .collect()
    }

    fn check(&self, config: &EstimatorConfig) -> Result<(), EstimatorError> {
        if config.kind() == self.name {
            Ok(())
        } else {
            Err(EstimatorError::BadConfig {
                estimator: self.name.into(),
                why: format!("given a configuration of `{}`", config.kind()),
            })
        }
    }

    /// `config` with every field written out (missing fields take the defaults), checked.
    ///
    /// # Errors
    /// [`EstimatorError::BadConfig`] for a configuration of another estimator, an unknown
    /// field or a wrong type; [`EstimatorError::Config`] for an invalid value.
    pub fn normalize(&self, config: &EstimatorConfig) -> Result<EstimatorConfig, EstimatorError> {
        self.check(config)?;
        Ok(EstimatorConfig::from_parts(self.name, self.erased.normalize(config.params())?))
    }

    /// Builds the estimator with the robot at `initial`.
    ///
    /// # Errors
    /// As [`normalize`](Self::normalize), the estimator's own errors, and
    /// [`EstimatorError::BadConfig`] if the built estimator does not name itself
    /// [`name`](Self::name).
    pub fn build(
        &self,
        config: &EstimatorConfig,
        initial: &Gaussian<Pose2>,
    ) -> Result<Box<dyn Estimator>, EstimatorError> {
        self.check(config)?;
        let ctx = BuildContext { name: self.name, initial };
        let estimator = self.erased.build(config.params(), &ctx)?;
        if estimator.name() != self.name {
            return Err(EstimatorError::BadConfig {
                estimator: self.name.into(),
                why: format!(
                    "its builder made an estimator that calls itself `{}` (use the name in \
                     the BuildContext)",
                    estimator.name()
                ),
            });
        }
        Ok(estimator)
    }
}
