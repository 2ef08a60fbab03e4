//! Line-oriented text input shared by the CARMEN, relations and TUM readers: bounded line
//! length, text checks, gzip detection, and a field cursor that names what it expected.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use crate::error::{END_OF_LINE, IoError, quote};

/// The two magic bytes that start a gzip member.
const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// Opens `path` for reading, transparently decompressing gzip (detected by its magic bytes,
/// not by the file name).
pub(crate) fn open_maybe_gzip(path: &Path) -> Result<Box<dyn BufRead + Send>, IoError> {
    let file = File::open(path).map_err(|source| IoError::File {
        file: path.to_path_buf(),
        action: "open for reading",
        source,
    })?;
    wrap_maybe_gzip(BufReader::with_capacity(1 << 16, file), path)
}

/// Wraps a buffered reader, decompressing it if it starts with the gzip magic bytes.
pub(crate) fn wrap_maybe_gzip<R: BufRead + Send + 'static>(
    mut reader: R,
    label: &Path,
) -> Result<Box<dyn BufRead + Send>, IoError> {
    let head = reader.fill_buf().map_err(|source| IoError::Read {
        file: label.to_path_buf(),
        line: 1,
        source,
    })?;
    if head.starts_with(&GZIP_MAGIC) {
        // MultiGzDecoder: a .gz may hold several members (concatenated gzip files).
        let decoder = flate2::bufread::MultiGzDecoder::new(reader);
        Ok(Box::new(BufReader::with_capacity(1 << 16, decoder)))
    } else {
        Ok(Box::new(reader))
    }
}

/// Reads lines with a length limit (so that a binary file or a missing newline cannot make
/// the reader allocate without bound) and checks that each is text.
pub(crate) struct LineReader<R> {
    inner: R,
    buf: Vec<u8>,
    line: u64,
    max_line_bytes: usize,
    file: PathBuf,
    failed: bool,
}

impl<R: BufRead> LineReader<R> {
    pub(crate) fn new(inner: R, file: PathBuf, max_line_bytes: usize) -> Self {
        Self { inner, buf: Vec::new(), line: 0, max_line_bytes, file, failed: false }
    }

    /// The number of the last line returned (1-based; 0 before the first).
    pub(crate) fn line_number(&self) -> u64 {
        self.line
    }

    /// The next line without its line terminator (`\n`, `\r\n`) and its number (1-based),
    /// `None` at the end of input. After an error it returns `None`.
    pub(crate) fn next_line(&mut self) -> Option<Result<(u64, &str), IoError>> {
        if self.failed {
            return None;
        }
        match self.fill_line() {
            Ok(false) => None,
            Ok(true) => match self.check_text() {
                Ok(()) => {
                    // check_text verified UTF-8; from_utf8 cannot fail here, but stay total.
                    match std::str::from_utf8(&self.buf) {
                        Ok(s) => Some(Ok((self.line, s))),
                        Err(_) => None,
                    }
                }
                Err(e) => {
                    self.failed = true;
                    Some(Err(e))
                }
            },
            Err(e) => {
                self.failed = true;
                Some(Err(e))
            }
        }
    }

    /// Reads the next line into `buf`; false at the end of input.
    fn fill_line(&mut self) -> Result<bool, IoError> {
        self.buf.clear();
        self.line += 1;
        let mut any = false;
        loop {
            let avail = match self.inner.fill_buf() {
                Ok(a) => a,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(source) => {
                    return Err(IoError::Read { file: self.file.clone(), line: self.line, source });
                }
            };
            if avail.is_empty() {
                break;
            }
            any = true;
            let (take, done) = match avail.iter().position(|&b| b == b'\n') {
                Some(i) => (i + 1, true),
                None => (avail.len(), false),
            };
            if self.buf.len() + take > self.max_line_bytes.saturating_add(2) {
                return Err(IoError::parse(
                    &self.file,
                    self.line,
                    "line",
                    "line",
                    format!("a line of at most {} bytes (`max_line_bytes`)", self.max_line_bytes),
                    "a longer line (a binary file, or a file without line breaks?)",
                ));
            }
            self.buf.extend_from_slice(&avail[..take]);
            self.inner.consume(take);
            if done {
                break;
            }
        }
        if !any {
            self.line -= 1;
            return Ok(false);
        }
        if self.buf.last() == Some(&b'\n') {
            self.buf.pop();
        }
        if self.buf.last() == Some(&b'\r') {
            self.buf.pop();
        }
        Ok(true)
    }

    fn check_text(&self) -> Result<(), IoError> {
        let bad = |found: String| {
            IoError::parse(
                &self.file,
                self.line,
                "line",
                "text",
                "UTF-8 text without control bytes (is this a binary file?)",
                found,
            )
        };
        // Tabs are whitespace; every other control byte (NUL, a bare carriage return from old
        // Mac line endings, escape codes, 0x7f) means this is not a text log.
        if let Some(col) = self.buf.iter().position(|&b| (b < 0x20 && b != b'\t') || b == 0x7f) {
            let what = if self.buf[col] == b'\r' {
                " (a bare carriage return: lines must end in \\n or \\r\\n)"
            } else {
                ""
            };
            return Err(bad(format!("byte 0x{:02x} at column {}{what}", self.buf[col], col + 1)));
        }
        if let Err(e) = std::str::from_utf8(&self.buf) {
            let col = e.valid_up_to();
            return Err(bad(format!(
                "invalid UTF-8 byte 0x{:02x} at column {}",
                self.buf.get(col).copied().unwrap_or(0),
                col + 1
            )));
        }
        Ok(())
    }
}

/// A cursor over the whitespace-separated tokens of one line, producing errors that name the
/// file, the line, the record, the field and what was expected.
pub(crate) struct Fields<'a> {
    tokens: Vec<&'a str>,
    pos: usize,
    file: &'a Path,
    line: u64,
    record: &'a str,
}

impl<'a> Fields<'a> {
    pub(crate) fn new(text: &'a str, file: &'a Path, line: u64, record: &'a str) -> Self {
        Self { tokens: text.split_ascii_whitespace().collect(), pos: 0, file, line, record }
    }

    /// Tokens not consumed yet.
    pub(crate) fn remaining(&self) -> usize {
        self.tokens.len() - self.pos
    }

    pub(crate) fn error(&self, field: &str, expected: impl Into<String>, found: String) -> IoError {
        IoError::parse(self.file, self.line, self.record, field, expected, found)
    }

    /// Skips one token (the message keyword).
    pub(crate) fn skip(&mut self) {
        self.pos = (self.pos + 1).min(self.tokens.len());
    }

    pub(crate) fn token(&mut self, field: &str, expected: &str) -> Result<&'a str, IoError> {
        match self.tokens.get(self.pos) {
            Some(t) => {
                self.pos += 1;
                Ok(t)
            }
            None => Err(self.error(field, expected, END_OF_LINE.into())),
        }
    }

    /// A finite number.
    pub(crate) fn f64(&mut self, field: &str) -> Result<f64, IoError> {
        let t = self.token(field, "a finite number")?;
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(self.error(field, "a finite number (not NaN or infinity)", quote(t))),
            Err(_) => Err(self.error(field, "a finite number", quote(t))),
        }
    }

    /// A finite number, with the field name built only on error (for per-beam fields).
    pub(crate) fn f64_indexed(&mut self, prefix: &str, index: usize) -> Result<f64, IoError> {
        match self.tokens.get(self.pos) {
            Some(t) => match t.parse::<f64>() {
                Ok(v) if v.is_finite() => {
                    self.pos += 1;
                    Ok(v)
                }
                Ok(_) => Err(self.error(
                    &format!("{prefix}{index}"),
                    "a finite number (not NaN or infinity)",
                    quote(t),
                )),
                Err(_) => Err(self.error(&format!("{prefix}{index}"), "a finite number", quote(t))),
            },
            None => {
                Err(self.error(&format!("{prefix}{index}"), "a finite number", END_OF_LINE.into()))
            }
        }
    }

    /// A range reading: any number, NaN and infinities included (what laser drivers write for
    /// "no return", REP 117: an invalid beam, not a malformed line), with the field name
    /// built only on error.
    pub(crate) fn range_indexed(&mut self, prefix: &str, index: usize) -> Result<f64, IoError> {
        match self.tokens.get(self.pos) {
            Some(t) => match t.parse::<f64>() {
                Ok(v) => {
                    self.pos += 1;
                    Ok(v)
                }
                Err(_) => Err(self.error(
                    &format!("{prefix}{index}"),
                    "a number (NaN and infinities mean no return)",
                    quote(t),
                )),
            },
            None => Err(self.error(
                &format!("{prefix}{index}"),
                "a number (NaN and infinities mean no return)",
                END_OF_LINE.into(),
            )),
        }
    }

    /// An integer.
    pub(crate) fn i64(&mut self, field: &str) -> Result<i64, IoError> {
        let t = self.token(field, "an integer")?;
        t.parse::<i64>().map_err(|_| self.error(field, "an integer", quote(t)))
    }

    /// A count of items that follow on the line, each one token, with `trailing` more
    /// tokens after them: checked against the tokens actually left before anything is
    /// allocated from it.
    pub(crate) fn count(&mut self, field: &str, trailing: usize) -> Result<usize, IoError> {
        let t = self.token(field, "a count (a non-negative integer)")?;
        let n: usize = t
            .parse()
            .map_err(|_| self.error(field, "a count (a non-negative integer)", quote(t)))?;
        let left = self.remaining().saturating_sub(trailing);
        if n > left {
            return Err(self.error(
                field,
                format!(
                    "at most {left} (the line has {} tokens after `{field}`, {trailing} of them \
                     for the fields after the list)",
                    self.remaining()
                ),
                quote(t),
            ));
        }
        Ok(n)
    }

    /// Nothing left on the line.
    pub(crate) fn end(&self) -> Result<(), IoError> {
        match self.tokens.get(self.pos) {
            None => Ok(()),
            Some(t) => Err(self.error(
                &format!("token {}", self.pos + 1),
                format!("end of line after {} tokens", self.pos),
                quote(t),
            )),
        }
    }
}

/// Reads all of `reader` through a [`LineReader`], calling `each` on every line that is not
/// blank and not a `#` comment.
pub(crate) fn for_each_data_line<R: BufRead>(
    reader: R,
    file: &Path,
    max_line_bytes: usize,
    mut each: impl FnMut(&str, u64) -> Result<(), IoError>,
) -> Result<(), IoError> {
    let mut lines = LineReader::new(reader, file.to_path_buf(), max_line_bytes);
    while let Some(line) = lines.next_line() {
        let (n, line) = line?;
        let trimmed = line.trim_start();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        each(line, n)?;
    }
    Ok(())
}
