//! # segslam-example-estimator
//!
//! An estimator written **outside** `segslam-estimators`, the way a contributor adds one: on
//! the crate's public EKF core ([`SpMapFilter`]), registered under its own name in a
//! [`Registry`] beside the built-ins, run by the pipeline, by `cargo xtask run` (through
//! [`registry`] handed to the xtask's command line) and checked by the conformance suite.
//! `docs/architecture.md` ("Adding an estimator") walks through this file.
//!
//! The estimator, `ekf-sequential`: the SPMap EKF with the pairings of a scan applied **one
//! at a time**, each linearised at the estimate the previous one left, instead of all at
//! once at the predicted estimate. Where the measurement model is linear the two are the
//! same (the Kalman update of stacked independent measurements equals their sequential
//! updates; `tests/sequential.rs` checks it to rounding); where it is not, each pairing
//! after the first sees a better linearisation point, as in an iterated EKF, at the cost of
//! one `O(N²)` downdate per pairing instead of one per scan.
//!
//! ```
//! use segslam_association::KnownCorrespondences;
//! use segslam_estimators::{EstimatorConfig, Estimator};
//! use segslam_geometry::{nalgebra::Matrix3, Gaussian, Observation, Pose2};
//!
//! let registry = segslam_example_estimator::registry()?;
//! let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros())?;
//! let mut ekf = registry.build(&EstimatorConfig::named("ekf-sequential"), &start)?;
//! assert_eq!(ekf.name(), "ekf-sequential");
//! let r = Matrix3::identity() * 1e-3;
//! let corner = Observation::oriented_point(&Pose2::new(1.0, 1.0, 0.0), &r)?.with_id(7);
//! assert_eq!(ekf.update(&[corner], &KnownCorrespondences)?.added.len(), 1);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use nalgebra::Matrix3;
use segslam_association::Associator;
use segslam_estimators::{
    BasePolicy, BuildContext, Capabilities, CovarianceHealth, EkfConfig, Estimator, EstimatorError,
    FeatureId, MapFeature, Params, Registration, Registry, SpMapFilter, UpdateReport,
};
use segslam_geometry::{Gaussian, Observation, Pose2};

/// The SPMap EKF with sequential updates (see the crate docs).
#[derive(Debug, Clone)]
pub struct SequentialEkf {
    filter: SpMapFilter,
    name: &'static str,
}

impl SequentialEkf {
    /// A filter with the robot at `initial` (additive world-frame covariance) and no map,
    /// called `name`.
    ///
    /// # Errors
    /// As [`SpMapFilter::new`]: a bad configuration, initial pose or covariance.
    pub fn new(
        config: &EkfConfig,
        initial: &Gaussian<Pose2>,
        name: &'static str,
    ) -> Result<Self, EstimatorError> {
        Ok(Self { filter: SpMapFilter::new(initial, config, BasePolicy::World)?, name })
    }

    /// The EKF core.
    #[must_use]
    pub fn filter(&self) -> &SpMapFilter {
        &self.filter
    }
}

impl Estimator for SequentialEkf {
    fn name(&self) -> &'static str {
        self.name
    }

    fn predict(&mut self, increment: &Pose2, q: &Matrix3<f64>) -> Result<(), EstimatorError> {
        self.filter.predict(increment, q)
    }

    /// The core's update in its three phases, with the correction phase applied pairing by
    /// pairing: association as usual, then one correction per pairing (each linearised at
    /// the current estimate), then extents, re-centring and new features as usual.
    fn update(
        &mut self,
        observations: &[Observation],
        associator: &dyn Associator,
    ) -> Result<UpdateReport, EstimatorError> {
        let association = self.filter.associate(observations, associator)?;
        let (mut nis, mut dof) = (0.0, 0);
        for pair in association.pairs() {
            let (n, d) = self.filter.correct_pairs(&association, [pair])?;
            nis += n;
            dof += d;
        }
        self.filter.complete_update(association, nis, dof)
    }

    fn robot(&self) -> Gaussian<Pose2> {
        self.filter.world_robot()
    }

    fn features(&self) -> Vec<MapFeature> {
        self.filter.world_features()
    }

    fn state_dim(&self) -> usize {
        self.filter.dim()
    }

    fn num_features(&self) -> usize {
        self.filter.num_features()
    }

    fn remove_feature(&mut self, id: FeatureId) -> Result<(), EstimatorError> {
        self.filter.remove(id)
    }

    fn covariance_health(&self) -> CovarianceHealth {
        self.filter.health()
    }
}

/// The registration of `ekf-sequential`: its name, description, capabilities (those of the
/// EKF core), parameters (the core's [`EkfConfig`], default [`EkfConfig::robust`], and the
/// paper's rules as a variant for the conformance suite) and builder.
#[must_use]
pub fn registration() -> Registration {
    Registration::new(
        "ekf-sequential",
        "the SPMap EKF with the pairings of a scan applied one at a time, each linearised \
         where the previous one left the estimate (an example written outside \
         segslam-estimators)",
        Capabilities::SPMAP_EKF,
        Params::new(EkfConfig::robust()).variant("paper", EkfConfig::paper()),
        |config: &EkfConfig, ctx: &BuildContext<'_>| {
            Ok(Box::new(SequentialEkf::new(config, ctx.initial, ctx.name)?))
        },
    )
}

/// The built-in estimators and `ekf-sequential`.
///
/// # Errors
/// [`EstimatorError::BadConfig`] if the registration is refused (it is not: a test says so).
pub fn registry() -> Result<Registry, EstimatorError> {
    Registry::builtin().with(registration())
}
