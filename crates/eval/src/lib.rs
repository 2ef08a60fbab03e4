//! # segslam-eval
//!
//! Evaluation of estimates against ground truth.
//!
//! - [`relations`]: the relations metric of Kümmerle et al. 2009 ("On measuring the accuracy
//!   of SLAM algorithms"): for each ground-truth relation `δ_gt` between two timestamps, the
//!   error `e = δ_est ⊖ δ_gt`; mean ± standard deviation of `|t(e)|` (m), `|t(e)|²` (m²),
//!   `|rot(e)|` (deg) and `rot(e)²` (deg²), the maxima, and the matched/unmatched counts.
//! - [`ate`]: absolute trajectory error against a reference trajectory, after an optional
//!   rigid alignment.
//!
//! - [`loops`]: revisits of a reference trajectory and the closure error of an estimate
//!   there (did the loop close?).
//! - [`nees`]: the NEES of the paper's Eq. 30 per step, and over Monte Carlo runs the ANEES
//!   and the median NEES with their chi-square bounds.
//!
//! Trajectories are slices of [`StampedPose`]; reading them from files (TUM, relations files)
//! is `segslam-io`'s job, so that this crate stays free of files.

pub mod ate;
mod error;
pub mod loops;
pub mod nees;
pub mod relations;

pub use ate::{AteAlignment, AteConfig, AteReport, absolute_trajectory_error};
pub use error::EvalError;
pub use relations::{
    ErrorStats, Relation, RelationResidual, RelationsConfig, RelationsReport, StampedPose,
    TimeIndex, evaluate_relations, relation_residuals, report_from_residuals,
};
