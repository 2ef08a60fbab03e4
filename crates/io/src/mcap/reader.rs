//! Reading: [`McapSource`] streams the decoded messages ([`McapItem`]) of an MCAP file,
//! configured by [`McapReadConfig`].

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use nalgebra::Matrix3;
use segslam_eval::StampedPose;
use segslam_geometry::{LaserScan, Odometry, OdometryReading, Pose2};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::IoError;
use crate::map::MapSnapshot;
use crate::tum::quaternion_to_yaw;

/// How much larger than the whole input a record may be when the input's size is known: a
/// record outside a chunk is never larger than the file, and one inside a compressed chunk
/// is at most this many times larger (lz4's ratio is below 255; zstd on segslam's JSON
/// messages stays far below it).
pub const MAX_EXPANSION: u64 = 1024;

/// The floor of the size-derived record limit (bytes), so that a small valid file is never
/// refused for its size.
const MIN_SIZE_LIMIT: u64 = 1 << 20;

/// The record limit for an input of `size` bytes (if known) under the configured `limit`.
fn effective_record_limit(limit: usize, size: Option<u64>) -> usize {
    match size {
        None => limit,
        Some(n) => {
            let by_size = n.saturating_mul(MAX_EXPANSION).max(MIN_SIZE_LIMIT);
            usize::try_from(by_size).map_or(limit, |b| b.min(limit))
        }
    }
}

/// How MCAP input is read.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct McapReadConfig {
    /// `range_min` of scans from `foxglove.LaserScan` channels (m).
    pub range_min: f64,
    /// `range_max` of scans from `foxglove.LaserScan` channels (m).
    pub range_max: f64,
    /// Largest record accepted (bytes): a corrupt length cannot make the reader allocate
    /// more. When the input's size is known ([`McapSource::open`],
    /// [`McapSource::from_bytes`]), the limit is also at most
    /// `max(1 MiB, MAX_EXPANSION × size)` ([`MAX_EXPANSION`]), so that a small file cannot
    /// ask for a large buffer.
    pub record_length_limit: usize,
}

impl McapReadConfig {
    /// Checks the configuration.
    ///
    /// # Errors
    /// [`IoError::Config`] unless `0 <= range_min < range_max`, both finite, and the record
    /// limit is at least 1 KiB.
    pub fn validate(&self) -> Result<(), IoError> {
        let ok = self.range_min.is_finite()
            && self.range_max.is_finite()
            && self.range_min >= 0.0
            && self.range_min < self.range_max;
        if !ok {
            return Err(IoError::Config {
                what: "range_min, range_max",
                value: format!("{}, {}", self.range_min, self.range_max),
                expected: "finite, with 0 <= range_min < range_max (m)",
            });
        }
        if self.record_length_limit < 1024 {
            return Err(IoError::Config {
                what: "record_length_limit",
                value: self.record_length_limit.to_string(),
                expected: "at least 1024 bytes",
            });
        }
        Ok(())
    }
}

impl Default for McapReadConfig {
    /// `range_min` 0.001 m (0 is "no return"), `range_max` 1000 m, records up to 256 MiB.
    fn default() -> Self {
        Self { range_min: 0.001, range_max: 1000.0, record_length_limit: 256 << 20 }
    }
}

/// Who wrote a scan.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum ScanOrigin {
    /// segslam's exact `segslam.LaserScan` channel.
    Segslam,
    /// A `foxglove.LaserScan` JSON channel, with its `frame_id`.
    Foxglove {
        /// The scan's frame.
        frame_id: String,
    },
}

/// A pose read from MCAP.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    /// Time and pose.
    pub stamped: StampedPose,
    /// The frame the pose is in.
    pub frame_id: String,
    /// The covariance (row-major 3×3), when recorded.
    pub covariance: Option<Matrix3<f64>>,
}

/// One decoded MCAP message.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum McapItem {
    /// A laser scan.
    Scan {
        /// Topic.
        topic: String,
        /// Who wrote it.
        origin: ScanOrigin,
        /// The scan.
        scan: LaserScan,
    },
    /// Odometry (`segslam.Odometry`).
    Odometry(Odometry),
    /// A pose: `segslam.PoseEstimate` (estimate or reference) or `foxglove.PoseInFrame`.
    Pose {
        /// Topic.
        topic: String,
        /// `estimate`, `reference`, or `foxglove` for a `foxglove.PoseInFrame`.
        role: String,
        /// The pose.
        pose: PoseRecord,
    },
    /// A map snapshot (`segslam.MapSnapshot`).
    Map(MapSnapshot),
    /// A message of another type (or another encoding), skipped.
    Other {
        /// Topic.
        topic: String,
        /// Schema name (empty without schema).
        schema: String,
        /// Message encoding.
        encoding: String,
    },
}

/// Streams decoded messages from an MCAP file, in file order (memory bounded by the largest
/// chunk).
pub struct McapSource {
    messages: super::linear::Messages,
    label: PathBuf,
    config: McapReadConfig,
    failed: bool,
}

impl std::fmt::Debug for McapSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapSource").field("file", &self.label).finish_non_exhaustive()
    }
}

impl McapSource {
    /// Opens an MCAP file.
    ///
    /// # Errors
    /// [`IoError::Config`] for a bad configuration, [`IoError::File`] if the file cannot be
    /// opened.
    pub fn open(path: impl AsRef<Path>, config: McapReadConfig) -> Result<Self, IoError> {
        let path = path.as_ref();
        config.validate()?;
        let file = File::open(path).map_err(|source| IoError::File {
            file: path.to_path_buf(),
            action: "open for reading",
            source,
        })?;
        let size = file.metadata().ok().map(|m| m.len());
        Self::with_size(BufReader::new(file), path, config, size)
    }

    /// Reads from any reader, naming it `label` in errors. The input's size is unknown, so
    /// records are limited by [`McapReadConfig::record_length_limit`] alone; prefer
    /// [`McapSource::from_bytes`] for input already in memory.
    ///
    /// # Errors
    /// [`IoError::Config`] for a bad configuration.
    pub fn from_reader(
        reader: impl Read + Send + 'static,
        label: impl Into<PathBuf>,
        config: McapReadConfig,
    ) -> Result<Self, IoError> {
        Self::with_size(reader, label, config, None)
    }

    /// Reads an MCAP file held in memory, naming it `label` in errors; records are limited
    /// by the input's size as well as by the configuration (see
    /// [`McapReadConfig::record_length_limit`]).
    ///
    /// # Errors
    /// [`IoError::Config`] for a bad configuration.
    pub fn from_bytes(
        bytes: Vec<u8>,
        label: impl Into<PathBuf>,
        config: McapReadConfig,
    ) -> Result<Self, IoError> {
        let size = u64::try_from(bytes.len()).ok();
        Self::with_size(std::io::Cursor::new(bytes), label, config, size)
    }

    fn with_size(
        reader: impl Read + Send + 'static,
        label: impl Into<PathBuf>,
        config: McapReadConfig,
        size: Option<u64>,
    ) -> Result<Self, IoError> {
        config.validate()?;
        let limit = effective_record_limit(config.record_length_limit, size);
        let boxed: Box<dyn Read + Send> = Box::new(reader);
        let label = label.into();
        Ok(Self {
            messages: super::linear::Messages::new(boxed, limit, label.clone()),
            label,
            config,
            failed: false,
        })
    }

    /// The raw messages of an MCAP file in file order, every length checked as for
    /// [`McapSource::open`] (for readers of other message encodings: ROS 2 bags).
    pub(crate) fn raw_messages(
        path: &Path,
        config: &McapReadConfig,
    ) -> Result<super::linear::Messages, IoError> {
        Ok(Self::open(path, *config)?.messages)
    }

    fn decode(&self, m: &::mcap::Message<'_>) -> Result<McapItem, IoError> {
        let topic = m.channel.topic.clone();
        let schema = m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        let encoding = m.channel.message_encoding.clone();
        let known = matches!(
            schema.as_str(),
            "segslam.LaserScan"
                | "segslam.Odometry"
                | "segslam.PoseEstimate"
                | "segslam.MapSnapshot"
                | "foxglove.LaserScan"
                | "foxglove.PoseInFrame"
        );
        if !known || encoding != "json" {
            return Ok(McapItem::Other { topic, schema, encoding });
        }
        let bad = |why: String| IoError::McapMessage {
            file: self.label.clone(),
            topic: topic.clone(),
            log_time: m.log_time,
            why,
        };
        let v: Value =
            serde_json::from_slice(&m.data).map_err(|e| bad(format!("invalid JSON: {e}")))?;
        let num = |v: &Value, path: &str| -> Result<f64, IoError> {
            let mut cur = v;
            for key in path.split('.') {
                cur = cur.get(key).ok_or_else(|| bad(format!("missing field `{path}`")))?;
            }
            cur.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                bad(format!("field `{path}`: expected a finite number, found {cur}"))
            })
        };
        let string = |v: &Value, key: &str| -> Result<String, IoError> {
            v.get(key)
                .and_then(Value::as_str)
                .map(str::to_string)
                .ok_or_else(|| bad(format!("field `{key}`: expected a string")))
        };
        let array = |v: &Value, key: &str| -> Result<Vec<Value>, IoError> {
            v.get(key)
                .and_then(Value::as_array)
                .cloned()
                .ok_or_else(|| bad(format!("field `{key}`: expected an array")))
        };
        let fox_time = |v: &Value| -> Result<f64, IoError> {
            let sec = v.get("timestamp").and_then(|t| t.get("sec")).and_then(Value::as_u64);
            let nsec = v.get("timestamp").and_then(|t| t.get("nsec")).and_then(Value::as_u64);
            match (sec, nsec) {
                (Some(s), Some(n)) if n < 1_000_000_000 => Ok(s as f64 + n as f64 * 1e-9),
                _ => {
                    Err(bad("field `timestamp`: expected {sec, nsec} with 0 <= nsec < 1e9".into()))
                }
            }
        };
        let fox_pose = |v: &Value| -> Result<Pose2, IoError> {
            let q = [
                num(v, "orientation.x")?,
                num(v, "orientation.y")?,
                num(v, "orientation.z")?,
                num(v, "orientation.w")?,
            ];
            let yaw =
                quaternion_to_yaw(q).ok_or_else(|| bad("orientation: a zero quaternion".into()))?;
            Ok(Pose2::new(num(v, "position.x")?, num(v, "position.y")?, yaw))
        };
        let pose2 = |v: &Value, key: &str| -> Result<Pose2, IoError> {
            let p = v.get(key).ok_or_else(|| bad(format!("missing field `{key}`")))?;
            Ok(Pose2::new(num(p, "x")?, num(p, "y")?, num(p, "theta")?))
        };
        match schema.as_str() {
            "segslam.LaserScan" => {
                let floats = |key: &str, allow_null: bool| -> Result<Vec<f64>, IoError> {
                    array(&v, key)?
                        .iter()
                        .enumerate()
                        .map(|(i, x)| match x {
                            Value::Null if allow_null => Ok(f64::NAN),
                            _ => x.as_f64().ok_or_else(|| {
                                bad(format!("field `{key}[{i}]`: expected a number"))
                            }),
                        })
                        .collect()
                };
                let scan = LaserScan::new(
                    num(&v, "timestamp")?,
                    floats("angles", false)?,
                    floats("ranges", true)?,
                    num(&v, "range_min")?,
                    num(&v, "range_max")?,
                    pose2(&v, "robot_from_sensor")?,
                )
                .map_err(|e| bad(e.to_string()))?;
                Ok(McapItem::Scan { topic: topic.clone(), origin: ScanOrigin::Segslam, scan })
            }
            "foxglove.LaserScan" => {
                let ranges: Vec<f64> = array(&v, "ranges")?
                    .iter()
                    .enumerate()
                    .map(|(i, x)| {
                        x.as_f64()
                            .ok_or_else(|| bad(format!("field `ranges[{i}]`: expected a number")))
                    })
                    .collect::<Result<_, _>>()?;
                let (start, end) = (num(&v, "start_angle")?, num(&v, "end_angle")?);
                let n = ranges.len();
                let inc = if n > 1 { (end - start) / (n - 1) as f64 } else { 0.0 };
                let sensor = match v.get("pose") {
                    Some(p) => fox_pose(p)?,
                    None => Pose2::IDENTITY,
                };
                let scan = LaserScan::uniform(
                    fox_time(&v)?,
                    start,
                    inc,
                    ranges,
                    self.config.range_min,
                    self.config.range_max,
                    sensor,
                )
                .map_err(|e| bad(e.to_string()))?;
                let frame_id = string(&v, "frame_id")?;
                Ok(McapItem::Scan {
                    topic: topic.clone(),
                    origin: ScanOrigin::Foxglove { frame_id },
                    scan,
                })
            }
            "segslam.Odometry" => {
                let p = Pose2::new(num(&v, "x")?, num(&v, "y")?, num(&v, "theta")?);
                let reading = match string(&v, "kind")?.as_str() {
                    "pose" => OdometryReading::Pose(p),
                    "increment" => OdometryReading::Increment(p),
                    k => {
                        return Err(bad(format!(
                            "field `kind`: expected \"pose\" or \"increment\", found {k:?}"
                        )));
                    }
                };
                Ok(McapItem::Odometry(Odometry { timestamp: num(&v, "timestamp")?, reading }))
            }
            "segslam.PoseEstimate" => {
                let covariance = match v.get("covariance") {
                    None | Some(Value::Null) => None,
                    Some(Value::Array(c)) if c.len() == 9 => {
                        let vals: Vec<f64> = c
                            .iter()
                            .map(|x| {
                                x.as_f64().ok_or_else(|| {
                                    bad("field `covariance`: expected numbers".into())
                                })
                            })
                            .collect::<Result<_, _>>()?;
                        Some(Matrix3::from_row_slice(&vals))
                    }
                    Some(other) => {
                        return Err(bad(format!(
                            "field `covariance`: expected 9 numbers or null, found {other}"
                        )));
                    }
                };
                let pose = PoseRecord {
                    stamped: StampedPose::new(num(&v, "timestamp")?, pose2(&v, "pose")?),
                    frame_id: string(&v, "frame_id")?,
                    covariance,
                };
                let role = string(&v, "role")?;
                Ok(McapItem::Pose { topic: topic.clone(), role, pose })
            }
            "foxglove.PoseInFrame" => {
                let p = v.get("pose").ok_or_else(|| bad("missing field `pose`".into()))?;
                let pose = PoseRecord {
                    stamped: StampedPose::new(fox_time(&v)?, fox_pose(p)?),
                    frame_id: string(&v, "frame_id")?,
                    covariance: None,
                };
                Ok(McapItem::Pose { topic: topic.clone(), role: "foxglove".into(), pose })
            }
            "segslam.MapSnapshot" => {
                let text = std::str::from_utf8(&m.data).map_err(|e| bad(e.to_string()))?;
                MapSnapshot::from_json(text, &self.label)
                    .map(McapItem::Map)
                    .map_err(|e| bad(e.to_string()))
            }
            _ => Ok(McapItem::Other {
                topic: topic.clone(),
                schema: schema.clone(),
                encoding: encoding.clone(),
            }),
        }
    }
}

impl Iterator for McapSource {
    type Item = Result<McapItem, IoError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let m = match self.messages.next()? {
            Ok(m) => m,
            Err(e) => {
                self.failed = true;
                return Some(Err(e));
            }
        };
        let item = self.decode(&m);
        if item.is_err() {
            self.failed = true;
        }
        Some(item)
    }
}
