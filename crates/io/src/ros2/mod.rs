//! ROS 2 bags in and out without ROS (`docs/ros2.md`): the CDR encoding ([`cdr`]), the
//! messages segslam reads ([`msgs`]: `LaserScan`, `Odometry`, `TFMessage`, `PoseStamped`,
//! `PoseWithCovarianceStamped`, `Path`, `MarkerArray`) and writes ([`mod@encode`], with their
//! `ros2msg` definitions), written against the ROS 2 message definitions, little- and
//! big-endian.
//!
//! [`Ros2Bag`] reads bag folders and single files, MCAP and `SQLite` storage, as raw
//! messages; [`Ros2Log`] reads one as a laser log (topic selection, odometry from `/odom` or
//! TF, the laser's mounting from `/tf_static`). [`Ros2BagWriter`] writes a bag folder (MCAP),
//! [`Ros2Recorder`] a SLAM run into one, and [`convert`] turns CARMEN logs into bags and
//! back. Checked against an independent implementation (the `rosbags` Python package;
//! `fixtures/ros2/make_bags.py`): its bags read in `crates/io/tests/ros2.rs`, segslam's read
//! by it in `crates/io/tests/ros2_write.rs`.

pub mod bag;
pub mod cdr;
#[cfg(feature = "mcap")]
pub mod convert;
pub mod encode;
pub mod log;
pub mod msgs;
#[cfg(feature = "mcap")]
pub mod record;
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
pub use record::Ros2Recorder;
#[cfg(feature = "mcap")]
pub use writer::Ros2BagWriter;
