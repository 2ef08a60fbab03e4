//! Writing CARMEN logs: `ODOM` and `ROBOTLASER1` lines (the format that carries its beam
//! angles), as agreed for simulated logs.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use segslam_geometry::{LaserScan, Pose2};
use serde::{Deserialize, Serialize};

use super::{CarmenRecord, OdometryRecord, ScanRecord};
use crate::IoError;

/// How [`CarmenWriter`] writes.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CarmenWriterConfig {
    /// The `ipc_hostname` of every line (no whitespace).
    pub hostname: String,
}

impl Default for CarmenWriterConfig {
    /// Host name `segslam`.
    fn default() -> Self {
        Self { hostname: "segslam".into() }
    }
}

impl CarmenWriterConfig {
    /// The agreed configuration of simulated logs: host name `segslam-sim`.
    #[must_use]
    pub fn simulated() -> Self {
        Self { hostname: "segslam-sim".into() }
    }
}

/// Writes a CARMEN log line by line.
///
/// - [`odometry`](Self::odometry): `ODOM x y theta 0 0 0 ts host ts` (the odometry-frame
///   pose; tv, rv and accel 0).
/// - [`robot_laser`](Self::robot_laser): `ROBOTLASER1 0 start_angle field_of_view
///   angular_resolution maximum_range 0.01 0 n r_1 … r_n 0 laser_pose robot_pose 0 0 0 0 0
///   ts host ts`, with `laser_pose = odom_from_robot ⊕ robot_from_sensor`,
///   `robot_pose = odom_from_robot`, `maximum_range = scan.range_max`, and non-finite
///   ranges (no return) written as `maximum_range`, CARMEN's no-return convention.
///
/// Numbers are written in Rust's shortest round-trip form, so that reading the log back with
/// [`CarmenConfig::exact`](super::CarmenConfig::exact) gives the same values (beam angles
/// to within rounding of `start + i·resolution`, about 1e-15 rad).
pub struct CarmenWriter<W: Write> {
    out: W,
    label: PathBuf,
    config: CarmenWriterConfig,
    lines: u64,
}

impl<W: Write> std::fmt::Debug for CarmenWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CarmenWriter")
            .field("file", &self.label)
            .field("lines", &self.lines)
            .finish_non_exhaustive()
    }
}

impl CarmenWriter<BufWriter<File>> {
    /// Creates (or truncates) `path`.
    ///
    /// # Errors
    /// [`IoError::File`] if it cannot be created; [`IoError::Config`] for a host name with
    /// whitespace.
    pub fn create(path: impl AsRef<Path>, config: CarmenWriterConfig) -> Result<Self, IoError> {
        let path = path.as_ref();
        Self::new(crate::files::create_buffered(path)?, path, config)
    }
}

impl<W: Write> CarmenWriter<W> {
    /// Writes to `out`, naming it `label` in errors.
    ///
    /// # Errors
    /// [`IoError::Config`] for an empty host name or one with whitespace.
    pub fn new(
        out: W,
        label: impl Into<PathBuf>,
        config: CarmenWriterConfig,
    ) -> Result<Self, IoError> {
        if config.hostname.is_empty() || config.hostname.chars().any(char::is_whitespace) {
            return Err(IoError::Config {
                what: "hostname",
                value: format!("{:?}", config.hostname),
                expected: "a non-empty name without whitespace",
            });
        }
        Ok(Self { out, label: label.into(), config, lines: 0 })
    }

    /// Lines written so far.
    #[must_use]
    pub fn lines(&self) -> u64 {
        self.lines
    }

    fn line(&mut self, text: &str) -> Result<(), IoError> {
        self.lines += 1;
        self.out
            .write_all(text.as_bytes())
            .and_then(|()| self.out.write_all(b"\n"))
            .map_err(|source| IoError::File { file: self.label.clone(), action: "write", source })
    }

    /// A `#` comment, one line per line of `text`.
    ///
    /// # Errors
    /// [`IoError::File`] if writing fails.
    pub fn comment(&mut self, text: &str) -> Result<(), IoError> {
        for l in text.lines() {
            self.line(&format!("# {l}"))?;
        }
        Ok(())
    }

    /// The usual header: the message formats of the lines that follow.
    ///
    /// # Errors
    /// [`IoError::File`] if writing fails.
    pub fn header(&mut self) -> Result<(), IoError> {
        self.comment(
            "message formats defined: ODOM ROBOTLASER1\n\
             ODOM x y theta tv rv accel ipc_timestamp ipc_hostname logger_timestamp\n\
             ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range \
             accuracy remission_mode num_readings [range_readings] num_remissions [remissions] \
             laser_pose_x laser_pose_y laser_pose_theta robot_pose_x robot_pose_y \
             robot_pose_theta laser_tv laser_rv forward_safety_dist side_safty_dist turn_axis \
             ipc_timestamp ipc_hostname logger_timestamp",
        )
    }

    /// An `ODOM` line: the robot pose in the odometry frame at `timestamp` (s).
    ///
    /// # Errors
    /// [`IoError::Unwritable`] for a non-finite value, [`IoError::File`] if writing fails.
    pub fn odometry(&mut self, timestamp: f64, odom_from_robot: &Pose2) -> Result<(), IoError> {
        self.odometry_full(timestamp, odom_from_robot, 0.0, 0.0, 0.0)
    }

    /// An `ODOM` line with velocities and acceleration.
    ///
    /// # Errors
    /// As [`CarmenWriter::odometry`].
    pub fn odometry_full(
        &mut self,
        timestamp: f64,
        p: &Pose2,
        tv: f64,
        rv: f64,
        accel: f64,
    ) -> Result<(), IoError> {
        check_finite("ODOM", &[timestamp, p.x, p.y, p.theta, tv, rv, accel])?;
        let host = &self.config.hostname;
        let text = format!(
            "ODOM {:?} {:?} {:?} {tv:?} {rv:?} {accel:?} {timestamp:?} {host} {timestamp:?}",
            p.x, p.y, p.theta
        );
        self.line(&text)
    }

    /// A `ROBOTLASER1` line for `scan`, taken with the robot at `odom_from_robot`.
    ///
    /// # Errors
    /// [`IoError::Unwritable`] if the beam angles are not evenly spaced (ROBOTLASER1 holds
    /// only a start angle and a resolution) or a value is not finite; [`IoError::File`] if
    /// writing fails.
    pub fn robot_laser(
        &mut self,
        scan: &LaserScan,
        odom_from_robot: &Pose2,
    ) -> Result<(), IoError> {
        let (start, res) = uniform_layout(&scan.angles)?;
        let p = odom_from_robot;
        let laser = p.compose(&scan.robot_from_sensor);
        check_finite(
            "ROBOTLASER1",
            &[scan.timestamp, scan.range_max, p.x, p.y, p.theta, laser.x, laser.y, laser.theta],
        )?;
        let n = scan.ranges.len();
        let fov = res * n.saturating_sub(1) as f64;
        let max = scan.range_max;
        let mut text = String::with_capacity(96 + 8 * n);
        use std::fmt::Write as _;
        // Writing to a String cannot fail.
        let _ = write!(text, "ROBOTLASER1 0 {start:?} {fov:?} {res:?} {max:?} 0.01 0 {n}");
        for r in &scan.ranges {
            let r = if r.is_finite() { *r } else { max };
            let _ = write!(text, " {r:?}");
        }
        let t = scan.timestamp;
        let host = &self.config.hostname;
        let _ = write!(
            text,
            " 0 {:?} {:?} {:?} {:?} {:?} {:?} 0 0 0 0 0 {t:?} {host} {t:?}",
            laser.x, laser.y, laser.theta, p.x, p.y, p.theta
        );
        self.line(&text)
    }

    /// Writes a record: an `ODOM` record as `ODOM` (with its velocities), a scan of any kind
    /// as `ROBOTLASER1`.
    ///
    /// # Errors
    /// As [`CarmenWriter::robot_laser`].
    pub fn record(&mut self, record: &CarmenRecord) -> Result<(), IoError> {
        match record {
            CarmenRecord::Odometry(OdometryRecord { timestamp, pose, tv, rv, accel, .. }) => {
                self.odometry_full(*timestamp, pose, *tv, *rv, *accel)
            }
            CarmenRecord::Scan(ScanRecord { scan, odometry_pose, .. }) => {
                self.robot_laser(scan, odometry_pose)
            }
        }
    }

    /// Flushes and returns the output.
    ///
    /// # Errors
    /// [`IoError::File`] if flushing fails.
    pub fn finish(mut self) -> Result<W, IoError> {
        self.out.flush().map_err(|source| IoError::File {
            file: self.label.clone(),
            action: "flush",
            source,
        })?;
        Ok(self.out)
    }
}

fn check_finite(what: &str, values: &[f64]) -> Result<(), IoError> {
    match values.iter().find(|v| !v.is_finite()) {
        None => Ok(()),
        Some(v) => Err(IoError::Unwritable {
            what: format!("a {what} line"),
            why: format!("a pose, time or range limit is not finite ({v})"),
        }),
    }
}

/// `(start, resolution)` of evenly spaced angles.
fn uniform_layout(angles: &[f64]) -> Result<(f64, f64), IoError> {
    let n = angles.len();
    let Some(&start) = angles.first() else {
        return Ok((0.0, 0.0));
    };
    if n == 1 {
        return Ok((start, 0.0));
    }
    let res = (angles[n - 1] - start) / (n - 1) as f64;
    for (i, a) in angles.iter().enumerate() {
        let expected = start + i as f64 * res;
        // Written so that NaN angles fail too.
        let close = (a - expected).abs() <= 1e-9 * (1.0 + expected.abs());
        if !close {
            return Err(IoError::Unwritable {
                what: "a ROBOTLASER1 line".into(),
                why: format!(
                    "beam angles are not evenly spaced: beam {i} is at {a} rad, expected \
                     {expected} (start {start}, resolution {res})"
                ),
            });
        }
    }
    Ok((start, res))
}
