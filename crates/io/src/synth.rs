//! Synthetic odometry for logs whose poses are SLAM-corrected (the Belgioioso corrected log):
//! the increments between consecutive scan poses, `δ_k = pose_{k−1}⁻¹ ⊕ pose_k`, corrupted by
//! a seeded noise model, with the corrected poses kept as the reference trajectory.
//!
//! Noise: `δ̃_k = δ_k + n_k` (θ wrapped) with `n_k ~ N(0, Q(δ_k))`, `Q` given by an
//! [`OdometryNoise`] and drawn through the eigen-decomposition of `Q` (so singular `Q`, e.g.
//! a robot standing still with no floor, is fine). The random stream is `ChaCha8` seeded by
//! [`SyntheticOdometryConfig::seed`]: the same seed gives the same increments, bit for bit.
//! The noisy odometry pose starts at the first reference pose and chains the noisy
//! increments.
//!
//! ```no_run
//! use segslam_io::datasets::Dataset;
//! use segslam_io::synth::{SyntheticOdometry, SyntheticOdometryConfig};
//! let b = Dataset::open("/data", "belgioioso")?;
//! let run = SyntheticOdometry::from_log(&b.log, &SyntheticOdometryConfig::default())?;
//! for step in &run.steps {
//!     // step.scan, step.increment (noisy), step.covariance, step.reference
//! }
//! # Ok::<(), segslam_io::IoError>(())
//! ```

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use segslam_eval::StampedPose;
use segslam_geometry::{LaserScan, Odometry, OdometryNoise, OdometryReading, Pose2};
use serde::{Deserialize, Serialize};

use crate::IoError;
use crate::carmen::{CarmenLog, ScanRecord};

/// Configuration of [`SyntheticOdometrySource`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SyntheticOdometryConfig {
    /// The noise model of an increment.
    pub noise: OdometryNoise,
    /// Seed of the `ChaCha8` random stream.
    pub seed: u64,
    /// If set, scan `k` gets the timestamp `k · scan_period` (s). The Belgioioso log's own
    /// timestamps are all the same truncated value, so this is on by default (1 s).
    pub scan_period: Option<f64>,
}

impl Default for SyntheticOdometryConfig {
    /// [`SyntheticOdometryConfig::wheel_odometry`], seed 0, 1 s between scans.
    fn default() -> Self {
        Self { noise: Self::wheel_odometry(), seed: 0, scan_period: Some(1.0) }
    }
}

impl SyntheticOdometryConfig {
    /// A common wheel-odometry model (chosen, not measured on any robot): 5 % of the distance
    /// along the motion, 1 % across it, 2°/m of heading drift plus 2 % of the rotation, and a
    /// floor of (1 mm)², (1 mm)², (0.1°)² per increment so that a robot turning on the spot
    /// or standing still still has a positive definite `Q`.
    #[must_use]
    pub fn wheel_odometry() -> OdometryNoise {
        OdometryNoise {
            distance_fraction: 0.05,
            lateral_fraction: 0.01,
            heading_per_meter: 2f64.to_radians(),
            heading_fraction: 0.02,
            translation_per_radian: 0.0,
            floor: [1e-6, 1e-6, 0.1f64.to_radians().powi(2)],
        }
    }

    /// Checks the configuration.
    ///
    /// # Errors
    /// [`IoError::Config`] for a bad noise parameter or scan period.
    pub fn validate(&self) -> Result<(), IoError> {
        self.noise.validate().map_err(|e| IoError::Config {
            what: "noise",
            value: e.to_string(),
            expected: "finite, non-negative noise parameters",
        })?;
        if let Some(p) = self.scan_period
            && !(p.is_finite() && p > 0.0)
        {
            return Err(IoError::Config {
                what: "scan_period",
                value: p.to_string(),
                expected: "a finite period > 0 (s)",
            });
        }
        Ok(())
    }
}

/// One scan with its synthetic odometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SyntheticStep {
    /// Index of the scan in the log (0-based).
    pub index: usize,
    /// The scan (timestamp replaced if [`SyntheticOdometryConfig::scan_period`] is set).
    pub scan: LaserScan,
    /// The corrected pose of the scan (the reference trajectory).
    pub reference: Pose2,
    /// `δ_k = reference_{k−1}⁻¹ ⊕ reference_k` (identity for the first scan).
    pub true_increment: Pose2,
    /// The noisy increment `δ̃_k` (identity for the first scan).
    pub increment: Pose2,
    /// `Q(δ_k)`, the covariance the noise was drawn with (zero for the first scan).
    pub covariance: Matrix3<f64>,
    /// The noisy odometry pose (chained increments, starting at the first reference pose).
    pub odometry_pose: Pose2,
}

impl SyntheticStep {
    /// The noisy increment as an odometry message at the scan's timestamp.
    #[must_use]
    pub fn odometry(&self) -> Odometry {
        Odometry {
            timestamp: self.scan.timestamp,
            reading: OdometryReading::Increment(self.increment),
        }
    }
}

/// Streams [`SyntheticStep`]s from scan records carrying corrected poses.
#[derive(Debug, Clone)]
pub struct SyntheticOdometrySource<I> {
    scans: I,
    config: SyntheticOdometryConfig,
    rng: ChaCha8Rng,
    previous: Option<(Pose2, Pose2)>,
    index: usize,
}

impl<I: Iterator<Item = ScanRecord>> SyntheticOdometrySource<I> {
    /// A source over `scans` (in order).
    ///
    /// # Errors
    /// [`IoError::Config`] for a bad configuration.
    pub fn new(scans: I, config: SyntheticOdometryConfig) -> Result<Self, IoError> {
        config.validate()?;
        Ok(Self {
            scans,
            config,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            previous: None,
            index: 0,
        })
    }

    fn noise(&mut self, q: &Matrix3<f64>) -> Vector3<f64> {
        let eig = SymmetricEigen::new(*q);
        let z = Vector3::from_fn(|_, _| self.rng.sample::<f64, _>(StandardNormal));
        let scaled = Vector3::from_fn(|i, _| eig.eigenvalues[i].max(0.0).sqrt() * z[i]);
        eig.eigenvectors * scaled
    }
}

impl<I: Iterator<Item = ScanRecord>> Iterator for SyntheticOdometrySource<I> {
    type Item = SyntheticStep;

    fn next(&mut self) -> Option<SyntheticStep> {
        let record = self.scans.next()?;
        let reference = record.odometry_pose;
        let mut scan = record.scan;
        if let Some(p) = self.config.scan_period {
            scan.timestamp = self.index as f64 * p;
        }
        let (true_increment, increment, covariance, odometry_pose) = match self.previous {
            None => (Pose2::IDENTITY, Pose2::IDENTITY, Matrix3::zeros(), reference),
            Some((prev_ref, prev_odo)) => {
                let delta = prev_ref.between(&reference);
                let q = self.config.noise.covariance(&delta);
                let n = self.noise(&q);
                let noisy = Pose2::new(delta.x + n[0], delta.y + n[1], delta.theta + n[2]);
                (delta, noisy, q, prev_odo.compose(&noisy))
            }
        };
        self.previous = Some((reference, odometry_pose));
        let step = SyntheticStep {
            index: self.index,
            scan,
            reference,
            true_increment,
            increment,
            covariance,
            odometry_pose,
        };
        self.index += 1;
        Some(step)
    }
}

/// All the steps of a log at once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SyntheticOdometry {
    /// The configuration used.
    pub config: SyntheticOdometryConfig,
    /// One step per scan, in log order.
    pub steps: Vec<SyntheticStep>,
}

impl SyntheticOdometry {
    /// Synthesises odometry for every scan of `log` (in the log's record order; the
    /// Belgioioso preset keeps file order).
    ///
    /// # Errors
    /// [`IoError::Config`] for a bad configuration; [`IoError::NoData`] for a log without
    /// scans.
    pub fn from_log(log: &CarmenLog, config: &SyntheticOdometryConfig) -> Result<Self, IoError> {
        let source = SyntheticOdometrySource::new(log.scans().cloned(), *config)?;
        let steps: Vec<SyntheticStep> = source.collect();
        if steps.is_empty() {
            return Err(IoError::NoData { file: log.file.clone(), what: "no scans".into() });
        }
        Ok(Self { config: *config, steps })
    }

    /// The corrected poses at the (possibly synthetic) scan timestamps.
    #[must_use]
    pub fn reference_trajectory(&self) -> Vec<StampedPose> {
        self.steps.iter().map(|s| StampedPose::new(s.scan.timestamp, s.reference)).collect()
    }

    /// Dead reckoning on the noisy odometry.
    #[must_use]
    pub fn odometry_trajectory(&self) -> Vec<StampedPose> {
        self.steps.iter().map(|s| StampedPose::new(s.scan.timestamp, s.odometry_pose)).collect()
    }
}
