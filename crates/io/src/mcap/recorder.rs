//! Writing: [`RunRecorder`] records a run to MCAP (the channels are listed in the
//! [module docs](super)), configured by [`RecorderConfig`].

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use nalgebra::Matrix3;
use segslam_geometry::{LaserScan, Odometry, OdometryReading, Pose2};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use super::foxglove::{color, ellipse, entity, fox_pose, foxglove_time, line, pose2_json};
use super::schema;
use crate::IoError;
use crate::map::MapSnapshot;
use crate::tum::yaw_to_quaternion;

/// Chunk compression of the MCAP file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum McapCompression {
    /// No compression.
    None,
    /// zstd (single-threaded, so that the same run gives the same bytes).
    #[default]
    Zstd,
    /// LZ4.
    Lz4,
}

/// Frame names of the transform tree.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameNames {
    /// The world (fixed) frame.
    pub world: String,
    /// The robot frame.
    pub robot: String,
    /// The laser frame.
    pub sensor: String,
    /// The frame of the reference (ground-truth) robot pose.
    pub reference: String,
}

impl Default for FrameNames {
    /// `map`, `base_link`, `laser`, `truth` (ROS REP 105 names).
    fn default() -> Self {
        Self {
            world: "map".into(),
            robot: "base_link".into(),
            sensor: "laser".into(),
            reference: "truth".into(),
        }
    }
}

/// Configuration of [`RunRecorder`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecorderConfig {
    /// Chunk compression.
    pub compression: McapCompression,
    /// Frame names.
    pub frames: FrameNames,
    /// Half-width of the drawn uncertainty bands and ellipses, in standard deviations.
    pub sigma: f64,
    /// On `/scan`, write readings that [`LaserScan::is_valid_range`] rejects (max-range "no
    /// return", too short) as 0, so that Foxglove does not draw a ring of points at the
    /// maximum range. The exact values are on `/segslam/scan` either way.
    pub hide_invalid_ranges: bool,
    /// Also write the exact `segslam.*` channels (needed to read the run back exactly).
    pub exact_channels: bool,
}

impl Default for RecorderConfig {
    /// zstd, default frames, 2σ, invalid ranges hidden, exact channels on.
    fn default() -> Self {
        Self {
            compression: McapCompression::Zstd,
            frames: FrameNames::default(),
            sigma: 2.0,
            hide_invalid_ranges: true,
            exact_channels: true,
        }
    }
}

fn log_time(t: f64, what: &str) -> Result<u64, IoError> {
    let ns = (t * 1e9).round();
    if !(t.is_finite() && ns >= 0.0 && ns < u64::MAX as f64) {
        return Err(IoError::Unwritable {
            what: format!("MCAP {what}"),
            why: format!("timestamp {t} s is not a finite time >= 0"),
        });
    }
    Ok(ns as u64)
}

/// The channel registered for one topic (its id in the MCAP file).
#[derive(Debug, Clone, Copy)]
struct Channel {
    id: u16,
}

/// Records a run to an MCAP file (see the module docs for the channels).
///
/// ```no_run
/// use segslam_geometry::{LaserScan, Pose2};
/// use segslam_io::mcap::{RecorderConfig, RunRecorder};
/// use segslam_io::map::MapSnapshot;
/// let mut rec = RunRecorder::create("run.mcap", RecorderConfig::default())?;
/// # let scan = LaserScan::uniform(1.0, -1.5, 0.01, vec![1.0; 300], 0.1, 30.0, Pose2::IDENTITY).unwrap();
/// rec.scan(&scan)?;
/// rec.estimate(1.0, &Pose2::new(0.1, 0.0, 0.0), None)?;
/// rec.map(&MapSnapshot { timestamp: 1.0, segments: vec![] })?;
/// rec.finish()?;
/// # Ok::<(), segslam_io::IoError>(())
/// ```
pub struct RunRecorder<W: Write + Seek> {
    writer: ::mcap::Writer<W>,
    label: PathBuf,
    config: RecorderConfig,
    channels: BTreeMap<&'static str, Channel>,
    sequence: u32,
    last_sensor_offset: Option<Pose2>,
    messages: u64,
}

impl<W: Write + Seek> std::fmt::Debug for RunRecorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunRecorder")
            .field("file", &self.label)
            .field("messages", &self.messages)
            .finish_non_exhaustive()
    }
}

impl RunRecorder<BufWriter<File>> {
    /// Creates (or truncates) an MCAP file.
    ///
    /// # Errors
    /// [`IoError::File`] if it cannot be created, [`IoError::Mcap`] if the header cannot be
    /// written, [`IoError::Config`] for a bad configuration.
    pub fn create(path: impl AsRef<Path>, config: RecorderConfig) -> Result<Self, IoError> {
        let path = path.as_ref();
        Self::new(crate::files::create_buffered(path)?, path, config)
    }
}

impl<W: Write + Seek> RunRecorder<W> {
    /// Records to any seekable writer (e.g. a `Cursor<Vec<u8>>`), naming it `label` in
    /// errors.
    ///
    /// # Errors
    /// As [`RunRecorder::create`].
    pub fn new(out: W, label: impl Into<PathBuf>, config: RecorderConfig) -> Result<Self, IoError> {
        let label = label.into();
        if !(config.sigma.is_finite() && config.sigma > 0.0) {
            return Err(IoError::Config {
                what: "sigma",
                value: config.sigma.to_string(),
                expected: "a finite number > 0",
            });
        }
        let compression = match config.compression {
            McapCompression::None => None,
            McapCompression::Zstd => Some(::mcap::Compression::Zstd),
            McapCompression::Lz4 => Some(::mcap::Compression::Lz4),
        };
        let options = ::mcap::WriteOptions::new()
            .compression(compression)
            .compression_threads(0)
            .profile("")
            .library(concat!("segslam-io/", env!("CARGO_PKG_VERSION")));
        let writer =
            options.create(out).map_err(|source| IoError::Mcap { file: label.clone(), source })?;
        Ok(Self {
            writer,
            label,
            config,
            channels: BTreeMap::new(),
            sequence: 0,
            last_sensor_offset: None,
            messages: 0,
        })
    }

    /// Messages written so far.
    #[must_use]
    pub fn messages(&self) -> u64 {
        self.messages
    }

    fn mcap_err(&self, source: ::mcap::McapError) -> IoError {
        IoError::Mcap { file: self.label.clone(), source }
    }

    fn channel(
        &mut self,
        topic: &'static str,
        schema_name: &'static str,
    ) -> Result<Channel, IoError> {
        if let Some(c) = self.channels.get(topic) {
            return Ok(*c);
        }
        let schema = schema::schema(schema_name).ok_or_else(|| IoError::Unwritable {
            what: format!("MCAP channel {topic}"),
            why: format!("no schema {schema_name}"),
        })?;
        let data = serde_json::to_vec(&schema).map_err(|e| IoError::Unwritable {
            what: format!("schema {schema_name}"),
            why: e.to_string(),
        })?;
        let schema_id = self
            .writer
            .add_schema(schema_name, "jsonschema", &data)
            .map_err(|e| self.mcap_err(e))?;
        let id = self
            .writer
            .add_channel(schema_id, topic, "json", &BTreeMap::new())
            .map_err(|e| self.mcap_err(e))?;
        let c = Channel { id };
        self.channels.insert(topic, c);
        Ok(c)
    }

    fn write(
        &mut self,
        topic: &'static str,
        schema_name: &'static str,
        ns: u64,
        message: &Value,
    ) -> Result<(), IoError> {
        let channel = self.channel(topic, schema_name)?;
        let data = serde_json::to_vec(message).map_err(|e| IoError::Unwritable {
            what: format!("MCAP message on {topic}"),
            why: e.to_string(),
        })?;
        let header = ::mcap::records::MessageHeader {
            channel_id: channel.id,
            sequence: self.sequence,
            log_time: ns,
            publish_time: ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, &data).map_err(|e| self.mcap_err(e))?;
        self.messages += 1;
        Ok(())
    }

    fn transform(&mut self, ns: u64, parent: &str, child: &str, p: &Pose2) -> Result<(), IoError> {
        let [qx, qy, qz, qw] = yaw_to_quaternion(p.theta);
        let msg = json!({
            "timestamp": foxglove_time(ns),
            "parent_frame_id": parent,
            "child_frame_id": child,
            "translation": {"x": p.x, "y": p.y, "z": 0.0},
            "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}
        });
        self.write("/tf", "foxglove.FrameTransform", ns, &msg)
    }

    /// Records a laser scan: `/scan` (and `/segslam/scan`), and `base_link → laser` on `/tf`
    /// when the sensor offset changes.
    ///
    /// # Errors
    /// [`IoError::Unwritable`] for an invalid scan (non-finite angle, pose or limits, a
    /// negative time) or unevenly spaced beams (which `foxglove.LaserScan` cannot hold);
    /// [`IoError::Mcap`] if writing fails.
    pub fn scan(&mut self, scan: &LaserScan) -> Result<(), IoError> {
        scan.validate()
            .map_err(|e| IoError::Unwritable { what: "MCAP scan".into(), why: e.to_string() })?;
        let ns = log_time(scan.timestamp, "scan")?;
        let n = scan.angles.len();
        let (start, end) = (
            scan.angles.first().copied().unwrap_or(0.0),
            scan.angles.last().copied().unwrap_or(0.0),
        );
        if n > 2 {
            let res = (end - start) / (n - 1) as f64;
            if let Some((i, a)) = scan
                .angles
                .iter()
                .enumerate()
                .find(|(i, a)| (*a - (start + *i as f64 * res)).abs() > 1e-9 * (1.0 + a.abs()))
            {
                return Err(IoError::Unwritable {
                    what: "foxglove.LaserScan".into(),
                    why: format!("beams are not evenly spaced (beam {i} at {a} rad)"),
                });
            }
        }
        if self.last_sensor_offset != Some(scan.robot_from_sensor) {
            let (robot, sensor) =
                (self.config.frames.robot.clone(), self.config.frames.sensor.clone());
            self.transform(ns, &robot, &sensor, &scan.robot_from_sensor)?;
            self.last_sensor_offset = Some(scan.robot_from_sensor);
        }
        let shown: Vec<f64> = scan
            .ranges
            .iter()
            .map(|&r| {
                if !r.is_finite() || (self.config.hide_invalid_ranges && !scan.is_valid_range(r)) {
                    0.0
                } else {
                    r
                }
            })
            .collect();
        let msg = json!({
            "timestamp": foxglove_time(ns),
            "frame_id": self.config.frames.sensor,
            "pose": fox_pose(&Pose2::IDENTITY),
            "start_angle": start,
            "end_angle": end,
            "ranges": shown,
            "intensities": []
        });
        self.write("/scan", "foxglove.LaserScan", ns, &msg)?;
        if self.config.exact_channels {
            let ranges: Vec<Value> = scan
                .ranges
                .iter()
                .map(|&r| if r.is_finite() { json!(r) } else { Value::Null })
                .collect();
            let exact = json!({
                "timestamp": scan.timestamp,
                "angles": scan.angles,
                "ranges": ranges,
                "range_min": scan.range_min,
                "range_max": scan.range_max,
                "robot_from_sensor": pose2_json(&scan.robot_from_sensor)
            });
            self.write("/segslam/scan", "segslam.LaserScan", ns, &exact)?;
        }
        Ok(())
    }

    /// Records an odometry message (`/segslam/odometry`; nothing is drawn).
    ///
    /// # Errors
    /// [`IoError::Unwritable`] for a non-finite value or negative time; [`IoError::Mcap`].
    pub fn odometry(&mut self, odometry: &Odometry) -> Result<(), IoError> {
        let ns = log_time(odometry.timestamp, "odometry")?;
        let (kind, p) = match odometry.reading {
            OdometryReading::Pose(p) => ("pose", p),
            OdometryReading::Increment(p) => ("increment", p),
        };
        if !p.is_finite() {
            return Err(IoError::Unwritable {
                what: "MCAP odometry".into(),
                why: format!("pose {p} is not finite"),
            });
        }
        if self.config.exact_channels {
            let msg = json!({"timestamp": odometry.timestamp, "kind": kind, "x": p.x, "y": p.y, "theta": p.theta});
            self.write("/segslam/odometry", "segslam.Odometry", ns, &msg)?;
        }
        Ok(())
    }

    fn pose_estimate(
        &mut self,
        role: &'static str,
        t: f64,
        p: &Pose2,
        cov: Option<&Matrix3<f64>>,
    ) -> Result<u64, IoError> {
        let ns = log_time(t, role)?;
        if !p.is_finite() || cov.is_some_and(|c| c.iter().any(|v| !v.is_finite())) {
            return Err(IoError::Unwritable {
                what: format!("MCAP {role}"),
                why: format!("pose {p} or its covariance is not finite"),
            });
        }
        let world = self.config.frames.world.clone();
        let (topic, exact_topic, child) = if role == "estimate" {
            ("/pose", "/segslam/estimate", self.config.frames.robot.clone())
        } else {
            ("/truth/pose", "/segslam/reference", self.config.frames.reference.clone())
        };
        self.transform(ns, &world, &child, p)?;
        let msg = json!({"timestamp": foxglove_time(ns), "frame_id": world, "pose": fox_pose(p)});
        self.write(topic, "foxglove.PoseInFrame", ns, &msg)?;
        if self.config.exact_channels {
            let c: Value = match cov {
                // Row-major 3x3.
                Some(c) => {
                    json!((0..3).flat_map(|r| (0..3).map(move |k| c[(r, k)])).collect::<Vec<f64>>())
                }
                None => Value::Null,
            };
            let exact = json!({"timestamp": t, "role": role, "frame_id": world, "pose": pose2_json(p), "covariance": c});
            self.write(exact_topic, "segslam.PoseEstimate", ns, &exact)?;
        }
        Ok(ns)
    }

    /// Records the estimated robot pose `world_from_robot` at `t` (s), with its covariance
    /// if known: `/pose`, `map → base_link` on `/tf`, the x-y covariance ellipse on
    /// `/pose/covariance`, and `/segslam/estimate`.
    ///
    /// # Errors
    /// [`IoError::Unwritable`] for a non-finite pose or covariance or a negative time;
    /// [`IoError::Mcap`] if writing fails.
    pub fn estimate(
        &mut self,
        t: f64,
        world_from_robot: &Pose2,
        covariance: Option<&Matrix3<f64>>,
    ) -> Result<(), IoError> {
        let ns = self.pose_estimate("estimate", t, world_from_robot, covariance)?;
        if let Some(c) = covariance {
            let xy = c.fixed_view::<2, 2>(0, 0).into_owned();
            let xy = 0.5 * (xy + xy.transpose());
            let pts = ellipse(world_from_robot.translation(), &xy, self.config.sigma, 48);
            let world = self.config.frames.world.clone();
            let e = entity(
                ns,
                &world,
                "robot_covariance",
                vec![line(1, &pts, 0.02, color(1.0, 0.6, 0.1, 1.0))],
            );
            self.write(
                "/pose/covariance",
                "foxglove.SceneUpdate",
                ns,
                &json!({"deletions": [], "entities": [e]}),
            )?;
        }
        Ok(())
    }

    /// Records a reference (ground-truth) pose: `/truth/pose`, `map → truth` on `/tf`, and
    /// `/segslam/reference`.
    ///
    /// # Errors
    /// As [`RunRecorder::estimate`].
    pub fn reference(&mut self, t: f64, world_from_robot: &Pose2) -> Result<(), IoError> {
        self.pose_estimate("reference", t, world_from_robot, None).map(|_| ())
    }

    /// Records a map snapshot: `/map` (segments and their uncertainty bands; each snapshot
    /// replaces the previous one) and `/segslam/map`.
    ///
    /// # Errors
    /// [`IoError::Unwritable`] for an invalid covariance or negative time; [`IoError::Mcap`].
    pub fn map(&mut self, map: &MapSnapshot) -> Result<(), IoError> {
        let ns = log_time(map.timestamp, "map")?;
        let json_doc = map.to_json()?;
        let world = self.config.frames.world.clone();
        let mut ends = Vec::with_capacity(2 * map.segments.len());
        for s in &map.segments {
            ends.extend(s.segment.endpoints());
        }
        let bands: Vec<Value> = map
            .segments
            .iter()
            .map(|s| {
                line(1, &s.band_polygon(self.config.sigma, 8), 0.01, color(0.3, 0.7, 1.0, 0.8))
            })
            .collect();
        let segments = entity(
            ns,
            &world,
            "map_segments",
            vec![line(2, &ends, 0.05, color(1.0, 1.0, 1.0, 1.0))],
        );
        let bands = entity(ns, &world, "map_bands", bands);
        self.write(
            "/map",
            "foxglove.SceneUpdate",
            ns,
            &json!({"deletions": [], "entities": [segments, bands]}),
        )?;
        if self.config.exact_channels {
            let doc: Value = serde_json::from_str(&json_doc)
                .map_err(|e| IoError::Unwritable { what: "map".into(), why: e.to_string() })?;
            self.write("/segslam/map", "segslam.MapSnapshot", ns, &doc)?;
        }
        Ok(())
    }

    /// Writes the summary and returns the output.
    ///
    /// # Errors
    /// [`IoError::Mcap`] if finishing fails.
    pub fn finish(mut self) -> Result<W, IoError> {
        self.writer.finish().map_err(|e| self.mcap_err(e))?;
        Ok(self.writer.into_inner())
    }
}
