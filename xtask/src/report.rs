//! What every report of the xtask carries: where and when it was made ([`Provenance`]), and
//! writing JSON reports.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use serde::Serialize;

/// Where and when a report was made.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Provenance {
    /// The task (`cargo xtask eval`, `cargo xtask run`, ...).
    pub(crate) tool: &'static str,
    /// The task's arguments.
    pub(crate) command: String,
    /// `git rev-parse HEAD`, with `+dirty` when tracked files are modified.
    pub(crate) git_revision: String,
    /// The machine.
    pub(crate) host: String,
    /// Seconds since the Unix epoch.
    pub(crate) unix_time: u64,
}

/// The provenance of a report made now by `tool`.
pub(crate) fn provenance(tool: &'static str) -> Provenance {
    let git = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into());
    let dirty = std::process::Command::new("git")
        .args(["status", "--porcelain", "--untracked-files=no"])
        .output()
        .ok()
        .is_some_and(|o| !o.stdout.is_empty());
    let host = std::fs::read_to_string("/etc/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".into());
    Provenance {
        tool,
        command: std::env::args().skip(1).collect::<Vec<_>>().join(" "),
        git_revision: if dirty { format!("{git}+dirty") } else { git },
        host,
        unix_time: SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs()),
    }
}

/// Writes `value` as pretty JSON (and a final newline), creating the folder.
pub(crate) fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}

/// `target/segslam/<sub>` in the workspace, wherever the task runs from.
pub(crate) fn workspace_target(sub: &str) -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = manifest.parent().unwrap_or(manifest);
    root.join("target").join("segslam").join(sub)
}
