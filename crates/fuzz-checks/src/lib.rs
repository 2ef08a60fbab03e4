//! # segslam-fuzz-checks
//!
//! What the fuzz targets in `fuzz/` check, beyond "no panic": one function per target that
//! feeds arbitrary bytes to a reader (or the extractor) and **panics if a property fails**,
//! so that libFuzzer reports it as a crash. The same functions run on stable Rust over the
//! committed seed corpora and regression inputs (`fuzz/seeds/<target>/`,
//! `fuzz/regressions/<target>/`, in this crate's `tests/seeds.rs`), so a regression is caught
//! by `cargo test --workspace` without nightly.
//!
//! | target | input | property |
//! |---|---|---|
//! | `carmen` | a CARMEN log (plain) | strict and lenient reading; every scan valid; what was read, written by `CarmenWriter` and read again ([`CarmenConfig::exact`]) is the same |
//! | `carmen_gzip` | a CARMEN log, gzipped or not | a gzip stream that decompresses reads like its text; a plain log gzipped reads like itself |
//! | `mcap` | an MCAP file | what was read, recorded by `RunRecorder` and read again is the same |
//! | `rblog` | an rb-log | read, written, read again: equal |
//! | `relations` | a relations file | every value finite, yaw wrapped; written as a relations line and read again: equal |
//! | `tum` | a TUM trajectory | read, written, read again: equal (yaw to 1e-12 rad) |
//! | `world_json` | a world file | parsed, serialised, parsed: the same spec and the same text |
//! | `map_json` | a map snapshot (JSON) | parsed, serialised, parsed: equal |
//! | `config_toml` | a run configuration (TOML) | parsed, serialised, parsed: equal |
//! | `ros2` | a type (the first byte, one of the seven [`segslam_io::ros2::KNOWN_TYPES`]) and a CDR message | a message that decodes, encoded again (little- and big-endian) and decoded, is the same; an error says which field |
//! | `extractor` | bytes made into a laser scan (NaN, ±∞, negative and huge ranges, 0, 1, 361 or 100 000 beams) | every segment finite with a symmetric positive semi-definite covariance; every beam labelled |
//!
//! Round trips apply to values of magnitude up to [`ROUND_TRIP_MAGNITUDE`]: beyond it (near
//! `f64::MAX`) composing two poses may overflow, and a writer refusing such a value
//! ([`IoError::Unwritable`]) is not a failure.

use std::io::{Read, Write};
use std::path::Path;

use flate2::Compression;
use flate2::read::MultiGzDecoder;
use flate2::write::GzEncoder;
use nalgebra::Matrix2;
use segslam_extraction::{BeamLabel, ExtractionConfig, Extractor};
use segslam_geometry::{LaserScan, Pose2, angle_diff};
use segslam_io::IoError;
use segslam_io::carmen::{CarmenConfig, CarmenReader, CarmenRecord, CarmenWriter};
use segslam_io::map::MapSnapshot;
use segslam_io::mcap::{McapReadConfig, McapRun, RecorderConfig, RunRecorder};
use segslam_io::{rblog, relations, tum};
use segslam_pipeline::RunConfig;
use segslam_sim::World;

/// What a check made of its input (the properties held either way).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// The input was read and its properties held.
    Accepted,
    /// The input was refused, with this message.
    Rejected(String),
}

/// A fuzz target: its name (the binary in `fuzz/`) and its check.
pub type Target = (&'static str, fn(&[u8]) -> Outcome);

/// Every target, in the order `cargo xtask fuzz` runs them.
pub const TARGETS: &[Target] = &[
    ("carmen", carmen),
    ("carmen_gzip", carmen_gzip),
    ("mcap", mcap),
    ("rblog", rblog),
    ("relations", relations),
    ("tum", tum),
    ("world_json", world_json),
    ("map_json", map_json),
    ("config_toml", config_toml),
    ("extractor", extractor),
    ("ros2", ros2),
];

/// Values up to this magnitude must survive a write and a read (see the crate docs).
pub const ROUND_TRIP_MAGNITUDE: f64 = 1e12;

/// Largest decompressed size the gzip check compares (bytes); libFuzzer's inputs (4 KiB by
/// default) decompress to at most about 4 MiB.
const MAX_DECOMPRESSED: u64 = 64 << 20;

fn rejected(e: &impl std::fmt::Display) -> Outcome {
    Outcome::Rejected(e.to_string())
}

fn label() -> &'static Path {
    Path::new("fuzz-input")
}

/// True for an input error: a reader may refuse bytes only with one of these.
fn is_input_error(e: &IoError) -> bool {
    matches!(
        e,
        IoError::Parse(_)
            | IoError::Read { .. }
            | IoError::NoData { .. }
            | IoError::Json { .. }
            | IoError::Mcap { .. }
            | IoError::McapMessage { .. }
            | IoError::Invalid { .. }
    )
}

fn assert_input_error(e: &IoError) {
    assert!(is_input_error(e), "not an input error: {e:?}");
    assert!(e.to_string().contains("fuzz-input"), "the error does not name the input: {e}");
}

// ---------------------------------------------------------------------------------------
// CARMEN

/// Records read (in file order) until the end or the first error.
fn read_carmen(bytes: Vec<u8>, config: CarmenConfig) -> (Vec<CarmenRecord>, Option<IoError>) {
    let reader = match CarmenReader::from_reader(std::io::Cursor::new(bytes), label(), config) {
        Ok(r) => r,
        Err(e) => return (Vec::new(), Some(e)),
    };
    let mut reader = reader;
    let mut out = Vec::new();
    loop {
        match reader.next_record() {
            Ok(Some(r)) => out.push(r),
            Ok(None) => return (out, None),
            Err(e) => {
                assert!(matches!(reader.next_record(), Ok(None)), "the reader goes on after {e}");
                return (out, Some(e));
            }
        }
    }
}

fn magnitude(values: &[f64]) -> f64 {
    values.iter().fold(0.0, |m, v| m.max(v.abs()))
}

fn pose_values(p: &Pose2) -> [f64; 3] {
    [p.x, p.y, p.theta]
}

/// The largest magnitude of the numbers a record holds.
fn record_magnitude(r: &CarmenRecord) -> f64 {
    match r {
        CarmenRecord::Odometry(o) => {
            magnitude(&[o.timestamp, o.pose.x, o.pose.y, o.tv, o.rv, o.accel, o.logger_timestamp])
        }
        CarmenRecord::Scan(s) => {
            let mut v = vec![s.scan.timestamp, s.scan.range_max, s.scan.range_min];
            v.extend(pose_values(&s.odometry_pose));
            v.extend(pose_values(&s.scan.robot_from_sensor));
            v.extend(s.scan.angles.iter().copied());
            v.extend(s.scan.ranges.iter().copied().filter(|r| r.is_finite()));
            magnitude(&v)
        }
    }
}

fn write_carmen(records: &[CarmenRecord]) -> Result<Vec<u8>, IoError> {
    let mut w = CarmenWriter::new(Vec::new(), "fuzz-output", Default::default())?;
    for r in records {
        w.record(r)?;
    }
    w.finish()
}

fn close(a: f64, b: f64, scale: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + scale)
}

/// `again` is `first` written and read back: the same records, up to what the format holds.
fn assert_same_carmen(first: &[CarmenRecord], again: &[CarmenRecord]) {
    assert_eq!(first.len(), again.len(), "records lost or made up by the round trip");
    for (a, b) in first.iter().zip(again) {
        match (a, b) {
            (CarmenRecord::Odometry(a), CarmenRecord::Odometry(b)) => {
                let bits = |o: &segslam_io::carmen::OdometryRecord| {
                    [o.timestamp, o.pose.x, o.pose.y, o.pose.theta, o.tv, o.rv, o.accel]
                        .map(f64::to_bits)
                };
                assert_eq!(bits(a), bits(b), "ODOM changed: {a:?} -> {b:?}");
            }
            (CarmenRecord::Scan(a), CarmenRecord::Scan(b)) => {
                let (sa, sb) = (&a.scan, &b.scan);
                assert_eq!(sa.timestamp.to_bits(), sb.timestamp.to_bits());
                assert_eq!(sa.range_max.to_bits(), sb.range_max.to_bits(), "range_max");
                assert_eq!(
                    pose_values(&a.odometry_pose).map(f64::to_bits),
                    pose_values(&b.odometry_pose).map(f64::to_bits),
                    "the odometry pose of a scan"
                );
                assert_eq!(sa.len(), sb.len(), "beam count");
                for (i, (ra, rb)) in sa.ranges.iter().zip(&sb.ranges).enumerate() {
                    // Non-finite ranges are written as the maximum range (no return).
                    let expected = if ra.is_finite() { *ra } else { sa.range_max };
                    assert_eq!(expected.to_bits(), rb.to_bits(), "range {i}: {ra} -> {rb}");
                }
                let scale = record_magnitude(&CarmenRecord::Scan(a.clone()));
                for (i, (aa, ab)) in sa.angles.iter().zip(&sb.angles).enumerate() {
                    assert!(close(*aa, *ab, scale), "angle {i}: {aa} -> {ab}");
                }
                let (pa, pb) = (sa.robot_from_sensor, sb.robot_from_sensor);
                assert!(
                    close(pa.x, pb.x, scale)
                        && close(pa.y, pb.y, scale)
                        && angle_diff(pa.theta, pb.theta).abs() <= 1e-9 * (1.0 + scale),
                    "robot_from_sensor: {pa} -> {pb}"
                );
            }
            _ => panic!("a record changed its type: {a:?} -> {b:?}"),
        }
    }
}

fn check_carmen_records(records: &[CarmenRecord]) {
    for r in records {
        if let CarmenRecord::Scan(s) = r {
            assert!(s.scan.validate().is_ok(), "an invalid scan was read: {s:?}");
        }
        assert!(r.timestamp().is_finite(), "a non-finite timestamp was read");
    }
    let writable: Vec<CarmenRecord> =
        records.iter().filter(|r| record_magnitude(r) <= ROUND_TRIP_MAGNITUDE).cloned().collect();
    let written = match write_carmen(&writable) {
        Ok(w) => w,
        Err(e) => panic!("a record read could not be written: {e}"),
    };
    let (again, err) = read_carmen(written.clone(), CarmenConfig::exact());
    if let Some(e) = err {
        panic!("the written log does not read back: {e}\n{}", String::from_utf8_lossy(&written));
    }
    assert_same_carmen(&writable, &again);
}

/// The CARMEN reader on a plain log, strict and lenient; what it read is written and read
/// again (see the crate docs).
pub fn carmen(data: &[u8]) -> Outcome {
    let lenient = CarmenConfig { skip_malformed_lines: true, ..CarmenConfig::default() };
    let (records, _) = read_carmen(data.to_vec(), lenient);
    check_carmen_records(&records);
    let (records, err) = read_carmen(data.to_vec(), CarmenConfig::default());
    check_carmen_records(&records);
    match err {
        Some(e) => {
            assert_input_error(&e);
            rejected(&e)
        }
        None => Outcome::Accepted,
    }
}

/// The records and the error (as text: the readers name the same input) of reading `bytes`.
fn carmen_outcome(bytes: Vec<u8>) -> (String, Option<String>) {
    let (records, err) = read_carmen(bytes, CarmenConfig::default());
    // Debug text: NaN ranges compare equal to themselves there.
    (format!("{records:?}"), err.map(|e| e.to_string()))
}

/// The CARMEN reader on gzip input: a stream that decompresses reads as its text does, and a
/// plain log gzipped reads as itself.
pub fn carmen_gzip(data: &[u8]) -> Outcome {
    let direct = carmen_outcome(data.to_vec());
    if data.starts_with(&[0x1f, 0x8b]) {
        let mut text = Vec::new();
        let decoded =
            MultiGzDecoder::new(data).take(MAX_DECOMPRESSED).read_to_end(&mut text).is_ok();
        if decoded && (text.len() as u64) < MAX_DECOMPRESSED {
            let plain = carmen_outcome(text);
            assert_eq!(direct, plain, "a gzip stream reads differently from its text");
        }
    } else {
        let mut gz = GzEncoder::new(Vec::new(), Compression::fast());
        let gzipped = gz.write_all(data).and_then(|()| gz.finish());
        let Ok(gzipped) = gzipped else { panic!("gzip into memory failed") };
        let again = carmen_outcome(gzipped);
        assert_eq!(direct, again, "a gzipped log reads differently from the plain one");
    }
    match direct.1 {
        Some(e) => Outcome::Rejected(e),
        None => Outcome::Accepted,
    }
}

// ---------------------------------------------------------------------------------------
// MCAP

/// Records the `segslam.*` content of a run; `None` if the recorder refuses a value (a
/// negative time, unevenly spaced beams), which the reader may accept.
fn record_run(run: &McapRun) -> Option<Vec<u8>> {
    let out = std::io::Cursor::new(Vec::new());
    let mut rec = RunRecorder::new(out, "fuzz-output", RecorderConfig::default()).ok()?;
    for s in &run.scans {
        rec.scan(s).ok()?;
    }
    for o in &run.odometry {
        rec.odometry(o).ok()?;
    }
    for e in &run.estimates {
        rec.estimate(e.stamped.timestamp, &e.stamped.pose, e.covariance.as_ref()).ok()?;
    }
    for r in &run.reference {
        rec.reference(r.stamped.timestamp, &r.stamped.pose).ok()?;
    }
    for m in &run.maps {
        rec.map(m).ok()?;
    }
    Some(rec.finish().ok()?.into_inner())
}

/// The MCAP reader (in memory, so records are limited by the input's size); what it read is
/// recorded and read again.
pub fn mcap(data: &[u8]) -> Outcome {
    let run = match McapRun::from_bytes(data.to_vec(), label(), McapReadConfig::default()) {
        Ok(r) => r,
        Err(e) => {
            assert_input_error(&e);
            return rejected(&e);
        }
    };
    for s in run.scans.iter().chain(run.foxglove_scans.values().flatten()) {
        assert!(s.validate().is_ok(), "an invalid scan was read: {s:?}");
    }
    if let Some(bytes) = record_run(&run) {
        let again = match McapRun::from_bytes(bytes, "fuzz-output", McapReadConfig::default()) {
            Ok(r) => r,
            Err(e) => panic!("a recorded run does not read back: {e}"),
        };
        // Debug text: NaN ranges (null in JSON) compare equal to themselves there.
        assert_eq!(format!("{:?}", run.scans), format!("{:?}", again.scans), "scans");
        assert_eq!(run.odometry, again.odometry, "odometry");
        let stamped = |v: &[segslam_io::mcap::PoseRecord]| {
            v.iter().map(|p| (p.stamped, p.covariance)).collect::<Vec<_>>()
        };
        assert_eq!(stamped(&run.estimates), stamped(&again.estimates), "estimates");
        assert_eq!(stamped(&run.reference), stamped(&again.reference), "reference poses");
        assert_eq!(run.maps, again.maps, "maps");
    }
    Outcome::Accepted
}

// ---------------------------------------------------------------------------------------
// Text formats

/// The rb-log reader: read, written, read again, equal.
pub fn rblog(data: &[u8]) -> Outcome {
    let log = match rblog::read_rblog_from(data, label()) {
        Ok(l) => l,
        Err(e) => {
            assert_input_error(&e);
            return rejected(&e);
        }
    };
    let mut bytes = Vec::new();
    if let Err(e) = rblog::write_rblog_to(&mut bytes, &log) {
        panic!("an rb-log read could not be written: {e}");
    }
    match rblog::read_rblog_from(bytes.as_slice(), label()) {
        Ok(again) => assert_eq!(log, again, "an rb-log changed in a round trip"),
        Err(e) => panic!("a written rb-log does not read back: {e}"),
    }
    Outcome::Accepted
}

/// The relations reader: values finite, yaw wrapped; each relation written as a line and
/// read again is the same.
pub fn relations(data: &[u8]) -> Outcome {
    let rels = match relations::read_relations_from(data, label()) {
        Ok(r) => r,
        Err(e) => {
            assert_input_error(&e);
            return rejected(&e);
        }
    };
    let mut text = String::new();
    for r in &rels {
        assert!(
            r.t1.is_finite() && r.t2.is_finite() && r.delta.is_finite(),
            "a non-finite relation was read: {r:?}"
        );
        assert!(
            r.delta.theta > -std::f64::consts::PI && r.delta.theta <= std::f64::consts::PI,
            "a yaw outside (-pi, pi]: {}",
            r.delta.theta
        );
        let d = r.delta;
        text.push_str(&format!("{:?} {:?} {:?} {:?} 0 0 0 {:?}\n", r.t1, r.t2, d.x, d.y, d.theta));
    }
    match relations::read_relations_from(text.as_bytes(), label()) {
        Ok(again) => assert_eq!(rels, again, "relations changed in a round trip"),
        Err(e) => panic!("written relations do not read back: {e}"),
    }
    Outcome::Accepted
}

/// The TUM reader: read, written, read again, the same (yaw to 1e-12 rad, the rest exactly).
pub fn tum(data: &[u8]) -> Outcome {
    let poses = match tum::read_tum_from(data, label()) {
        Ok(p) => p,
        Err(e) => {
            assert_input_error(&e);
            return rejected(&e);
        }
    };
    let mut bytes = Vec::new();
    if let Err(e) = tum::write_tum_to(&mut bytes, &poses) {
        panic!("a TUM trajectory read could not be written: {e}");
    }
    let again = match tum::read_tum_from(bytes.as_slice(), label()) {
        Ok(p) => p,
        Err(e) => panic!("a written TUM trajectory does not read back: {e}"),
    };
    assert_eq!(poses.len(), again.len());
    for (a, b) in poses.iter().zip(&again) {
        assert_eq!(
            [a.timestamp, a.pose.x, a.pose.y].map(f64::to_bits),
            [b.timestamp, b.pose.x, b.pose.y].map(f64::to_bits),
            "a TUM pose changed: {a:?} -> {b:?}"
        );
        assert!(angle_diff(a.pose.theta, b.pose.theta).abs() <= 1e-12, "yaw: {a:?} -> {b:?}");
    }
    Outcome::Accepted
}

// ---------------------------------------------------------------------------------------
// JSON and TOML documents

/// A world file: parsed, serialised, parsed gives the same spec and the same text.
pub fn world_json(data: &[u8]) -> Outcome {
    let Ok(text) = std::str::from_utf8(data) else {
        return Outcome::Rejected("not UTF-8".into());
    };
    let world = match World::from_json_str(text) {
        Ok(w) => w,
        Err(e) => return rejected(&e),
    };
    let json = world.to_json_string();
    let again = match World::from_json_str(&json) {
        Ok(w) => w,
        Err(e) => panic!("a serialised world does not parse: {e}\n{json}"),
    };
    assert_eq!(world.spec(), again.spec(), "a world changed in a round trip");
    assert_eq!(json, again.to_json_string(), "a world's JSON changed in a round trip");
    Outcome::Accepted
}

/// A map snapshot: parsed, serialised, parsed, equal.
pub fn map_json(data: &[u8]) -> Outcome {
    let Ok(text) = std::str::from_utf8(data) else {
        return Outcome::Rejected("not UTF-8".into());
    };
    let map = match MapSnapshot::from_json(text, label()) {
        Ok(m) => m,
        Err(e) => {
            assert_input_error(&e);
            return rejected(&e);
        }
    };
    let json = match map.to_json() {
        Ok(j) => j,
        Err(e) => panic!("a map read could not be written: {e}"),
    };
    match MapSnapshot::from_json(&json, label()) {
        Ok(again) => assert_eq!(map, again, "a map changed in a round trip"),
        Err(e) => panic!("a written map does not parse: {e}"),
    }
    Outcome::Accepted
}

/// A run configuration: parsed (and validated), serialised, parsed, equal.
pub fn config_toml(data: &[u8]) -> Outcome {
    let Ok(text) = std::str::from_utf8(data) else {
        return Outcome::Rejected("not UTF-8".into());
    };
    let config = match RunConfig::from_toml(text) {
        Ok(c) => c,
        Err(e) => return rejected(&e),
    };
    let toml = match config.to_toml() {
        Ok(t) => t,
        Err(e) => panic!("a configuration read could not be written: {e}"),
    };
    match RunConfig::from_toml(&toml) {
        Ok(again) => assert_eq!(config, again, "a configuration changed in a round trip"),
        Err(e) => panic!("a written configuration does not parse: {e}\n{toml}"),
    }
    Outcome::Accepted
}

// ---------------------------------------------------------------------------------------
// Extraction

/// Bytes as a cursor of small values, zeros after the end.
struct Bytes<'a> {
    data: &'a [u8],
    pos: usize,
}

impl Bytes<'_> {
    fn u8(&mut self) -> u8 {
        let b = self.data.get(self.pos).copied().unwrap_or(0);
        self.pos += 1;
        b
    }

    fn f64(&mut self) -> f64 {
        let mut b = [0u8; 8];
        for x in &mut b {
            *x = self.u8();
        }
        f64::from_le_bytes(b)
    }
}

/// The laser scan a fuzz input describes: a beam count (0, 1, 361, 100 000 or one per
/// remaining byte pair), a layout (180°, a full circle, reversed, duplicated or raw
/// angles), range limits (some invalid), and per beam a wall of a rectangular room, noise,
/// NaN, ±∞, a negative, a huge or a raw value. 100 000 beams repeat the input's beams.
#[must_use]
pub fn scan_from_bytes(data: &[u8]) -> LaserScan {
    let mut b = Bytes { data, pos: 0 };
    let (count, layout, limits) = (b.u8(), b.u8(), b.u8());
    let room = [0.3 + f64::from(b.u8()) / 16.0, 0.3 + f64::from(b.u8()) / 16.0];
    let beams_given = data.len().saturating_sub(b.pos) / 2;
    let n = match count % 8 {
        0 => 0,
        1 => 1,
        2 => 100_000,
        3 => 361,
        _ => beams_given,
    };
    let (range_min, range_max) = match limits % 6 {
        0 => (0.05, 30.0),
        1 => (0.0, 81.91),
        2 => (0.0, 1e300),
        3 => (1.0, 1.0 + 1e-12),
        4 => (f64::from(b.u8()) / 10.0, f64::from(b.u8()) / 5.0), // may be empty
        _ => (b.f64(), b.f64()),                                  // may be NaN, negative
    };
    let (start, inc) = match layout % 5 {
        0 | 4 => (-std::f64::consts::FRAC_PI_2, std::f64::consts::PI / n.max(2) as f64),
        1 => (0.0, 2.0 * std::f64::consts::PI / n.max(1) as f64),
        2 => (std::f64::consts::FRAC_PI_2, -std::f64::consts::PI / n.max(2) as f64),
        _ => (0.0, 0.0), // every beam at the same angle
    };
    let per_beam_start = b.pos;
    let mut angles = Vec::with_capacity(n);
    let mut ranges = Vec::with_capacity(n);
    for i in 0..n {
        if beams_given > 0 {
            b.pos = per_beam_start + 2 * (i % beams_given);
        }
        let (kind, v) = (b.u8(), b.u8());
        let mut angle = start + i as f64 * inc;
        if layout % 5 == 4 && kind & 0x80 != 0 {
            angle = f64::from(v) * 0.1 - 12.0; // out of order, outside [-pi, pi]
        }
        let (c, s) = (angle.cos().abs().max(1e-9), angle.sin().abs().max(1e-9));
        let wall = (room[0] / c).min(room[1] / s);
        let r = match kind % 10 {
            0..=2 => wall,
            3 => wall + (f64::from(v) - 128.0) * 1e-3,
            4 => f64::NAN,
            5 => f64::INFINITY,
            6 => f64::NEG_INFINITY,
            7 => -f64::from(v),
            8 => 1e300 * f64::from(v),
            _ => f64::from_bits(u64::from(v).wrapping_mul(0x0101_0101_0101_0101)),
        };
        angles.push(angle);
        ranges.push(r);
    }
    let robot_from_sensor = Pose2::new(0.1, 0.0, 0.0);
    // Built by hand: a scan with bad limits must reach the extractor too.
    LaserScan { timestamp: 1.0, angles, ranges, range_min, range_max, robot_from_sensor }
}

fn assert_psd(cov: &Matrix2<f64>) {
    let (a, b, c, d) = (cov[(0, 0)], cov[(0, 1)], cov[(1, 0)], cov[(1, 1)]);
    assert!(cov.iter().all(|v| v.is_finite()), "a non-finite covariance: {cov}");
    let scale = a.abs().max(d.abs()).max(f64::MIN_POSITIVE);
    assert!((b - c).abs() <= 1e-12 * scale, "an asymmetric covariance: {cov}");
    assert!(a >= 0.0 && d >= 0.0, "a negative variance: {cov}");
    assert!(a * d - b * c >= -1e-9 * a * d, "a covariance that is not PSD: {cov}");
}

/// The extractor on any scan: segments finite with PSD covariances, every beam labelled.
pub fn extractor(data: &[u8]) -> Outcome {
    let scan = scan_from_bytes(data);
    let n = scan.len();
    let extractor = match Extractor::new(ExtractionConfig::for_beam_count(n)) {
        Ok(e) => e,
        Err(e) => panic!("a preset configuration is invalid: {e}"),
    };
    let out = extractor.extract(&scan);
    let d = &out.diagnostics;
    assert_eq!(d.labels.len(), n, "every beam gets a label");
    assert_eq!(d.num_beams, n);
    for (k, s) in out.segments.iter().enumerate() {
        let f = s.segment.frame();
        assert!(
            f.is_finite() && s.segment.start().is_finite() && s.segment.end().is_finite(),
            "a non-finite segment: {s:?}"
        );
        assert_psd(&s.cov);
        assert!(s.rms_residual.is_finite() && s.rms_residual >= 0.0, "rms: {s:?}");
        assert!(s.first_beam < n && s.last_beam < n, "beam indices: {s:?}");
        assert!(s.num_points >= 2 && s.num_points <= n, "points: {s:?}");
        let labelled = d.labels.iter().filter(|l| **l == BeamLabel::Segment(k)).count();
        assert!(labelled >= s.num_points, "segment {k}: {labelled} beams labelled");
    }
    match &d.malformed {
        Some(e) => Outcome::Rejected(e.to_string()),
        None => Outcome::Accepted,
    }
}

/// The `ros2` target: the first byte chooses one of [`segslam_io::ros2::KNOWN_TYPES`], the
/// rest is decoded as a CDR message of that type.
///
/// # Panics
/// If a decoded message, encoded again in either byte order, decodes to something else, or
/// an error names no field or reason.
pub fn ros2(data: &[u8]) -> Outcome {
    use segslam_io::ros2::{Endianness, KNOWN_TYPES, decode, encode, msgtype};
    let Some((&which, cdr)) = data.split_first() else {
        return Outcome::Rejected("empty input".into());
    };
    let ty = KNOWN_TYPES[usize::from(which) % KNOWN_TYPES.len()];
    let msg = match decode(ty, cdr) {
        Ok(Some(m)) => m,
        Ok(None) => panic!("{ty} is a known type, yet decode gave None"),
        Err(e) => {
            assert!(!e.field.is_empty() && !e.why.is_empty(), "an unclear CDR error: {e:?}");
            return rejected(&e);
        }
    };
    // PoseStamped and PoseWithCovarianceStamped share one message type: decode by its own.
    let own = msgtype(&msg);
    for e in [Endianness::Little, Endianness::Big] {
        let bytes = encode(&msg, e);
        let again = match decode(own, &bytes) {
            Ok(Some(m)) => m,
            other => panic!("a {own} encoded again does not decode: {other:?}"),
        };
        // Debug text: NaN prints the same, where NaN != NaN.
        assert_eq!(format!("{msg:?}"), format!("{again:?}"), "{own} changed in a round trip");
    }
    Outcome::Accepted
}
