//! Writing a simulated run to disk in the agreed format (see `/work/wt/COMMON.md`, "Agreed
//! formats between crates"):
//!
//! - `<stem>.clf`: a CARMEN log of `ODOM` and `ROBOTLASER1` lines, host name `segslam-sim`
//!   (see [`CarmenWriter`] for the exact fields);
//! - `<stem>.truth.tum`: the true robot pose at every scan timestamp (TUM, one line per
//!   scan);
//! - `<stem>.world.json`: the simulated world, as the simulator serialises it.
//!
//! `<stem>` is the log path without its `.clf` (or `.log`, optionally `.gz`) extension.
//! The log reads back with the general reader, `CarmenLog::load(path,
//! CarmenConfig::exact())`: the same odometry poses, timestamps and ranges, bit for bit;
//! `range_max` equal to the written maximum range; beam angles to within 1e-15 rad.

use std::path::{Path, PathBuf};

use segslam_eval::StampedPose;
use segslam_geometry::{LaserScan, Pose2};
use serde::Serialize;

use crate::IoError;
use crate::carmen::{CarmenWriter, CarmenWriterConfig};
use crate::tum::write_tum;

/// One message of a simulated run, in time order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SimMessage<'a> {
    /// An odometry reading: the robot pose in the odometry frame.
    Odometry {
        /// Time (s).
        timestamp: f64,
        /// `odom_from_robot`.
        odom_from_robot: Pose2,
    },
    /// A laser scan, taken with the robot at `odom_from_robot` (its odometry pose at the
    /// scan's timestamp).
    Scan {
        /// The scan (evenly spaced beams; `robot_from_sensor` as mounted).
        scan: &'a LaserScan,
        /// `odom_from_robot` at the scan.
        odom_from_robot: Pose2,
    },
}

/// The three files of a simulated run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimulatedLogPaths {
    /// The CARMEN log.
    pub log: PathBuf,
    /// The ground truth (TUM).
    pub truth: PathBuf,
    /// The world (JSON).
    pub world: PathBuf,
}

impl SimulatedLogPaths {
    /// The file names that go with the log at `log` (`run.clf` → `run.truth.tum`,
    /// `run.world.json`).
    #[must_use]
    pub fn for_log(log: impl AsRef<Path>) -> Self {
        let log = log.as_ref().to_path_buf();
        let name = log.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let base = name.strip_suffix(".gz").unwrap_or(&name);
        let stem = base
            .strip_suffix(".clf")
            .or_else(|| base.strip_suffix(".log"))
            .unwrap_or(base)
            .to_string();
        let with = |suffix: &str| log.with_file_name(format!("{stem}{suffix}"));
        Self { truth: with(".truth.tum"), world: with(".world.json"), log }
    }
}

/// Writes a simulated run: the CARMEN log at `log_path`, the ground truth beside it (one
/// pose per scan, at the scan timestamps), and the world as JSON.
///
/// `truth` must hold exactly one pose per scan message, with the scan's timestamp, in the
/// same order (checked before anything is written).
///
/// # Errors
/// [`IoError::Unwritable`] if `truth` does not match the scans, a scan's beams are not
/// evenly spaced, or a value is not finite; [`IoError::File`] if a file cannot be written.
pub fn write_simulated_log<'a, W: Serialize + ?Sized>(
    log_path: impl AsRef<Path>,
    messages: &[SimMessage<'a>],
    truth: &[StampedPose],
    world: &W,
) -> Result<SimulatedLogPaths, IoError> {
    let paths = SimulatedLogPaths::for_log(log_path);
    let scan_times: Vec<f64> = messages
        .iter()
        .filter_map(|m| match m {
            SimMessage::Scan { scan, .. } => Some(scan.timestamp),
            SimMessage::Odometry { .. } => None,
        })
        .collect();
    if scan_times.len() != truth.len() {
        return Err(IoError::Unwritable {
            what: format!("ground truth {}", paths.truth.display()),
            why: format!("{} scans but {} truth poses", scan_times.len(), truth.len()),
        });
    }
    if let Some((i, (t, p))) = scan_times
        .iter()
        .zip(truth)
        .enumerate()
        .find(|(_, (t, p))| t.to_bits() != p.timestamp.to_bits())
    {
        return Err(IoError::Unwritable {
            what: format!("ground truth {}", paths.truth.display()),
            why: format!("truth pose {i} is at t = {}, its scan at t = {t}", p.timestamp),
        });
    }
    let world_json = serde_json::to_string_pretty(world).map_err(|e| IoError::Unwritable {
        what: format!("world {}", paths.world.display()),
        why: e.to_string(),
    })?;
    let mut w = CarmenWriter::create(&paths.log, CarmenWriterConfig::simulated())?;
    w.comment("segslam simulated log (segslam-io write_simulated_log)")?;
    w.header()?;
    for m in messages {
        match m {
            SimMessage::Odometry { timestamp, odom_from_robot } => {
                w.odometry(*timestamp, odom_from_robot)?;
            }
            SimMessage::Scan { scan, odom_from_robot } => w.robot_laser(scan, odom_from_robot)?,
        }
    }
    w.finish()?;
    write_tum(&paths.truth, truth)?;
    crate::files::write_all(&paths.world, world_json + "\n")?;
    Ok(paths)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn companion_paths() {
        let p = SimulatedLogPaths::for_log("/tmp/x/loop.clf");
        assert_eq!(p.truth, PathBuf::from("/tmp/x/loop.truth.tum"));
        assert_eq!(p.world, PathBuf::from("/tmp/x/loop.world.json"));
        let p = SimulatedLogPaths::for_log("run.log.gz");
        assert_eq!(p.truth, PathBuf::from("run.truth.tum"));
        let p = SimulatedLogPaths::for_log("plain");
        assert_eq!(p.world, PathBuf::from("plain.world.json"));
    }
}
