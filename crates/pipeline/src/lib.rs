//! # segslam-pipeline
//!
//! The SLAM loop of the paper's Fig. 9 / Fig. 12 pseudocode as a library, so that the xtask
//! stays a thin command-line layer and experiments can run it in-process:
//!
//! ```text
//!  Source ──► OdometryIntegrator ──► Slam (predict, extract, update) ──► StepRecord, hooks
//!  (CARMEN, MCAP,   (increment + Q        │                              RunResult ──► RunSummary
//!   simulator,       per scan,            └ Estimator::update: associate, correct,
//!   synthetic)       interpolated)          geometric update, add, constrain
//! ```
//!
//! - [`Source`]: timed scans and odometry from a CARMEN log ([`Source::carmen`], `ODOM`
//!   lines or the poses embedded in the laser lines), an MCAP run ([`Source::mcap`]), a
//!   simulated log in memory ([`Source::simulated`], with ground truth and the true wall of
//!   every beam) or a log with synthetic odometry ([`Source::synthetic`], Belgioioso).
//! - [`OdometryIntegrator`]: odometry between two scans composed into one increment with its
//!   covariance (first-order propagation of [`OdometryNoise`](segslam_geometry::OdometryNoise)
//!   per message), interpolated at the scan timestamps.
//! - [`Slam`]: per scan, `predict`, then (when the robot moved enough, [`UpdatePolicy`])
//!   extraction and `Estimator::update` (association, correction, geometric update of the
//!   extents, new features, constraints); a [`StepRecord`] with timings and counts; per-step
//!   [`StepHook`]s for progress bars and recording.
//! - [`RunConfig`] (serde, TOML): extraction, association, estimator, odometry noise, update
//!   policy, with the presets [`RunConfig::simulator`] and [`RunConfig::real`] (one preset
//!   for every real dataset).
//! - [`RunSummary`]: counts, timings (percentiles of the step times), real-time factor,
//!   relations metric against the dead-reckoning floor, ATE and NEES against a reference,
//!   pairings against the true walls, the [`CovarianceHealth`] of the estimator at the end.
//! - The estimator by name: a [`Registry`] ([`Registry::builtin`] by default, or one a
//!   downstream crate extended with its own estimators, [`Slam::with_registry`]) resolves
//!   the run configuration's [`EstimatorConfig`].
//!
//! ```
//! use segslam_pipeline::{RunConfig, RunOptions, RunSummary, Slam, Source};
//! use segslam_sim::{LogConfig, simulate_log, worlds};
//!
//! let world = worlds::builtin("corridor")?;
//! let log = simulate_log(&world, &LogConfig::standard(7))?;
//! let mut slam = Slam::new(RunConfig::simulator())?;
//! let options = RunOptions { max_scans: Some(60) };
//! let result = slam.run(Source::simulated(log), &options, &mut [])?;
//! assert!(result.stopped.is_none());
//! let summary = RunSummary::new(&result, None)?;
//! assert_eq!(summary.scans, 60);
//! assert!(summary.features > 0);
//! assert!(summary.ate_rmse.expect("ground truth") < 0.2);
//! assert!(summary.covariance_health.expect("checked").healthy);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! **Determinism:** given its configuration and source, a run produces the same records,
//! map and trajectory, bit for bit (the timing fields aside).

mod config;
mod error;
pub mod odometry;
mod slam;
pub mod source;
pub mod summary;

pub use config::{ExtractionSettings, OdometryModel, RunConfig, UpdatePolicy};
pub use error::PipelineError;
pub use odometry::{Increment, OdometryIntegrator, OdometryStats, ScanStep};
pub use segslam_estimators::{CovarianceHealth, EstimatorConfig, Registry};
pub use segslam_scanmatch::{FrontEndConfig, FrontEndStats, IncrementSource, StepStatus};
pub use slam::{
    FinishView, RunOptions, RunResult, Slam, StepHook, StepRecord, StepView, StopKind, StopReason,
};
pub use source::{
    CarmenOdometry, OdometryOrigin, ReferenceKind, Source, SourceEvent, SourceInfo, SourceScan,
};
pub use summary::{
    NeesSummary, PairingSummary, Percentiles, RelationsSummary, RunSummary, map_snapshot,
};
