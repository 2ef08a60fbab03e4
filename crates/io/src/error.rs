//! The crate's error type.

use std::path::{Path, PathBuf};

/// Errors of segslam-io. Each names the file, and for text formats the line number, the field
/// and what was expected there.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    /// A file could not be opened, created, read or written.
    #[error("{}: cannot {action}: {source}", file.display())]
    File {
        /// The file.
        file: PathBuf,
        /// What was being done (`open`, `create`, `write`, …).
        action: &'static str,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// Reading failed in the middle of a file, e.g. a gzip stream cut short or corrupt.
    #[error("{}:{line}: reading failed: {source}", file.display())]
    Read {
        /// The file.
        file: PathBuf,
        /// The line being read (1-based).
        line: u64,
        /// The underlying error (for gzip: "unexpected end of file", "corrupt deflate
        /// stream", a CRC mismatch, …).
        #[source]
        source: std::io::Error,
    },
    /// A line that does not have the expected format (boxed: errors are rare, and a small
    /// `Result` keeps the parsers fast).
    #[error("{0}")]
    Parse(Box<ParseError>),
    /// A file that holds none of the data asked for (an empty file, a file of comments).
    #[error("{}: {what}", file.display())]
    NoData {
        /// The file.
        file: PathBuf,
        /// What is missing.
        what: String,
    },
    /// A JSON document that does not decode.
    #[error("{}: invalid JSON: {source}", file.display())]
    Json {
        /// The file.
        file: PathBuf,
        /// The decoder's error (with its line and column).
        #[source]
        source: serde_json::Error,
    },
    /// The MCAP container is malformed, or writing it failed.
    #[cfg(feature = "mcap")]
    #[error("{}: MCAP: {source}", file.display())]
    Mcap {
        /// The file (or a label for an in-memory buffer).
        file: PathBuf,
        /// The MCAP library's error.
        #[source]
        source: ::mcap::McapError,
    },
    /// A message inside an MCAP file that does not decode.
    #[error("{}: MCAP topic `{topic}`, message at log time {log_time} ns: {why}", file.display())]
    McapMessage {
        /// The file.
        file: PathBuf,
        /// The message's topic.
        topic: String,
        /// The message's log time (ns).
        log_time: u64,
        /// What is wrong with it.
        why: String,
    },
    /// A document that parses but holds an invalid value (e.g. a map segment whose
    /// covariance is not positive semi-definite).
    #[error("{}: invalid {what}: {why}", file.display())]
    Invalid {
        /// The file (or a label for an in-memory buffer).
        file: PathBuf,
        /// What is invalid.
        what: String,
        /// Why.
        why: String,
    },
    /// Data that cannot be written in the requested format.
    #[error("cannot write {what}: {why}")]
    Unwritable {
        /// What was being written.
        what: String,
        /// Why it cannot be.
        why: String,
    },
    /// A configuration value outside its valid range.
    #[error("invalid configuration: {what} = {value}: expected {expected}")]
    Config {
        /// The parameter.
        what: &'static str,
        /// Its value, printed.
        value: String,
        /// The valid range, in words.
        expected: &'static str,
    },
    /// A dataset folder or data root that is missing or incomplete.
    #[error("dataset {name}: {why}")]
    Dataset {
        /// The dataset's name (or folder).
        name: String,
        /// What is wrong.
        why: String,
    },
    /// A ROS 2 bag (folder or file) that cannot be read.
    #[error("{}: ROS 2 bag: {why}", path.display())]
    Bag {
        /// The bag folder or file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
}

/// Where and why a line of a text file does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}:{line}: {record}: field `{field}`: expected {expected}, found {found}", file.display())]
pub struct ParseError {
    /// The file.
    pub file: PathBuf,
    /// The line (1-based).
    pub line: u64,
    /// The kind of line (`FLASER`, `ODOM`, `relation`, `TUM pose`, …).
    pub record: String,
    /// The field, named as in the format's description (`num_readings`, `r_17`,
    /// `ipc_timestamp`, …).
    pub field: String,
    /// What the field must hold.
    pub expected: String,
    /// What was there (quoted and shortened), or `end of line`.
    pub found: String,
}

impl IoError {
    /// A parse error.
    pub(crate) fn parse(
        file: &Path,
        line: u64,
        record: &str,
        field: &str,
        expected: impl Into<String>,
        found: impl Into<String>,
    ) -> Self {
        Self::Parse(Box::new(ParseError {
            file: file.to_path_buf(),
            line,
            record: record.to_string(),
            field: field.to_string(),
            expected: expected.into(),
            found: found.into(),
        }))
    }

    /// The line number of a parse or read error, if it has one.
    #[must_use]
    pub fn line(&self) -> Option<u64> {
        match self {
            Self::Parse(p) => Some(p.line),
            Self::Read { line, .. } => Some(*line),
            _ => None,
        }
    }

    /// The field of a parse error, if it is one.
    #[must_use]
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::Parse(p) => Some(&p.field),
            _ => None,
        }
    }
}

/// Quotes a token for an error message, shortened to at most 40 characters.
pub(crate) fn quote(token: &str) -> String {
    const MAX: usize = 40;
    if token.chars().count() <= MAX {
        format!("{token:?}")
    } else {
        let short: String = token.chars().take(MAX).collect();
        format!("{short:?}…")
    }
}

/// What a missing token is reported as.
pub(crate) const END_OF_LINE: &str = "end of line";
