//! # segslam-estimators
//!
//! SLAM estimators behind one object-safe [`Estimator`] trait: predict with an odometry
//! increment, update with the features observed in a scan (data association plugged in
//! through an [`Associator`](segslam_association::Associator)), and report the robot and the
//! map in the world frame with their covariances.
//!
//! **Built:**
//! - [`DeadReckoning`]: odometry only, the baseline;
//! - [`GlobalEkf`]: the standard SPMap EKF-SLAM of the paper's Section 2.1 (Eqs. 5-14), full
//!   covariance in faer, the implicit pairing constraint (Eqs. 8-11) or the explicit
//!   measurement `z = ⊖x_R ⊕ x_F` ([`MeasurementForm`]), feature deletion;
//! - [`LocalEkf`]: the paper's reference estimate of Section 2.3.2, a stochastic change of
//!   base to the robot (Eq. 29, [`change_of_base`]) before every new feature.
//!
//! **Planned** (see `docs/architecture.md`, "Estimators"): shape constraints (Section 3.1),
//! local map joining (3.2), robocentric mapping (3.3), the tree of transformations and its
//! optimistic version (3.4), first-estimates Jacobians and observability-constrained EKF.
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

mod config;
mod dead_reckoning;
mod error;
mod estimator;
mod filter;
mod frames;
mod global_ekf;
mod health;
mod local_ekf;
mod measurement;
mod select;
pub mod shape;
mod shape_ekf;

pub use config::{EkfConfig, RelationChoice, ShapeConfig, ShapeEkfConfig, ShapeRelation};
pub use dead_reckoning::DeadReckoning;
pub use error::EstimatorError;
pub use estimator::{Estimator, FeatureId, MapFeature, StepInput, UpdateReport};
pub use frames::{BaseChange, change_of_base};
pub use global_ekf::GlobalEkf;
pub use health::CovarianceHealth;
pub use local_ekf::LocalEkf;
pub use measurement::{
    ExplicitLinearization, MeasurementForm, MeasurementLinearization, explicit_measurement,
    linearize_pairing,
};
pub use select::EstimatorConfig;
pub use shape::{RelationLinearization, ShapeConstraint, relation_constraint};
pub use shape_ekf::ShapeEkf;
