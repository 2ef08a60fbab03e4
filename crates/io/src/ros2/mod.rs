//! ROS 2 messages without ROS: the CDR encoding ([`cdr`]) and the messages segslam reads
//! ([`msgs`]: `LaserScan`, `Odometry`, `TFMessage`, `PoseStamped`,
//! `PoseWithCovarianceStamped`), written against the ROS 2 message definitions, little- and
//! big-endian.
//!
//! Checked against bags written by an independent implementation (the `rosbags` Python
//! package; `fixtures/ros2/make_bags.py`): `crates/io/tests/ros2.rs`. The bag reader (bag
//! folders, MCAP and `SQLite` storage, topic selection, TF odometry, the laser's mounting) and
//! the ROS 2 output are still to come (issue 20).

pub mod cdr;
pub mod msgs;

pub use cdr::{CdrError, CdrReader, CdrWriter, Endianness};
pub use msgs::{
    Header, KNOWN_TYPES, LaserScanMsg, OdometryMsg, PoseStampedMsg, Ros2Message, Time, Transform3,
    TransformStampedMsg, decode,
};
