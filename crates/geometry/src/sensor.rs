//! Sensor data shared by every crate (io reads it, sim makes it, extraction and the pipeline
//! consume it), so that those crates need not depend on each other.

use nalgebra::{Matrix2, Matrix3, Vector2};
use serde::{Deserialize, Serialize};

use crate::{GeometryError, Pose2};

/// One laser scan: per-beam angle and range, in the sensor frame.
///
/// Ranges may hold anything a real log holds (NaN, infinity, zeros, max-range "no return"
/// readings): deciding which beams are valid is the extraction's job, with
/// [`LaserScan::is_valid_range`] as the default rule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    /// Acquisition time (s).
    pub timestamp: f64,
    /// Beam angles in the sensor frame (rad, counter-clockwise from the sensor's x axis).
    pub angles: Vec<f64>,
    /// Measured ranges (m), one per angle.
    pub ranges: Vec<f64>,
    /// Smallest valid range (m).
    pub range_min: f64,
    /// Largest valid range (m); readings at or beyond it mean "no return".
    pub range_max: f64,
    /// Location of the sensor on the robot.
    pub robot_from_sensor: Pose2,
}

impl LaserScan {
    /// A scan with explicit per-beam angles.
    ///
    /// # Errors
    /// [`GeometryError::DimensionMismatch`] if `angles` and `ranges` differ in length;
    /// [`GeometryError::NonFinite`] for a non-finite timestamp, angle, range limit or sensor
    /// pose; [`GeometryError::OutOfRange`] unless `0 ≤ range_min < range_max`.
    pub fn new(
        timestamp: f64,
        angles: Vec<f64>,
        ranges: Vec<f64>,
        range_min: f64,
        range_max: f64,
        robot_from_sensor: Pose2,
    ) -> Result<Self, GeometryError> {
        let scan = Self { timestamp, angles, ranges, range_min, range_max, robot_from_sensor };
        scan.validate()?;
        Ok(scan)
    }

    /// A scan whose beam `i` lies at `angle_min + i · angle_increment`.
    ///
    /// # Errors
    /// As [`LaserScan::new`], and `NonFinite` for a non-finite `angle_min` or increment.
    #[allow(clippy::too_many_arguments)] // reason: mirrors the fields of a scan message
    pub fn uniform(
        timestamp: f64,
        angle_min: f64,
        angle_increment: f64,
        ranges: Vec<f64>,
        range_min: f64,
        range_max: f64,
        robot_from_sensor: Pose2,
    ) -> Result<Self, GeometryError> {
        for (what, value) in [("angle_min", angle_min), ("angle_increment", angle_increment)] {
            if !value.is_finite() {
                return Err(GeometryError::NonFinite { what, value });
            }
        }
        let angles = (0..ranges.len()).map(|i| angle_min + i as f64 * angle_increment).collect();
        Self::new(timestamp, angles, ranges, range_min, range_max, robot_from_sensor)
    }

    /// Checks the structure of the scan (not its ranges).
    ///
    /// # Errors
    /// As [`LaserScan::new`].
    pub fn validate(&self) -> Result<(), GeometryError> {
        if self.angles.len() != self.ranges.len() {
            return Err(GeometryError::DimensionMismatch {
                what: "laser scan angles vs ranges",
                expected: self.ranges.len(),
                got: self.angles.len(),
            });
        }
        let finite = [
            ("scan timestamp", self.timestamp),
            ("range_min", self.range_min),
            ("range_max", self.range_max),
            ("robot_from_sensor x", self.robot_from_sensor.x),
            ("robot_from_sensor y", self.robot_from_sensor.y),
            ("robot_from_sensor theta", self.robot_from_sensor.theta),
        ];
        for (what, value) in finite {
            if !value.is_finite() {
                return Err(GeometryError::NonFinite { what, value });
            }
        }
        if let Some(&a) = self.angles.iter().find(|a| !a.is_finite()) {
            return Err(GeometryError::NonFinite { what: "beam angle", value: a });
        }
        if !(self.range_min >= 0.0 && self.range_min < self.range_max) {
            return Err(GeometryError::OutOfRange {
                what: "range_min",
                value: self.range_min,
                range: "[0, range_max)",
            });
        }
        Ok(())
    }

    /// Number of beams.
    #[inline]
    #[must_use]
    pub fn len(&self) -> usize {
        self.ranges.len()
    }

    /// True for a scan without beams.
    #[inline]
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    /// The default validity rule: finite and within `[range_min, range_max)`.
    #[inline]
    #[must_use]
    pub fn is_valid_range(&self, r: f64) -> bool {
        r.is_finite() && r >= self.range_min && r < self.range_max
    }

    /// The end point of beam `i` in the sensor frame, if its range is valid.
    #[must_use]
    pub fn point(&self, i: usize) -> Option<Vector2<f64>> {
        let r = *self.ranges.get(i)?;
        let a = *self.angles.get(i)?;
        self.is_valid_range(r).then(|| Vector2::new(r * a.cos(), r * a.sin()))
    }
}

/// What an odometry message carries.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum OdometryReading {
    /// The robot pose in the odometry frame (as CARMEN `ODOM` lines hold it); increments are
    /// `previous.between(&current)`.
    Pose(Pose2),
    /// The increment since the previous message, in the robot frame at the previous message.
    Increment(Pose2),
}

/// One odometry message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Time of the reading (s).
    pub timestamp: f64,
    /// The reading.
    pub reading: OdometryReading,
}

/// An odometry noise model: the covariance `Q` of an increment, growing with the distance
/// travelled and the rotation, plus a constant floor.
///
/// For an increment `u = (dx, dy, dθ)` with travelled distance `d = ‖(dx, dy)‖`, the standard
/// deviations along and across the motion direction and of the heading are
/// `σ_long = distance_fraction · d`, `σ_lat = lateral_fraction · d`,
/// `σ_θ = heading_per_meter · d + heading_fraction · |dθ|`; `Q` is the longitudinal/lateral
/// block rotated into the robot frame, plus `σ_r² I₂` in translation with
/// `σ_r = translation_per_radian · |dθ|` (wheels that slip as the robot turns on the spot move
/// it a few centimetres however little they roll), plus `diag(floor)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OdometryNoise {
    /// Standard deviation of the travelled distance as a fraction of it (0.05 is 5 %).
    pub distance_fraction: f64,
    /// Standard deviation of the sideways motion as a fraction of the distance.
    pub lateral_fraction: f64,
    /// Heading standard deviation per metre travelled (rad/m).
    pub heading_per_meter: f64,
    /// Heading standard deviation as a fraction of the rotation (rad/rad).
    pub heading_fraction: f64,
    /// Standard deviation of the translation, in each direction, per radian of rotation
    /// (m/rad). Optional in files (0: none).
    #[serde(default)]
    pub translation_per_radian: f64,
    /// Constant variances `(m², m², rad²)` added to every increment (the paper's Section 2.3.2
    /// uses `Q = diag(2.5e-5, 2.5e-5, 2.5e-5)` per 0.1 m step and no proportional part).
    pub floor: [f64; 3],
}

impl OdometryNoise {
    /// A constant covariance per increment, as in the paper's simulations.
    #[must_use]
    pub fn constant(variances: [f64; 3]) -> Self {
        Self {
            distance_fraction: 0.0,
            lateral_fraction: 0.0,
            heading_per_meter: 0.0,
            heading_fraction: 0.0,
            translation_per_radian: 0.0,
            floor: variances,
        }
    }

    /// Checks that every parameter is finite and non-negative.
    ///
    /// # Errors
    /// [`GeometryError::OutOfRange`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let params = [
            ("distance_fraction", self.distance_fraction),
            ("lateral_fraction", self.lateral_fraction),
            ("heading_per_meter", self.heading_per_meter),
            ("heading_fraction", self.heading_fraction),
            ("translation_per_radian", self.translation_per_radian),
            ("floor x", self.floor[0]),
            ("floor y", self.floor[1]),
            ("floor theta", self.floor[2]),
        ];
        for (what, value) in params {
            if !(value.is_finite() && value >= 0.0) {
                return Err(GeometryError::OutOfRange { what, value, range: "[0, ∞)" });
            }
        }
        Ok(())
    }

    /// The covariance `Q` of `increment` (robot frame at the start of the increment).
    #[must_use]
    pub fn covariance(&self, increment: &Pose2) -> Matrix3<f64> {
        let d = increment.x.hypot(increment.y);
        let s_long = self.distance_fraction * d;
        let s_lat = self.lateral_fraction * d;
        let s_th = self.heading_per_meter * d + self.heading_fraction * increment.theta.abs();
        let mut q = Matrix3::from_diagonal(&self.floor.into());
        if d > 0.0 {
            let (s, c) = (increment.y / d, increment.x / d);
            let rot = Matrix2::new(c, -s, s, c);
            let local = Matrix2::new(s_long * s_long, 0.0, 0.0, s_lat * s_lat);
            let xy = rot * local * rot.transpose();
            let mut block = q.fixed_view_mut::<2, 2>(0, 0);
            block += xy;
        }
        q[(2, 2)] += s_th * s_th;
        let s_r = self.translation_per_radian * increment.theta.abs();
        q[(0, 0)] += s_r * s_r;
        q[(1, 1)] += s_r * s_r;
        q
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp, reason = "exact values are what these tests check")]
mod tests {
    use super::*;

    #[test]
    fn uniform_scan_angles_and_points() {
        let scan = LaserScan::uniform(
            1.0,
            -std::f64::consts::FRAC_PI_2,
            std::f64::consts::FRAC_PI_2,
            vec![1.0, f64::NAN, 2.0],
            0.1,
            80.0,
            Pose2::IDENTITY,
        )
        .expect("valid");
        assert_eq!(scan.len(), 3);
        let p = scan.point(0).expect("valid beam");
        assert!((p - Vector2::new(0.0, -1.0)).norm() < 1e-12);
        assert!(scan.point(1).is_none());
        assert!((scan.point(2).expect("valid") - Vector2::new(0.0, 2.0)).norm() < 1e-12);
        assert!(scan.point(3).is_none());
    }

    #[test]
    fn malformed_scans_are_rejected_with_a_reason() {
        let e = LaserScan::new(0.0, vec![0.0], vec![], 0.0, 1.0, Pose2::IDENTITY);
        assert!(matches!(e, Err(GeometryError::DimensionMismatch { .. })));
        let e = LaserScan::new(f64::NAN, vec![], vec![], 0.0, 1.0, Pose2::IDENTITY);
        assert!(matches!(e, Err(GeometryError::NonFinite { what: "scan timestamp", .. })));
        let e = LaserScan::new(0.0, vec![], vec![], 2.0, 1.0, Pose2::IDENTITY);
        assert!(matches!(e, Err(GeometryError::OutOfRange { what: "range_min", .. })));
        let empty = LaserScan::new(0.0, vec![], vec![], 0.0, 1.0, Pose2::IDENTITY).expect("ok");
        assert!(empty.is_empty());
    }

    #[test]
    fn odometry_noise_grows_with_distance_and_rotation() {
        let n = OdometryNoise {
            distance_fraction: 0.05,
            lateral_fraction: 0.01,
            heading_per_meter: 2f64.to_radians(),
            heading_fraction: 0.02,
            translation_per_radian: 0.0,
            floor: [0.0; 3],
        };
        n.validate().expect("valid");
        let q = n.covariance(&Pose2::new(1.0, 0.0, 0.0));
        assert!((q[(0, 0)] - 0.0025).abs() < 1e-15);
        assert!((q[(1, 1)] - 1e-4).abs() < 1e-15);
        assert!((q[(2, 2)] - 2f64.to_radians().powi(2)).abs() < 1e-15);
        // Motion along y: the longitudinal variance moves to y.
        let q = n.covariance(&Pose2::new(0.0, 2.0, 0.0));
        assert!((q[(1, 1)] - 0.01).abs() < 1e-15);
        let q = n.covariance(&Pose2::new(0.0, 0.0, 1.0));
        assert!((q[(2, 2)] - 0.0004).abs() < 1e-15 && q[(0, 0)] == 0.0);
        let c = OdometryNoise::constant([2.5e-5; 3]).covariance(&Pose2::new(0.1, 0.0, 0.0));
        assert_eq!(c, Matrix3::from_diagonal(&[2.5e-5; 3].into()));
        let bad = OdometryNoise { distance_fraction: -1.0, ..n };
        assert!(bad.validate().is_err());
    }
}
