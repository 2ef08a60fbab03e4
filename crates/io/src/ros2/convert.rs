//! CARMEN logs to ROS 2 bags and back, so that every dataset of the project runs as a bag.
//!
//! CARMEN → bag ([`carmen_to_bag`]): the front-laser scans (`FLASER`, `ROBOTLASER1`) on
//! `/scan` (`sensor_msgs/msg/LaserScan`, frame `laser`), the rear laser's (`RLASER`) on
//! `/scan_rear` (frame `laser_rear`), the odometry on `/odom` (`nav_msgs/msg/Odometry`,
//! `odom -> base_link`) from the `ODOM` lines or, for logs without them, from the pose each
//! laser line carries, and the lasers' mountings on `/tf_static` (`base_link -> laser`). Every
//! stamp is the record's `ipc_timestamp` ([`Time::from_seconds`]: to the nanosecond, exact for
//! CARMEN's microseconds), and so is its bag time.
//!
//! What a bag cannot hold exactly: `LaserScan` keeps ranges and angles as `float32`. Ranges
//! read back through their shortest decimal digits ([`super::log`]), so CARMEN's ranges (at
//! most seven significant digits) come back bit for bit; the beam angles of a CARMEN layout
//! (`−fov/2 + i·res` in `f64`) come back within `float32` precision (about 1e-7 rad), and so
//! does `range_max` (0.99 × the maximum: 81.0117 for intel's 81.83).
//! Orientations pass through quaternions (a few 1e-16 rad). A bag has one mounting per
//! laser (the first scan's), where CARMEN derives one per line (`odometry⁻¹ ⊕ laser`,
//! which differs from line to line by rounding: 1e-18 m on intel).
//!
//! Bag → CARMEN ([`bag_to_carmen`]): `ODOM` lines from the odometry and a `ROBOTLASER1` line
//! per scan (which keeps the beam angles and the mounting, unlike `FLASER`), the robot's
//! odometry pose at the scan interpolated between the odometry messages around it.

use std::path::Path;

use segslam_geometry::{LaserScan, OdometryReading, Pose2};

use super::log::{EXACT_SCAN_LAYOUTS, ExactLayout, Ros2Log};
use super::msgs::{
    Header, LaserScanMsg, OdometryMsg, Ros2Message, Time, Transform3, TransformStampedMsg,
};
use super::writer::Ros2BagWriter;
use crate::IoError;
use crate::carmen::{CarmenLog, CarmenRecord, CarmenWriter, CarmenWriterConfig, LaserKind};
use crate::tum::yaw_to_quaternion;

/// What a conversion wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Conversion {
    /// Scans written.
    pub scans: usize,
    /// Odometry messages (or `ODOM` lines) written.
    pub odometry: usize,
    /// Static transforms written.
    pub static_transforms: usize,
    /// What was assumed, in words.
    pub notes: Vec<String>,
}

pub(crate) fn transform3(p: &Pose2) -> Transform3 {
    Transform3 { translation: [p.x, p.y, 0.0], rotation: yaw_to_quaternion(p.theta) }
}

fn stamp(t: f64, what: &str, line: u64) -> Result<Time, IoError> {
    Time::from_seconds(t).ok_or_else(|| IoError::Unwritable {
        what: format!("{what} of line {line}"),
        why: format!("timestamp {t} s is not a ROS 2 stamp (finite, 32-bit seconds)"),
    })
}

/// Mountings equal to 1 nm and 1 nrad (CARMEN's `odometry⁻¹ ⊕ laser` of each line differs
/// from line to line by rounding).
fn same_mount(a: &Pose2, b: &Pose2) -> bool {
    (a.x - b.x).abs() <= 1e-9
        && (a.y - b.y).abs() <= 1e-9
        && segslam_geometry::wrap_angle(a.theta - b.theta).abs() <= 1e-9
}

pub(crate) fn bag_ns(t: Time) -> u64 {
    u64::try_from(t.nanos()).unwrap_or(0)
}

/// The exact layout of a scan whose beams are `angle_min + i · increment` bit for bit
/// (CARMEN's layouts are), if there is such an increment near `(last − first)/(n − 1)`.
fn exact_layout(scan: &LaserScan) -> Option<ExactLayout> {
    let a = &scan.angles;
    let (first, last) = (*a.first()?, *a.last()?);
    let n = a.len();
    let mut guesses = vec![if n > 1 { (last - first) / (n - 1) as f64 } else { 0.0 }];
    if n > 1 {
        guesses.push(a[1] - a[0]);
    }
    for g in guesses.clone() {
        let (mut up, mut down) = (g, g);
        for _ in 0..4 {
            up = up.next_up();
            down = down.next_down();
            guesses.extend([up, down]);
        }
    }
    let increment = guesses.into_iter().find(|inc| {
        a.iter().enumerate().all(|(i, x)| (first + i as f64 * inc).to_bits() == x.to_bits())
    })?;
    Some(ExactLayout {
        beams: n,
        angle_min: first,
        angle_increment: increment,
        range_min: scan.range_min,
        range_max: scan.range_max,
    })
}

/// A scan as a `LaserScan` message in `frame`.
///
/// # Errors
/// [`IoError::Unwritable`] for a scan whose beams are not evenly spaced.
pub(crate) fn scan_msg(
    scan: &LaserScan,
    stamp: Time,
    frame: &str,
) -> Result<LaserScanMsg, IoError> {
    let n = scan.angles.len();
    let (first, last) = (scan.angles.first().copied(), scan.angles.last().copied());
    let (min, max) = (first.unwrap_or(0.0), last.unwrap_or(0.0));
    let increment = if n > 1 { (max - min) / (n - 1) as f64 } else { 0.0 };
    let uneven = scan
        .angles
        .iter()
        .enumerate()
        .any(|(i, a)| (a - (min + i as f64 * increment)).abs() > 1e-9);
    if uneven {
        return Err(IoError::Unwritable {
            what: format!("scan at {} s", scan.timestamp),
            why: "its beams are not evenly spaced (a LaserScan has one increment)".into(),
        });
    }
    Ok(LaserScanMsg {
        header: Header { stamp, frame_id: frame.into() },
        angle_min: min as f32,
        angle_max: max as f32,
        angle_increment: increment as f32,
        time_increment: 0.0,
        scan_time: 0.0,
        range_min: scan.range_min as f32,
        range_max: scan.range_max as f32,
        ranges: scan.ranges.iter().map(|r| *r as f32).collect(),
        intensities: Vec::new(),
    })
}

pub(crate) fn odometry_msg(stamp: Time, pose: &Pose2) -> Ros2Message {
    Ros2Message::Odometry(Box::new(OdometryMsg {
        header: Header { stamp, frame_id: "odom".into() },
        child_frame_id: "base_link".into(),
        pose: transform3(pose),
        pose_covariance: [0.0; 36],
        linear: [0.0; 3],
        angular: [0.0; 3],
        twist_covariance: [0.0; 36],
    }))
}

/// Writes a CARMEN log as a ROS 2 bag folder `dir` (which must not exist).
///
/// # Errors
/// [`IoError::Unwritable`] for a timestamp that is not a ROS 2 stamp or a scan with uneven
/// beams; [`IoError::Bag`], [`IoError::File`], [`IoError::Mcap`] if the bag cannot be written.
pub fn carmen_to_bag(log: &CarmenLog, dir: impl AsRef<Path>) -> Result<Conversion, IoError> {
    let mut bag = Ros2BagWriter::create(dir)?;
    let mut notes = Vec::new();
    // The exact f64 layouts of each laser's scans, in the channel metadata.
    for (topic, rear) in [("/scan", false), ("/scan_rear", true)] {
        let mut layouts: Vec<ExactLayout> = Vec::new();
        for s in log.scans().filter(|s| (s.kind == LaserKind::Rear) == rear) {
            if let Some(l) = exact_layout(&s.scan)
                && !layouts.contains(&l)
            {
                layouts.push(l);
            }
        }
        if !layouts.is_empty() {
            let text = serde_json::to_string(&layouts).map_err(|e| IoError::Unwritable {
                what: format!("the scan layouts of {topic}"),
                why: e.to_string(),
            })?;
            bag.set_topic_metadata(topic, EXACT_SCAN_LAYOUTS, &text)?;
        }
    }
    let odom_lines = log.num_odometry() > 0;
    notes.push(if odom_lines {
        "odometry from the ODOM lines".to_string()
    } else {
        "odometry from the poses of the laser lines (the log has no ODOM lines)".to_string()
    });
    // The mountings: one per laser, from its first scan; later scans that differ are counted.
    // (frame, first mounting, scans that differ, largest difference in m and in rad)
    let mut mounts: Vec<(&'static str, Pose2, usize, f64, f64)> = Vec::new();
    let mut out = Conversion { scans: 0, odometry: 0, static_transforms: 0, notes: Vec::new() };
    let mut wrote_statics = false;
    for record in &log.records {
        match record {
            CarmenRecord::Odometry(o) if odom_lines => {
                let t = stamp(o.timestamp, "ODOM", o.line)?;
                bag.write("/odom", &odometry_msg(t, &o.pose), bag_ns(t))?;
                out.odometry += 1;
            }
            CarmenRecord::Odometry(_) => {}
            CarmenRecord::Scan(s) => {
                let t = stamp(s.scan.timestamp, s.kind.keyword(), s.line)?;
                let (topic, frame) = match s.kind {
                    LaserKind::Rear => ("/scan_rear", "laser_rear"),
                    LaserKind::Front | LaserKind::Robot => ("/scan", "laser"),
                };
                let here = s.scan.robot_from_sensor;
                match mounts.iter_mut().find(|m| m.0 == frame) {
                    Some(m) if !same_mount(&m.1, &here) => {
                        m.2 += 1;
                        m.3 = m.3.max((m.1.translation() - here.translation()).norm());
                        m.4 = m.4.max(segslam_geometry::angle_diff(m.1.theta, here.theta).abs());
                    }
                    Some(_) => {}
                    None => {
                        mounts.push((frame, here, 0, 0.0, 0.0));
                        wrote_statics = false;
                    }
                }
                if !wrote_statics {
                    let transforms = mounts
                        .iter()
                        .map(|(child, p, ..)| TransformStampedMsg {
                            header: Header { stamp: t, frame_id: "base_link".into() },
                            child_frame_id: (*child).into(),
                            transform: transform3(p),
                        })
                        .collect();
                    bag.write("/tf_static", &Ros2Message::Tf(transforms), bag_ns(t))?;
                    out.static_transforms = mounts.len();
                    wrote_statics = true;
                }
                if !odom_lines {
                    bag.write("/odom", &odometry_msg(t, &s.odometry_pose), bag_ns(t))?;
                    out.odometry += 1;
                }
                let msg = scan_msg(&s.scan, t, frame).map_err(|e| match e {
                    IoError::Unwritable { why, .. } => IoError::Unwritable {
                        what: format!("{} line {}", s.kind.keyword(), s.line),
                        why,
                    },
                    other => other,
                })?;
                bag.write(topic, &Ros2Message::LaserScan(msg), bag_ns(t))?;
                out.scans += 1;
            }
        }
    }
    for (frame, p, differ, metres, radians) in &mounts {
        notes.push(format!("base_link -> {frame} on /tf_static: {p}"));
        if *differ > 0 {
            notes.push(format!(
                "{differ} scans of {frame} had another mounting than the first, by up to \
                 {metres:.1e} m and {radians:.1e} rad (a bag has one static transform): the \
                 first kept"
            ));
        }
    }
    bag.finish()?;
    out.notes = notes;
    Ok(out)
}

/// The odometry pose at `t`, linearly interpolated between the messages around it (the
/// nearest one outside their span); `None` without odometry.
fn odometry_at(log: &Ros2Log, t: f64) -> Option<Pose2> {
    let pose = |i: usize| match log.odometry[i].reading {
        OdometryReading::Pose(p) => Some(p),
        _ => None,
    };
    let after = log.odometry.partition_point(|o| o.timestamp < t);
    if after == 0 {
        return pose(0);
    }
    if after == log.odometry.len() {
        return pose(after - 1);
    }
    let (a, b) = (&log.odometry[after - 1], &log.odometry[after]);
    let (pa, pb) = (pose(after - 1)?, pose(after)?);
    let span = b.timestamp - a.timestamp;
    if span <= 0.0 {
        return Some(pb);
    }
    Some(pa.interpolate(&pb, (t - a.timestamp) / span))
}

/// Writes a bag read as a laser log as a CARMEN log at `path` (gzipped if it ends in `.gz`):
/// `ODOM` lines and one `ROBOTLASER1` line per scan, in time order.
///
/// # Errors
/// [`IoError::Unwritable`] for a scan with uneven beams or a non-finite value,
/// [`IoError::File`] if writing fails.
pub fn bag_to_carmen(log: &Ros2Log, path: impl AsRef<Path>) -> Result<Conversion, IoError> {
    let mut w = CarmenWriter::create(path, CarmenWriterConfig::default())?;
    w.header()?;
    let mut out =
        Conversion { scans: 0, odometry: 0, static_transforms: 0, notes: log.notes.clone() };
    let (mut i, mut j) = (0, 0);
    while i < log.odometry.len() || j < log.scans.len() {
        let odom_next = match (log.odometry.get(i), log.scans.get(j)) {
            (Some(o), Some(s)) => o.timestamp <= s.timestamp,
            (Some(_), None) => true,
            _ => false,
        };
        if odom_next {
            let o = &log.odometry[i];
            if let OdometryReading::Pose(p) = o.reading {
                w.odometry(o.timestamp, &p)?;
                out.odometry += 1;
            }
            i += 1;
        } else {
            let s = &log.scans[j];
            let robot = odometry_at(log, s.timestamp).unwrap_or(Pose2::IDENTITY);
            w.robot_laser(s, &robot)?;
            out.scans += 1;
            j += 1;
        }
    }
    if log.odometry.is_empty() {
        out.notes.push("no odometry: the laser lines carry the origin as the robot pose".into());
    }
    w.finish()?;
    Ok(out)
}
