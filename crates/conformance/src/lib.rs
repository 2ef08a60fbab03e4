//! # segslam-conformance
//!
//! The estimator conformance suite, generated from a
//! [`Registry`]: every registered estimator, with its default
//! configuration and every variant its registration lists, runs every check its
//! [`Capabilities`] call for. **A contributor who
//! registers an estimator gets all of these checks** with one line in a test file:
//!
//! ```text
//! // tests/conformance.rs of a crate that registers `my-ekf`
//! segslam_conformance::suite!(my_crate::registry(), only = Some("my-ekf"));
//! ```
//!
//! `suite!` expands to one `#[test]` per check (so that they run in parallel and a failure
//! names its check); [`check_registry`] runs them from ordinary code and returns the
//! [`Failure`]s.
//!
//! The checks ([`CHECKS`]):
//! - **registration**: the built estimator calls itself by its registered name; its
//!   configuration reads back as itself (JSON) and an unknown field is refused; the counts
//!   it reports agree with its map;
//! - **deterministic**: the same seed gives the same bits, another seed does not;
//! - **odometry only** equals dead reckoning to rounding (with empty updates and
//!   [`finish`](segslam_estimators::Estimator::finish));
//! - **NEES, known correspondences**: the robot's ANEES over 50 Monte Carlo runs inside the
//!   99.9 % chi-square band on benign runs (oriented points with little heading noise; a
//!   corridor of wall segments), for the feature kinds the estimator maps;
//! - **NEES, NN and JCBB**: the same runs associated by nearest neighbour and by JCBB
//!   (20 runs): no wrong pairing and most observations paired for every configuration, and
//!   for the default one the robot's ANEES in the band. A broken association view
//!   (innovations, covariances, gates) fails here;
//! - **association view**: with known ids, a probing associator looks at what the
//!   estimator shows associators: the joint NIS of every scan's true pairings (cross
//!   covariances included) adds up to a chi-square of its degrees of freedom (99.9 %), and
//!   the geometric gate closes no more than 1 % of the true pairings;
//! - **world-frame map**: features reported in the world frame, consistent with the truth
//!   (NEES of their perturbations), extents that grew;
//! - **shape constraints**: reported (and applied) by an estimator that has them, never by
//!   one that does not;
//! - **bad input**: NaN, non-PSD covariances, a broken hypothesis, a bad start give the
//!   documented error, and a rejected prediction leaves the state unchanged;
//! - **deletion** of features;
//! - **finish**: called at the end of every run; idempotent; for an estimator without
//!   deferred work it changes nothing;
//! - **health**: a healthy covariance at the end of every run, the full joint covariance of
//!   the state's dimension for an estimator that keeps one.
//!
//! Every run ends with `finish()`, and the results are read after it.

mod checks;
pub mod scenarios;

use segslam_estimators::{
    Capabilities, Estimator, EstimatorConfig, EstimatorError, Registration, Registry,
};
use segslam_geometry::{Gaussian, Pose2};

pub use checks::CHECKS;

/// One estimator configuration under test: a registration with its default configuration
/// or one of its variants.
#[derive(Debug, Clone)]
pub struct Subject {
    /// `name` or `name (variant)`, for messages.
    pub label: String,
    /// The registration.
    pub registration: Registration,
    /// The variant's label, `None` for the registration's default configuration.
    pub variant: Option<&'static str>,
    /// What this configuration can do (a variant's own, or the registration's).
    pub capabilities: Capabilities,
    /// The configuration it is built with.
    pub config: EstimatorConfig,
}

impl Subject {
    /// The registered name.
    #[must_use]
    pub fn name(&self) -> &'static str {
        self.registration.name()
    }

    /// What the estimator can do in this configuration.
    #[must_use]
    pub fn capabilities(&self) -> Capabilities {
        self.capabilities
    }

    /// Builds the estimator with the robot at `initial`.
    ///
    /// # Errors
    /// As [`Registration::build`].
    pub fn build(&self, initial: &Gaussian<Pose2>) -> Result<Box<dyn Estimator>, EstimatorError> {
        self.registration.build(&self.config, initial)
    }
}

/// The subjects of `registry`: every registration (or only the one called `only`), its
/// default configuration and each variant.
///
/// # Errors
/// [`EstimatorError::UnknownEstimator`] for an `only` that is not registered; a
/// registration whose configurations do not serialise.
pub fn subjects(registry: &Registry, only: Option<&str>) -> Result<Vec<Subject>, EstimatorError> {
    if let Some(name) = only {
        registry.get(name)?;
    }
    let mut out = Vec::new();
    for r in registry.iter().filter(|r| only.is_none_or(|n| n == r.name())) {
        out.push(Subject {
            label: r.name().to_string(),
            registration: r.clone(),
            variant: None,
            capabilities: r.capabilities(),
            config: r.default_config()?,
        });
        for v in r.variants()? {
            out.push(Subject {
                label: format!("{} ({})", r.name(), v.label),
                registration: r.clone(),
                variant: Some(v.label),
                capabilities: v.capabilities,
                config: v.config,
            });
        }
    }
    Ok(out)
}

/// One check of the suite.
#[derive(Debug, Clone, Copy)]
pub struct Check {
    /// Its name (a test name: lower case and `_`).
    pub name: &'static str,
    /// What it checks, in one line.
    pub what: &'static str,
    run: fn(&Subject) -> Result<(), String>,
}

impl Check {
    /// Runs the check on one subject: `Err` says what failed.
    ///
    /// # Errors
    /// What failed, in words.
    pub fn run(&self, subject: &Subject) -> Result<(), String> {
        (self.run)(subject)
    }
}

/// A failed check.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    /// The check's name.
    pub check: &'static str,
    /// The subject's label.
    pub subject: String,
    /// What failed.
    pub why: String,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} on `{}`: {}", self.check, self.subject, self.why)
    }
}

/// Runs `check` on every subject of `registry` (or only `only`).
#[must_use]
pub fn run_check(check: &Check, registry: &Registry, only: Option<&str>) -> Vec<Failure> {
    let subjects = match subjects(registry, only) {
        Ok(s) => s,
        Err(e) => {
            return vec![Failure {
                check: check.name,
                subject: only.unwrap_or("registry").into(),
                why: e.to_string(),
            }];
        }
    };
    subjects
        .iter()
        .filter_map(|s| {
            check.run(s).err().map(|why| Failure {
                check: check.name,
                subject: s.label.clone(),
                why,
            })
        })
        .collect()
}

/// Runs every check on every subject of `registry` (or only `only`).
#[must_use]
pub fn check_registry(registry: &Registry, only: Option<&str>) -> Vec<Failure> {
    CHECKS.iter().flat_map(|c| run_check(c, registry, only)).collect()
}

/// Runs the check called `name` and panics with every failure listed (for tests; what
/// [`suite!`] calls).
///
/// # Panics
/// When the check fails on some subject, or no check has this name.
pub fn assert_check(name: &str, registry: &Registry, only: Option<&str>) {
    let Some(check) = CHECKS.iter().find(|c| c.name == name) else {
        panic!("no conformance check called `{name}`");
    };
    let failures = run_check(check, registry, only);
    assert!(
        failures.is_empty(),
        "{} failure(s):\n{}",
        failures.len(),
        failures.iter().map(ToString::to_string).collect::<Vec<_>>().join("\n")
    );
}

/// One `#[test]` per conformance check, over the estimators of a registry:
/// `suite!(registry_expression)` for all of them, `suite!(registry_expression, only =
/// Some("name"))` for one.
#[macro_export]
macro_rules! suite {
    ($registry:expr) => {
        $crate::suite!($registry, only = None);
    };
    ($registry:expr, only = $only:expr) => {
        $crate::suite!(@tests $registry, $only;
            registration, deterministic, odometry_only, nees_known, nees_nn_jcbb,
            association_view, world_frame_map, shape_constraints, bad_input, deletion, finish, health);
    };
    (@tests $registry:expr, $only:expr; $($check:ident),*) => {
        $(
            #[test]
            fn $check() {
                $crate::assert_check(stringify!($check), &$registry, $only);
            }
        )*
    };
}
