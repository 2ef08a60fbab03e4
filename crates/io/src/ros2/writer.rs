//! Writes a ROS 2 bag: a folder with one MCAP file (profile `ros2`, schemas `ros2msg`,
//! messages CDR, zstd chunks) and the `metadata.yaml` that `ros2 bag info` and
//! `ros2 bag play` read (version 5, which every ROS 2 distribution since Humble reads).
//! `/tf_static` is offered with the transient-local durability that `ros2 bag play` needs
//! to latch it.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use super::cdr::Endianness;
use super::encode::{definition, encode, msgtype};
use super::msgs::Ros2Message;
use crate::IoError;

/// The quality of service `rosbag2` records for a topic (YAML, as in `metadata.yaml` and the MCAP channel
/// metadata): reliable, volatile; transient local for `/tf_static`.
fn qos(topic: &str) -> String {
    let durability = if topic == "/tf_static" { 1 } else { 2 };
    format!(
        "- history: 3\n  depth: 0\n  reliability: 1\n  durability: {durability}\n  deadline:\n    \
         sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: \
         854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    \
         nsec: 854775807\n  avoid_ros_namespace_conventions: false"
    )
}

struct Topic {
    channel: u16,
    msgtype: String,
    count: u64,
}

/// A ROS 2 bag being written.
pub struct Ros2BagWriter {
    dir: PathBuf,
    file_name: String,
    writer: ::mcap::Writer<BufWriter<File>>,
    topics: BTreeMap<String, Topic>,
    /// Channel metadata to add when a topic's channel is made.
    extra: BTreeMap<String, BTreeMap<String, String>>,
    sequence: u32,
    start_ns: Option<u64>,
    end_ns: u64,
    count: u64,
}

impl std::fmt::Debug for Ros2BagWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2BagWriter")
            .field("dir", &self.dir)
            .field("count", &self.count)
            .finish_non_exhaustive()
    }
}

impl Ros2BagWriter {
    /// Creates the bag folder `dir` (which must not exist, as with `ros2 bag record -o`) and
    /// its MCAP file `<name>_0.mcap`.
    ///
    /// # Errors
    /// [`IoError::Bag`] if `dir` exists; [`IoError::File`] or [`IoError::Mcap`] if it cannot
    /// be created.
    pub fn create(dir: impl AsRef<Path>) -> Result<Self, IoError> {
        let dir = dir.as_ref().to_path_buf();
        if dir.exists() {
            return Err(IoError::Bag {
                path: dir,
                why: "already exists (a bag is written into a new folder)".into(),
            });
        }
        std::fs::create_dir_all(&dir).map_err(|source| IoError::File {
            file: dir.clone(),
            action: "create",
            source,
        })?;
        let stem = dir.file_name().map_or("bag".into(), |n| n.to_string_lossy().into_owned());
        let file_name = format!("{stem}_0.mcap");
        let path = dir.join(&file_name);
        let file = File::create(&path).map_err(|source| IoError::File {
            file: path.clone(),
            action: "create",
            source,
        })?;
        let writer = ::mcap::WriteOptions::new()
            .compression(Some(::mcap::Compression::Zstd))
            .compression_threads(0)
            .profile("ros2")
            .library(concat!("segslam-io/", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|source| IoError::Mcap { file: path, source })?;
        Ok(Self {
            dir,
            file_name,
            writer,
            topics: BTreeMap::new(),
            extra: BTreeMap::new(),
            sequence: 0,
            start_ns: None,
            end_ns: 0,
            count: 0,
        })
    }

    fn mcap_err(&self, source: ::mcap::McapError) -> IoError {
        IoError::Mcap { file: self.dir.join(&self.file_name), source }
    }

    /// Adds `key: value` to the MCAP channel metadata of `topic` (before its first message).
    ///
    /// # Errors
    /// [`IoError::Bag`] if the topic already has messages.
    pub fn set_topic_metadata(
        &mut self,
        topic: &str,
        key: &str,
        value: &str,
    ) -> Result<(), IoError> {
        if self.topics.contains_key(topic) {
            return Err(IoError::Bag {
                path: self.dir.clone(),
                why: format!("topic {topic} already has messages: its metadata is written"),
            });
        }
        self.extra.entry(topic.to_string()).or_default().insert(key.into(), value.into());
        Ok(())
    }

    /// Writes `msg` on `topic` at bag time `log_time_ns` (ns since the epoch).
    ///
    /// # Errors
    /// [`IoError::Bag`] for a topic already written with another type; [`IoError::Mcap`] if
    /// writing fails.
    pub fn write(
        &mut self,
        topic: &str,
        msg: &Ros2Message,
        log_time_ns: u64,
    ) -> Result<(), IoError> {
        self.write_cdr(topic, msgtype(msg), &encode(msg, Endianness::Little), log_time_ns)
    }

    /// Writes a message already in CDR, of type `msgtype` (`pkg/msg/Name`), on `topic`: for
    /// messages segslam does not build itself (and for tests of damaged bags). A type
    /// segslam does not know gets an empty schema definition.
    ///
    /// # Errors
    /// As [`Ros2BagWriter::write`].
    pub fn write_cdr(
        &mut self,
        topic: &str,
        msgtype: &str,
        data: &[u8],
        log_time_ns: u64,
    ) -> Result<(), IoError> {
        let ty = msgtype;
        let channel = match self.topics.get(topic) {
            Some(t) if t.msgtype == ty => t.channel,
            Some(t) => {
                return Err(IoError::Bag {
                    path: self.dir.clone(),
                    why: format!("topic {topic} is {}, not {ty}", t.msgtype),
                });
            }
            None => {
                let text = definition(ty).unwrap_or_default();
                let schema = self
                    .writer
                    .add_schema(ty, "ros2msg", text.as_bytes())
                    .map_err(|e| self.mcap_err(e))?;
                let mut metadata = self.extra.get(topic).cloned().unwrap_or_default();
                metadata.insert("offered_qos_profiles".to_string(), qos(topic));
                let channel = self
                    .writer
                    .add_channel(schema, topic, "cdr", &metadata)
                    .map_err(|e| self.mcap_err(e))?;
                self.topics.insert(
                    topic.to_string(),
                    Topic { channel, msgtype: ty.to_string(), count: 0 },
                );
                channel
            }
        };
        let header = ::mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer.write_to_known_channel(&header, data).map_err(|e| self.mcap_err(e))?;
        self.sequence = self.sequence.wrapping_add(1);
        if let Some(t) = self.topics.get_mut(topic) {
            t.count += 1;
        }
        self.start_ns = Some(self.start_ns.map_or(log_time_ns, |s| s.min(log_time_ns)));
        self.end_ns = self.end_ns.max(log_time_ns);
        self.count += 1;
        Ok(())
    }

    /// Messages written so far.
    #[must_use]
    pub fn messages(&self) -> u64 {
        self.count
    }

    /// Finishes the MCAP file and writes `metadata.yaml`; returns the bag's folder.
    ///
    /// # Errors
    /// [`IoError::Mcap`] or [`IoError::File`] if writing fails.
    pub fn finish(mut self) -> Result<PathBuf, IoError> {
        self.writer.finish().map_err(|e| self.mcap_err(e))?;
        let start = self.start_ns.unwrap_or(0);
        let duration = self.end_ns.saturating_sub(start);
        let mut y = String::from("rosbag2_bagfile_information:\n  version: 5\n");
        let _ = write!(
            y,
            "  storage_identifier: mcap\n  duration:\n    nanoseconds: {duration}\n  \
             starting_time:\n    nanoseconds_since_epoch: {start}\n  message_count: {}\n  \
             topics_with_message_count:\n",
            self.count
        );
        for (name, t) in &self.topics {
            let q = qos(name);
            let _ = write!(
                y,
                "    - topic_metadata:\n        name: {name}\n        type: {}\n        \
                 serialization_format: cdr\n        offered_qos_profiles: \"{}\"\n      \
                 message_count: {}\n",
                t.msgtype,
                q.replace('\n', "\\n"),
                t.count
            );
        }
        let _ = write!(
            y,
            "  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n    \
             - {0}\n  files:\n    - path: {0}\n      starting_time:\n        \
             nanoseconds_since_epoch: {start}\n      duration:\n        nanoseconds: \
             {duration}\n      message_count: {1}\n",
            self.file_name, self.count
        );
        let path = self.dir.join("metadata.yaml");
        std::fs::write(&path, y).map_err(|source| IoError::File {
            file: path,
            action: "write",
            source,
        })?;
        Ok(self.dir)
    }
}
