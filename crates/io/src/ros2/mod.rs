//! ROS 2 messages without ROS: the CDR encoding ([`cdr`]) and the messages segslam reads
//! ([`msgs`]: `LaserScan`, `Odometry`, `TFMessage`, `PoseStamped`,
//! `PoseWithCovarianceStamped`), written against the ROS 2 message definitions, little- and
//! big-endian.
//!
//! Checked against bags written by an independent implementation (the `rosbags` Python
//! package; `fixtures/ros2/make_bags.py`): `crates/io/tests/ros2.rs`. [`Ros2Bag`] reads bag
//! folders and single files, MCAP and `SQLite` storage, as raw messages. Still to come
//! (issue 20): topic selection, odometry from TF, the laser's mounting as a pipeline source,
//! and the ROS 2 output.

pub mod bag;
pub mod cdr;
#[cfg(feature = "mcap")]
pub mod convert;
pub mod encode;
pub mod log;
pub mod msgs;
#[cfg(feature = "mcap")]
pub mod writer;

pub use bag::{BagMessage, Ros2Bag, Storage, TopicInfo};
pub use cdr::{CdrError, CdrReader, CdrWriter, Endianness};
#[cfg(feature = "mcap")]
pub use convert::{Conversion, bag_to_carmen, carmen_to_bag};
pub use encode::{definition, encode, msgtype};
pub use log::{EXACT_SCAN_LAYOUTS, ExactLayout, OdometrySource, Ros2Log, Ros2LogConfig};
pub use msgs::{
    Header, KNOWN_TYPES, LaserScanMsg, MarkerMsg, OdometryMsg, PathMsg, PoseStampedMsg,
    Ros2Message, Time, Transform3, TransformStampedMsg, decode,
};
#[cfg(feature = "mcap")]
pub use writer::Ros2BagWriter;
