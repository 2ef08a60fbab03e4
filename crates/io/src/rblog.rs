//! rb-logs: a plain text range-bearing SLAM log of point landmarks, used to run segslam and
//! other SLAM systems on identical data.
//!
//! One record a line, whitespace-separated, `#` starts a comment line:
//!
//! ```text
//! NOISE odo_sx odo_sy odo_sphi range_s bearing_s   # standard deviations used to simulate (m, rad)
//! LANDMARK id x y                                   # true landmark positions (header)
//! STEP k                                            # a new time step k (0-based)
//! ODOM dx dy dphi                                   # odometry increment, robot frame, since step k-1
//! OBS id range bearing                              # one landmark observation at step k (id = true id)
//! TRUTH x y phi                                     # true robot pose at step k (world)
//! ```
//!
//! The robot starts at `(0, 0, 0)`, known exactly, before step 0; `ODOM` at step `k` is the
//! increment from the pose at step `k − 1` (or the start) to the pose at step `k`, and the
//! `OBS` lines of step `k` are taken at that pose. Bearings lie in `(−π, π]`,
//! counter-clockwise from the robot's x axis; observation ids are the true landmark ids.
//!
//! The reader is strict: `NOISE` (at most once) and `LANDMARK` lines belong to the header
//! (before the first `STEP`); steps are numbered `0, 1, 2, …` without gaps; each step holds at
//! most one `ODOM` and one `TRUTH`; `OBS`, `ODOM` and `TRUTH` need a `STEP` before them; every
//! number is finite, standard deviations are non-negative, ranges positive and bearings
//! within `[−π, π]`; landmark ids are unique. Any violation is an [`IoError::Parse`] naming the
//! line, the record, the field and what was expected. The writer writes numbers in shortest
//! round-trip form, so a log reads back bit for bit.
//!
//! ```
//! use segslam_io::rblog::{RbLog, RbObservation, RbStep, read_rblog_from, write_rblog_to};
//! use segslam_geometry::Pose2;
//!
//! let text = "STEP 0\nODOM 0.1 0 0\nOBS 3 2.5 0.25\nTRUTH 0.1 0 0\n";
//! let log = read_rblog_from(text.as_bytes(), "mem.rblog".as_ref())?;
//! assert_eq!(log.steps.len(), 1);
//! assert_eq!(log.steps[0].observations[0], RbObservation { id: 3, range: 2.5, bearing: 0.25 });
//! let mut bytes = Vec::new();
//! write_rblog_to(&mut bytes, &log)?;
//! assert_eq!(read_rblog_from(bytes.as_slice(), "again.rblog".as_ref())?, log);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::HashSet;
use std::f64::consts::PI;
use std::io::{BufRead, Write};
use std::path::Path;

use nalgebra::Vector2;
use segslam_geometry::Pose2;
use serde::{Deserialize, Serialize};

use crate::IoError;
use crate::error::quote;
use crate::text::{Fields, for_each_data_line, open_maybe_gzip};

/// Longest rb-log line accepted (bytes).
const MAX_LINE: usize = 4096;

/// The standard deviations a log was simulated with (`NOISE` line).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RbNoise {
    /// Odometry increment noise `(σ_dx, σ_dy, σ_dφ)` (m, m, rad), additive per step.
    pub odometry: [f64; 3],
    /// Range noise `σ_r` (m).
    pub range: f64,
    /// Bearing noise `σ_b` (rad).
    pub bearing: f64,
}

/// One observation of a landmark (`OBS` line), in the robot frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RbObservation {
    /// The true landmark id.
    pub id: u64,
    /// Range (m), positive.
    pub range: f64,
    /// Bearing (rad) in `(−π, π]`, counter-clockwise from the robot's x axis.
    pub bearing: f64,
}

/// One time step (`STEP` and the lines after it).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RbStep {
    /// The odometry increment since the previous step (robot frame at the previous step), if
    /// the step has an `ODOM` line.
    pub odometry: Option<Pose2>,
    /// The observations taken at this step, in file order.
    pub observations: Vec<RbObservation>,
    /// The true robot pose in the world, if the step has a `TRUTH` line.
    pub truth: Option<Pose2>,
}

/// A whole rb-log: header and steps (step `k` is `steps[k]`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RbLog {
    /// The simulation noise, if the log has a `NOISE` line.
    pub noise: Option<RbNoise>,
    /// The true landmarks `(id, position)`, in file order.
    pub landmarks: Vec<(u64, Vector2<f64>)>,
    /// The steps, in order.
    pub steps: Vec<RbStep>,
}

impl RbLog {
    /// The number of observations over all steps.
    #[must_use]
    pub fn num_observations(&self) -> usize {
        self.steps.iter().map(|s| s.observations.len()).sum()
    }

    /// The number of distinct landmark ids observed.
    #[must_use]
    pub fn num_observed_landmarks(&self) -> usize {
        let ids: HashSet<u64> =
            self.steps.iter().flat_map(|s| s.observations.iter().map(|o| o.id)).collect();
        ids.len()
    }
}

/// Reads an rb-log (plain or gzip).
///
/// # Errors
/// [`IoError::File`]/[`IoError::Read`] for I/O, [`IoError::Parse`] naming the line, record
/// and field of a malformed line, [`IoError::NoData`] for a log without steps.
pub fn read_rblog(path: impl AsRef<Path>) -> Result<RbLog, IoError> {
    let path = path.as_ref();
    read_rblog_from(open_maybe_gzip(path)?, path)
}

/// Reads an rb-log from a reader, naming it `label` in errors.
///
/// # Errors
/// As [`read_rblog`].
pub fn read_rblog_from(reader: impl BufRead, label: &Path) -> Result<RbLog, IoError> {
    let mut log = RbLog::default();
    parse(reader, label, &mut log)?;
    if log.steps.is_empty() {
        return Err(IoError::NoData { file: label.to_path_buf(), what: "no STEP lines".into() });
    }
    Ok(log)
}

/// Reads an rb-log as far as it is whole: a bad line or a read error (a gzip stream cut
/// short) after the first complete step ends the log there, with the steps before the one
/// in progress kept and where and why it stopped. Errors in the header (`NOISE`,
/// `LANDMARK`) and logs without a complete step stay errors.
///
/// # Errors
/// As [`read_rblog`], for a header that does not read or a log without a complete step.
pub fn read_rblog_partial(
    path: impl AsRef<Path>,
) -> Result<(RbLog, Option<crate::carmen::Truncation>), IoError> {
    let path = path.as_ref();
    read_rblog_partial_from(open_maybe_gzip(path)?, path)
}

/// [`read_rblog_partial`] from a reader, naming it `label` in errors.
///
/// # Errors
/// As [`read_rblog_partial`].
pub fn read_rblog_partial_from(
    reader: impl BufRead,
    label: &Path,
) -> Result<(RbLog, Option<crate::carmen::Truncation>), IoError> {
    let mut log = RbLog::default();
    let truncation = match parse(reader, label, &mut log) {
        Ok(()) => None,
        // The step in progress at the damage may lack lines: it goes too.
        Err(e) if log.steps.len() > 1 => {
            log.steps.pop();
            Some(crate::carmen::Truncation { line: e.line().unwrap_or(0), error: e.to_string() })
        }
        Err(e) => return Err(e),
    };
    if log.steps.is_empty() {
        return Err(IoError::NoData { file: label.to_path_buf(), what: "no STEP lines".into() });
    }
    Ok((log, truncation))
}

/// Reads the lines of an rb-log into `log`, stopping at the first bad one.
fn parse(reader: impl BufRead, label: &Path, log: &mut RbLog) -> Result<(), IoError> {
    let mut landmark_ids = HashSet::new();
    for_each_data_line(reader, label, MAX_LINE, |line, n| {
        let keyword = line.split_ascii_whitespace().next().unwrap_or_default();
        let mut f = Fields::new(line, label, n, keyword);
        f.skip();
        let in_header = log.steps.is_empty();
        let need_step = |f: &Fields<'_>| {
            if in_header {
                Err(f.error(
                    "keyword",
                    "a STEP line before it",
                    format!("{keyword} before any STEP"),
                ))
            } else {
                Ok(())
            }
        };
        match keyword {
            "NOISE" => {
                if !in_header {
                    return Err(f.error(
                        "keyword",
                        "NOISE in the header (before the first STEP)",
                        "NOISE after a STEP".into(),
                    ));
                }
                if log.noise.is_some() {
                    return Err(f.error(
                        "keyword",
                        "at most one NOISE line",
                        "a second NOISE line".into(),
                    ));
                }
                let mut sd = [0.0; 5];
                for (v, name) in
                    sd.iter_mut().zip(["odo_sx", "odo_sy", "odo_sphi", "range_s", "bearing_s"])
                {
                    *v = non_negative(&mut f, name)?;
                }
                f.end()?;
                log.noise =
                    Some(RbNoise { odometry: [sd[0], sd[1], sd[2]], range: sd[3], bearing: sd[4] });
            }
            "LANDMARK" => {
                if !in_header {
                    return Err(f.error(
                        "keyword",
                        "LANDMARK in the header (before the first STEP)",
                        "LANDMARK after a STEP".into(),
                    ));
                }
                let id = id(&mut f)?;
                let (x, y) = (f.f64("x")?, f.f64("y")?);
                f.end()?;
                if !landmark_ids.insert(id) {
                    return Err(f.error(
                        "id",
                        "a landmark id not used before",
                        format!("{id} again"),
                    ));
                }
                log.landmarks.push((id, Vector2::new(x, y)));
            }
            "STEP" => {
                let t = f.token("k", "the step number")?;
                let expected = log.steps.len();
                match t.parse::<usize>() {
                    Ok(k) if k == expected => {}
                    _ => {
                        return Err(f.error(
                            "k",
                            format!("{expected} (steps are numbered 0, 1, 2, … without gaps)"),
                            quote(t),
                        ));
                    }
                }
                f.end()?;
                log.steps.push(RbStep::default());
            }
            "ODOM" => {
                need_step(&f)?;
                let u = Pose2::new(f.f64("dx")?, f.f64("dy")?, f.f64("dphi")?);
                f.end()?;
                let step = log
                    .steps
                    .last_mut()
                    .ok_or_else(|| f.error("keyword", "a STEP line before it", "none".into()))?;
                if step.odometry.is_some() {
                    return Err(f.error(
                        "keyword",
                        "at most one ODOM line per step",
                        "a second ODOM line".into(),
                    ));
                }
                step.odometry = Some(u);
            }
            "OBS" => {
                need_step(&f)?;
                let id = id(&mut f)?;
                let range = f.f64("range")?;
                if range <= 0.0 {
                    return Err(f.error("range", "a positive range (m)", format!("{range}")));
                }
                let bearing = f.f64("bearing")?;
                if bearing.abs() > PI {
                    return Err(f.error(
                        "bearing",
                        "a bearing in (-pi, pi] (rad)",
                        format!("{bearing}"),
                    ));
                }
                f.end()?;
                let step = log
                    .steps
                    .last_mut()
                    .ok_or_else(|| f.error("keyword", "a STEP line before it", "none".into()))?;
                step.observations.push(RbObservation { id, range, bearing });
            }
            "TRUTH" => {
                need_step(&f)?;
                let x = Pose2::new(f.f64("x")?, f.f64("y")?, f.f64("phi")?);
                f.end()?;
                let step = log
                    .steps
                    .last_mut()
                    .ok_or_else(|| f.error("keyword", "a STEP line before it", "none".into()))?;
                if step.truth.is_some() {
                    return Err(f.error(
                        "keyword",
                        "at most one TRUTH line per step",
                        "a second TRUTH line".into(),
                    ));
                }
                step.truth = Some(x);
            }
            other => {
                return Err(f.error(
                    "keyword",
                    "one of NOISE, LANDMARK, STEP, ODOM, OBS, TRUTH",
                    quote(other),
                ));
            }
        }
        Ok(())
    })
}

/// A landmark id: a non-negative integer.
fn id(f: &mut Fields<'_>) -> Result<u64, IoError> {
    let t = f.token("id", "a landmark id (a non-negative integer)")?;
    t.parse::<u64>().map_err(|_| f.error("id", "a landmark id (a non-negative integer)", quote(t)))
}

/// A finite, non-negative number.
fn non_negative(f: &mut Fields<'_>, field: &str) -> Result<f64, IoError> {
    let v = f.f64(field)?;
    if v < 0.0 {
        return Err(f.error(field, "a non-negative standard deviation", format!("{v}")));
    }
    Ok(v)
}

/// Writes an rb-log to `path`.
///
/// # Errors
/// [`IoError::File`] if the file cannot be written, [`IoError::Unwritable`] for a value the
/// reader would reject (non-finite numbers, a non-positive range, a bearing outside
/// `[−π, π]`, a negative standard deviation).
pub fn write_rblog(path: impl AsRef<Path>, log: &RbLog) -> Result<(), IoError> {
    let path = path.as_ref();
    check_writable(log)?;
    crate::files::write_with(path, |w| write_lines(w, log))
}

/// Writes an rb-log to any writer: a `#` header comment, `NOISE`, the `LANDMARK` lines, then
/// per step `STEP`, `ODOM`, the `OBS` lines and `TRUTH`.
///
/// # Errors
/// As [`write_rblog`]; nothing is written if a value is unwritable.
pub fn write_rblog_to(mut w: impl Write, log: &RbLog) -> Result<(), IoError> {
    check_writable(log)?;
    write_lines(&mut w, log).map_err(|source| IoError::File {
        file: "<writer>".into(),
        action: "write",
        source,
    })
}

fn write_lines(w: &mut impl Write, log: &RbLog) -> std::io::Result<()> {
    writeln!(
        w,
        "# rb-log (segslam): NOISE, LANDMARK id x y, then STEP k / ODOM / OBS id range bearing / TRUTH"
    )?;
    if let Some(n) = &log.noise {
        let [a, b, c] = n.odometry;
        writeln!(w, "NOISE {a:?} {b:?} {c:?} {:?} {:?}", n.range, n.bearing)?;
    }
    for (id, p) in &log.landmarks {
        writeln!(w, "LANDMARK {id} {:?} {:?}", p.x, p.y)?;
    }
    for (k, s) in log.steps.iter().enumerate() {
        writeln!(w, "STEP {k}")?;
        if let Some(u) = &s.odometry {
            writeln!(w, "ODOM {:?} {:?} {:?}", u.x, u.y, u.theta)?;
        }
        for o in &s.observations {
            writeln!(w, "OBS {} {:?} {:?}", o.id, o.range, o.bearing)?;
        }
        if let Some(x) = &s.truth {
            writeln!(w, "TRUTH {:?} {:?} {:?}", x.x, x.y, x.theta)?;
        }
    }
    Ok(())
}

/// Checks every value against what the reader accepts.
fn check_writable(log: &RbLog) -> Result<(), IoError> {
    let bad = |what: String, why: String| Err(IoError::Unwritable { what, why });
    if let Some(n) = &log.noise {
        let all = [n.odometry[0], n.odometry[1], n.odometry[2], n.range, n.bearing];
        if !all.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return bad("rb-log NOISE".into(), format!("not finite and non-negative: {n:?}"));
        }
    }
    let mut ids = HashSet::new();
    for (id, p) in &log.landmarks {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return bad(format!("rb-log LANDMARK {id}"), format!("not finite: {p:?}"));
        }
        if !ids.insert(*id) {
            return bad(format!("rb-log LANDMARK {id}"), "duplicate landmark id".into());
        }
    }
    for (k, s) in log.steps.iter().enumerate() {
        if let Some(u) = s.odometry.filter(|u| !u.is_finite()) {
            return bad(format!("rb-log step {k} ODOM"), format!("not finite: {u}"));
        }
        if let Some(x) = s.truth.filter(|x| !x.is_finite()) {
            return bad(format!("rb-log step {k} TRUTH"), format!("not finite: {x}"));
        }
        for o in &s.observations {
            if !(o.range.is_finite()
                && o.range > 0.0
                && o.bearing.is_finite()
                && o.bearing.abs() <= PI)
            {
                return bad(
                    format!("rb-log step {k} OBS {}", o.id),
                    format!(
                        "range must be finite and positive, bearing in [-pi, pi]: range {}, bearing {}",
                        o.range, o.bearing
                    ),
                );
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(s: &str) -> Result<RbLog, IoError> {
        read_rblog_from(s.as_bytes(), Path::new("t.rblog"))
    }

    fn sample() -> RbLog {
        RbLog {
            noise: Some(RbNoise { odometry: [0.01, 0.005, 0.002], range: 0.05, bearing: 0.01 }),
            landmarks: vec![(0, Vector2::new(1.5, -2.0)), (7, Vector2::new(1e-17, 3.25))],
            steps: vec![
                RbStep {
                    odometry: Some(Pose2::new(0.1, 0.0, 0.01)),
                    observations: vec![
                        RbObservation { id: 0, range: 2.5, bearing: -0.9272952180016122 },
                        RbObservation { id: 7, range: 3.0000000000000004, bearing: PI },
                    ],
                    truth: Some(Pose2::new(0.1, 1e-300, -PI + 1e-15)),
                },
                RbStep { odometry: None, observations: vec![], truth: None },
                RbStep {
                    odometry: Some(Pose2::new(-0.3, 0.2, -1.0 / 3.0)),
                    observations: vec![],
                    truth: Some(Pose2::new(0.0, 0.0, 0.0)),
                },
            ],
        }
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let log = sample();
        let mut bytes = Vec::new();
        write_rblog_to(&mut bytes, &log).expect("writable");
        let back = read(std::str::from_utf8(&bytes).expect("utf8")).expect("reads back");
        assert_eq!(back, log);
        let bits = |l: &RbLog| {
            l.steps
                .iter()
                .flat_map(|s| {
                    s.observations.iter().flat_map(|o| [o.range.to_bits(), o.bearing.to_bits()])
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&back), bits(&log));
        // Written twice: the same bytes.
        let mut again = Vec::new();
        write_rblog_to(&mut again, &back).expect("writable");
        assert_eq!(again, bytes);
        assert_eq!(back.num_observations(), 2);
        assert_eq!(back.num_observed_landmarks(), 2);
    }

    #[test]
    fn a_file_round_trips_too() {
        let dir = std::env::temp_dir().join(format!("segslam-rblog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("a.rblog");
        write_rblog(&path, &sample()).expect("written");
        assert_eq!(read_rblog(&path).expect("read"), sample());
        let missing = read_rblog(dir.join("missing.rblog")).unwrap_err();
        assert!(matches!(missing, IoError::File { .. }), "{missing}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn comments_blank_lines_and_crlf_are_accepted() {
        let log =
            read("# a comment\r\n\r\nSTEP 0\r\n  # indented comment\nOBS 1 2 0.5\n").expect("ok");
        assert_eq!(log.steps[0].observations.len(), 1);
        assert_eq!(log.steps[0].odometry, None);
    }

    /// Asserts that `text` fails on `line` in `field`, with `needle` in the message.
    fn fails(text: &str, line: u64, field: &str, needle: &str) {
        let e = read(text).expect_err(text);
        assert_eq!(e.line(), Some(line), "{e}");
        assert_eq!(e.field(), Some(field), "{e}");
        let msg = e.to_string();
        assert!(msg.contains(needle), "`{msg}` lacks `{needle}`");
        assert!(msg.contains("t.rblog:"), "{msg}");
    }

    #[test]
    fn malformed_input_is_reported_with_line_and_reason() {
        fails("STEP 0\nOBS 1 2 nan\n", 2, "bearing", "not NaN");
        fails("STEP 0\nOBS 1 inf 0\n", 2, "range", "not NaN or infinity");
        fails("STEP 0\nOBS x 2 0\n", 2, "id", "landmark id");
        fails("STEP 0\nOBS -1 2 0\n", 2, "id", "landmark id");
        fails("STEP 0\nOBS 1 2\n", 2, "bearing", "end of line");
        fails("STEP 0\nOBS 1 2 0 9\n", 2, "token 5", "end of line after 4 tokens");
        fails("STEP 0\nOBS 1 0 0\n", 2, "range", "positive range");
        fails("STEP 0\nOBS 1 2 3.5\n", 2, "bearing", "(-pi, pi]");
        fails("OBS 1 2 0\n", 1, "keyword", "OBS before any STEP");
        fails("# c\nODOM 1 2 0\n", 2, "keyword", "ODOM before any STEP");
        fails("TRUTH 1 2 0\n", 1, "keyword", "TRUTH before any STEP");
        fails("STEP 0\nFOO 1\n", 2, "keyword", "\"FOO\"");
        fails("STEP 1\n", 1, "k", "0 (steps are numbered");
        fails("STEP 0\nSTEP 2\n", 2, "k", "1 (steps");
        fails("STEP 0\nSTEP zero\n", 2, "k", "\"zero\"");
        fails("STEP 0\nODOM 1 0 0\nODOM 1 0 0\n", 3, "keyword", "at most one ODOM");
        fails("STEP 0\nTRUTH 1 0 0\nTRUTH 1 0 0\n", 3, "keyword", "at most one TRUTH");
        fails("NOISE 1 1 1 1\n", 1, "bearing_s", "end of line");
        fails("NOISE 1 1 -1 1 1\n", 1, "odo_sphi", "non-negative");
        fails("NOISE 1 1 1 1 1\nNOISE 1 1 1 1 1\n", 2, "keyword", "at most one NOISE");
        fails("STEP 0\nNOISE 1 1 1 1 1\n", 2, "keyword", "NOISE after a STEP");
        fails("LANDMARK 1 0 0\nLANDMARK 1 2 2\n", 2, "id", "1 again");
        fails("STEP 0\nLANDMARK 1 0 0\n", 2, "keyword", "LANDMARK after a STEP");
        fails("LANDMARK 1 0 nan\n", 1, "y", "finite");
        fails("STEP 0\nOBS 1 2\x00 0\n", 2, "text", "byte 0x00");
        assert!(matches!(read("# only a comment\nLANDMARK 1 0 0\n"), Err(IoError::NoData { .. })));
        assert!(matches!(read(""), Err(IoError::NoData { .. })));
    }

    #[test]
    fn unwritable_values_are_refused_before_writing() {
        let mut log = sample();
        log.steps[0].observations[0].range = -1.0;
        let mut out = Vec::new();
        assert!(matches!(write_rblog_to(&mut out, &log), Err(IoError::Unwritable { .. })));
        assert!(out.is_empty());
        let mut log = sample();
        log.steps[2].truth = Some(Pose2::new(f64::NAN, 0.0, 0.0));
        assert!(matches!(write_rblog_to(Vec::new(), &log), Err(IoError::Unwritable { .. })));
        let mut log = sample();
        log.landmarks.push((0, Vector2::zeros()));
        assert!(matches!(write_rblog_to(Vec::new(), &log), Err(IoError::Unwritable { .. })));
    }
}
