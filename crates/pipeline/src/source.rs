//! Sources of timed scans and odometry: CARMEN logs and MCAP runs (read by `segslam-io`),
//! simulated logs (in memory, from `segslam-sim`), and logs with synthetic odometry
//! (Belgioioso).
//!
//! A [`Source`] is a stream of [`SourceEvent`]s in time order, with a [`SourceInfo`] that
//! says what it holds. Scans carry what the source knows beyond the sensor data: a reference
//! pose (simulated truth, or the corrected poses of a SLAM output) and, for simulated logs,
//! the true wall behind every beam ([`SourceScan::beam_labels`]), from which the loop labels
//! each observation so that pairings can be checked.
//!
//! A source may also hand out **ready-made observations** instead of laser beams
//! ([`SourceScan::observations`]): the rb-logs of range-bearing point landmarks
//! ([`Source::rblog`]) do, so that they run through the same SLAM loop as laser logs, with
//! no extraction.

use segslam_estimators::RangeBearing;
use segslam_eval::{StampedPose, TimeIndex};
use segslam_geometry::{LaserScan, Observation, Odometry, OdometryReading, Pose2, angle_diff};
use segslam_io::carmen::{CarmenLog, CarmenRecord};
use segslam_io::rblog::RbLog;
use segslam_io::synth::SyntheticOdometry;
use segslam_sim::{SimulatedLog, World};
use serde::{Deserialize, Serialize};

use crate::PipelineError;

/// A scan as a source hands it out.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceScan {
    /// The scan (sensor frame, `robot_from_sensor` set).
    pub scan: LaserScan,
    /// The reference pose `world_from_robot` at the scan, when the source knows it
    /// ([`SourceInfo::reference`] says what it is).
    pub reference: Option<Pose2>,
    /// For each beam, the identity of the true wall line it hit (simulated logs: colinear
    /// wall pieces share one identity, see [`line_labels`]).
    pub beam_labels: Option<Vec<Option<u64>>>,
    /// Observations already made (robot frame), used instead of extracting segments from
    /// `scan`, which then has no beams (rb-logs); their [`Observation::id`] is the true
    /// identity of what they see, when the source knows it.
    pub observations: Option<Vec<Observation>>,
}

impl SourceScan {
    /// A scan of laser beams, with nothing else known about it.
    #[must_use]
    pub fn laser(scan: LaserScan) -> Self {
        Self { scan, reference: None, beam_labels: None, observations: None }
    }
}

/// One message of a source.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceEvent {
    /// An odometry reading.
    Odometry(Odometry),
    /// A laser scan.
    Scan(SourceScan),
}

impl SourceEvent {
    /// The message's timestamp (s).
    #[must_use]
    pub fn timestamp(&self) -> f64 {
        match self {
            Self::Odometry(o) => o.timestamp,
            Self::Scan(s) => s.scan.timestamp,
        }
    }
}

/// Where a source's odometry comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OdometryOrigin {
    /// Odometry messages of their own (CARMEN `ODOM` lines, MCAP odometry), interpolated at
    /// the scan timestamps.
    Messages,
    /// The odometry pose embedded in each laser line (FLASER, ROBOTLASER1).
    Embedded,
    /// The simulator's odometry messages.
    Simulated,
    /// Odometry synthesised from corrected poses with seeded noise (Belgioioso).
    Synthetic,
    /// None: the robot is taken to stand still.
    None,
}

/// What a source's reference poses are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceKind {
    /// Ground truth (simulation).
    GroundTruth,
    /// The poses of another SLAM solution (Belgioioso's corrected log): a reference, not
    /// the truth.
    CorrectedPoses,
}

/// Which odometry of a CARMEN log to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CarmenOdometry {
    /// `ODOM` lines when the log has any and its scans' timestamps never go back, otherwise
    /// the poses embedded in the laser lines (a scan whose timestamp is wrong would take the
    /// wheels' pose of another instant; its embedded pose is its own).
    #[default]
    Auto,
    /// The `ODOM` lines, interpolated at the scan timestamps.
    OdomLines,
    /// The poses embedded in the laser lines.
    Embedded,
}

/// What a source holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SourceInfo {
    /// Its name (dataset, world or file stem).
    pub name: String,
    /// What kind of source it is (`carmen`, `mcap`, `simulator`, `synthetic-odometry`,
    /// `rb-log`, `events`).
    pub kind: String,
    /// Number of scans, when known in advance.
    pub num_scans: Option<usize>,
    /// First and last scan timestamps (s), when known in advance.
    pub scan_time_span: Option<(f64, f64)>,
    /// Where the odometry comes from.
    pub odometry: OdometryOrigin,
    /// What the scans' reference poses are, if they have any.
    pub reference: Option<ReferenceKind>,
    /// Whether scans carry the truth of what they see: beam labels (the true wall behind each
    /// beam) or ready-made observations with their true identities.
    pub beam_labels: bool,
    /// Where and why the input was cut before its end (a log read up to a bad record or a
    /// gzip stream cut short): the source holds what came before.
    #[serde(default)]
    pub truncated: Option<String>,
}

impl SourceInfo {
    /// The duration covered by the scans (s), 0 when unknown.
    #[must_use]
    pub fn log_duration(&self) -> f64 {
        self.scan_time_span.map_or(0.0, |(a, b)| (b - a).max(0.0))
    }
}

type Events = Box<dyn Iterator<Item = Result<SourceEvent, PipelineError>> + Send>;

/// A stream of timed scans and odometry (see the module docs).
pub struct Source {
    info: SourceInfo,
    events: Events,
}

impl std::fmt::Debug for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Source").field("info", &self.info).finish_non_exhaustive()
    }
}

impl Iterator for Source {
    type Item = Result<SourceEvent, PipelineError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.events.next()
    }
}

fn span(ts: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    ts.fold(None, |acc, t| match acc {
        None => Some((t, t)),
        Some((a, b)) => Some((a.min(t), b.max(t))),
    })
}

impl Source {
    /// What the source holds.
    #[must_use]
    pub fn info(&self) -> &SourceInfo {
        &self.info
    }

    /// A source over events already in memory (in time order).
    #[must_use]
    pub fn from_events(info: SourceInfo, events: Vec<SourceEvent>) -> Self {
        Self { info, events: Box::new(events.into_iter().map(Ok)) }
    }

    /// A CARMEN log in the order its reader kept (by time, or the file's for a log whose
    /// timestamps go back, as intel's), named `name`.
    ///
    /// # Errors
    /// [`PipelineError::Source`] when `odometry` asks for `ODOM` lines and the log has none,
    /// or the log has no scans.
    pub fn carmen(
        log: CarmenLog,
        name: impl Into<String>,
        odometry: CarmenOdometry,
    ) -> Result<Self, PipelineError> {
        let name = name.into();
        let has_lines = log.num_odometry() > 0;
        let stamps = || log.scans().map(|s| s.scan.timestamp);
        let monotonic = stamps().zip(stamps().skip(1)).all(|(a, b)| b >= a);
        let origin = match (odometry, has_lines) {
            (CarmenOdometry::Auto, true) if monotonic => OdometryOrigin::Messages,
            (CarmenOdometry::OdomLines, true) => OdometryOrigin::Messages,
            (CarmenOdometry::OdomLines, false) => {
                return Err(PipelineError::Source {
                    source_name: name,
                    why: format!(
                        "{} has no ODOM lines; use the odometry embedded in the laser lines",
                        log.file.display()
                    ),
                });
            }
            (CarmenOdometry::Auto | CarmenOdometry::Embedded, _) => OdometryOrigin::Embedded,
        };
        let num_scans = log.num_scans();
        if num_scans == 0 {
            return Err(PipelineError::Source {
                source_name: name,
                why: format!("{} has no laser scans", log.file.display()),
            });
        }
        let truncated = log.truncated.as_ref().map(ToString::to_string);
        let info = SourceInfo {
            name,
            kind: "carmen".into(),
            num_scans: Some(num_scans),
            scan_time_span: log.scan_time_span(),
            odometry: origin,
            reference: None,
            beam_labels: false,
            truncated,
        };
        let embedded = origin == OdometryOrigin::Embedded;
        let events = log.records.into_iter().flat_map(move |r| {
            let mut out = Vec::with_capacity(2);
            match r {
                CarmenRecord::Odometry(o) if !embedded => {
                    out.push(Ok(SourceEvent::Odometry(o.odometry())));
                }
                CarmenRecord::Odometry(_) => {}
                CarmenRecord::Scan(s) => {
                    if embedded {
                        out.push(Ok(SourceEvent::Odometry(s.odometry())));
                    }
                    out.push(Ok(SourceEvent::Scan(SourceScan::laser(s.scan))));
                }
            }
            out
        });
        Ok(Self { info, events: Box::new(events) })
    }

    /// A simulated log (in memory), named after its world: the simulator's odometry
    /// messages, the scans with their true poses as references and their beams labelled
    /// with the true wall lines.
    #[must_use]
    pub fn simulated(log: SimulatedLog) -> Self {
        let lines = line_labels(&log.world);
        let info = SourceInfo {
            name: log.world.name().to_string(),
            kind: "simulator".into(),
            num_scans: Some(log.scans.len()),
            scan_time_span: span(log.scans.iter().map(|s| s.scan.timestamp)),
            odometry: OdometryOrigin::Simulated,
            reference: Some(ReferenceKind::GroundTruth),
            beam_labels: true,
            truncated: None,
        };
        // Odometry messages and scans merged by time; a scan's odometry message (same
        // timestamp) goes first.
        let mut events: Vec<(f64, u8, SourceEvent)> =
            log.odometry.into_iter().map(|o| (o.timestamp, 0, SourceEvent::Odometry(o))).collect();
        events.extend(log.scans.into_iter().map(|s| {
            let labels = s.hits.iter().map(|h| h.and_then(|i| lines.get(i).copied())).collect();
            (
                s.scan.timestamp,
                1,
                SourceEvent::Scan(SourceScan {
                    scan: s.scan,
                    reference: Some(s.world_from_robot),
                    beam_labels: Some(labels),
                    observations: None,
                }),
            )
        }));
        events.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        Self::from_events(info, events.into_iter().map(|(_, _, e)| e).collect())
    }

    /// Scans with synthetic odometry ([`segslam_io::synth`], Belgioioso): each scan's noisy
    /// odometry pose as an odometry message at its timestamp, and its corrected pose as the
    /// reference.
    #[must_use]
    pub fn synthetic(run: SyntheticOdometry, name: impl Into<String>) -> Self {
        let info = SourceInfo {
            name: name.into(),
            kind: "synthetic-odometry".into(),
            num_scans: Some(run.steps.len()),
            scan_time_span: span(run.steps.iter().map(|s| s.scan.timestamp)),
            odometry: OdometryOrigin::Synthetic,
            reference: Some(ReferenceKind::CorrectedPoses),
            beam_labels: false,
            truncated: None,
        };
        let events = run.steps.into_iter().flat_map(|s| {
            [
                Ok(SourceEvent::Odometry(Odometry {
                    timestamp: s.scan.timestamp,
                    reading: OdometryReading::Pose(s.odometry_pose),
                })),
                Ok(SourceEvent::Scan(SourceScan {
                    reference: Some(s.reference),
                    ..SourceScan::laser(s.scan)
                })),
            ]
        });
        Self { info, events: Box::new(events) }
    }

    /// An MCAP run ([`segslam_io::mcap::McapRun`]): its scans (the exact channel, or the first
    /// `foxglove.LaserScan` topic), its odometry, and its reference poses (`/segslam/reference`)
    /// matched to the scans by timestamp (within 1 µs).
    ///
    /// # Errors
    /// [`PipelineError::Source`] for a run without scans; [`PipelineError::Eval`] for a
    /// non-finite reference pose.
    pub fn mcap(
        run: segslam_io::mcap::McapRun,
        name: impl Into<String>,
    ) -> Result<Self, PipelineError> {
        let name = name.into();
        let scans = run.any_scans().to_vec();
        if scans.is_empty() {
            return Err(PipelineError::Source {
                source_name: name,
                why: "the MCAP file has no laser scans (segslam.LaserScan or foxglove.LaserScan)"
                    .into(),
            });
        }
        let has_odometry = !run.odometry.is_empty();
        let reference: Vec<StampedPose> = run.reference.iter().map(|p| p.stamped).collect();
        let truncated = run.truncated.clone();
        let info = SourceInfo {
            name,
            kind: "mcap".into(),
            num_scans: Some(scans.len()),
            scan_time_span: span(scans.iter().map(|s| s.timestamp)),
            odometry: if has_odometry { OdometryOrigin::Messages } else { OdometryOrigin::None },
            reference: None,
            beam_labels: false,
            truncated,
        };
        let mut events: Vec<(f64, u8, SourceEvent)> =
            run.odometry.into_iter().map(|o| (o.timestamp, 0, SourceEvent::Odometry(o))).collect();
        events.extend(
            scans
                .into_iter()
                .map(|scan| (scan.timestamp, 1, SourceEvent::Scan(SourceScan::laser(scan)))),
        );
        events.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let source = Self::from_events(info, events.into_iter().map(|(_, _, e)| e).collect());
        if reference.is_empty() {
            Ok(source)
        } else {
            source.with_reference(&reference, 1e-6, ReferenceKind::GroundTruth)
        }
    }

    /// A ROS 2 bag read as a laser log ([`segslam_io::ros2::Ros2Log`]): its scans (each with
    /// the laser's mounting from `/tf_static`), its odometry poses (from an `Odometry` topic or
    /// TF) and its reference poses interpolated at each scan's stamp between the two around
    /// it (in gaps of at most 0.5 s; [`Source::with_interpolated_reference`]), all in time
    /// order; at equal stamps, scans and odometry in the order the bag recorded them (a
    /// converted CARMEN log: the log's order).
    ///
    /// # Errors
    /// [`PipelineError::Source`] for a log without scans; [`PipelineError::Eval`] for a
    /// non-finite reference pose.
    pub fn ros2(
        log: segslam_io::ros2::Ros2Log,
        name: impl Into<String>,
    ) -> Result<Self, PipelineError> {
        let name = name.into();
        if log.scans.is_empty() {
            return Err(PipelineError::Source {
                source_name: name,
                why: "the bag has no laser scans".into(),
            });
        }
        let info = SourceInfo {
            name,
            kind: "ros2".into(),
            num_scans: Some(log.scans.len()),
            scan_time_span: span(log.scans.iter().map(|s| s.timestamp)),
            odometry: if log.odometry.is_empty() {
                OdometryOrigin::None
            } else {
                OdometryOrigin::Messages
            },
            reference: None,
            beam_labels: false,
            truncated: None,
        };
        // By stamp; at equal stamps in the order of the bag (as recorded).
        let mut events: Vec<(f64, usize, SourceEvent)> = log
            .odometry
            .into_iter()
            .zip(log.odometry_sequence)
            .map(|(o, at)| (o.timestamp, at, SourceEvent::Odometry(o)))
            .collect();
        events.extend(
            log.scans
                .into_iter()
                .zip(log.scan_sequence)
                .map(|(scan, at)| (scan.timestamp, at, SourceEvent::Scan(SourceScan::laser(scan)))),
        );
        events.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let source = Self::from_events(info, events.into_iter().map(|(_, _, e)| e).collect());
        if log.reference.is_empty() {
            Ok(source)
        } else {
            source.with_interpolated_reference(&log.reference, 0.5, ReferenceKind::GroundTruth)
        }
    }

    /// An rb-log of range-bearing point landmarks ([`segslam_io::rblog`]) as ready-made
    /// observations: its readings turned into point observations by the sensor of its `NOISE`
    /// line ([`RangeBearing::observation`], labelled with the true landmark ids), its `ODOM`
    /// increments as odometry messages, its `TRUTH` poses as the reference. The robot starts
    /// at the origin, known exactly, before step 0 (the format's convention): the source's
    /// first scan is that start, at time 0 with no observation and the origin as its
    /// reference, so that step 0 gets its increment like every other step; step `k` is at
    /// time `k + 1` (s).
    ///
    /// # Errors
    /// [`PipelineError::Source`] for a log without a `NOISE` line or with a sensor noise or
    /// reading the range-bearing model refuses (naming the step and the landmark).
    pub fn rblog(log: &RbLog, name: impl Into<String>) -> Result<Self, PipelineError> {
        let name = name.into();
        let bad = |why: String| PipelineError::Source { source_name: name.clone(), why };
        let Some(noise) = log.noise else {
            return Err(bad(
                "no NOISE line: the run needs the sensor's range and bearing deviations".into(),
            ));
        };
        let sensor = RangeBearing::new(noise.range, noise.bearing)
            .map_err(|e| bad(format!("the NOISE line's range and bearing: {e}")))?;
        let empty = |t: f64| {
            LaserScan::new(t, Vec::new(), Vec::new(), 0.0, 1.0, Pose2::IDENTITY)
                .map_err(|e| bad(format!("step at t = {t}: {e}")))
        };
        let truth = log.steps.iter().all(|s| s.truth.is_some()) && !log.steps.is_empty();
        let mut events = Vec::with_capacity(3 * log.steps.len() + 2);
        events.push(SourceEvent::Odometry(Odometry {
            timestamp: 0.0,
            reading: OdometryReading::Pose(Pose2::IDENTITY),
        }));
        events.push(SourceEvent::Scan(SourceScan {
            scan: empty(0.0)?,
            reference: truth.then_some(Pose2::IDENTITY),
            beam_labels: None,
            observations: Some(Vec::new()),
        }));
        for (k, step) in log.steps.iter().enumerate() {
            let t = (k + 1) as f64;
            if let Some(u) = step.odometry {
                events.push(SourceEvent::Odometry(Odometry {
                    timestamp: t,
                    reading: OdometryReading::Increment(u),
                }));
            }
            let observations = step
                .observations
                .iter()
                .map(|o| {
                    sensor.observation(o.range, o.bearing, Some(o.id)).map_err(|e| {
                        bad(format!("step {k}: the observation of landmark {}: {e}", o.id))
                    })
                })
                .collect::<Result<Vec<_>, _>>()?;
            events.push(SourceEvent::Scan(SourceScan {
                scan: empty(t)?,
                reference: step.truth,
                beam_labels: None,
                observations: Some(observations),
            }));
        }
        let info = SourceInfo {
            name: name.clone(),
            kind: "rb-log".into(),
            num_scans: Some(log.steps.len() + 1),
            scan_time_span: Some((0.0, log.steps.len() as f64)),
            odometry: OdometryOrigin::Messages,
            reference: truth.then_some(ReferenceKind::GroundTruth),
            beam_labels: true,
            truncated: None,
        };
        Ok(Self::from_events(info, events))
    }

    /// The same source with reference poses taken from `reference` (e.g. a simulated log's
    /// `<log>.truth.tum`), matched to each scan by the nearest timestamp within `tolerance`
    /// (s). Scans that already have a reference keep it.
    ///
    /// # Errors
    /// [`PipelineError::Eval`] for a non-finite reference pose.
    pub fn with_reference(
        self,
        reference: &[StampedPose],
        tolerance: f64,
        kind: ReferenceKind,
    ) -> Result<Self, PipelineError> {
        let index = TimeIndex::new(reference)?;
        let poses: Vec<Pose2> = reference.iter().map(|p| p.pose).collect();
        let Self { mut info, events } = self;
        info.reference = Some(kind);
        let events = events.map(move |e| {
            e.map(|e| match e {
                SourceEvent::Scan(mut s) if s.reference.is_none() => {
                    s.reference = index.nearest(s.scan.timestamp, tolerance).map(|i| poses[i]);
                    SourceEvent::Scan(s)
                }
                other => other,
            })
        });
        Ok(Self { info, events: Box::new(events) })
    }
}

impl Source {
    /// The same source, marked as read from an input cut short (`why`: where and why; the
    /// run's summary reports it as `input_truncated`).
    #[must_use]
    pub fn with_truncation(mut self, why: impl Into<String>) -> Self {
        self.info.truncated = Some(why.into());
        self
    }

    /// The same source with reference poses interpolated from `reference` (sorted by time,
    /// as [`segslam_io::ros2::Ros2Log`] gives them) at each scan's time: linearly between the
    /// two poses around it (the heading along the shorter arc), the pose itself at an equal
    /// time, none when the scan lies outside the reference or in a gap longer than `max_gap`
    /// (s). For references at their own rate (a motion-capture or ground-truth topic).
    /// Scans that already have a reference keep it.
    ///
    /// # Errors
    /// [`PipelineError::Source`] for a non-finite reference pose or one out of time order.
    pub fn with_interpolated_reference(
        self,
        reference: &[StampedPose],
        max_gap: f64,
        kind: ReferenceKind,
    ) -> Result<Self, PipelineError> {
        let bad = |why: String| PipelineError::Source { source_name: self.info.name.clone(), why };
        if let Some(i) =
            reference.iter().position(|p| !p.timestamp.is_finite() || !p.pose.is_finite())
        {
            return Err(bad(format!("reference pose {i} is not finite")));
        }
        if let Some(i) = reference.windows(2).position(|w| w[1].timestamp < w[0].timestamp) {
            return Err(bad(format!("reference pose {} is before the one ahead of it", i + 1)));
        }
        let reference = reference.to_vec();
        let Self { mut info, events } = self;
        info.reference = Some(kind);
        let events = events.map(move |e| {
            e.map(|e| match e {
                SourceEvent::Scan(mut s) if s.reference.is_none() => {
                    s.reference = interpolate(&reference, s.scan.timestamp, max_gap);
                    SourceEvent::Scan(s)
                }
                other => other,
            })
        });
        Ok(Self { info, events: Box::new(events) })
    }
}

/// The pose of a time-sorted trajectory at `t`, linearly interpolated (see
/// [`Source::with_interpolated_reference`]).
fn interpolate(poses: &[StampedPose], t: f64, max_gap: f64) -> Option<Pose2> {
    let after = poses.partition_point(|p| p.timestamp < t);
    let b = poses.get(after)?;
    if b.timestamp.total_cmp(&t).is_eq() {
        return Some(b.pose);
    }
    let a = poses.get(after.checked_sub(1)?)?;
    let span = b.timestamp - a.timestamp;
    if span > max_gap {
        return None;
    }
    Some(a.pose.interpolate(&b.pose, (t - a.timestamp) / span))
}

/// A label for every segment of a world: colinear pieces (the pieces of one wall between
/// its doors) share one label, the identity of their supporting line. Labels are numbered
/// in order of first appearance.
#[must_use]
pub fn line_labels(world: &World) -> Vec<u64> {
    // A line as (direction angle mod π, signed offset of the origin along its normal).
    let key = |s: &segslam_sim::WorldSegment| {
        let f = s.segment.frame();
        let mut theta = f.theta.rem_euclid(std::f64::consts::PI);
        if theta >= std::f64::consts::PI - 1e-9 {
            theta = 0.0;
        }
        let normal = (-theta.sin(), theta.cos());
        (theta, normal.0 * f.x + normal.1 * f.y)
    };
    let mut lines: Vec<(f64, f64)> = Vec::new();
    world
        .segments()
        .iter()
        .map(|s| {
            let (theta, offset) = key(s);
            let found = lines
                .iter()
                .position(|&(t, o)| angle_diff(t, theta).abs() < 1e-6 && (o - offset).abs() < 1e-6);
            match found {
                Some(k) => k as u64,
                None => {
                    lines.push((theta, offset));
                    (lines.len() - 1) as u64
                }
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use segslam_sim::{LogConfig, simulate_log, worlds};

    #[test]
    fn references_are_interpolated_at_the_scans_within_their_gaps() {
        let poses = vec![
            StampedPose::new(1.0, Pose2::new(0.0, 0.0, 3.0)),
            StampedPose::new(2.0, Pose2::new(2.0, -2.0, -3.0)),
            StampedPose::new(5.0, Pose2::new(9.0, 9.0, 0.0)),
        ];
        let at = |t| interpolate(&poses, t, 0.5 + 1.0);
        let p = at(1.5).unwrap();
        assert!((p.x - 1.0).abs() < 1e-12 && (p.y + 1.0).abs() < 1e-12);
        // Across ±π by the shorter arc: 3.0 and -3.0 are 0.28 rad apart, the middle is π.
        assert!((segslam_geometry::angle_diff(p.theta, std::f64::consts::PI)).abs() < 1e-12);
        assert_eq!(at(2.0), Some(poses[1].pose));
        assert_eq!(at(1.0), Some(poses[0].pose));
        assert_eq!(at(3.0), None, "a gap of 3 s is longer than 1.5 s");
        assert_eq!(at(0.5), None);
        assert_eq!(at(6.0), None);
        let scans: Vec<SourceEvent> = [1.5, 3.0]
            .iter()
            .map(|t| {
                let scan =
                    LaserScan::new(*t, vec![0.0], vec![1.0], 0.1, 10.0, Pose2::IDENTITY).unwrap();
                SourceEvent::Scan(SourceScan::laser(scan))
            })
            .collect();
        let info = SourceInfo {
            name: "test".into(),
            kind: "test".into(),
            num_scans: Some(2),
            scan_time_span: Some((1.5, 3.0)),
            odometry: OdometryOrigin::None,
            reference: None,
            beam_labels: false,
            truncated: None,
        };
        let source = Source::from_events(info.clone(), scans.clone())
            .with_interpolated_reference(&poses, 1.5, ReferenceKind::GroundTruth)
            .unwrap();
        let refs: Vec<Option<Pose2>> = source
            .map(|e| match e.unwrap() {
                SourceEvent::Scan(s) => s.reference,
                SourceEvent::Odometry(_) => None,
            })
            .collect();
        assert!(refs[0].is_some() && refs[1].is_none());
        let mut backwards = poses.clone();
        backwards.swap(0, 1);
        let e = Source::from_events(info, scans)
            .with_interpolated_reference(&backwards, 1.5, ReferenceKind::GroundTruth)
            .unwrap_err();
        assert!(e.to_string().contains("reference pose 1 is before"), "{e}");
    }

    #[test]
    fn colinear_wall_pieces_share_a_label() {
        let world = worlds::builtin("corridor").expect("built-in");
        let labels = line_labels(&world);
        assert_eq!(labels.len(), world.segments().len());
        let distinct: std::collections::BTreeSet<u64> = labels.iter().copied().collect();
        assert!(distinct.len() < labels.len(), "doors split walls into colinear pieces");
        for (i, a) in world.segments().iter().enumerate() {
            for (j, b) in world.segments().iter().enumerate() {
                if labels[i] == labels[j] {
                    // Same line: parallel, and b's midpoint on a's line.
                    let d = a.segment.offset_of(&b.segment.midpoint());
                    assert!(d.abs() < 1e-6, "{i} {j}");
                }
            }
        }
    }

    #[test]
    fn a_simulated_source_merges_odometry_and_scans_in_time_order() {
        let world = worlds::builtin("office").expect("built-in");
        let mut config = LogConfig::standard(3);
        config.scan_every = 40;
        let log = simulate_log(&world, &config).expect("simulates");
        let (n_scans, n_odom) = (log.scans.len(), log.odometry.len());
        let source = Source::simulated(log);
        assert_eq!(source.info().num_scans, Some(n_scans));
        assert_eq!(source.info().reference, Some(ReferenceKind::GroundTruth));
        let events: Vec<SourceEvent> = source.map(|e| e.expect("ok")).collect();
        assert_eq!(events.len(), n_scans + n_odom);
        assert!(events.windows(2).all(|w| w[0].timestamp() <= w[1].timestamp()));
        let SourceEvent::Odometry(_) = &events[0] else { panic!("odometry first") };
        let scans: Vec<&SourceScan> = events
            .iter()
            .filter_map(|e| match e {
                SourceEvent::Scan(s) => Some(s),
                SourceEvent::Odometry(_) => None,
            })
            .collect();
        for s in scans {
            let labels = s.beam_labels.as_ref().expect("labels");
            assert_eq!(labels.len(), s.scan.len());
            for (r, l) in s.scan.ranges.iter().zip(labels) {
                assert_eq!(s.scan.is_valid_range(*r), l.is_some());
            }
            assert!(s.reference.is_some());
        }
    }
}
