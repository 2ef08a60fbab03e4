//! The messages of an MCAP stream, in file order: the mcap crate's linear reader, with the
//! length prefixes of schema and channel records checked before they are parsed.
//!
//! Why not `mcap::io::MessageReader`: the mcap crate (0.26) parses strings and byte arrays
//! through binrw, which reserves a prefixed length in full before reading it, so a 30-byte
//! schema record whose name claims 4 GiB allocates 4 GiB (found by `cargo xtask fuzz`, target
//! `mcap`; `fuzz/regressions/mcap/`). Here only schema, channel and message records are
//! parsed, and only once every length prefix in them fits in the record.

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
    pub(super) fn new(
        source: Box<dyn Read + Send>,
        options: LinearReaderOptions,
        label: PathBuf,
    ) -> Self {
        Self {
            source,
            reader: LinearReader::new_with_options(options.with_emit_chunks(false)),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            past_data_end: false,
            done: false,
            label,
        }
    }

    fn mcap_error(&self, source: McapError) -> IoError {
        IoError::Mcap { file: self.label.clone(), source }
    }

    /// Handles one schema, channel or message record; a message if it is one.
    fn record(&mut self, opcode: u8, body: &[u8]) -> Result<Option<Message<'static>>, IoError> {
        check_lengths(opcode, body).map_err(|why| IoError::Invalid {
            file: self.label.clone(),
            what: "MCAP record".into(),
            why,
        })?;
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
                    if self.past_data_end
                        || !matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE)
                    {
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
