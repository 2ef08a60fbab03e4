//! # segslam-estimators
//!
//! SLAM estimators behind one object-safe [`Estimator`] trait: predict with an odometry
//! increment, update with the features observed in a scan (data association plugged in
//! through an [`Associator`](segslam_association::Associator)), and report the robot and the
//! map in the world frame with their covariances.
//!
//! **Built:**
//! - [`DeadReckoning`]: odometry only, the baseline (`odometry`);
//! - [`GlobalEkf`]: the standard SPMap EKF-SLAM of the paper's Section 2.1 (Eqs. 5-14), full
//!   covariance in faer, the implicit pairing constraint (Eqs. 8-11) or the explicit
//!   measurement `z = ⊖x_R ⊕ x_F` ([`MeasurementForm`]), the geometric update of segment
//!   extents, feature deletion (`ekf`);
//! - [`ShapeEkf`]: the same with shape constraints (Section 3.1, Fig. 9): new segments
//!   related to map segments of at least 2 m (parallel, orthogonal, colinear) and the
//!   relations applied as perfect measurements ([`shape`]) (`ekf-shape`);
//! - [`LocalEkf`]: the paper's reference estimate of Section 2.3.2, a stochastic change of
//!   base to the robot (Eq. 29, [`change_of_base`]) before every new feature (`local-ekf`);
//! - [`Robocentric`]: single-map robocentric mapping (Section 3.3, Fig. 10), the change of
//!   base to the robot at every prediction, so that updates run with no robot uncertainty
//!   (`robocentric`);
//! - [`LocalMaps`]: local map joining (Section 3.2, ref. 33): small local maps joined into
//!   the global map through the run's associator (`local-maps`), and robocentric map joining
//!   (ref. 34) with robocentric local maps (`robocentric-maps`).
//! - Range-bearing point landmarks for all of them: [`RangeBearing`] turns readings into
//!   point observations, [`MeasurementForm::RangeBearing`] pairs them as range and bearing
//!   (bearing wrapped), [`EkfConfig::range_bearing`] is the preset.
//!
//! The [`Registry`] builds any of them by name (`cargo xtask estimators` lists the names) from
//! a serde configuration, as a `Box<dyn Estimator>`; every estimator reports
//! the [`CovarianceHealth`] of its whole state ([`Estimator::covariance_health`]).
//!
//! **Planned** (see `docs/architecture.md`, "Estimators"): the tree of transformations and
//! its optimistic version (3.4), first-estimates Jacobians and observability-constrained EKF.
//!
//! ## Segments (Section 2.1, Fig. 9)
//!
//! An observed segment pairs with a map segment through the pairing constraint (the supports
//! coincide: `y` and `θ` of the map segment in the observation's frame, modulo π); the
//! associator sees that innovation and, as a geometric gate, whether the observed segment
//! overlaps the map segment's extent within [`EkfConfig::segment_overlap_margin`] plus
//! [`EkfConfig::segment_overlap_sigmas`] standard deviations of the robot's uncertainty
//! along the segment. After the EKF correction (all pairings of a scan in one update), the
//! **geometric update** grows each paired segment's extent to cover the observed endpoints,
//! projected on the corrected map segment and measured along its own frame's x axis; the
//! filter never moves a segment along itself (its perturbation is `(dy, dθ)`). A segment
//! whose extent grew to one side is **re-centred** ([`EkfConfig::recenter_distance`]): its
//! frame slides to the middle of the extent and its covariance rows and columns are
//! transformed exactly (`FeatureKind::Segment.self_binding`), so that linearisations (and
//! colinearity constraints) are evaluated where the segment is, not at a far-away origin.
//! Unpaired observations become new features, unless the duplicate guard
//! ([`EkfConfig::new_feature_confidence`]) finds them compatible with a mapped feature or
//! they are shorter than [`EkfConfig::min_new_segment_length`] (reported as ignored).
//! [`EkfConfig::segment_model_noise`] adds the model error of real, not quite straight,
//! walls to every observed segment.
//!
//! ## Example
//!
//! ```
//! use segslam_association::KnownCorrespondences;
//! use segslam_estimators::{EkfConfig, Estimator, GlobalEkf};
//! use segslam_geometry::{nalgebra::Matrix3, Gaussian, Observation, Pose2};
//!
//! let start = Gaussian::new(Pose2::IDENTITY, Matrix3::zeros())?;
//! let mut ekf: Box<dyn Estimator> = Box::new(GlobalEkf::new(EkfConfig::paper(), &start)?);
//! let r = Matrix3::identity() * 6e-4;
//! // A corner seen at (1, 1, 0): unknown so far, so it becomes a map feature.
//! let corner = Observation::oriented_point(&Pose2::new(1.0, 1.0, 0.0), &r)?.with_id(7);
//! let report = ekf.update(&[corner], &KnownCorrespondences)?;
//! assert_eq!(report.added.len(), 1);
//! // Move 10 cm and see it again: now it pairs (known correspondences: same id).
//! ekf.predict(&Pose2::new(0.1, 0.0, 0.0), &(Matrix3::identity() * 2.5e-5))?;
//! let again = Observation::oriented_point(&Pose2::new(0.9, 1.0, 0.0), &r)?.with_id(7);
//! let report = ekf.update(&[again], &KnownCorrespondences)?;
//! assert_eq!(report.paired.len(), 1);
//! assert_eq!(ekf.state_dim(), 6);
//! assert!(ekf.robot().cov[(2, 2)] < 2.5e-5);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## Speed
//!
//! `cargo bench -p segslam-benches --bench estimators` (release, one core): see
//! `docs/architecture.md` ("Estimators: the trait and the plan") for the numbers of the
//! shape-constraint update against the plain update at 100, 300 and 500 map segments.
//! The EKF core keeps the covariance as a lower triangle and applies all pairings of a step
//! as one sparse batched update with faer kernels and reused buffers;
//! `cargo bench -p segslam-benches --bench ekf` measures it against a plain memory pass over
//! the same triangle (`docs/performance.md`: 1.7-1.8x that floor at state dimension 2000,
//! 0.13 to 0.19 ms per step on a 200-landmark range-bearing run with known ids).
//!
//! ## Conventions
//!
//! - Internally, SPMap perturbations: `x = x̂ ⊕ Bᵀ p` with `p` in the element's own frame;
//!   corrections are applied as `x̂ ← x̂ ⊕ Bᵀ p̂` ([`segslam_geometry::apply_perturbation`]).
//! - At the trait's boundary: the robot as a [`Gaussian<Pose2>`](segslam_geometry::Gaussian)
//!   with the additive world-frame covariance; features with their perturbation covariance
//!   ([`MapFeature`]).
//! - Covariances are exactly symmetric after every step; innovation covariances are
//!   factorised by Cholesky, never inverted; angle innovations are wrapped.
//!
//! **Architecture invariant:** estimators are deterministic given their configuration and
//! input; they never read files or draw random numbers.

/// The [`Estimator`] methods every estimator on the EKF core ([`SpMapFilter`] in its
/// `filter` field, its registered name in `name`) answers the same way: the name, the
/// prediction, the world-frame robot and features, the state dimension and the number of
/// features, feature removal and the covariance health; `with_update` adds the core's
/// update.
macro_rules! spmap_filter_methods {
    (with_update) => {
        fn update(
            &mut self,
            observations: &[segslam_geometry::Observation],
            associator: &dyn segslam_association::Associator,
        ) -> Result<crate::UpdateReport, crate::EstimatorError> {
            self.filter.update(observations, associator)
        }

        spmap_filter_methods!();
    };
    () => {
        fn name(&self) -> &'static str {
            self.name
        }

        fn predict(
            &mut self,
            increment: &segslam_geometry::Pose2,
            q: &nalgebra::Matrix3<f64>,
        ) -> Result<(), crate::EstimatorError> {
            self.filter.predict(increment, q)
        }

        fn robot(&self) -> segslam_geometry::Gaussian<segslam_geometry::Pose2> {
            self.filter.world_robot()
        }

        fn features(&self) -> Vec<crate::MapFeature> {
            self.filter.world_features()
        }

        fn state_dim(&self) -> usize {
            self.filter.dim()
        }

        fn num_features(&self) -> usize {
            self.filter.num_features()
        }

        fn remove_feature(&mut self, id: crate::FeatureId) -> Result<(), crate::EstimatorError> {
            self.filter.remove(id)
        }

        fn covariance_health(&self) -> crate::CovarianceHealth {
            self.filter.health()
        }
    };
}

mod chain;
pub mod checks;
mod config;
mod dead_reckoning;
mod error;
mod estimator;
mod estimator_config;
pub mod filter;
mod frames;
mod global_ekf;
mod health;
mod local_ekf;
mod local_maps;
mod measurement;
mod range_bearing;
mod registry;
mod robocentric;
pub mod shape;
mod shape_ekf;
mod tree;

pub use chain::{ChainLinearization, linearize_chain_pairing};
pub use config::{
    EkfConfig, RelationChoice, ShapeConfig, ShapeEkfConfig, ShapeRelation, StateForm,
};
pub use dead_reckoning::DeadReckoning;
pub use error::EstimatorError;
pub use estimator::{Estimator, FeatureId, MapFeature, StepInput, UpdateReport};
pub use estimator_config::EstimatorConfig;
pub use filter::{
    BasePolicy, Element, ElementRole, Fusion, JacobianBlock, JoinReport, Linearization,
    MAX_JOIN_PASSES, MeasurementBatch, PerfectOutcome, SpMapFilter,
};
pub use frames::{BaseChange, change_of_base};
pub use global_ekf::GlobalEkf;
pub use health::CovarianceHealth;
pub use local_ekf::LocalEkf;
pub use local_maps::{LocalMaps, LocalMapsConfig};
pub use measurement::{
    ExplicitLinearization, MeasurementForm, MeasurementLinearization, explicit_measurement,
    linearize_pairing, range_bearing_measurement,
};
pub use range_bearing::RangeBearing;
pub use registry::{
    BuildContext, Capabilities, EstimatorParams, NoParams, Params, Registration, Registry, Variant,
    builtin_registrations,
};
pub use robocentric::Robocentric;
pub use shape::{RelationLinearization, ShapeConstraint, ShapeGates, relation_constraint};
pub use shape_ekf::ShapeEkf;
pub use tree::{Tree, TreeConfig};
