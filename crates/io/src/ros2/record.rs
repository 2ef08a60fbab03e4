//! A SLAM run recorded as a ROS 2 bag, for `ros2 bag play`, `RViz` and Foxglove's ROS 2 mode:
//!
//! | topic | type | what |
//! |---|---|---|
//! | `/scan` | `sensor_msgs/msg/LaserScan` | each scan, frame `laser` |
//! | `/tf_static` | `tf2_msgs/msg/TFMessage` | `base_link -> laser` (the first scan's mounting, again when it changes) |
//! | `/odom` | `nav_msgs/msg/Odometry` | the odometry pose at each scan, `odom -> base_link` |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | the estimate `map -> base_link` at each scan |
//! | `/segslam/pose` | `geometry_msgs/msg/PoseWithCovarianceStamped` | the estimate with its covariance (x, y, yaw in the 6x6 layout) |
//! | `/segslam/map` | `visualization_msgs/msg/MarkerArray` | the map's segments (a `DELETEALL`, then one `LINE_LIST`), each snapshot replacing the last |
//! | `/segslam/path` | `nav_msgs/msg/Path` | the whole estimated trajectory, once at the end |
//!
//! Bag times are the stamps.

use std::path::{Path, PathBuf};

use nalgebra::Matrix3;
use segslam_eval::StampedPose;
use segslam_geometry::{LaserScan, Pose2};

use super::convert::{bag_ns as ns, odometry_msg, scan_msg, transform3};
use super::msgs::{
    Header, MarkerMsg, PathMsg, PoseStampedMsg, Ros2Message, Time, TransformStampedMsg,
};
use super::writer::Ros2BagWriter;
use crate::IoError;
use crate::map::MapSnapshot;

/// Records a run into a ROS 2 bag.
#[derive(Debug)]
pub struct Ros2Recorder {
    bag: Ros2BagWriter,
    mounting: Option<Pose2>,
}

fn stamp(t: f64, what: &str) -> Result<Time, IoError> {
    Time::from_seconds(t).filter(|s| s.sec >= 0).ok_or_else(|| IoError::Unwritable {
        what: what.to_string(),
        why: format!("time {t} s is not a ROS 2 stamp from the epoch (finite, 0 to 2^31 s)"),
    })
}

fn header(stamp: Time, frame: &str) -> Header {
    Header { stamp, frame_id: frame.into() }
}

impl Ros2Recorder {
    /// Creates the bag folder `dir` (which must not exist).
    ///
    /// # Errors
    /// As [`Ros2BagWriter::create`].
    pub fn create(dir: impl AsRef<Path>) -> Result<Self, IoError> {
        Ok(Self { bag: Ros2BagWriter::create(dir)?, mounting: None })
    }

    /// Records a scan on `/scan`, and its mounting on `/tf_static` when it is new.
    ///
    /// # Errors
    /// [`IoError::Unwritable`] for a scan with uneven beams or a time that is not a stamp;
    /// [`IoError::Mcap`] if writing fails.
    pub fn scan(&mut self, scan: &LaserScan) -> Result<(), IoError> {
        let t = stamp(scan.timestamp, "a scan")?;
        if self.mounting != Some(scan.robot_from_sensor) {
            let tf = TransformStampedMsg {
                header: header(t, "base_link"),
                child_frame_id: "laser".into(),
                transform: transform3(&scan.robot_from_sensor),
            };
            self.bag.write("/tf_static", &Ros2Message::Tf(vec![tf]), ns(t))?;
            self.mounting = Some(scan.robot_from_sensor);
        }
        let msg = scan_msg(scan, t, "laser")?;
        self.bag.write("/scan", &Ros2Message::LaserScan(msg), ns(t))
    }

    /// Records the odometry pose at `t` on `/odom`.
    ///
    /// # Errors
    /// As [`Ros2Recorder::scan`].
    pub fn odometry(&mut self, t: f64, odom_from_robot: &Pose2) -> Result<(), IoError> {
        let s = stamp(t, "an odometry pose")?;
        self.bag.write("/odom", &odometry_msg(s, odom_from_robot), ns(s))
    }

    /// Records the estimate at `t`: `map -> base_link` on `/tf` and, with its covariance,
    /// on `/segslam/pose`.
    ///
    /// # Errors
    /// [`IoError::Unwritable`] for a non-finite pose or covariance; as [`Ros2Recorder::scan`].
    pub fn estimate(
        &mut self,
        t: f64,
        world_from_robot: &Pose2,
        covariance: &Matrix3<f64>,
    ) -> Result<(), IoError> {
        let s = stamp(t, "an estimate")?;
        if !world_from_robot.is_finite() || covariance.iter().any(|v| !v.is_finite()) {
            return Err(IoError::Unwritable {
                what: format!("the estimate at {t} s"),
                why: "not finite".into(),
            });
        }
        let tf = TransformStampedMsg {
            header: header(s, "map"),
            child_frame_id: "base_link".into(),
            transform: transform3(world_from_robot),
        };
        self.bag.write("/tf", &Ros2Message::Tf(vec![tf]), ns(s))?;
        // x, y, yaw of the 3x3 at rows/columns 0, 1, 5 of ROS's (x, y, z, roll, pitch, yaw).
        let mut c = [0.0; 36];
        let at = [0, 1, 5];
        for (i, r) in at.iter().enumerate() {
            for (j, k) in at.iter().enumerate() {
                c[r * 6 + k] = covariance[(i, j)];
            }
        }
        let pose = PoseStampedMsg {
            header: header(s, "map"),
            pose: transform3(world_from_robot),
            covariance: Some(Box::new(c)),
        };
        self.bag.write("/segslam/pose", &Ros2Message::Pose(pose), ns(s))
    }

    /// Records a map snapshot on `/segslam/map`: a `DELETEALL` marker, then the segments as
    /// one `LINE_LIST` (5 cm wide, blue).
    ///
    /// # Errors
    /// As [`Ros2Recorder::scan`].
    pub fn map(&mut self, map: &MapSnapshot) -> Result<(), IoError> {
        let s = stamp(map.timestamp, "a map snapshot")?;
        let marker = |id: i32, marker_type: i32, action: i32, points: Vec<[f64; 3]>| MarkerMsg {
            header: header(s, "map"),
            ns: "segments".into(),
            id,
            marker_type,
            action,
            pose: transform3(&Pose2::IDENTITY),
            scale: [0.05, 0.0, 0.0],
            color: [0.1, 0.35, 0.9, 1.0],
            lifetime: Time { sec: 0, nanosec: 0 },
            frame_locked: false,
            points,
            colors: Vec::new(),
            text: String::new(),
        };
        let points = map
            .segments
            .iter()
            .flat_map(|m| m.segment.endpoints())
            .map(|p| [p.x, p.y, 0.0])
            .collect();
        let markers = vec![
            marker(0, MarkerMsg::LINE_LIST, MarkerMsg::DELETEALL, Vec::new()),
            marker(1, MarkerMsg::LINE_LIST, MarkerMsg::ADD, points),
        ];
        self.bag.write("/segslam/map", &Ros2Message::Markers(markers), ns(s))
    }

    /// Records the whole trajectory on `/segslam/path`, stamped with its last pose's time.
    ///
    /// # Errors
    /// As [`Ros2Recorder::estimate`].
    pub fn path(&mut self, trajectory: &[StampedPose]) -> Result<(), IoError> {
        let Some(last) = trajectory.last() else { return Ok(()) };
        let s = stamp(last.timestamp, "the path")?;
        let poses = trajectory
            .iter()
            .map(|p| {
                Ok(PoseStampedMsg {
                    header: header(stamp(p.timestamp, "a pose of the path")?, "map"),
                    pose: transform3(&p.pose),
                    covariance: None,
                })
            })
            .collect::<Result<Vec<_>, IoError>>()?;
        let msg = PathMsg { header: header(s, "map"), poses };
        self.bag.write("/segslam/path", &Ros2Message::Path(msg), ns(s))
    }

    /// Messages written so far.
    #[must_use]
    pub fn messages(&self) -> u64 {
        self.bag.messages()
    }

    /// Finishes the bag; returns its folder.
    ///
    /// # Errors
    /// As [`Ros2BagWriter::finish`].
    pub fn finish(self) -> Result<PathBuf, IoError> {
        self.bag.finish()
    }
}
