//! # segslam-geometry
//!
//! The mathematical vocabulary that every other segslam crate speaks:
//!
//! - [`Pose2`]: location vectors `x_AB = (x, y, θ)` of SE(2), with the composition `⊕` and
//!   inversion `⊖` of Smith, Self and Cheeseman and their Jacobians `J1⊕`, `J2⊕`, `J⊖`
//!   (Castellanos & Tardós' notation), angles always wrapped to `(-π, π]`;
//! - [`FeatureKind`] and the SPMap symmetries-and-perturbation model: binding matrices,
//!   perturbations `x = x̂ ⊕ Bᵀ p`, the pairing constraint `h = B_EF x_EF = 0` linearised in the
//!   robot, observation and feature perturbations ([`pairing_constraint`]), the Jacobians of a
//!   new feature ([`new_feature_jacobians`]) and of a change of the feature's own frame
//!   ([`FeatureKind::self_binding`]);
//! - [`Segment`]: a 2D segment carried in its own frame (x axis along the segment), with the
//!   projections, extent updates, overlap and intersection queries (through parry2d-f64) that
//!   data association and the geometric map update need;
//! - [`Gaussian`]: a mean and covariance, propagated to first order through `⊕` and `⊖`, with
//!   the Mahalanobis distance, and [`chi2_quantile`];
//! - the sensor data shared by every crate: [`LaserScan`], [`Odometry`] and its noise model
//!   [`OdometryNoise`], and [`Observation`] (a feature seen in the robot frame).
//!
//! The equations are written out in `docs/math.md` at the workspace root, and every Jacobian
//! is tested against central finite differences.
//!
//! ```
//! use segslam_geometry::Pose2;
//! let world_from_robot = Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
//! let robot_from_sensor = Pose2::new(0.2, 0.0, 0.0);
//! let world_from_sensor = world_from_robot.compose(&robot_from_sensor);
//! assert!((world_from_sensor.x - 1.0).abs() < 1e-12);
//! assert!((world_from_sensor.y - 2.2).abs() < 1e-12);
//! // x ⊕ (⊖x) = 0
//! let zero = world_from_robot.compose(&world_from_robot.inverse());
//! assert!(zero.to_vector().norm() < 1e-12);
//! ```
//!
//! **Architecture invariant:** this crate knows nothing about estimators, files or randomness.

mod angle;
mod error;
mod feature;
mod gaussian;
mod pose;
mod segment;
mod sensor;

pub use angle::{angle_diff, wrap_angle};
pub use error::GeometryError;
pub use feature::{
    FeatureKind, NewFeatureJacobians, Observation, PairingLinearization, apply_perturbation,
    new_feature_jacobians, pairing_constraint, pairing_constraint_with_flip, pairing_rows,
};
pub use gaussian::{Gaussian, GaussianSpace, chi2_quantile};
pub use pose::Pose2;
pub use segment::{Segment, SegmentIntersection};
pub use sensor::{LaserScan, Odometry, OdometryNoise, OdometryReading};

/// Re-exported so that downstream crates name the same nalgebra types as this crate.
pub use nalgebra;
