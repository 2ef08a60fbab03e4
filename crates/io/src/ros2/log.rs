//! A ROS 2 bag as a laser log: the scans of one `LaserScan` topic with the laser's mounting
//! from `/tf_static`, the odometry from `Odometry` messages or from TF (`odom -> base_link`),
//! and a reference trajectory from a `PoseStamped` or `PoseWithCovarianceStamped` topic, all
//! at their header stamps and in time order.

use std::collections::HashMap;

use segslam_eval::StampedPose;
use segslam_geometry::{LaserScan, Odometry, OdometryReading, Pose2};
use serde::{Deserialize, Serialize};

use super::bag::Ros2Bag;
use super::msgs::{Ros2Message, Transform3, decode};
use crate::IoError;

/// The MCAP channel metadata key under which segslam's bag writer keeps the exact `f64`
/// beam layouts of a `LaserScan` topic (a JSON list of [`ExactLayout`]): `LaserScan` holds
/// its angles and range limits as `float32`, which cannot hold a CARMEN layout
/// (`−fov/2 + i·res` in `f64`). A scan uses a layout only when its beam count matches and
/// each of its `float32` fields is that layout's value rounded to `float32`, so a bag whose
/// scans another tool changed is read from its messages alone. Other readers ignore the key.
pub const EXACT_SCAN_LAYOUTS: &str = "segslam/exact_scan_layouts";

/// The exact beam layout of scans of a topic (see [`EXACT_SCAN_LAYOUTS`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExactLayout {
    /// Beams per scan.
    pub beams: usize,
    /// The first beam's angle (rad): beam `i` at `angle_min + i · angle_increment`.
    pub angle_min: f64,
    /// Between beams (rad).
    pub angle_increment: f64,
    /// Smallest valid range (m).
    pub range_min: f64,
    /// Largest valid range (m).
    pub range_max: f64,
}

impl ExactLayout {
    /// Whether a message's fields are this layout's rounded to `float32`.
    fn matches(&self, s: &super::msgs::LaserScanMsg) -> bool {
        let same = |exact: f64, narrow: f32| (exact as f32).to_bits() == narrow.to_bits();
        self.beams == s.ranges.len()
            && same(self.angle_min, s.angle_min)
            && same(self.angle_increment, s.angle_increment)
            && same(self.range_min, s.range_min)
            && same(self.range_max, s.range_max)
    }
}

/// Where the odometry comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OdometrySource {
    /// An `Odometry` topic when the bag has one (`/odom` first), otherwise TF.
    #[default]
    Auto,
    /// The `Odometry` topic.
    Topic,
    /// TF: the `odom_frame -> base_frame` transforms of `/tf`.
    Tf,
}

/// How a bag is read as a laser log: the topics and frames to use. Every field has a default
/// that fits a typical robot (`/scan` or the only `LaserScan` topic, `/odom`, `odom`,
/// `base_link`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ros2LogConfig {
    /// The `LaserScan` topic; by default the only one, or `/scan` among several.
    pub scan_topic: Option<String>,
    /// Where the odometry comes from.
    pub odometry: OdometrySource,
    /// The `Odometry` topic; by default `/odom`, or the only one.
    pub odometry_topic: Option<String>,
    /// The odometry frame of TF.
    pub odom_frame: String,
    /// The robot's frame.
    pub base_frame: String,
    /// The reference topic (`PoseStamped` or `PoseWithCovarianceStamped`); by default the
    /// only one, none when there are several.
    pub reference_topic: Option<String>,
}

impl Default for Ros2LogConfig {
    fn default() -> Self {
        Self {
            scan_topic: None,
            odometry: OdometrySource::Auto,
            odometry_topic: None,
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            reference_topic: None,
        }
    }
}

/// A bag read as a laser log.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Log {
    /// The scans, by header stamp, each with the laser's mounting.
    pub scans: Vec<LaserScan>,
    /// The odometry poses (`odom -> base_link`), by stamp.
    pub odometry: Vec<Odometry>,
    /// The reference poses, by stamp.
    pub reference: Vec<StampedPose>,
    /// The laser's mounting on the robot (`base_link -> laser`).
    pub robot_from_sensor: Pose2,
    /// Where each scan was in the bag (the index of its message): at equal stamps, scans and
    /// odometry go in the order they were recorded.
    pub scan_sequence: Vec<usize>,
    /// Where each odometry pose was in the bag (the index of its message).
    pub odometry_sequence: Vec<usize>,
    /// The topics used and what was assumed, in words.
    pub notes: Vec<String>,
}

/// A `float32` field as the `f64` of its shortest decimal digits (what it prints as): a
/// range of a CARMEN log (at most seven significant digits) written into a bag reads back
/// bit for bit, where widening the bits would add a tail of binary noise (`2.87` would read
/// `2.869999885559082`). Not finite values stay as they are.
fn widen(x: f32) -> f64 {
    if !x.is_finite() {
        return f64::from(x);
    }
    x.to_string().parse().unwrap_or(f64::from(x))
}

fn frame(f: &str) -> &str {
    f.strip_prefix('/').unwrap_or(f)
}

fn pose2(t: &Transform3) -> Option<Pose2> {
    let p = Pose2::new(t.translation[0], t.translation[1], t.yaw()?);
    p.is_finite().then_some(p)
}

impl Ros2Log {
    /// Reads a bag as a laser log.
    ///
    /// # Errors
    /// [`IoError::Bag`] when a topic cannot be chosen (none, or several and none named), a
    /// named topic is missing or of another type, a message does not decode (with its topic,
    /// bag time and the CDR error), a pose is not finite, or the bag has no scan.
    pub fn from_bag(bag: &Ros2Bag, config: &Ros2LogConfig) -> Result<Self, IoError> {
        let bad = |why: String| IoError::Bag { path: bag.path.clone(), why };
        let mut notes = Vec::new();
        let scan_topic =
            choose(bag, "sensor_msgs/msg/LaserScan", config.scan_topic.as_deref(), "/scan")
                .map_err(bad)?
                .ok_or_else(|| bad("no sensor_msgs/msg/LaserScan topic".into()))?;
        notes.push(format!("scans from {scan_topic}"));
        let odom_topic = match config.odometry {
            OdometrySource::Tf => None,
            OdometrySource::Topic | OdometrySource::Auto => {
                let t =
                    choose(bag, "nav_msgs/msg/Odometry", config.odometry_topic.as_deref(), "/odom")
                        .map_err(bad)?;
                if t.is_none() && config.odometry == OdometrySource::Topic {
                    return Err(
                        bad("no nav_msgs/msg/Odometry topic (odometry = \"topic\")".into()),
                    );
                }
                t
            }
        };
        let reference_topic =
            ["geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped"]
                .iter()
                .flat_map(|ty| bag.topics_of(ty))
                .map(|t| t.name.clone())
                .collect::<Vec<_>>();
        let reference_topic = match &config.reference_topic {
            Some(t) if reference_topic.contains(t) => Some(t.clone()),
            Some(t) => {
                return Err(bad(format!("no pose topic {t} (pose topics: {reference_topic:?})")));
            }
            None if reference_topic.len() == 1 => Some(reference_topic[0].clone()),
            None => None,
        };

        let (odom_frame, base_frame) = (config.odom_frame.as_str(), config.base_frame.as_str());
        let mut raw_scans = Vec::new();
        let mut odometry = Vec::new();
        let mut reference = Vec::new();
        // Static transforms: child -> (parent, transform).
        let mut statics: HashMap<String, (String, Pose2)> = HashMap::new();
        let mut scan_sequence = Vec::new();
        let mut odometry_sequence = Vec::new();
        for (index, m) in bag.messages.iter().enumerate() {
            let used = m.topic == scan_topic
                || Some(&m.topic) == odom_topic.as_ref()
                || Some(&m.topic) == reference_topic.as_ref()
                || m.topic == "/tf_static"
                || (odom_topic.is_none() && m.topic == "/tf");
            if !used {
                continue;
            }
            let msg = decode(&m.msgtype, &m.data).map_err(|e| {
                bad(format!("topic {}, bag time {} ns: {e}", m.topic, m.bag_time_ns))
            })?;
            let not_finite = |what: &str| {
                bad(format!("topic {}, bag time {} ns: {what} not finite", m.topic, m.bag_time_ns))
            };
            match msg {
                Some(Ros2Message::LaserScan(s)) if m.topic == scan_topic => {
                    raw_scans.push(s);
                    scan_sequence.push(index);
                }
                Some(Ros2Message::Odometry(o)) => {
                    let p = pose2(&o.pose).ok_or_else(|| not_finite("the pose"))?;
                    odometry.push(Odometry {
                        timestamp: o.header.stamp.seconds(),
                        reading: OdometryReading::Pose(p),
                    });
                    odometry_sequence.push(index);
                }
                Some(Ros2Message::Pose(p)) => {
                    let pose = pose2(&p.pose).ok_or_else(|| not_finite("the pose"))?;
                    reference.push(StampedPose::new(p.header.stamp.seconds(), pose));
                }
                Some(Ros2Message::Tf(transforms)) => {
                    for t in transforms {
                        let (parent, child) = (frame(&t.header.frame_id), frame(&t.child_frame_id));
                        let p = pose2(&t.transform).ok_or_else(|| not_finite("a transform"))?;
                        if m.topic == "/tf_static" {
                            statics.insert(child.to_string(), (parent.to_string(), p));
                        } else if parent == odom_frame && child == base_frame {
                            odometry.push(Odometry {
                                timestamp: t.header.stamp.seconds(),
                                reading: OdometryReading::Pose(p),
                            });
                            odometry_sequence.push(index);
                        }
                    }
                }
                _ => {}
            }
        }
        match &odom_topic {
            Some(t) => notes.push(format!("odometry from {t}")),
            None if odometry.is_empty() => notes.push(format!(
                "no odometry: no Odometry topic and no {odom_frame} -> {base_frame} on /tf"
            )),
            None => notes.push(format!("odometry from /tf ({odom_frame} -> {base_frame})")),
        }
        if let Some(t) = &reference_topic {
            notes.push(format!("reference from {t}"));
        }
        let Some(first) = raw_scans.first() else {
            return Err(bad(format!("no message on {scan_topic}")));
        };
        let laser_frame = frame(&first.header.frame_id).to_string();
        let robot_from_sensor = match chain(&statics, base_frame, &laser_frame) {
            Some(p) => {
                notes.push(format!(
                    "laser mounting {base_frame} -> {laser_frame} from /tf_static: {p}"
                ));
                p
            }
            None => {
                notes.push(format!("no static transform {base_frame} -> {laser_frame}: the laser taken at the robot's origin"));
                Pose2::IDENTITY
            }
        };
        let layouts: Vec<ExactLayout> = bag
            .topics
            .iter()
            .find(|t| t.name == scan_topic)
            .and_then(|t| t.metadata.get(EXACT_SCAN_LAYOUTS))
            .map(|text| {
                serde_json::from_str(text).map_err(|e| {
                    bad(format!("{scan_topic}: channel metadata {EXACT_SCAN_LAYOUTS}: {e}"))
                })
            })
            .transpose()?
            .unwrap_or_default();
        let mut exact = 0;
        let scans = raw_scans
            .iter()
            .map(|s| {
                let ranges = s.ranges.iter().map(|r| widen(*r)).collect();
                let layout =
                    layouts.iter().find(|l| l.matches(s)).copied().unwrap_or(ExactLayout {
                        beams: s.ranges.len(),
                        angle_min: widen(s.angle_min),
                        angle_increment: widen(s.angle_increment),
                        range_min: widen(s.range_min),
                        range_max: widen(s.range_max),
                    });
                if layouts.iter().any(|l| l.matches(s)) {
                    exact += 1;
                }
                LaserScan::uniform(
                    s.header.stamp.seconds(),
                    layout.angle_min,
                    layout.angle_increment,
                    ranges,
                    layout.range_min,
                    layout.range_max,
                    robot_from_sensor,
                )
                .map_err(|e| {
                    bad(format!("{scan_topic} at stamp {} ns: {e}", s.header.stamp.nanos()))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        if exact > 0 {
            notes.push(format!(
                "{exact} of {} scans with their exact beam layout from the channel metadata \
                 ({EXACT_SCAN_LAYOUTS})",
                scans.len()
            ));
        }
        let out_of_order = scans.windows(2).filter(|w| w[1].timestamp < w[0].timestamp).count();
        if out_of_order > 0 {
            notes.push(format!(
                "{out_of_order} scans out of time order in the bag, sorted by stamp"
            ));
        }
        let (scans, scan_sequence) = by_stamp(scans, scan_sequence, |s| s.timestamp);
        let (odometry, odometry_sequence) = by_stamp(odometry, odometry_sequence, |o| o.timestamp);
        reference.sort_by(|a, b| a.timestamp.total_cmp(&b.timestamp));
        Ok(Self {
            scans,
            odometry,
            reference,
            robot_from_sensor,
            scan_sequence,
            odometry_sequence,
            notes,
        })
    }
}

/// `items` with their bag positions, sorted by stamp and, at equal stamps, by position.
fn by_stamp<T>(
    items: Vec<T>,
    sequence: Vec<usize>,
    stamp: impl Fn(&T) -> f64,
) -> (Vec<T>, Vec<usize>) {
    let mut both: Vec<(T, usize)> = items.into_iter().zip(sequence).collect();
    both.sort_by(|a, b| stamp(&a.0).total_cmp(&stamp(&b.0)).then(a.1.cmp(&b.1)));
    both.into_iter().unzip()
}

/// The topic of `msgtype` to use: the one named (which must exist with that type), else
/// `preferred` when it is one of them, else the only one; `Ok(None)` when there is none.
fn choose(
    bag: &Ros2Bag,
    msgtype: &str,
    named: Option<&str>,
    preferred: &str,
) -> Result<Option<String>, String> {
    let topics: Vec<&str> = bag.topics_of(msgtype).map(|t| t.name.as_str()).collect();
    match named {
        Some(n) if topics.contains(&n) => Ok(Some(n.to_string())),
        Some(n) => Err(format!("no {msgtype} topic {n} (the bag's: {topics:?})")),
        None if topics.contains(&preferred) => Ok(Some(preferred.to_string())),
        None if topics.len() == 1 => Ok(Some(topics[0].to_string())),
        None if topics.is_empty() => Ok(None),
        None => Err(format!("several {msgtype} topics {topics:?}: name the one to use")),
    }
}

/// `base -> target` through the static transforms (child -> parent links), if they connect.
fn chain(statics: &HashMap<String, (String, Pose2)>, base: &str, target: &str) -> Option<Pose2> {
    let mut pose = Pose2::IDENTITY;
    let mut at = target.to_string();
    for _ in 0..=statics.len() {
        if at == base {
            return Some(pose);
        }
        let (parent, p) = statics.get(&at)?;
        pose = p.compose(&pose);
        at.clone_from(parent);
    }
    None
}
