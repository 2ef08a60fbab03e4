//! [`McapRun`]: every message of an MCAP file, read into memory and sorted by kind.

use std::collections::BTreeMap;
use std::path::Path;

use segslam_geometry::{LaserScan, Odometry};

use super::reader::{McapItem, McapReadConfig, McapSource, PoseRecord, ScanOrigin};
use crate::IoError;
use crate::map::MapSnapshot;

/// A whole MCAP run in memory.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct McapRun {
    /// Scans of segslam's exact channel.
    pub scans: Vec<LaserScan>,
    /// Scans of `foxglove.LaserScan` channels, by topic.
    pub foxglove_scans: BTreeMap<String, Vec<LaserScan>>,
    /// Odometry.
    pub odometry: Vec<Odometry>,
    /// Estimated poses (`segslam.PoseEstimate`, role `estimate`).
    pub estimates: Vec<PoseRecord>,
    /// Reference poses (`segslam.PoseEstimate`, role `reference`).
    pub reference: Vec<PoseRecord>,
    /// Poses of `foxglove.PoseInFrame` channels, by topic.
    pub foxglove_poses: BTreeMap<String, Vec<PoseRecord>>,
    /// Map snapshots.
    pub maps: Vec<MapSnapshot>,
    /// Messages skipped, by topic.
    pub skipped: BTreeMap<String, u64>,
    /// Where and why reading stopped before the end of the file (only from
    /// [`McapRun::read_partial`]): the messages before it are kept.
    pub truncated: Option<String>,
}

impl McapRun {
    /// Reads every message of an MCAP file.
    ///
    /// # Errors
    /// [`IoError::File`], [`IoError::Mcap`] for a malformed container,
    /// [`IoError::McapMessage`] for a message that does not decode.
    pub fn read(path: impl AsRef<Path>, config: McapReadConfig) -> Result<Self, IoError> {
        Self::collect(McapSource::open(path, config)?)
    }

    /// Reads the messages of an MCAP file up to its first error (a file cut short when the
    /// recorder lost power, a message that does not decode), keeping every message before it
    /// and saying where and why in [`McapRun::truncated`].
    ///
    /// # Errors
    /// As [`McapRun::read`] when the error comes before the first message.
    pub fn read_partial(path: impl AsRef<Path>, config: McapReadConfig) -> Result<Self, IoError> {
        Self::collect_up_to_error(McapSource::open(path, config)?)
    }

    /// Reads every message of an MCAP file held in memory ([`McapSource::from_bytes`]).
    ///
    /// # Errors
    /// As [`McapRun::read`].
    pub fn from_bytes(
        bytes: Vec<u8>,
        label: impl Into<std::path::PathBuf>,
        config: McapReadConfig,
    ) -> Result<Self, IoError> {
        Self::collect(McapSource::from_bytes(bytes, label, config)?)
    }

    /// Reads every message of a source.
    ///
    /// # Errors
    /// As [`McapRun::read`].
    pub fn collect(source: McapSource) -> Result<Self, IoError> {
        Self::gather(source, true)
    }

    /// [`McapRun::read_partial`] from a source.
    ///
    /// # Errors
    /// As [`McapRun::read_partial`].
    pub fn collect_up_to_error(source: McapSource) -> Result<Self, IoError> {
        Self::gather(source, false)
    }

    fn gather(source: McapSource, strict: bool) -> Result<Self, IoError> {
        let mut run = Self::default();
        for (messages, item) in source.enumerate() {
            let item = match item {
                Ok(item) => item,
                Err(e) if strict || messages == 0 => return Err(e),
                Err(e) => {
                    run.truncated = Some(format!("stopped after {messages} messages: {e}"));
                    break;
                }
            };
            match item {
                McapItem::Scan { origin: ScanOrigin::Segslam, scan, .. } => run.scans.push(scan),
                McapItem::Scan { topic, scan, .. } => {
                    run.foxglove_scans.entry(topic).or_default().push(scan)
                }
                McapItem::Odometry(o) => run.odometry.push(o),
                McapItem::Pose { role, pose, topic } => match role.as_str() {
                    "estimate" => run.estimates.push(pose),
                    "reference" => run.reference.push(pose),
                    _ => run.foxglove_poses.entry(topic).or_default().push(pose),
                },
                McapItem::Map(m) => run.maps.push(m),
                McapItem::Other { topic, .. } => *run.skipped.entry(topic).or_insert(0) += 1,
            }
        }
        Ok(run)
    }

    /// The exact scans if there are any, otherwise those of the first `foxglove.LaserScan`
    /// topic (in name order).
    #[must_use]
    pub fn any_scans(&self) -> &[LaserScan] {
        if self.scans.is_empty() {
            self.foxglove_scans.values().next().map_or(&[], Vec::as_slice)
        } else {
            &self.scans
        }
    }
}
