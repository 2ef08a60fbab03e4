//! The estimator registry: every estimator is registered once, with its name, a one-line
//! description, its capabilities, its default configuration and a builder. Names, parsing by
//! name, the error for an unknown name, the command line's choices, the docs table and the
//! conformance suite's list all come from a [`Registry`].
//!
//! [`Registry::builtin`] holds the estimators of this crate. A crate outside it registers
//! its own estimator into a registry (a value: no global state) and hands that registry to
//! the pipeline (`segslam_pipeline::Slam::with_registry`), to `xtask`'s command line, and to
//! the conformance suite (`segslam-conformance`); nothing in segslam is edited.
//!
//! ```
//! use segslam_estimators::{
//!     BuildContext, Capabilities, EkfConfig, EstimatorConfig, GlobalEkf, Params,
//!     Registration, Registry,
//! };
//! use segslam_geometry::{nalgebra::Matrix3, Gaussian, Pose2};
//!
//! // An EKF variant of one's own, registered beside the built-ins.
//! let mine = Registration::new(
//!     "ekf-explicit",
//!     "the standard EKF with the explicit measurement equation",
//!     Capabilities::SPMAP_EKF,
//!     Params::new(EkfConfig::explicit()),
//!     |c: &EkfConfig, ctx: &BuildContext<'_>| {
//!         Ok(Box::new(GlobalEkf::new(*c, ctx.initial)?.named(ctx.name)))
//!     },
//! );
//! let registry = Registry::builtin().with(mine)?;
//! assert!(registry.names().contains(&"ekf-explicit"));
//! let config: EstimatorConfig = serde_json::from_str(r#"{"kind": "ekf-explicit"}"#)?;
//! let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros())?;
//! let estimator = registry.build(&config, &start)?;
//! assert_eq!(estimator.name(), "ekf-explicit");
//! let unknown = registry.config("ukf").expect_err("not registered");
//! assert!(unknown.to_string().contains("ekf-explicit"), "{unknown}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod builtin;
mod params;
mod registration;

use std::fmt::Write as _;
use std::sync::OnceLock;

use segslam_geometry::{Gaussian, Pose2};

use crate::{Estimator, EstimatorConfig, EstimatorError};

pub use builtin::builtin_registrations;
pub use params::{Capabilities, EstimatorParams, NoParams};
pub use registration::{BuildContext, Params, Registration, Variant};

/// A list of registered estimators, by name (see the module docs). Cheap to clone.
#[derive(Debug, Clone, Default)]
pub struct Registry {
    entries: Vec<Registration>,
}

impl Registry {
    /// An empty registry.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// The estimators of this crate, as [`builtin_registrations`] lists them.
    #[must_use]
    pub fn builtin() -> Self {
        static BUILTIN: OnceLock<Registry> = OnceLock::new();
        BUILTIN.get_or_init(|| Self { entries: builtin_registrations() }).clone()
    }

    /// Adds `registration`.
    ///
    /// # Errors
    /// [`EstimatorError::BadConfig`] for a name that is empty, not lower-case kebab
    /// (`a-z`, `0-9`, `-`), or already registered, or a default or variant configuration
    /// that does not validate and read back.
    pub fn register(&mut self, registration: Registration) -> Result<(), EstimatorError> {
        let name = registration.name;
        let bad = |why: String| EstimatorError::BadConfig { estimator: name.into(), why };
        let kebab = !name.is_empty()
            && !name.starts_with('-')
            && name.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-');
        if !kebab {
            return Err(bad("a name is lower case letters, digits and `-`".into()));
        }
        if self.contains(name) {
            return Err(bad("is already registered".into()));
        }
        let mut configs = vec![("default", registration.default_config()?)];
        configs.extend(registration.variants()?.into_iter().map(|v| (v.label, v.config)));
        for (label, config) in configs {
            let back = registration.normalize(&config)?;
            if back != config {
                return Err(bad(format!(
                    "its {label} configuration does not read back as itself: {config:?} vs \
                     {back:?}"
                )));
            }
        }
        self.entries.push(registration);
        Ok(())
    }

    /// This registry with `registration` added.
    ///
    /// # Errors
    /// As [`register`](Self::register).
    pub fn with(mut self, registration: Registration) -> Result<Self, EstimatorError> {
        self.register(registration)?;
        Ok(self)
    }

    /// The registered names, in registration order.
    #[must_use]
    pub fn names(&self) -> Vec<&'static str> {
        self.entries.iter().map(|r| r.name).collect()
    }

    /// The registrations, in order.
    pub fn iter(&self) -> impl Iterator<Item = &Registration> {
        self.entries.iter()
    }

    /// Whether `name` is registered.
    #[must_use]
    pub fn contains(&self, name: &str) -> bool {
        self.entries.iter().any(|r| r.name == name)
    }

    /// The registration called `name`.
    ///
    /// # Errors
    /// [`EstimatorError::UnknownEstimator`], listing the registered names.
    pub fn get(&self, name: &str) -> Result<&Registration, EstimatorError> {
        self.entries.iter().find(|r| r.name == name).ok_or_else(|| {
            EstimatorError::UnknownEstimator { name: name.into(), choices: self.names().join(", ") }
        })
    }

    /// The default configuration of the estimator called `name`.
    ///
    /// # Errors
    /// [`EstimatorError::UnknownEstimator`], listing the registered names.
    pub fn config(&self, name: &str) -> Result<EstimatorConfig, EstimatorError> {
        self.get(name)?.default_config()
    }

    /// `config` with every field written out and checked (see [`Registration::normalize`]).
    ///
    /// # Errors
    /// [`EstimatorError::UnknownEstimator`] for an unregistered kind, and the
    /// registration's errors.
    pub fn normalize(&self, config: &EstimatorConfig) -> Result<EstimatorConfig, EstimatorError> {
        self.get(config.kind())?.normalize(config)
    }

    /// Checks `config` without building anything.
    ///
    /// # Errors
    /// As [`normalize`](Self::normalize).
    pub fn validate(&self, config: &EstimatorConfig) -> Result<(), EstimatorError> {
        self.normalize(config).map(|_| ())
    }

    /// Builds the estimator `config` names, with the robot at `initial` (additive
    /// world-frame covariance) and an empty map.
    ///
    /// # Errors
    /// As [`Registration::build`], and [`EstimatorError::UnknownEstimator`].
    pub fn build(
        &self,
        config: &EstimatorConfig,
        initial: &Gaussian<Pose2>,
    ) -> Result<Box<dyn Estimator>, EstimatorError> {
        self.get(config.kind())?.build(config, initial)
    }

    /// The estimator called `name`, keeping `config`'s parameters where they carry over: the
    /// same kind keeps everything; another kind gets its default configuration with the EKF
    /// core's part of `config` ([`EstimatorParams::ekf`]) when both have one. What a command
    /// line's `--estimator` does to a configuration file.
    ///
    /// # Errors
    /// [`EstimatorError::UnknownEstimator`] for either kind, and the registrations' errors.
    pub fn with_kind(
        &self,
        config: &EstimatorConfig,
        name: &str,
    ) -> Result<EstimatorConfig, EstimatorError> {
        let target = self.get(name)?;
        if config.kind() == name {
            return target.normalize(config);
        }
        let source = self.get(config.kind())?;
        let fresh = target.erased.default_map()?;
        let params = match source.erased.ekf(config.params())? {
            Some(ekf) if target.erased.ekf(&fresh)?.is_some() => {
                target.erased.set_ekf(&fresh, ekf)?
            }
            _ => fresh,
        };
        Ok(EstimatorConfig::from_parts(target.name, params))
    }

    /// The registered estimators as a markdown table (name, description, feature kinds,
    /// shape constraints, deferred work): the table of `docs/architecture.md`.
    #[must_use]
    pub fn markdown_table(&self) -> String {
        let mut s = String::from(
            "| name | what it is | maps | shape constraints | deferred work |\n|---|---|---|---|---|\n",
        );
        let yes = |b: bool| if b { "yes" } else { "no" };
        for r in &self.entries {
            let c = r.capabilities;
            let _ = writeln!(
                s,
                "| `{}` | {} | {} | {} | {} |",
                r.name,
                r.description,
                c.kinds(),
                yes(c.shape_constraints),
                yes(c.deferred_work)
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        EkfConfig, GlobalEkf, LocalMapsConfig, RelationChoice, ShapeConfig, ShapeEkfConfig,
        TreeConfig,
    };
    use nalgebra::Matrix3;

    fn start() -> Gaussian<Pose2> {
        Gaussian::new(Pose2::new(1.0, 2.0, 0.3), Matrix3::identity() * 1e-4).expect("valid")
    }

    fn config(json: &str) -> EstimatorConfig {
        serde_json::from_str(json).expect("parses")
    }

    #[test]
    fn every_builtin_registers_cleanly_and_builds_what_it_says() {
        let mut fresh = Registry::new();
        for r in builtin_registrations() {
            fresh.register(r).expect("valid registration");
        }
        let registry = Registry::builtin();
        assert_eq!(fresh.names(), registry.names());
        for name in ["odometry", "ekf", "ekf-shape", "local-ekf", "robocentric"] {
            assert!(registry.contains(name), "{name} is built in");
        }
        for r in registry.iter() {
            let c = registry.config(r.name()).expect("known");
            assert_eq!(c.kind(), r.name());
            let e = registry.build(&c, &start()).expect("builds");
            assert_eq!(e.name(), r.name());
            assert_eq!(e.robot().mean, start().mean);
            assert_eq!(e.num_features(), 0);
            let back: EstimatorConfig =
                serde_json::from_str(&serde_json::to_string(&c).expect("ser")).expect("de");
            assert_eq!(registry.normalize(&back).expect("valid"), c);
            for v in r.variants().expect("variants") {
                let e = registry
                    .build(&v.config, &start())
                    .unwrap_or_else(|e| panic!("{}: {e}", v.label));
                assert_eq!(e.name(), r.name());
            }
        }
        let e = registry.config("fastslam").expect_err("unknown");
        assert!(matches!(e, EstimatorError::UnknownEstimator { .. }));
        for name in registry.names() {
            assert!(e.to_string().contains(name), "{e}");
        }
    }

    #[test]
    fn bad_registrations_are_refused() {
        let mut registry = Registry::builtin();
        let again = builtin_registrations().remove(1);
        assert!(matches!(registry.register(again), Err(EstimatorError::BadConfig { .. })));
        let bad_name = Registration::new(
            "My EKF",
            "x",
            Capabilities::SPMAP_EKF,
            Params::new(EkfConfig::paper()),
            |c: &EkfConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(GlobalEkf::new(*c, ctx.initial)?.named(ctx.name)))
            },
        );
        assert!(registry.register(bad_name).is_err());
        let invalid = Registration::new(
            "ekf-broken",
            "x",
            Capabilities::SPMAP_EKF,
            Params::new(EkfConfig { segment_overlap_margin: -1.0, ..EkfConfig::paper() }),
            |c: &EkfConfig, ctx: &BuildContext<'_>| {
                Ok(Box::new(GlobalEkf::new(*c, ctx.initial)?.named(ctx.name)))
            },
        );
        assert!(matches!(
            registry.register(invalid),
            Err(EstimatorError::Config { what: "segment_overlap_margin", .. })
        ));
        // A builder that forgets the name is caught when it builds.
        let forgetful = Registration::new(
            "ekf-forgetful",
            "x",
            Capabilities::SPMAP_EKF,
            Params::new(EkfConfig::paper()),
            |c: &EkfConfig, ctx: &BuildContext<'_>| Ok(Box::new(GlobalEkf::new(*c, ctx.initial)?)),
        );
        registry.register(forgetful).expect("registers");
        let c = registry.config("ekf-forgetful").expect("known");
        let Err(e) = registry.build(&c, &start()) else { panic!("a misnamed estimator built") };
        assert!(e.to_string().contains("calls itself `ekf`"), "{e}");
    }

    #[test]
    fn kind_tagged_with_optional_fields_and_typos_refused() {
        let r = Registry::builtin();
        let c = r.normalize(&config(r#"{"kind": "ekf", "segment_overlap_margin": 0.8}"#));
        let want = EkfConfig { segment_overlap_margin: 0.8, ..EkfConfig::robust() };
        assert_eq!(c.expect("ok").params_as::<EkfConfig>().expect("typed"), want);
        let c = r
            .normalize(&config(
                r#"{"kind": "ekf-shape", "shape": {"colinear": false, "choice": "minimum-distance"}}"#,
            ))
            .expect("ok");
        let want = ShapeEkfConfig {
            shape: ShapeConfig {
                colinear: false,
                choice: RelationChoice::MinimumDistance,
                ..ShapeConfig::paper()
            },
            ..ShapeEkfConfig::robust()
        };
        assert_eq!(c.params_as::<ShapeEkfConfig>().expect("typed"), want);
        let c = r
            .normalize(&config(r#"{"kind": "local-ekf", "recenter_distance": null}"#))
            .expect("ok");
        let want = EkfConfig { recenter_distance: None, ..EkfConfig::robust() };
        assert_eq!(c.params_as::<EkfConfig>().expect("typed"), want);
        // The paper's rules, spelt out (`null` in JSON, `"none"` in TOML).
        for none in ["null", r#""none""#] {
            let text = format!(
                r#"{{"kind": "ekf", "new_feature_confidence": {none}, "unpaired_scan_inflation": 1, "join_base_inflation": 1, "segment_jacobians_on_line": false}}"#
            );
            let c = r.normalize(&config(&text)).expect("ok");
            assert_eq!(c, r.get("ekf").expect("known").variants().expect("v")[0].config);
        }
        let e = r.normalize(&config(r#"{"kind": "ekf", "margin": 1}"#)).expect_err("typo");
        assert!(e.to_string().contains("margin"), "{e}");
        assert!(r.normalize(&config(r#"{"kind": "ekf-shape", "shape": {"len": 1}}"#)).is_err());
        assert!(matches!(
            r.normalize(&config(r#"{"kind": "ukf"}"#)),
            Err(EstimatorError::UnknownEstimator { .. })
        ));
        assert!(r.normalize(&config(r#"{"kind": "odometry", "x": 1}"#)).is_err());
        assert_eq!(
            r.normalize(&config(r#"{"kind": "odometry"}"#)).expect("ok"),
            r.config("odometry").expect("known")
        );
    }

    #[test]
    fn with_kind_keeps_the_ekf_parameters() {
        let r = Registry::builtin();
        let tuned = EkfConfig { segment_model_noise: [0.05, 0.02], ..EkfConfig::robust() };
        let shape = ShapeConfig { colinear: false, ..ShapeConfig::paper() };
        let c = EstimatorConfig::new("ekf-shape", &ShapeEkfConfig { ekf: tuned, shape })
            .expect("serialises");
        let typed = |c: EstimatorConfig| c.params_as::<EkfConfig>().expect("an EKF config");
        assert_eq!(typed(r.with_kind(&c, "ekf").expect("known")), tuned);
        assert_eq!(r.with_kind(&c, "local-ekf").expect("known").kind(), "local-ekf");
        assert_eq!(typed(r.with_kind(&c, "robocentric").expect("known")), tuned);
        assert_eq!(r.with_kind(&c, "ekf-shape").expect("known"), r.normalize(&c).expect("ok"));
        let ekf = EstimatorConfig::new("ekf", &tuned).expect("serialises");
        let back = r.with_kind(&ekf, "ekf-shape").expect("known");
        assert_eq!(
            back.params_as::<ShapeEkfConfig>().expect("typed"),
            ShapeEkfConfig { ekf: tuned, shape: ShapeConfig::paper() }
        );
        assert_eq!(r.with_kind(&c, "odometry").expect("known"), r.config("odometry").expect("k"));
        let odometry = r.config("odometry").expect("known");
        assert_eq!(r.with_kind(&odometry, "ekf").expect("known"), r.config("ekf").expect("k"));
        assert!(r.with_kind(&c, "ukf").is_err());
    }

    #[test]
    fn the_linearization_belongs_to_the_estimator_not_to_the_carried_over_core() {
        use crate::Linearization;
        let r = Registry::builtin();
        let tuned = EkfConfig { segment_model_noise: [0.05, 0.02], ..EkfConfig::robust() };
        let ekf = EstimatorConfig::new("ekf", &tuned).expect("serialises");
        let typed = |c: EstimatorConfig| c.params_as::<EkfConfig>().expect("an EKF config");
        // `--estimator ekf-fej` on an `ekf` configuration: its tuning, FEJ's Jacobians.
        let fej = typed(r.with_kind(&ekf, "ekf-fej").expect("known"));
        assert_eq!(fej, tuned.with_linearization(Linearization::FirstEstimates));
        let oc = typed(r.with_kind(&ekf, "ekf-oc").expect("known"));
        assert_eq!(oc.linearization, Linearization::ObservabilityConstrained);
        // And back: the standard EKF's own.
        let back = EstimatorConfig::new("ekf-oc", &oc).expect("serialises");
        assert_eq!(typed(r.with_kind(&back, "ekf").expect("known")), tuned);
        // Read from a configuration file by name.
        let c = config(r#"{"kind": "ekf", "linearization": "first-estimates"}"#);
        assert_eq!(
            typed(r.normalize(&c).expect("ok")).linearization,
            Linearization::FirstEstimates
        );
        assert!(r.normalize(&config(r#"{"kind": "ekf", "linearization": "fej"}"#)).is_err());
        // Where the anchors cannot be kept, a clear error, not the standard Jacobians.
        for kind in ["local-ekf", "robocentric", "local-maps", "tree"] {
            let c = config(&format!(r#"{{"kind": "{kind}"}}"#));
            let mut params = r.normalize(&c).expect("ok").params().clone();
            let oc = serde_json::json!("observability-constrained");
            match kind {
                "local-ekf" | "robocentric" => {
                    params.insert("linearization".into(), oc);
                }
                _ => params["ekf"]["linearization"] = oc,
            }
            let c = EstimatorConfig::from_parts(r.get(kind).expect("known").name, params);
            let e = r.build(&c, &start()).err().expect("refused");
            assert!(matches!(e, EstimatorError::Unsupported { .. }), "{kind}: {e}");
        }
        let reset = config(r#"{"kind": "ekf-fej", "reset": true}"#);
        assert!(matches!(
            r.build(&reset, &start()),
            Err(EstimatorError::Config { what: "reset", .. })
        ));
    }

    #[test]
    fn a_partial_configuration_takes_the_registered_defaults() {
        let r = Registry::builtin();
        let read = |json: &str| r.normalize(&config(json)).expect("ok");
        let tree = read(r#"{"kind": "tree-optimistic", "min_frame_distance": 1.0}"#);
        let tree = tree.params_as::<TreeConfig>().expect("typed");
        assert_eq!(
            tree,
            TreeConfig { optimistic: true, min_frame_distance: 1.0, ..TreeConfig::robust() }
        );
        let maps = read(r#"{"kind": "robocentric-maps", "ekf": {"reset": false}}"#);
        assert_eq!(
            maps.params_as::<LocalMapsConfig>().expect("typed"),
            LocalMapsConfig::robocentric()
        );
        // Unknown fields are still refused, at any depth.
        assert!(r.normalize(&config(r#"{"kind": "tree", "ekf": {"rest": true}}"#)).is_err());
    }

    #[test]
    fn the_docs_table_lists_every_estimator() {
        let r = Registry::builtin();
        let table = r.markdown_table();
        assert_eq!(table.lines().count(), 2 + r.names().len());
        for name in r.names() {
            assert!(table.contains(&format!("| `{name}` |")), "{table}");
        }
        assert!(
            table.contains("| `odometry` | dead reckoning: odometry only, the baseline | none |")
        );
    }

    #[test]
    fn invalid_configurations_are_refused_when_built() {
        let r = Registry::builtin();
        let bad = EstimatorConfig::new(
            "ekf-shape",
            &ShapeEkfConfig {
                shape: ShapeConfig { confidence: 1.5, ..ShapeConfig::paper() },
                ..ShapeEkfConfig::paper()
            },
        );
        // A configuration that does not validate cannot even be made.
        assert!(matches!(bad, Err(EstimatorError::Config { what: "shape.confidence", .. })));
        let bad = config(r#"{"kind": "ekf", "recenter_distance": 0.0}"#);
        assert!(matches!(
            r.build(&bad, &start()),
            Err(EstimatorError::Config { what: "recenter_distance", .. })
        ));
        let bad = config(r#"{"kind": "local-ekf", "segment_overlap_sigmas": -1.0}"#);
        assert!(r.validate(&bad).is_err());
        assert!(r.validate(&EstimatorConfig::default()).is_ok());
        // A configuration of one estimator is not given to another's registration.
        let ekf = r.config("ekf").expect("known");
        assert!(r.get("local-ekf").expect("known").build(&ekf, &start()).is_err());
    }
}
