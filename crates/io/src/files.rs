//! Creating and writing output files, with every failure reported as [`IoError::File`]
//! naming the file and the action (create, write, flush) that failed.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::error::IoError;

/// The [`IoError::File`] maker for `path` and one action.
pub(crate) fn file_error<'a>(
    path: &'a Path,
    action: &'static str,
) -> impl FnOnce(std::io::Error) -> IoError + 'a {
    move |source| IoError::File { file: path.to_path_buf(), action, source }
}

/// Creates (or truncates) `path` behind a 64 KiB write buffer.
pub(crate) fn create_buffered(path: &Path) -> Result<BufWriter<File>, IoError> {
    let file = File::create(path).map_err(file_error(path, "create"))?;
    Ok(BufWriter::with_capacity(1 << 16, file))
}

/// Creates (or truncates) `path`, lets `write` fill it, and flushes it.
pub(crate) fn write_with(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<(), IoError> {
    let mut w = create_buffered(path)?;
    write(&mut w).map_err(file_error(path, "write"))?;
    w.flush().map_err(file_error(path, "flush"))
}

/// Writes `contents` to `path` at once (creating or truncating it).
pub(crate) fn write_all(path: &Path, contents: impl AsRef<[u8]>) -> Result<(), IoError> {
    std::fs::write(path, contents).map_err(file_error(path, "write"))
}
