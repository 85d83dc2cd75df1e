//! Decoding the records the reader meets: channels, schemas, metadata,
//! chunks and the messages inside them.

use super::{Last, RecordingReader};
use crate::recording::parse_camera_topic;
use crate::recording::records::{
    le_u16, le_u32, le_u64, op, ChannelInfo, ReadError, MESSAGE_HEADER,
};
use crate::recording::JsonTopic;

use std::io::Read;

/// Largest chunk we unpack; larger ones are taken as corrupt headers.
const MAX_CHUNK: u64 = 1 << 30;

impl RecordingReader {
    pub(super) fn add_channel(&mut self, c: mcap::records::Channel) {
        let info = ChannelInfo {
            id: c.id,
            schema_name: self.schemas.get(&c.schema_id).cloned().unwrap_or_default(),
            camera: c
                .metadata
                .get("camera_index")
                .and_then(|s| s.parse().ok())
                .or_else(|| parse_camera_topic(&c.topic)),
            json: JsonTopic::from_topic(&c.topic),
            topic: c.topic,
            message_encoding: c.message_encoding,
            metadata: c.metadata,
        };
        let i = usize::from(info.id);
        if self.channels.len() <= i {
            self.channels.resize(i + 1, None);
            self.wanted.resize(i + 1, false);
        }
        self.wanted[i] = self.filter.as_ref().is_none_or(|f| f(&info));
        self.channels[i] = Some(info);
        self.new_channel = true;
    }

    /// Handles a non-message record held in `bytes` (the body or a chunk slice).
    pub(super) fn other_record(
        &mut self,
        op: u8,
        at: u64,
        in_chunk: bool,
        range: (usize, usize),
    ) -> Result<(), ReadError> {
        // Moved out so the record can borrow it while `self` is updated.
        let src = if in_chunk {
            std::mem::take(&mut self.chunk)
        } else {
            std::mem::take(&mut self.body)
        };
        let r = self.handle_record(op, at, &src[range.0..range.1]);
        if in_chunk {
            self.chunk = src;
        } else {
            self.body = src;
        }
        r
    }

    pub(super) fn handle_record(&mut self, op: u8, at: u64, bytes: &[u8]) -> Result<(), ReadError> {
        let rec = match mcap::parse_record(op, bytes) {
            Ok(r) => r,
            Err(e) => return Err(self.corrupt(at, e.to_string())),
        };
        match rec {
            mcap::records::Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name);
            }
            mcap::records::Record::Channel(c) => self.add_channel(c),
            mcap::records::Record::Metadata(m) => self.metadata.push((m.name, m.metadata)),
            mcap::records::Record::Chunk { header, data } => {
                if header.uncompressed_size > MAX_CHUNK {
                    return Err(self.corrupt(at, "chunk larger than 1 GiB"));
                }
                self.chunk.clear();
                let raw: &[u8] = &data;
                let unpacked = match header.compression.as_str() {
                    "" => {
                        self.chunk.extend_from_slice(raw);
                        Ok(())
                    }
                    "zstd" => ruzstd::decoding::StreamingDecoder::new(raw)
                        .map_err(|e| e.to_string())
                        .and_then(|mut d| {
                            d.read_to_end(&mut self.chunk)
                                .map(drop)
                                .map_err(|e| e.to_string())
                        }),
                    "lz4" => lz4_flex::frame::FrameDecoder::new(raw)
                        .read_to_end(&mut self.chunk)
                        .map(drop)
                        .map_err(|e| e.to_string()),
                    other => {
                        let what = format!("chunk compression {other:?}");
                        return Err(ReadError::Unsupported {
                            path: self.path.clone(),
                            offset: at,
                            what,
                        });
                    }
                };
                if let Err(e) = unpacked {
                    return Err(self.corrupt(at, format!("chunk does not decompress: {e}")));
                }
                if self.chunk.len() as u64 != header.uncompressed_size {
                    return Err(self.corrupt(at, "chunk size differs from its header"));
                }
                if header.uncompressed_crc != 0
                    && crc32fast::hash(&self.chunk) != header.uncompressed_crc
                {
                    return Err(self.corrupt(at, "chunk crc mismatch"));
                }
                self.chunk_pos = 0;
                self.chunk_offset = at;
                self.in_chunk = true;
            }
            _ => {}
        }
        Ok(())
    }

    /// Next record inside the current chunk (chunks are never nested).
    pub(super) fn advance_chunk(&mut self) -> Result<Option<Last>, ReadError> {
        let at = self.chunk_offset;
        let rest = &self.chunk[self.chunk_pos..];
        if rest.is_empty() {
            self.in_chunk = false;
            return Ok(None);
        }
        if rest.len() < 9 {
            return Err(self.corrupt(at, "record cut off inside chunk"));
        }
        let op = rest[0];
        let len = usize::try_from(le_u64(rest, 1)).unwrap_or(usize::MAX);
        if len > rest.len() - 9 {
            return Err(self.corrupt(at, "record overruns its chunk"));
        }
        let start = self.chunk_pos + 9;
        self.chunk_pos = start + len;
        if op == op::MESSAGE {
            return self.message(at, true, start, start + len).map(Some);
        }
        if op == op::CHUNK {
            return Err(self.corrupt(at, "chunk inside chunk"));
        }
        self.other_record(op, at, true, (start, start + len))?;
        Ok(None)
    }

    pub(super) fn message(
        &self,
        at: u64,
        in_chunk: bool,
        start: usize,
        end: usize,
    ) -> Result<Last, ReadError> {
        let b = if in_chunk { &self.chunk } else { &self.body };
        if end - start < MESSAGE_HEADER {
            return Err(self.corrupt(at, "message record too short"));
        }
        let channel = le_u16(b, start);
        if self
            .channels
            .get(usize::from(channel))
            .is_none_or(Option::is_none)
        {
            return Err(self.corrupt(at, format!("message on undeclared channel {channel}")));
        }
        Ok(Last {
            channel,
            sequence: le_u32(b, start + 2),
            log_time: le_u64(b, start + 6),
            offset: at,
            in_chunk,
            start: start + MESSAGE_HEADER,
            end,
        })
    }
}
