//! The messages of an MCAP stream, in file order: the mcap crate's linear reader for the
//! top-level records, with the length prefixes of schema and channel records checked before
//! they are parsed, and chunks opened here.
//!
//! Why not `mcap::io::MessageReader`: the mcap crate (0.26) parses strings and byte arrays
//! through binrw, which reserves a prefixed length in full before reading it, so a 30-byte
//! schema record whose name claims 4 GiB allocates 4 GiB (found by `cargo xtask fuzz`, target
//! `mcap`; `fuzz/regressions/mcap/`). Here only schema, channel and message records are
//! parsed, and only once every length prefix in them fits in the record.
//!
//! Why chunks are opened here, not by the linear reader: its chunk loop (0.26,
//! `sans_io/linear_reader.rs`) subtracts a record's length from what is left of an
//! uncompressed chunk without checking it, so a record that claims more than its chunk holds
//! overflows (a panic with overflow checks, reading past the chunk without them; found by
//! `cargo xtask fuzz`, target `mcap`). [`open_chunk`] checks every length of the chunk header,
//! decompresses to at most the declared size (itself under the record limit), checks the
//! size and the CRC, and the records inside are split with their lengths checked.

use std::borrow::Cow;
use std::collections::HashMap;
use std::collections::hash_map::Entry;
use std::io::Read;
use std::path::PathBuf;
use std::sync::Arc;

use ::mcap::records::{Record, op};
use ::mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use ::mcap::{Channel, McapError, Message, Schema};

use crate::IoError;

/// Streams the messages of an MCAP file.
pub(crate) struct Messages {
    source: Box<dyn Read + Send>,
    reader: LinearReader,
    schemas: HashMap<u16, Arc<Schema<'static>>>,
    channels: HashMap<u16, Arc<Channel<'static>>>,
    past_data_end: bool,
    done: bool,
    label: PathBuf,
    /// Largest decompressed chunk accepted (bytes): the reader's record limit.
    limit: usize,
    /// The records of the chunk being read, and where the next one starts.
    chunk: Vec<u8>,
    chunk_pos: usize,
}

/// A little-endian `u32` at `pos` of `body`, if there.
fn u32_at(body: &[u8], pos: usize) -> Option<u32> {
    let bytes = body.get(pos..pos.checked_add(4)?)?;
    Some(u32::from_le_bytes(bytes.try_into().ok()?))
}

/// A little-endian `u64` at `pos` of `body`, if there.
fn u64_at(body: &[u8], pos: usize) -> Option<u64> {
    let bytes = body.get(pos..pos.checked_add(8)?)?;
    Some(u64::from_le_bytes(bytes.try_into().ok()?))
}

/// The uncompressed records of a chunk record's `body` (MCAP spec: start and end time,
/// uncompressed size, uncompressed CRC, compression, records), decompressed to at most
/// `limit` bytes; every length is checked against what the record holds before it is used.
pub(crate) fn open_chunk(body: &[u8], limit: usize) -> Result<Vec<u8>, String> {
    const HEADER: usize = 8 + 8 + 8 + 4;
    if body.len() < HEADER + 4 {
        return Err(format!("chunk: {} bytes, shorter than its header", body.len()));
    }
    let declared = u64_at(body, 16).unwrap_or(0);
    let crc = u32_at(body, 24).unwrap_or(0);
    let name_len = u32_at(body, HEADER).unwrap_or(0) as usize;
    let name_start = HEADER + 4;
    let Some(name) = name_start.checked_add(name_len).and_then(|end| body.get(name_start..end))
    else {
        return Err(format!(
            "chunk compression: {name_len} bytes claimed, {} left in the record",
            body.len() - name_start
        ));
    };
    let records_at = name_start + name_len;
    let Some(records_len) = u64_at(body, records_at) else {
        return Err("chunk: the record ends before the length of its records".into());
    };
    let left = body.len() - records_at - 8;
    let records_len = usize::try_from(records_len).unwrap_or(usize::MAX);
    if records_len > left {
        return Err(format!(
            "chunk records: {records_len} bytes claimed, {left} left in the record"
        ));
    }
    let records = &body[records_at + 8..records_at + 8 + records_len];
    let size = match usize::try_from(declared) {
        Ok(n) if n <= limit => n,
        _ => {
            return Err(format!(
                "chunk: uncompressed size {declared} bytes is over the record limit of {limit}"
            ));
        }
    };
    let data = match name {
        b"" => records.to_vec(),
        b"zstd" => inflate(zstd::stream::read::Decoder::new(records), size, "zstd")?,
        b"lz4" => inflate(lz4::Decoder::new(records), size, "lz4")?,
        other => {
            return Err(format!(
                "chunk: unsupported compression {:?}",
                String::from_utf8_lossy(other)
            ));
        }
    };
    if data.len() != size {
        return Err(format!(
            "chunk: {} bytes of records, {size} declared as its uncompressed size",
            data.len()
        ));
    }
    if crc != 0 {
        let calculated = crc32fast::hash(&data);
        if calculated != crc {
            return Err(format!("chunk: CRC {calculated:#010x} of its records, {crc:#010x} saved"));
        }
    }
    Ok(data)
}

/// Everything `decoder` gives, up to one byte more than `size` (so that too much shows).
fn inflate(
    decoder: std::io::Result<impl Read>,
    size: usize,
    what: &str,
) -> Result<Vec<u8>, String> {
    let decoder = decoder.map_err(|e| format!("chunk: {what} decoder: {e}"))?;
    let mut out = Vec::with_capacity(size);
    decoder
        .take(size as u64 + 1)
        .read_to_end(&mut out)
        .map_err(|e| format!("chunk: {what} decompression failed: {e}"))?;
    Ok(out)
}

/// The next record `(opcode, body)` of a chunk's records from `*pos`, its length checked.
fn next_chunk_record<'a>(records: &'a [u8], pos: &mut usize) -> Result<(u8, &'a [u8]), String> {
    let left = records.len() - *pos;
    let (Some(&opcode), Some(len)) = (records.get(*pos), u64_at(records, *pos + 1)) else {
        return Err(format!("chunk: {left} bytes left, too few for a record's opcode and length"));
    };
    let len = usize::try_from(len).unwrap_or(usize::MAX);
    if len > left - 9 {
        return Err(format!(
            "chunk: record {opcode:#04x} claims {len} bytes, {} left in the chunk",
            left - 9
        ));
    }
    let body = &records[*pos + 9..*pos + 9 + len];
    *pos += 9 + len;
    Ok((opcode, body))
}

/// Reads a `u32` length prefix from `body` at `*pos` and skips that many bytes, failing if
/// they are not all there.
fn skip_prefixed(body: &[u8], pos: &mut usize, what: &str) -> Result<(), String> {
    let left = body.len().saturating_sub(*pos);
    let Some(prefix) = body.get(*pos..*pos + 4) else {
        return Err(format!("{what}: the record ends before its length ({left} bytes left)"));
    };
    let len = u32::from_le_bytes([prefix[0], prefix[1], prefix[2], prefix[3]]) as usize;
    if len > left - 4 {
        return Err(format!("{what}: {len} bytes claimed, {} left in the record", left - 4));
    }
    *pos += 4 + len;
    Ok(())
}

/// Checks every length prefix of a schema or channel record against the record's size.
fn check_lengths(opcode: u8, body: &[u8]) -> Result<(), String> {
    match opcode {
        op::SCHEMA => {
            let mut pos = 2; // id
            skip_prefixed(body, &mut pos, "schema name")?;
            skip_prefixed(body, &mut pos, "schema encoding")?;
            skip_prefixed(body, &mut pos, "schema data")
        }
        op::CHANNEL => {
            let mut pos = 4; // id, schema id
            skip_prefixed(body, &mut pos, "channel topic")?;
            skip_prefixed(body, &mut pos, "channel message encoding")?;
            let map_start = pos + 4;
            skip_prefixed(body, &mut pos, "channel metadata")?;
            let mut entry = map_start;
            while entry < pos {
                skip_prefixed(&body[..pos], &mut entry, "channel metadata key")?;
                skip_prefixed(&body[..pos], &mut entry, "channel metadata value")?;
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

impl Messages {
    pub(super) fn new(source: Box<dyn Read + Send>, limit: usize, label: PathBuf) -> Self {
        let options =
            LinearReaderOptions::default().with_record_length_limit(limit).with_emit_chunks(true);
        Self {
            source,
            reader: LinearReader::new_with_options(options),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            past_data_end: false,
            done: false,
            label,
            limit,
            chunk: Vec::new(),
            chunk_pos: 0,
        }
    }

    fn invalid(&self, why: String) -> IoError {
        IoError::Invalid { file: self.label.clone(), what: "MCAP record".into(), why }
    }

    /// The next message of the open chunk, if it has one left.
    fn next_in_chunk(&mut self) -> Option<Result<Message<'static>, IoError>> {
        while self.chunk_pos < self.chunk.len() {
            let records = std::mem::take(&mut self.chunk);
            let item = match next_chunk_record(&records, &mut self.chunk_pos) {
                Ok((opcode, body)) if matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE) => {
                    self.record(opcode, body).transpose()
                }
                Ok(_) => None,
                Err(why) => Some(Err(self.invalid(why))),
            };
            self.chunk = records;
            if item.is_some() {
                return item;
            }
        }
        None
    }

    fn mcap_error(&self, source: McapError) -> IoError {
        IoError::Mcap { file: self.label.clone(), source }
    }

    /// Handles one schema, channel or message record; a message if it is one.
    fn record(&mut self, opcode: u8, body: &[u8]) -> Result<Option<Message<'static>>, IoError> {
        check_lengths(opcode, body).map_err(|why| self.invalid(why))?;
        match ::mcap::parse_record(opcode, body).map_err(|e| self.mcap_error(e))? {
            Record::Schema { header, data } => {
                if header.id == 0 {
                    return Err(self.mcap_error(McapError::InvalidSchemaId));
                }
                let schema = Schema {
                    id: header.id,
                    name: header.name,
                    encoding: header.encoding,
                    data: Cow::Owned(data.into_owned()),
                };
                match self.schemas.entry(schema.id) {
                    Entry::Occupied(e) => {
                        let old = e.get();
                        if old.name != schema.name
                            || old.encoding != schema.encoding
                            || old.data != schema.data
                        {
                            let name = schema.name.clone();
                            return Err(self.mcap_error(McapError::ConflictingSchemas(name)));
                        }
                    }
                    Entry::Vacant(e) => {
                        e.insert(Arc::new(schema));
                    }
                }
                Ok(None)
            }
            Record::Channel(c) => {
                let schema = match c.schema_id {
                    0 => None,
                    id => match self.schemas.get(&id) {
                        Some(s) => Some(Arc::clone(s)),
                        None => return Err(self.mcap_error(McapError::UnknownSchema(c.topic, id))),
                    },
                };
                let channel = Channel {
                    id: c.id,
                    topic: c.topic,
                    schema,
                    message_encoding: c.message_encoding,
                    metadata: c.metadata,
                };
                match self.channels.entry(channel.id) {
                    Entry::Occupied(e) => {
                        let old = e.get();
                        let same = old.topic == channel.topic
                            && old.schema.as_ref().map(|s| s.id)
                                == channel.schema.as_ref().map(|s| s.id)
                            && old.message_encoding == channel.message_encoding
                            && old.metadata == channel.metadata;
                        if !same {
                            let topic = channel.topic.clone();
                            return Err(self.mcap_error(McapError::ConflictingChannels(topic)));
                        }
                    }
                    Entry::Vacant(e) => {
                        e.insert(Arc::new(channel));
                    }
                }
                Ok(None)
            }
            Record::Message { header, data } => {
                let Some(channel) = self.channels.get(&header.channel_id) else {
                    let e = McapError::UnknownChannel(header.sequence, header.channel_id);
                    return Err(self.mcap_error(e));
                };
                Ok(Some(Message {
                    channel: Arc::clone(channel),
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: Cow::Owned(data.into_owned()),
                }))
            }
            _ => Ok(None),
        }
    }

    fn next_message(&mut self) -> Option<Result<Message<'static>, IoError>> {
        loop {
            if let Some(item) = self.next_in_chunk() {
                return Some(item);
            }
            let event = match self.reader.next_event()? {
                Ok(event) => event,
                Err(e) => return Some(Err(self.mcap_error(e))),
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let read = loop {
                        match self.source.read(self.reader.insert(need)) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                            Err(e) => return Some(Err(self.mcap_error(McapError::Io(e)))),
                        }
                    };
                    self.reader.notify_read(read);
                }
                LinearReadEvent::Record { opcode, data } => {
                    if opcode == op::DATA_END {
                        self.past_data_end = true;
                        continue;
                    }
                    if self.past_data_end {
                        continue;
                    }
                    if opcode == op::CHUNK {
                        match open_chunk(data, self.limit) {
                            Ok(records) => {
                                self.chunk = records;
                                self.chunk_pos = 0;
                            }
                            Err(why) => return Some(Err(self.invalid(why))),
                        }
                        continue;
                    }
                    if !matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE) {
                        continue;
                    }
                    // The record borrows the reader's buffer: copy what a message keeps.
                    let body = data.to_vec();
                    match self.record(opcode, &body) {
                        Ok(Some(m)) => return Some(Ok(m)),
                        Ok(None) => {}
                        Err(e) => return Some(Err(e)),
                    }
                }
            }
        }
    }
}

impl Iterator for Messages {
    type Item = Result<Message<'static>, IoError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let item = self.next_message();
        if !matches!(item, Some(Ok(_))) {
            self.done = true;
        }
        item
    }
}
