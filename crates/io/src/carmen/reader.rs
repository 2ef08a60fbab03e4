//! The streaming CARMEN reader and the whole-log loader.

use std::collections::BTreeMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};

use segslam_eval::StampedPose;
use segslam_geometry::{LaserScan, Odometry, Pose2};
use serde::{Deserialize, Serialize};

use super::{CarmenConfig, CarmenRecord, LaserKind, OdometryRecord, RecordOrder, ScanRecord};
use crate::IoError;
use crate::text::{Fields, LineReader, open_maybe_gzip, wrap_maybe_gzip};

/// At most this many distinct unknown message types are named in [`LogStats::unknown`]; the
/// rest are counted under `"(other)"`, so that the statistics stay small on any input.
const MAX_UNKNOWN_KINDS: usize = 32;

/// What a reader saw, line by line.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LogStats {
    /// Lines read.
    pub lines: u64,
    /// `#` comment lines.
    pub comments: u64,
    /// Blank lines.
    pub blank: u64,
    /// `ODOM` lines.
    pub odometry: u64,
    /// `FLASER` lines.
    pub front_laser: u64,
    /// `RLASER` lines.
    pub rear_laser: u64,
    /// `ROBOTLASER1` lines.
    pub robot_laser: u64,
    /// Skipped lines of other message types, by keyword.
    pub unknown: BTreeMap<String, u64>,
    /// Malformed lines skipped (only with [`CarmenConfig::skip_malformed_lines`]).
    pub malformed: u64,
    /// The first malformed line's error, printed (only with `skip_malformed_lines`).
    pub first_error: Option<String>,
    /// Records whose timestamp is smaller than the previous record's (file order).
    pub backwards_timestamps: u64,
    /// Range readings that are NaN or infinite (a driver's "no return", REP 117): kept in the
    /// scans as they are, invalid beams for the extraction.
    #[serde(default)]
    pub non_finite_ranges: u64,
}

impl LogStats {
    /// Laser lines of any kind.
    #[must_use]
    pub fn scans(&self) -> u64 {
        self.front_laser + self.rear_laser + self.robot_laser
    }

    /// Lines of unknown message types.
    #[must_use]
    pub fn unknown_total(&self) -> u64 {
        self.unknown.values().sum()
    }

    fn count_unknown(&mut self, keyword: &str) {
        if let Some(n) = self.unknown.get_mut(keyword) {
            *n += 1;
        } else if self.unknown.len() < MAX_UNKNOWN_KINDS {
            self.unknown.insert(keyword.to_string(), 1);
        } else {
            *self.unknown.entry("(other)".to_string()).or_insert(0) += 1;
        }
    }
}

/// Streams the records of a CARMEN log in file order, one line at a time: memory stays
/// bounded by the longest line, whatever the size of the log.
///
/// ```no_run
/// use segslam_io::carmen::{CarmenConfig, CarmenReader, CarmenRecord};
/// let mut reader = CarmenReader::open("intel.clf.gz", CarmenConfig::default())?;
/// for record in &mut reader {
///     match record? {
///         CarmenRecord::Scan(s) => println!("{} beams at {}", s.scan.len(), s.scan.timestamp),
///         CarmenRecord::Odometry(o) => println!("odometry {}", o.pose),
///     }
/// }
/// println!("{:?}", reader.stats());
/// # Ok::<(), segslam_io::IoError>(())
/// ```
///
/// The iterator yields `Err` once, for the first malformed line (or read error), and then
/// ends.
pub struct CarmenReader {
    lines: LineReader<Box<dyn BufRead + Send>>,
    file: PathBuf,
    config: CarmenConfig,
    stats: LogStats,
    last_timestamp: f64,
    done: bool,
}

impl std::fmt::Debug for CarmenReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CarmenReader")
            .field("file", &self.file)
            .field("line", &self.lines.line_number())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl CarmenReader {
    /// Opens a log, plain or gzip-compressed (detected by content).
    ///
    /// # Errors
    /// [`IoError::Config`] for a bad configuration, [`IoError::File`] if the file cannot be
    /// opened, [`IoError::Read`] if its first bytes cannot be read.
    pub fn open(path: impl AsRef<Path>, config: CarmenConfig) -> Result<Self, IoError> {
        config.validate()?;
        let path = path.as_ref();
        let input = open_maybe_gzip(path)?;
        Ok(Self::with_input(input, path.to_path_buf(), config))
    }

    /// Reads from any buffered reader (plain or gzip), naming it `label` in errors.
    ///
    /// # Errors
    /// As [`CarmenReader::open`].
    pub fn from_reader<R: BufRead + Send + 'static>(
        reader: R,
        label: impl Into<PathBuf>,
        config: CarmenConfig,
    ) -> Result<Self, IoError> {
        config.validate()?;
        let label = label.into();
        let input = wrap_maybe_gzip(reader, &label)?;
        Ok(Self::with_input(input, label, config))
    }

    fn with_input(input: Box<dyn BufRead + Send>, file: PathBuf, config: CarmenConfig) -> Self {
        let max = config.max_line_bytes;
        Self {
            lines: LineReader::new(input, file.clone(), max),
            file,
            config,
            stats: LogStats::default(),
            last_timestamp: f64::NEG_INFINITY,
            done: false,
        }
    }

    /// What was read so far.
    #[must_use]
    pub fn stats(&self) -> &LogStats {
        &self.stats
    }

    /// The file (or label) being read.
    #[must_use]
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &CarmenConfig {
        &self.config
    }

    /// The next record, `Ok(None)` at the end of the log.
    ///
    /// # Errors
    /// [`IoError::Parse`] for a malformed line (unless skipping them), [`IoError::Read`]
    /// when reading fails (e.g. a truncated gzip stream).
    pub fn next_record(&mut self) -> Result<Option<CarmenRecord>, IoError> {
        if self.done {
            return Ok(None);
        }
        loop {
            let Some(line) = self.lines.next_line() else {
                self.done = true;
                return Ok(None);
            };
            let (number, line) = match line {
                Ok(l) => l,
                Err(e) => {
                    self.done = true;
                    return Err(e);
                }
            };
            self.stats.lines += 1;
            let trimmed = line.trim_start();
            if trimmed.is_empty() {
                self.stats.blank += 1;
                continue;
            }
            if trimmed.starts_with('#') {
                self.stats.comments += 1;
                continue;
            }
            match parse_line(trimmed, &self.file, number, &self.config, &mut self.stats) {
                Ok(Some(record)) => {
                    let t = record.timestamp();
                    if t < self.last_timestamp {
                        self.stats.backwards_timestamps += 1;
                    }
                    self.last_timestamp = t;
                    match &record {
                        CarmenRecord::Odometry(_) => self.stats.odometry += 1,
                        CarmenRecord::Scan(s) => match s.kind {
                            LaserKind::Front => self.stats.front_laser += 1,
                            LaserKind::Rear => self.stats.rear_laser += 1,
                            LaserKind::Robot => self.stats.robot_laser += 1,
                        },
                    }
                    return Ok(Some(record));
                }
                Ok(None) => continue,
                Err(e) if self.config.skip_malformed_lines && matches!(e, IoError::Parse(_)) => {
                    self.stats.malformed += 1;
                    if self.stats.first_error.is_none() {
                        self.stats.first_error = Some(e.to_string());
                    }
                }
                Err(e) => {
                    self.done = true;
                    return Err(e);
                }
            }
        }
    }
}

impl Iterator for CarmenReader {
    type Item = Result<CarmenRecord, IoError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_record().transpose()
    }
}

/// True for a plausible message keyword: ASCII letters, digits and `_`, at most 64 bytes.
fn is_keyword(t: &str) -> bool {
    !t.is_empty() && t.len() <= 64 && t.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_')
}

/// Parses one non-blank, non-comment line: `Ok(None)` for a skipped message type.
pub(crate) fn parse_line(
    line: &str,
    file: &Path,
    number: u64,
    config: &CarmenConfig,
    stats: &mut LogStats,
) -> Result<Option<CarmenRecord>, IoError> {
    let keyword = line.split_ascii_whitespace().next().unwrap_or("");
    let mut f = Fields::new(line, file, number, keyword);
    if !is_keyword(keyword) {
        return Err(f.error(
            "message type",
            "a message keyword (ASCII letters, digits, `_`) such as ODOM or FLASER",
            crate::error::quote(keyword),
        ));
    }
    f.skip();
    match keyword {
        "ODOM" => parse_odom(&mut f, number).map(|o| Some(CarmenRecord::Odometry(o))),
        "FLASER" => parse_flaser(&mut f, number, LaserKind::Front, config, stats).map(Some),
        "RLASER" => parse_flaser(&mut f, number, LaserKind::Rear, config, stats).map(Some),
        "ROBOTLASER1" => parse_robotlaser(&mut f, number, config, stats).map(Some),
        other => {
            stats.count_unknown(other);
            Ok(None)
        }
    }
}

fn pose(f: &mut Fields<'_>, x: &str, y: &str, theta: &str) -> Result<Pose2, IoError> {
    Ok(Pose2::new(f.f64(x)?, f.f64(y)?, f.f64(theta)?))
}

fn parse_odom(f: &mut Fields<'_>, line: u64) -> Result<OdometryRecord, IoError> {
    let pose = pose(f, "x", "y", "theta")?;
    let tv = f.f64("tv")?;
    let rv = f.f64("rv")?;
    let accel = f.f64("accel")?;
    let timestamp = f.f64("ipc_timestamp")?;
    let host = f.token("ipc_hostname", "a host name")?.to_string();
    let logger_timestamp = f.f64("logger_timestamp")?;
    f.end()?;
    Ok(OdometryRecord { timestamp, pose, tv, rv, accel, host, logger_timestamp, line })
}

/// The `n` ranges of a laser line and how many of them are NaN or infinite.
fn ranges(f: &mut Fields<'_>, n: usize) -> Result<(Vec<f64>, u64), IoError> {
    // `n` was checked against the tokens on the line by `Fields::count`.
    let mut r = Vec::with_capacity(n);
    let mut non_finite = 0;
    for i in 1..=n {
        let v = f.range_indexed("r_", i)?;
        non_finite += u64::from(!v.is_finite());
        r.push(v);
    }
    Ok((r, non_finite))
}

/// The laser's place on the robot from the two poses of a laser line, `⊖odometry ⊕ laser`,
/// computed as `Rᵀ(laser − odometry)` so that equal poses (a laser at the robot's origin, as
/// in most logs) give exactly zero, not a rounding residue of 1e-18 m that differs from line
/// to line.
fn mounting(odometry: &Pose2, laser: &Pose2) -> Pose2 {
    let t = odometry.inverse_transform_point(&laser.translation());
    Pose2::new(t.x, t.y, segslam_geometry::wrap_angle(laser.theta - odometry.theta))
}

#[allow(clippy::too_many_arguments)] // reason: the fields of one scan line
fn make_scan(
    f: &Fields<'_>,
    line: u64,
    kind: LaserKind,
    timestamp: f64,
    angles: Vec<f64>,
    ranges: Vec<f64>,
    maximum_range: f64,
    odometry_pose: Pose2,
    laser_pose: Pose2,
    robot_from_sensor: Pose2,
    host: String,
    logger_timestamp: f64,
    config: &CarmenConfig,
) -> Result<CarmenRecord, IoError> {
    let range_max = maximum_range * config.max_range_fraction;
    if range_max.partial_cmp(&config.range_min) != Some(std::cmp::Ordering::Greater) {
        return Err(f.error(
            "maximum_range",
            format!("a maximum range above range_min = {} m", config.range_min),
            maximum_range.to_string(),
        ));
    }
    let scan =
        LaserScan::new(timestamp, angles, ranges, config.range_min, range_max, robot_from_sensor)
            .map_err(|e| f.error("scan", "a valid scan", e.to_string()))?;
    Ok(CarmenRecord::Scan(ScanRecord {
        kind,
        scan,
        odometry_pose,
        laser_pose,
        maximum_range,
        host,
        logger_timestamp,
        line,
    }))
}

/// The fields after the ranges of a FLASER line.
const FLASER_TRAILING: usize = 9;

fn parse_flaser(
    f: &mut Fields<'_>,
    line: u64,
    kind: LaserKind,
    config: &CarmenConfig,
    stats: &mut LogStats,
) -> Result<CarmenRecord, IoError> {
    let n = f.count("num_readings", FLASER_TRAILING)?;
    let (ranges, non_finite) = ranges(f, n)?;
    let laser_pose = pose(f, "x", "y", "theta")?;
    let odometry_pose = pose(f, "odom_x", "odom_y", "odom_theta")?;
    let timestamp = f.f64("ipc_timestamp")?;
    let host = f.token("ipc_hostname", "a host name")?.to_string();
    let logger_timestamp = f.f64("logger_timestamp")?;
    f.end()?;
    let (start, res) = config.flaser_angles.layout(n);
    let angles = (0..n).map(|i| start + i as f64 * res).collect();
    let robot_from_sensor = match (kind, config.front_laser_offset) {
        (LaserKind::Front, Some(offset)) => offset,
        _ => mounting(&odometry_pose, &laser_pose),
    };
    make_scan(
        f,
        line,
        kind,
        timestamp,
        angles,
        ranges,
        config.flaser_max_range,
        odometry_pose,
        laser_pose,
        robot_from_sensor,
        host,
        logger_timestamp,
        config,
    )
    .inspect(|_| stats.non_finite_ranges += non_finite)
}

/// The fields after the remissions of a ROBOTLASER1 line.
const ROBOTLASER_TAIL: usize = 14;

fn parse_robotlaser(
    f: &mut Fields<'_>,
    line: u64,
    config: &CarmenConfig,
    stats: &mut LogStats,
) -> Result<CarmenRecord, IoError> {
    let _laser_type = f.i64("laser_type")?;
    let start_angle = f.f64("start_angle")?;
    let _fov = f.f64("field_of_view")?;
    let resolution = f.f64("angular_resolution")?;
    let maximum_range = f.f64("maximum_range")?;
    let _accuracy = f.f64("accuracy")?;
    let _remission_mode = f.i64("remission_mode")?;
    // After the ranges: num_remissions and the 14 fields of the tail, at least.
    let n = f.count("num_readings", ROBOTLASER_TAIL + 1)?;
    let (ranges, non_finite) = ranges(f, n)?;
    let m = f.count("num_remissions", ROBOTLASER_TAIL)?;
    for i in 1..=m {
        f.f64_indexed("remission_", i)?;
    }
    let laser_pose = pose(f, "laser_pose_x", "laser_pose_y", "laser_pose_theta")?;
    let odometry_pose = pose(f, "robot_pose_x", "robot_pose_y", "robot_pose_theta")?;
    for field in ["laser_tv", "laser_rv", "forward_safety_dist", "side_safety_dist", "turn_axis"] {
        f.f64(field)?;
    }
    let timestamp = f.f64("ipc_timestamp")?;
    let host = f.token("ipc_hostname", "a host name")?.to_string();
    let logger_timestamp = f.f64("logger_timestamp")?;
    f.end()?;
    let angles = (0..n).map(|i| start_angle + i as f64 * resolution).collect();
    let robot_from_sensor = mounting(&odometry_pose, &laser_pose);
    make_scan(
        f,
        line,
        LaserKind::Robot,
        timestamp,
        angles,
        ranges,
        maximum_range,
        odometry_pose,
        laser_pose,
        robot_from_sensor,
        host,
        logger_timestamp,
        config,
    )
    .inspect(|_| stats.non_finite_ranges += non_finite)
}

/// A whole CARMEN log in memory, in the configured [`RecordOrder`] (by default a stable sort
/// by `ipc_timestamp`).
#[derive(Debug, Clone, PartialEq)]
pub struct CarmenLog {
    /// The file it was read from.
    pub file: PathBuf,
    /// The records (ODOM and laser lines).
    pub records: Vec<CarmenRecord>,
    /// What the reader saw.
    pub stats: LogStats,
    /// The configuration it was read with.
    pub config: CarmenConfig,
    /// Where and why reading stopped before the end of the file (only from
    /// [`CarmenLog::load_partial`]): the records before it are kept.
    pub truncated: Option<Truncation>,
}

/// Where a log was cut: a bad record or a read error (a gzip stream cut short) in the middle
/// of a file, with every record before it kept.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truncation {
    /// The line of the bad record or of the failed read (1-based).
    pub line: u64,
    /// The error, printed (it names the file, the line, the field and what was expected).
    pub error: String,
}

impl std::fmt::Display for Truncation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "stopped reading at line {}: {}", self.line, self.error)
    }
}

impl CarmenLog {
    /// Reads and sorts a whole log.
    ///
    /// # Errors
    /// As [`CarmenReader`]; [`IoError::NoData`] if the log holds no ODOM or laser message
    /// (an empty file, or a file of comments and unknown messages).
    pub fn load(path: impl AsRef<Path>, config: CarmenConfig) -> Result<Self, IoError> {
        Self::from_carmen_reader(CarmenReader::open(path, config)?)
    }

    /// Reads and sorts a whole log from a reader.
    ///
    /// # Errors
    /// As [`CarmenLog::load`].
    pub fn from_carmen_reader(reader: CarmenReader) -> Result<Self, IoError> {
        Self::read_all(reader, true)
    }

    /// Reads and sorts a log up to its first bad record or read error (a log cut short when
    /// a robot lost power, a gzip stream cut mid-way, a corrupt line), keeping every record
    /// before it and saying where and why in [`CarmenLog::truncated`].
    ///
    /// # Errors
    /// As [`CarmenLog::load`] when the error comes before the first record (nothing to
    /// keep), and for errors opening the file.
    pub fn load_partial(path: impl AsRef<Path>, config: CarmenConfig) -> Result<Self, IoError> {
        Self::from_carmen_reader_partial(CarmenReader::open(path, config)?)
    }

    /// [`CarmenLog::load_partial`] from a reader.
    ///
    /// # Errors
    /// As [`CarmenLog::load_partial`].
    pub fn from_carmen_reader_partial(reader: CarmenReader) -> Result<Self, IoError> {
        Self::read_all(reader, false)
    }

    fn read_all(mut reader: CarmenReader, strict: bool) -> Result<Self, IoError> {
        let mut records = Vec::new();
        let mut truncated = None;
        loop {
            match reader.next_record() {
                Ok(Some(r)) => records.push(r),
                Ok(None) => break,
                Err(e) if strict || records.is_empty() => return Err(e),
                Err(e) => {
                    let line = e.line().unwrap_or(reader.lines.line_number());
                    truncated = Some(Truncation { line, error: e.to_string() });
                    break;
                }
            }
        }
        if records.is_empty() {
            return Err(IoError::NoData {
                file: reader.file().to_path_buf(),
                what: format!(
                    "no ODOM, FLASER, RLASER or ROBOTLASER1 message in {} lines \
                     ({} comments, {} of unknown types)",
                    reader.stats.lines,
                    reader.stats.comments,
                    reader.stats.unknown_total()
                ),
            });
        }
        if reader.config.order == RecordOrder::Timestamp {
            // `sort_by` is stable: equal timestamps keep their file order.
            records.sort_by(|a, b| a.timestamp().total_cmp(&b.timestamp()));
        }
        Ok(Self {
            file: reader.file().to_path_buf(),
            records,
            stats: reader.stats,
            config: reader.config,
            truncated,
        })
    }

    /// The laser records, in log order.
    pub fn scans(&self) -> impl Iterator<Item = &ScanRecord> + '_ {
        self.records.iter().filter_map(|r| match r {
            CarmenRecord::Scan(s) => Some(s),
            CarmenRecord::Odometry(_) => None,
        })
    }

    /// The `ODOM` records, in log order.
    pub fn odometry_records(&self) -> impl Iterator<Item = &OdometryRecord> + '_ {
        self.records.iter().filter_map(|r| match r {
            CarmenRecord::Odometry(o) => Some(o),
            CarmenRecord::Scan(_) => None,
        })
    }

    /// Number of laser records.
    #[must_use]
    pub fn num_scans(&self) -> usize {
        self.scans().count()
    }

    /// Number of `ODOM` records.
    #[must_use]
    pub fn num_odometry(&self) -> usize {
        self.odometry_records().count()
    }

    /// The odometry of the log as shared messages: the `ODOM` lines if there are any,
    /// otherwise the odometry embedded in the laser lines (mit-csail, fr-clinic).
    #[must_use]
    pub fn odometry(&self) -> Vec<Odometry> {
        if self.num_odometry() > 0 {
            self.odometry_records().map(OdometryRecord::odometry).collect()
        } else {
            self.scans().map(ScanRecord::odometry).collect()
        }
    }

    /// Dead reckoning: the raw odometry pose embedded in each laser line, at the scan's
    /// timestamp (the trajectory to evaluate against the relations files).
    #[must_use]
    pub fn dead_reckoning(&self) -> Vec<StampedPose> {
        self.scans().map(|s| StampedPose::new(s.scan.timestamp, s.odometry_pose)).collect()
    }

    /// The first and last timestamp of the laser records (`None` without scans).
    #[must_use]
    pub fn scan_time_span(&self) -> Option<(f64, f64)> {
        span(self.scans().map(|s| s.scan.timestamp))
    }

    /// The first and last timestamp of all records.
    #[must_use]
    pub fn time_span(&self) -> Option<(f64, f64)> {
        span(self.records.iter().map(CarmenRecord::timestamp))
    }

    /// The largest range reading of all scans (m), e.g. to find a log's no-return value.
    #[must_use]
    pub fn max_reading(&self) -> Option<f64> {
        self.scans().flat_map(|s| s.scan.ranges.iter().copied()).reduce(f64::max)
    }
}

fn span(ts: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    ts.fold(None, |acc, t| match acc {
        None => Some((t, t)),
        Some((a, b)) => Some((a.min(t), b.max(t))),
    })
}
