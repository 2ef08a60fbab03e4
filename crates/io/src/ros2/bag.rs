//! ROS 2 bags on disk: a bag folder (`metadata.yaml` and its `.mcap` or `.db3` files, as
//! `ros2 bag record` writes it) or a single `.mcap` or `.db3` file, read into memory as raw
//! messages in storage order with their topic, type and bag time.
//!
//! MCAP storage (the default since ROS 2 Iron) needs the `mcap` feature, `SQLite` storage (the
//! default before) the `sqlite` feature; both are on by default.

use std::path::{Path, PathBuf};

use crate::IoError;

/// Which storage a bag file uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Storage {
    /// MCAP (`.mcap`, `storage_identifier: mcap`).
    Mcap,
    /// `SQLite` 3 (`.db3`, `storage_identifier: sqlite3`).
    Sqlite,
}

/// One message of a bag, not decoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagMessage {
    /// Its topic.
    pub topic: String,
    /// Its type (`sensor_msgs/msg/LaserScan`).
    pub msgtype: String,
    /// When it was recorded (ns since the epoch).
    pub bag_time_ns: i64,
    /// Its CDR bytes.
    pub data: Vec<u8>,
}

/// A topic of a bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Its name.
    pub name: String,
    /// Its message type.
    pub msgtype: String,
    /// Its messages in the bag.
    pub count: usize,
    /// Its MCAP channel metadata (`offered_qos_profiles`, and segslam's own keys such as
    /// [`super::log::EXACT_SCAN_LAYOUTS`]); empty for `SQLite` storage.
    pub metadata: std::collections::BTreeMap<String, String>,
}

/// A whole bag in memory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ros2Bag {
    /// The folder or file it was read from.
    pub path: PathBuf,
    /// Its storage.
    pub storage: Storage,
    /// Its topics in name order.
    pub topics: Vec<TopicInfo>,
    /// Every message, file by file in the bag's order, each file in storage order (MCAP:
    /// file order; `SQLite`: by row id, the order they were written in).
    pub messages: Vec<BagMessage>,
}

fn bag_error(path: &Path, why: impl Into<String>) -> IoError {
    IoError::Bag { path: path.to_path_buf(), why: why.into() }
}

impl Ros2Bag {
    /// Opens a bag folder (its `metadata.yaml` names the storage and the files; without it,
    /// every `.mcap` or `.db3` file of the folder in name order) or a single bag file.
    ///
    /// # Errors
    /// A path that is neither, a folder without bag files, a storage not built in, and any
    /// error reading a file (with the file and why).
    pub fn open(path: impl AsRef<Path>) -> Result<Self, IoError> {
        let path = path.as_ref();
        let files = if path.is_dir() {
            bag_files(path)?
        } else if path.is_file() {
            vec![(path.to_path_buf(), storage_of(path)?)]
        } else {
            return Err(bag_error(path, "no such bag folder or file"));
        };
        let storage = files[0].1;
        if files.iter().any(|(_, s)| *s != storage) {
            return Err(bag_error(path, "a bag mixes MCAP and SQLite files"));
        }
        let mut messages = Vec::new();
        let mut metadata = std::collections::BTreeMap::new();
        for (file, storage) in &files {
            match storage {
                Storage::Mcap => read_mcap(file, &mut messages, &mut metadata)?,
                Storage::Sqlite => read_sqlite(file, &mut messages)?,
            }
        }
        let mut topics: Vec<TopicInfo> = Vec::new();
        for m in &messages {
            match topics.iter_mut().find(|t| t.name == m.topic) {
                Some(t) if t.msgtype == m.msgtype => t.count += 1,
                Some(t) => {
                    return Err(bag_error(
                        path,
                        format!("topic {} has two types: {} and {}", t.name, t.msgtype, m.msgtype),
                    ));
                }
                None => topics.push(TopicInfo {
                    name: m.topic.clone(),
                    msgtype: m.msgtype.clone(),
                    count: 1,
                    metadata: metadata.get(&m.topic).cloned().unwrap_or_default(),
                }),
            }
        }
        topics.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(Self { path: path.to_path_buf(), storage, topics, messages })
    }

    /// The topics of a type, in name order.
    pub fn topics_of<'a>(&'a self, msgtype: &'a str) -> impl Iterator<Item = &'a TopicInfo> + 'a {
        self.topics.iter().filter(move |t| t.msgtype == msgtype)
    }
}

fn storage_of(file: &Path) -> Result<Storage, IoError> {
    match file.extension().and_then(|e| e.to_str()) {
        Some("mcap") => Ok(Storage::Mcap),
        Some("db3") => Ok(Storage::Sqlite),
        _ => Err(bag_error(file, "not a bag file: expected a .mcap or .db3 file, or a bag folder")),
    }
}

/// The files of a bag folder: from `metadata.yaml`'s `relative_file_paths` when it is there,
/// else every `.mcap`/`.db3` file in name order.
fn bag_files(dir: &Path) -> Result<Vec<(PathBuf, Storage)>, IoError> {
    let metadata = dir.join("metadata.yaml");
    let mut names = Vec::new();
    if metadata.is_file() {
        let text = std::fs::read_to_string(&metadata).map_err(|source| IoError::File {
            file: metadata.clone(),
            action: "read",
            source,
        })?;
        names = relative_file_paths(&text);
        if names.is_empty() {
            return Err(bag_error(&metadata, "no `relative_file_paths` entries"));
        }
    } else {
        let entries = std::fs::read_dir(dir).map_err(|source| IoError::File {
            file: dir.to_path_buf(),
            action: "list",
            source,
        })?;
        for e in entries.flatten() {
            let p = e.path();
            if storage_of(&p).is_ok() {
                names.push(e.file_name().to_string_lossy().into_owned());
            }
        }
        names.sort();
        if names.is_empty() {
            return Err(bag_error(
                dir,
                "a folder without metadata.yaml and without .mcap or .db3 files",
            ));
        }
    }
    names
        .into_iter()
        .map(|n| {
            let p = dir.join(&n);
            if p.is_file() {
                Ok((p.clone(), storage_of(&p)?))
            } else {
                Err(bag_error(dir, format!("metadata.yaml names {n}, which is not in the folder")))
            }
        })
        .collect()
}

/// The `relative_file_paths` list of a rosbag2 `metadata.yaml` (block style, as rosbag2 and
/// rosbags write it).
fn relative_file_paths(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut inside: Option<usize> = None;
    for line in text.lines() {
        let indent = line.len() - line.trim_start().len();
        let t = line.trim();
        if let Some(level) = inside {
            if let Some(item) = t.strip_prefix("- ")
                && indent >= level
            {
                out.push(item.trim().trim_matches(['\'', '"']).to_string());
                continue;
            }
            if !t.is_empty() {
                inside = None;
            }
        }
        if t == "relative_file_paths:" {
            inside = Some(indent);
        }
    }
    out
}

/// Channel metadata by topic.
type TopicMetadata = std::collections::BTreeMap<String, std::collections::BTreeMap<String, String>>;

#[cfg(feature = "mcap")]
fn read_mcap(
    file: &Path,
    out: &mut Vec<BagMessage>,
    metadata: &mut TopicMetadata,
) -> Result<(), IoError> {
    // The checked reader of segslam's MCAP input: every record length and length prefix
    // checked against the file before anything is allocated.
    let config = crate::mcap::McapReadConfig::default();
    for m in crate::mcap::McapSource::raw_messages(file, &config)? {
        let m = m?;
        let msgtype = m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        if m.channel.message_encoding != "cdr" {
            return Err(bag_error(
                file,
                format!(
                    "topic {}: message encoding `{}`, expected `cdr` (a ROS 2 bag)",
                    m.channel.topic, m.channel.message_encoding
                ),
            ));
        }
        if !metadata.contains_key(&m.channel.topic) {
            metadata.insert(m.channel.topic.clone(), m.channel.metadata.clone());
        }
        let bag_time_ns = i64::try_from(m.log_time).map_err(|_| {
            bag_error(
                file,
                format!("topic {}: log time {} ns out of range", m.channel.topic, m.log_time),
            )
        })?;
        out.push(BagMessage {
            topic: m.channel.topic.clone(),
            msgtype,
            bag_time_ns,
            data: m.data.into_owned(),
        });
    }
    Ok(())
}

#[cfg(not(feature = "mcap"))]
fn read_mcap(
    file: &Path,
    _out: &mut Vec<BagMessage>,
    _metadata: &mut TopicMetadata,
) -> Result<(), IoError> {
    Err(bag_error(file, "MCAP storage needs segslam-io's `mcap` feature"))
}

#[cfg(feature = "sqlite")]
fn read_sqlite(file: &Path, out: &mut Vec<BagMessage>) -> Result<(), IoError> {
    use rusqlite::{Connection, OpenFlags};
    let sql = |e: rusqlite::Error| bag_error(file, format!("SQLite: {e}"));
    let db = Connection::open_with_flags(file, OpenFlags::SQLITE_OPEN_READ_ONLY).map_err(sql)?;
    let mut query = db
        .prepare(
            "SELECT topics.name, topics.type, topics.serialization_format, messages.timestamp, \
             messages.data FROM messages JOIN topics ON messages.topic_id = topics.id \
             ORDER BY messages.id",
        )
        .map_err(sql)?;
    let rows = query
        .query_map([], |r| {
            Ok((
                r.get::<_, String>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, String>(2)?,
                r.get::<_, i64>(3)?,
                r.get::<_, Vec<u8>>(4)?,
            ))
        })
        .map_err(sql)?;
    for row in rows {
        let (topic, msgtype, format, bag_time_ns, data) = row.map_err(sql)?;
        if format != "cdr" {
            return Err(bag_error(
                file,
                format!("topic {topic}: serialization format `{format}`, expected `cdr`"),
            ));
        }
        out.push(BagMessage { topic, msgtype, bag_time_ns, data });
    }
    Ok(())
}

#[cfg(not(feature = "sqlite"))]
fn read_sqlite(file: &Path, _out: &mut Vec<BagMessage>) -> Result<(), IoError> {
    Err(bag_error(file, "SQLite storage needs segslam-io's `sqlite` feature"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_file_paths_of_rosbag2_metadata() {
        let text = "rosbag2_bagfile_information:\n  files:\n  - path: a.db3\n  relative_file_paths:\n  - a_0.db3\n  - 'a_1.db3'\n  ros_distro: humble\n";
        assert_eq!(relative_file_paths(text), ["a_0.db3", "a_1.db3"]);
        assert!(relative_file_paths("x: 1\n").is_empty());
    }
}
