//! MCAP output of a run that opens in Foxglove without configuration, and MCAP input.
//!
//! # Output: [`RunRecorder`]
//!
//! Every message is JSON (`message_encoding = "json"`) on a channel whose schema has the
//! `jsonschema` encoding and the Foxglove schema name, so that Foxglove's 3D panel shows it
//! as is. Frames: `map` (world) → `base_link` (robot) → `laser` (sensor), and
//! `map` → `truth` for a reference trajectory (names in [`FrameNames`]).
//!
//! | topic | schema | content |
//! |---|---|---|
//! | `/scan` | `foxglove.LaserScan` | each scan in frame `laser` (invalid readings as 0 unless [`RecorderConfig::hide_invalid_ranges`] is off) |
//! | `/tf` | `foxglove.FrameTransform` | `map → base_link` at each estimate, `base_link → laser` when it changes, `map → truth` at each reference pose |
//! | `/pose` | `foxglove.PoseInFrame` | the estimated robot pose in `map` |
//! | `/pose/covariance` | `foxglove.SceneUpdate` | the ±k σ ellipse of the estimate's x-y covariance |
//! | `/truth/pose` | `foxglove.PoseInFrame` | the reference pose in `map` |
//! | `/map` | `foxglove.SceneUpdate` | map segments (a `LINE_LIST`) and their ±k σ uncertainty bands (`LINE_LOOP`s) |
//! | `/segslam/scan` | `segslam.LaserScan` | the scan, exactly |
//! | `/segslam/odometry` | `segslam.Odometry` | odometry, exactly |
//! | `/segslam/estimate` | `segslam.PoseEstimate` | estimate (and covariance), exactly |
//! | `/segslam/reference` | `segslam.PoseEstimate` | reference pose, exactly |
//! | `/segslam/map` | `segslam.MapSnapshot` | the map (the [`crate::map`] JSON document), exactly |
//!
//! Log times are the data's timestamps in nanoseconds (timestamps must be ≥ 0). The
//! `segslam/*` channels make the file a lossless record of the run (read back by
//! [`McapRun::read`]); the `foxglove.*` channels are for viewing.
//!
//! # Input: [`McapSource`], [`McapRun`]
//!
//! segslam's own channels, and `foxglove.LaserScan` and `foxglove.PoseInFrame` channels in
//! JSON from any producer (ranges taken as evenly spaced from `start_angle` to `end_angle`;
//! the scan's `pose` in its frame becomes `robot_from_sensor`, and `range_min`/`range_max`
//! come from [`McapReadConfig`]). Other channels are counted and skipped.

pub mod schema;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Matrix2, Matrix3, SymmetricEigen, Vector2};
use segslam_eval::StampedPose;
use segslam_geometry::{LaserScan, Odometry, OdometryReading, Pose2};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::IoError;
use crate::map::MapSnapshot;
use crate::tum::{quaternion_to_yaw, yaw_to_quaternion};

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

fn foxglove_time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn fox_pose(p: &Pose2) -> Value {
    let [qx, qy, qz, qw] = yaw_to_quaternion(p.theta);
    json!({
        "position": {"x": p.x, "y": p.y, "z": 0.0},
        "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}
    })
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

fn line(kind: u8, points: &[Vector2<f64>], thickness: f64, c: Value) -> Value {
    let pts: Vec<Value> = points.iter().map(|p| json!({"x": p.x, "y": p.y, "z": 0.0})).collect();
    json!({
        "type": kind,
        "pose": fox_pose(&Pose2::IDENTITY),
        "thickness": thickness,
        "scale_invariant": false,
        "points": pts,
        "color": c,
        "colors": [],
        "indices": []
    })
}

fn entity(ns: u64, frame: &str, id: &str, lines: Vec<Value>) -> Value {
    json!({
        "timestamp": foxglove_time(ns),
        "frame_id": frame,
        "id": id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": false,
        "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
        "lines": lines,
        "triangles": [], "texts": [], "models": []
    })
}

fn pose2_json(p: &Pose2) -> Value {
    json!({"x": p.x, "y": p.y, "theta": p.theta})
}

/// The points of the `k`-σ ellipse of a 2×2 covariance centred at `c`.
fn ellipse(c: Vector2<f64>, cov: &Matrix2<f64>, k: f64, n: usize) -> Vec<Vector2<f64>> {
    let eig = SymmetricEigen::new(*cov);
    let (a, b) = (eig.eigenvalues[0].max(0.0).sqrt(), eig.eigenvalues[1].max(0.0).sqrt());
    let (u, v) = (eig.eigenvectors.column(0).into_owned(), eig.eigenvectors.column(1).into_owned());
    (0..n)
        .map(|i| {
            let t = std::f64::consts::TAU * i as f64 / n as f64;
            c + u * (k * a * t.cos()) + v * (k * b * t.sin())
        })
        .collect()
}

/// The channels of one topic: the id and the schema name.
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

/// How MCAP input is read.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct McapReadConfig {
    /// `range_min` of scans from `foxglove.LaserScan` channels (m).
    pub range_min: f64,
    /// `range_max` of scans from `foxglove.LaserScan` channels (m).
    pub range_max: f64,
    /// Largest record accepted (bytes): a corrupt length cannot make the reader allocate
    /// more.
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
    messages: ::mcap::io::MessageReader<Box<dyn Read + Send>>,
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
        Self::from_reader(BufReader::new(file), path, config)
    }

    /// Reads from any reader, naming it `label` in errors.
    ///
    /// # Errors
    /// [`IoError::Config`] for a bad configuration.
    pub fn from_reader(
        reader: impl Read + Send + 'static,
        label: impl Into<PathBuf>,
        config: McapReadConfig,
    ) -> Result<Self, IoError> {
        config.validate()?;
        let options = ::mcap::sans_io::LinearReaderOptions::default()
            .with_record_length_limit(config.record_length_limit);
        let boxed: Box<dyn Read + Send> = Box::new(reader);
        Ok(Self {
            messages: ::mcap::io::MessageReader::new_with_options(boxed, options),
            label: label.into(),
            config,
            failed: false,
        })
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
            Err(source) => {
                self.failed = true;
                return Some(Err(IoError::Mcap { file: self.label.clone(), source }));
            }
        };
        let item = self.decode(&m);
        if item.is_err() {
            self.failed = true;
        }
        Some(item)
    }
}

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

    /// Reads every message of a source.
    ///
    /// # Errors
    /// As [`McapRun::read`].
    pub fn collect(source: McapSource) -> Result<Self, IoError> {
        let mut run = Self::default();
        for item in source {
            match item? {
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
