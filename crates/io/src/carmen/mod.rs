//! CARMEN logs: a streaming reader ([`CarmenReader`], constant memory), a sorted whole-log
//! loader ([`CarmenLog`]) and a writer ([`CarmenWriter`]).
//!
//! # Messages read
//!
//! One message per line, whitespace-separated; `#` lines are comments. Angles in radians,
//! distances in metres, timestamps in seconds (the **`ipc_timestamp`** is used everywhere).
//!
//! ```text
//! ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp
//! FLASER num_readings r_1 … r_n x y theta odom_x odom_y odom_theta ipc_timestamp
//!        ipc_hostname logger_timestamp                       (RLASER: the same layout)
//! ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range
//!        accuracy remission_mode num_readings r_1 … r_n num_remissions [remissions]
//!        laser_pose_x laser_pose_y laser_pose_theta robot_pose_x robot_pose_y
//!        robot_pose_theta laser_tv laser_rv forward_safety_dist side_safety_dist turn_axis
//!        ipc_timestamp ipc_hostname logger_timestamp
//! ```
//!
//! - `ODOM` → [`OdometryRecord`] (the robot pose in the odometry frame).
//! - `FLASER`, `RLASER` (the rear laser) → [`ScanRecord`]. The format carries no angles: beam
//!   `i` lies at `−fov/2 + i·res` with CARMEN's `carmen_laser_get_fov()` convention
//!   ([`FlaserAngles::Carmen`]: 180 beams → 1°/179°, 181 → 1°/180°, 360 → 0.5°/179.5°,
//!   361 → 0.5°/180°, any other n → 180° spread over n−1 steps), right to left; or the
//!   ricoslam converter's choice ([`FlaserAngles::Spread180`]: n beams over exactly 180°).
//! - `ROBOTLASER1` → [`ScanRecord`], beam `i` at `start_angle + i·angular_resolution`.
//!
//! Every laser line also carries the robot's odometry pose at the scan's time (FLASER's
//! `odom_x odom_y odom_theta`, ROBOTLASER1's robot pose): [`ScanRecord::odometry_pose`], also
//! as an [`Odometry`] by [`ScanRecord::odometry`]. Logs without
//! `ODOM` lines (mit-csail, fr-clinic) get their odometry from there. The sensor's place on
//! the robot is `robot_from_sensor = odometry_pose⁻¹ ⊕ laser_pose` (from the two poses of the
//! line) unless [`CarmenConfig::front_laser_offset`] overrides it for FLASER lines.
//!
//! Every other message type (`PARAM`, `NEFF`, `SYNC`, `RAWLASER1`, …) is counted in
//! [`LogStats::unknown`] and skipped.
//!
//! # Max-range readings
//!
//! "No return" readings are left as the logged values. `range_max` of each scan is set to
//! `max_range_fraction × maximum` (0.99 × by default: the datasets README's rule that
//! readings at or above about 0.99 × max are invalid), where `maximum` is ROBOTLASER1's
//! `maximum_range` field and [`CarmenConfig::flaser_max_range`] for FLASER/RLASER (whose
//! format has no such field; the dataset presets in [`crate::datasets`] set the value
//! measured on each log). [`LaserScan::is_valid_range`](segslam_geometry::LaserScan) then
//! rejects them. `range_min` is [`CarmenConfig::range_min`].
//!
//! A range written as `nan`, `inf`, `-inf` (any spelling Rust's `f64` parser reads) is what
//! laser drivers write for "no return" (REP 117): it is kept as it is, an invalid beam for
//! the extraction, and counted in [`LogStats::non_finite_ranges`]; it is not a malformed line.
//! Every other field must be finite.
//!
//! # Errors
//!
//! Every error names the file, the line, the field and what was expected; nothing panics on
//! any input, and no allocation is sized by a count before the count has been checked
//! against the tokens actually on the line. Lines are bounded by
//! [`CarmenConfig::max_line_bytes`]. Windows line endings (`\r\n`) are accepted; a bare
//! carriage return, a NUL or any other control byte is an error (a binary file).
//!
//! [`CarmenLog::load`] fails on the first error; [`CarmenLog::load_partial`] keeps every
//! record before it (a log cut short when the robot lost power, a gzip stream cut mid-way)
//! and says where and why in [`CarmenLog::truncated`].

mod reader;
mod writer;

pub use reader::{CarmenLog, CarmenReader, LogStats, Truncation};
pub use writer::{CarmenWriter, CarmenWriterConfig};

use segslam_geometry::{LaserScan, Odometry, OdometryReading, Pose2};
use serde::{Deserialize, Serialize};

use crate::IoError;

/// How FLASER/RLASER beam angles are laid out (the format does not say).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlaserAngles {
    /// CARMEN's `carmen_laser_get_fov()`: 180 beams span 179°, 181 span 180°, 360 span
    /// 179.5°, 361 span 180° (so 1° or 0.5° steps); other counts span 180°. Centred, from
    /// right (−fov/2) to left (+fov/2).
    #[default]
    Carmen,
    /// n beams spread over exactly 180° (`π/(n−1)` steps), from −90° to +90°: the choice of
    /// the ricoslam bag converter.
    Spread180,
}

impl FlaserAngles {
    /// `(first angle, increment)` for `n` beams (rad). One beam or none: `(0, 0)`.
    #[must_use]
    pub fn layout(self, n: usize) -> (f64, f64) {
        use std::f64::consts::PI;
        if n < 2 {
            return (0.0, 0.0);
        }
        let fov = match (self, n) {
            (Self::Carmen, 180) => 179f64.to_radians(),
            (Self::Carmen, 360) => 179.5f64.to_radians(),
            _ => PI,
        };
        let res = fov / (n - 1) as f64;
        (-fov / 2.0, res)
    }
}

/// In what order [`CarmenLog`] keeps the records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordOrder {
    /// A stable sort by `ipc_timestamp`; records with equal timestamps keep their file
    /// order. (The Intel log's file order is not its timestamps' order, and there the file
    /// is right: its dataset preset reads it in [`File`](Self::File) order.)
    #[default]
    Timestamp,
    /// File order (the Belgioioso corrected log, whose timestamps are truncated).
    File,
}

/// How CARMEN logs are read. Presets per dataset are in [`crate::datasets`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CarmenConfig {
    /// Beam angle convention for FLASER and RLASER lines.
    pub flaser_angles: FlaserAngles,
    /// The "no return" value of the FLASER/RLASER sensor (m), which the format does not
    /// carry. Default 81.91 (a SICK LMS's 8191 cm, the value in fr079, mit-csail, fr-clinic
    /// and Belgioioso).
    pub flaser_max_range: f64,
    /// `range_max = max_range_fraction × maximum` (see the module docs). Default 0.99; set
    /// 1.0 to read back a simulated log exactly.
    pub max_range_fraction: f64,
    /// `range_min` of every scan (m). Default 0.001: a zero reading is an error code, not a
    /// return.
    pub range_min: f64,
    /// If set, `robot_from_sensor` of FLASER scans (e.g. fr079's laser, 0.04 m ahead of the
    /// base, which its log's poses do not show). Otherwise it is derived from the line's two
    /// poses.
    pub front_laser_offset: Option<Pose2>,
    /// Record order of the whole-log loader (the streaming reader keeps file order).
    pub order: RecordOrder,
    /// Longest line accepted (bytes).
    pub max_line_bytes: usize,
    /// Skip malformed lines (counting them in [`LogStats::malformed`], keeping the first
    /// error in [`LogStats::first_error`]) instead of stopping at the first. Default false:
    /// a malformed line is an error.
    pub skip_malformed_lines: bool,
}

impl Default for CarmenConfig {
    fn default() -> Self {
        Self {
            flaser_angles: FlaserAngles::Carmen,
            flaser_max_range: 81.91,
            max_range_fraction: 0.99,
            range_min: 0.001,
            front_laser_offset: None,
            order: RecordOrder::Timestamp,
            max_line_bytes: 1 << 20,
            skip_malformed_lines: false,
        }
    }
}

impl CarmenConfig {
    /// Reading back a log written by [`CarmenWriter`] (e.g. a simulated one): `range_max`
    /// equals the written `maximum_range` (fraction 1.0), `range_min` 0, file order.
    #[must_use]
    pub fn exact() -> Self {
        Self {
            max_range_fraction: 1.0,
            range_min: 0.0,
            order: RecordOrder::File,
            ..Self::default()
        }
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`IoError::Config`] naming the first bad parameter.
    pub fn validate(&self) -> Result<(), IoError> {
        let bad = |what, value: f64, expected| IoError::Config {
            what,
            value: value.to_string(),
            expected,
        };
        if !(self.flaser_max_range.is_finite() && self.flaser_max_range > 0.0) {
            return Err(bad("flaser_max_range", self.flaser_max_range, "a finite number > 0 (m)"));
        }
        if !(self.max_range_fraction > 0.0 && self.max_range_fraction <= 1.0) {
            return Err(bad("max_range_fraction", self.max_range_fraction, "a number in (0, 1]"));
        }
        if !(self.range_min.is_finite()
            && self.range_min >= 0.0
            && self.range_min < self.flaser_max_range * self.max_range_fraction)
        {
            return Err(bad("range_min", self.range_min, "a finite number in [0, range_max)"));
        }
        if let Some(p) = self.front_laser_offset
            && !p.is_finite()
        {
            return Err(bad("front_laser_offset", p.x + p.y + p.theta, "a finite pose"));
        }
        if self.max_line_bytes < 64 {
            return Err(IoError::Config {
                what: "max_line_bytes",
                value: self.max_line_bytes.to_string(),
                expected: "at least 64",
            });
        }
        Ok(())
    }
}

/// Which laser message a scan came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LaserKind {
    /// `FLASER` (front laser, old format).
    Front,
    /// `RLASER` (rear laser, old format).
    Rear,
    /// `ROBOTLASER1`.
    Robot,
}

impl LaserKind {
    /// The message keyword.
    #[must_use]
    pub fn keyword(self) -> &'static str {
        match self {
            Self::Front => "FLASER",
            Self::Rear => "RLASER",
            Self::Robot => "ROBOTLASER1",
        }
    }
}

/// An `ODOM` line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OdometryRecord {
    /// `ipc_timestamp` (s).
    pub timestamp: f64,
    /// The robot pose in the odometry frame (`odom_from_robot`).
    pub pose: Pose2,
    /// Translational velocity (m/s).
    pub tv: f64,
    /// Rotational velocity (rad/s).
    pub rv: f64,
    /// Acceleration (m/s²).
    pub accel: f64,
    /// `ipc_hostname`.
    pub host: String,
    /// `logger_timestamp` (s).
    pub logger_timestamp: f64,
    /// Line in the file (1-based).
    pub line: u64,
}

impl OdometryRecord {
    /// As a shared odometry message (a pose reading).
    #[must_use]
    pub fn odometry(&self) -> Odometry {
        Odometry { timestamp: self.timestamp, reading: OdometryReading::Pose(self.pose) }
    }
}

/// A laser line (`FLASER`, `RLASER`, `ROBOTLASER1`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanRecord {
    /// The message it came from.
    pub kind: LaserKind,
    /// The scan (timestamp = `ipc_timestamp`; angles by the convention of the module docs;
    /// `robot_from_sensor` from the line or the configuration).
    pub scan: LaserScan,
    /// The robot's odometry pose at the scan (`odom_from_robot`): FLASER's
    /// `odom_x odom_y odom_theta`, ROBOTLASER1's robot pose.
    pub odometry_pose: Pose2,
    /// The laser pose as logged (`odom_from_sensor`, FLASER's `x y theta`, ROBOTLASER1's
    /// laser pose).
    pub laser_pose: Pose2,
    /// The sensor's maximum value (m): ROBOTLASER1's `maximum_range`, or
    /// [`CarmenConfig::flaser_max_range`].
    pub maximum_range: f64,
    /// `ipc_hostname`.
    pub host: String,
    /// `logger_timestamp` (s).
    pub logger_timestamp: f64,
    /// Line in the file (1-based).
    pub line: u64,
}

impl ScanRecord {
    /// The embedded odometry as a shared odometry message (a pose reading at the scan time).
    #[must_use]
    pub fn odometry(&self) -> Odometry {
        Odometry {
            timestamp: self.scan.timestamp,
            reading: OdometryReading::Pose(self.odometry_pose),
        }
    }
}

/// One message of a CARMEN log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum CarmenRecord {
    /// An `ODOM` line.
    Odometry(OdometryRecord),
    /// A laser line.
    Scan(ScanRecord),
}

impl CarmenRecord {
    /// `ipc_timestamp` (s).
    #[must_use]
    pub fn timestamp(&self) -> f64 {
        match self {
            Self::Odometry(o) => o.timestamp,
            Self::Scan(s) => s.scan.timestamp,
        }
    }

    /// Line in the file (1-based).
    #[must_use]
    pub fn line(&self) -> u64 {
        match self {
            Self::Odometry(o) => o.line,
            Self::Scan(s) => s.line,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deg(x: f64) -> f64 {
        x.to_radians()
    }

    #[test]
    fn flaser_angles_follow_carmen_get_fov() {
        // (beams, first angle, step) in degrees: carmen_laser_get_fov() as the datasets
        // README quotes it, centred, right to left.
        for (n, first, step) in
            [(180, -89.5, 1.0), (181, -90.0, 1.0), (360, -89.75, 0.5), (361, -90.0, 0.5)]
        {
            let (a, r) = FlaserAngles::Carmen.layout(n);
            assert!((a - deg(first)).abs() < 1e-12 && (r - deg(step)).abs() < 1e-12, "{n}");
            let last = a + (n - 1) as f64 * r;
            assert!((last + a).abs() < 1e-12, "{n}: symmetric about the x axis");
        }
        let (a, r) = FlaserAngles::Spread180.layout(180);
        assert!((a + deg(90.0)).abs() < 1e-12 && (r - std::f64::consts::PI / 179.0).abs() < 1e-15);
        assert_eq!(FlaserAngles::Carmen.layout(1), (0.0, 0.0));
        assert_eq!(FlaserAngles::Carmen.layout(0), (0.0, 0.0));
    }

    #[test]
    fn configurations_are_validated() {
        CarmenConfig::default().validate().unwrap();
        CarmenConfig::exact().validate().unwrap();
        let bad = [
            CarmenConfig { flaser_max_range: 0.0, ..CarmenConfig::default() },
            CarmenConfig { max_range_fraction: 1.5, ..CarmenConfig::default() },
            CarmenConfig { range_min: 100.0, ..CarmenConfig::default() },
            CarmenConfig { range_min: f64::NAN, ..CarmenConfig::default() },
            CarmenConfig {
                front_laser_offset: Some(Pose2 { x: f64::NAN, y: 0.0, theta: 0.0 }),
                ..CarmenConfig::default()
            },
            CarmenConfig { max_line_bytes: 3, ..CarmenConfig::default() },
        ];
        for c in bad {
            assert!(matches!(c.validate(), Err(IoError::Config { .. })), "{c:?}");
        }
        let json = serde_json::to_string(&CarmenConfig::default()).unwrap();
        let back: CarmenConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, CarmenConfig::default());
        let partial: CarmenConfig = serde_json::from_str(r#"{"flaser_max_range": 50.0}"#).unwrap();
        assert!((partial.flaser_max_range - 50.0).abs() < 1e-15);
    }
}
