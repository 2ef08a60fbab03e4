//! Scan matching for the odometry front end: point-to-line ICP of each laser scan against a
//! keyframe (or a small local map of recent keyframes), with the covariance of the result,
//! degenerate geometry detected from the information matrix, fusion with the wheel odometry
//! in information form, and wheel odometry that calibrates itself against the matches.
//!
//! - [`ScanPoints`] and [`Reference`]: a scan's points with normals, and what scans are
//!   matched against (a `kiddo` k-d tree over the points).
//! - [`match_scan`]: one match ([`IcpConfig`]), its [`MatchResult`] or a [`MatchFailure`].
//! - [`ScanOdometry`]: the front end ([`FrontEndConfig`], [`IncrementSource`]); one
//!   increment and covariance per scan, what the estimators' `predict` takes.
//! - [`OdometryCalibrator`]: the wheels' systematic error and noise measured over the run.
//!
//! The crate sits in the perception layer with only `segslam-geometry` below it.

mod calibrate;
mod error;
mod frontend;
mod icp;
mod points;
#[cfg(test)]
mod test_scans;

pub use calibrate::{CalibrationConfig, CalibrationState, OdometryCalibrator, Systematic};
pub use error::ScanMatchError;
pub use frontend::{
    FrontEndConfig, FrontEndStats, FrontEndStep, IncrementSource, SICK_LMS_SWEEP_TIME,
    ScanOdometry, StepStatus,
};
pub use icp::{
    CovarianceModel, IcpConfig, MatchFailure, MatchResult, invert_information, match_scan,
    rotation_search, weakest,
};
pub use points::{PointsConfig, Reference, ScanPoints};
