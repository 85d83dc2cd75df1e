//! Streaming MCAP reader that locates damage to the byte and can stop cleanly
//! before it. It walks top-level records itself (mcap's own readers do not
//! report offsets) and leaves record decoding to `mcap::parse_record`.

use super::{parse_camera_topic, JsonTopic};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

mod op {
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const METADATA: u8 = 0x0c;
    pub const DATA_END: u8 = 0x0f;
}

/// Message record header: channel u16, sequence u32, log and publish time u64.
const MESSAGE_HEADER: usize = 22;

/// Errors reading a recording. Damage (truncation, corruption) carries the
/// byte offset of the first bad record.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not an MCAP file (bad magic at byte 0)")]
    NotMcap { path: PathBuf },
    #[error("{path}: truncated at byte {offset}")]
    Truncated { path: PathBuf, offset: u64 },
    #[error("{path}: corrupt record at byte {offset}: {reason}")]
    Corrupt {
        path: PathBuf,
        offset: u64,
        reason: String,
    },
    #[error("{path}: unsupported at byte {offset}: {what}")]
    Unsupported {
        path: PathBuf,
        offset: u64,
        what: String,
    },
}

impl ReadError {
    /// Byte offset of the damage, where there is one.
    pub fn offset(&self) -> Option<u64> {
        match self {
            Self::NotMcap { .. } => Some(0),
            Self::Truncated { offset, .. }
            | Self::Corrupt { offset, .. }
            | Self::Unsupported { offset, .. } => Some(*offset),
            Self::Io { .. } => None,
        }
    }

    /// The file itself is bad (the CLI's exit 65), rather than unreadable.
    pub fn is_damage(&self) -> bool {
        !matches!(self, Self::Io { .. })
    }
}

/// What to do about damage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadMode {
    /// Check the whole file's structure at open; damage is an error there.
    Strict,
    /// Yield everything before the damage, then end; see [`RecordingReader::damage`].
    Salvage,
}

/// A channel as the file declares it.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub schema_name: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
    /// Camera index, for camera topics.
    pub camera: Option<usize>,
    pub json: Option<JsonTopic>,
}

/// One message, borrowing the reader's buffers until the next call.
#[derive(Debug, Clone, Copy)]
pub struct MessageRef<'a> {
    pub channel: &'a ChannelInfo,
    pub sequence: u32,
    pub log_time: u64,
    /// Byte offset of the message record.
    pub offset: u64,
    pub data: &'a [u8],
}

#[derive(Debug, Clone, Copy)]
struct Last {
    channel: u16,
    sequence: u32,
    log_time: u64,
    offset: u64,
    in_chunk: bool,
    start: usize,
    end: usize,
}

type Filter = Box<dyn Fn(&ChannelInfo) -> bool + Send>;

/// Reads one MCAP file front to back.
pub struct RecordingReader {
    path: PathBuf,
    file: BufReader<File>,
    file_len: u64,
    pos: u64,
    body: Vec<u8>,
    chunk: Vec<u8>,
    chunk_pos: usize,
    chunk_offset: u64,
    in_chunk: bool,
    schemas: BTreeMap<u16, String>,
    channels: Vec<Option<ChannelInfo>>,
    filter: Option<Filter>,
    wanted: Vec<bool>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    mode: ReadMode,
    damage: Option<ReadError>,
    done: bool,
    new_channel: bool,
}

impl std::fmt::Debug for RecordingReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingReader")
            .field("path", &self.path)
            .field("pos", &self.pos)
            .field("damage", &self.damage)
            .finish_non_exhaustive()
    }
}

fn le_u16(b: &[u8], at: usize) -> u16 {
    let mut a = [0u8; 2];
    a.copy_from_slice(&b[at..at + 2]);
    u16::from_le_bytes(a)
}
fn le_u32(b: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}
fn le_u64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

fn known_opcode(op: u8) -> bool {
    (0x01..=0x0f).contains(&op) || op >= 0x80
}

impl RecordingReader {
    pub fn open(path: &Path, mode: ReadMode) -> Result<Self, ReadError> {
        let io = |source| ReadError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        let file_len = file.metadata().map_err(io)?.len();
        let mut r = Self {
            path: path.to_path_buf(),
            file: BufReader::with_capacity(1 << 18, file),
            file_len,
            pos: 0,
            body: Vec::new(),
            chunk: Vec::new(),
            chunk_pos: 0,
            chunk_offset: 0,
            in_chunk: false,
            schemas: BTreeMap::new(),
            channels: Vec::new(),
            filter: None,
            wanted: Vec::new(),
            metadata: Vec::new(),
            mode,
            damage: None,
            done: false,
            new_channel: false,
        };
        let mut magic = [0u8; 8];
        if r.file.read_exact(&mut magic).is_err() || magic != mcap::MAGIC {
            return Err(ReadError::NotMcap {
                path: path.to_path_buf(),
            });
        }
        r.pos = 8;
        if mode == ReadMode::Strict {
            r.scan()?;
            r.seek(8)?;
        }
        Ok(r)
    }

    /// Messages of channels `keep` rejects are skipped without being read.
    pub fn set_filter(&mut self, keep: impl Fn(&ChannelInfo) -> bool + Send + 'static) {
        let keep: Filter = Box::new(keep);
        for (w, c) in self.wanted.iter_mut().zip(&self.channels) {
            *w = c.as_ref().is_some_and(&keep);
        }
        self.filter = Some(keep);
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Channels declared so far, by id.
    pub fn channels(&self) -> impl Iterator<Item = &ChannelInfo> {
        self.channels.iter().flatten()
    }

    /// Metadata records seen so far, `(name, map)`.
    pub fn metadata(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    /// In salvage mode, the damage that ended reading early.
    pub fn damage(&self) -> Option<&ReadError> {
        self.damage.as_ref()
    }

    fn io(&self, source: std::io::Error) -> ReadError {
        ReadError::Io {
            path: self.path.clone(),
            source,
        }
    }
    fn truncated(&self, offset: u64) -> ReadError {
        ReadError::Truncated {
            path: self.path.clone(),
            offset,
        }
    }
    fn corrupt(&self, offset: u64, reason: impl Into<String>) -> ReadError {
        ReadError::Corrupt {
            path: self.path.clone(),
            offset,
            reason: reason.into(),
        }
    }

    fn seek(&mut self, to: u64) -> Result<(), ReadError> {
        self.file
            .seek(SeekFrom::Start(to))
            .map_err(|e| self.io(e))?;
        self.pos = to;
        Ok(())
    }

    /// Reads the 9-byte record header at `pos`: (opcode, body length).
    fn record_header(&mut self) -> Result<(u8, u64), ReadError> {
        let at = self.pos;
        if at + 9 > self.file_len {
            return Err(self.truncated(at));
        }
        let mut h = [0u8; 9];
        self.file.read_exact(&mut h).map_err(|e| self.io(e))?;
        let (op, len) = (h[0], le_u64(&h, 1));
        if !known_opcode(op) {
            return Err(self.corrupt(at, format!("unknown opcode {op:#04x}")));
        }
        if len > self.file_len - at - 9 {
            return Err(self.truncated(at));
        }
        Ok((op, len))
    }

    /// Structure check of the whole file: every record fits, the data section
    /// ends, and the file closes with the magic.
    fn scan(&mut self) -> Result<(), ReadError> {
        loop {
            let at = self.pos;
            let (op, len) = self.record_header()?;
            if op == op::MESSAGE && len < MESSAGE_HEADER as u64 {
                return Err(self.corrupt(at, "message record too short"));
            }
            if op == op::FOOTER {
                let end = at + 9 + len;
                let mut magic = [0u8; 8];
                self.seek(end)?;
                if end + 8 != self.file_len
                    || self.file.read_exact(&mut magic).is_err()
                    || magic != mcap::MAGIC
                {
                    return Err(self.corrupt(end, "no closing magic after the footer"));
                }
                return Ok(());
            }
            self.seek(at + 9 + len)?;
        }
    }

    /// Reads the body of a `len`-byte record into `self.body`.
    fn read_body(&mut self, len: u64) -> Result<(), ReadError> {
        let n = usize::try_from(len).map_err(|_| self.truncated(self.pos))?;
        self.body.clear();
        self.body.resize(n, 0);
        let r = self.file.read_exact(&mut self.body);
        r.map_err(|e| self.io(e))
    }

    fn add_channel(&mut self, c: mcap::records::Channel) {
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
    fn other_record(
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

    fn handle_record(&mut self, op: u8, at: u64, bytes: &[u8]) -> Result<(), ReadError> {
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
                if !header.compression.is_empty() {
                    let what = format!("chunk compression {:?}", header.compression);
                    return Err(ReadError::Unsupported {
                        path: self.path.clone(),
                        offset: at,
                        what,
                    });
                }
                if header.uncompressed_crc != 0 && crc32fast::hash(&data) != header.uncompressed_crc
                {
                    return Err(self.corrupt(at, "chunk crc mismatch"));
                }
                self.chunk.clear();
                self.chunk.extend_from_slice(&data);
                self.chunk_pos = 0;
                self.chunk_offset = at;
                self.in_chunk = true;
            }
            _ => {}
        }
        Ok(())
    }

    /// Next record inside the current chunk (chunks are never nested).
    fn advance_chunk(&mut self) -> Result<Option<Last>, ReadError> {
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

    fn message(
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

    /// Moves to the next wanted message; with `stop_on_channel`, also stops
    /// (returning `Ok(None)` with `done` unset) after a channel declaration.
    fn advance(&mut self, stop_on_channel: bool) -> Result<Option<Last>, ReadError> {
        loop {
            if stop_on_channel && std::mem::take(&mut self.new_channel) {
                return Ok(None);
            }
            if self.in_chunk {
                if let Some(m) = self.advance_chunk()? {
                    if self.wanted[usize::from(m.channel)] {
                        return Ok(Some(m));
                    }
                }
                continue;
            }
            if self.done {
                return Ok(None);
            }
            let at = self.pos;
            let (op, len) = self.record_header()?;
            let next = at + 9 + len;
            match op {
                op::MESSAGE => {
                    if len < MESSAGE_HEADER as u64 {
                        return Err(self.corrupt(at, "message record too short"));
                    }
                    let mut h = [0u8; 2];
                    self.file.read_exact(&mut h).map_err(|e| self.io(e))?;
                    let ch = usize::from(u16::from_le_bytes(h));
                    if self.channels.get(ch).is_none_or(Option::is_none) {
                        return Err(self.corrupt(at, format!("message on undeclared channel {ch}")));
                    }
                    if !self.wanted[ch] {
                        self.seek(next)?;
                        continue;
                    }
                    self.seek(at + 9)?;
                    self.read_body(len)?;
                    self.pos = next;
                    let end = self.body.len();
                    return self.message(at, false, 0, end).map(Some);
                }
                op::SCHEMA | op::CHANNEL | op::METADATA | op::CHUNK => {
                    self.read_body(len)?;
                    self.pos = next;
                    let end = self.body.len();
                    self.other_record(op, at, false, (0, end))?;
                }
                op::DATA_END | op::FOOTER => {
                    self.done = true;
                    return Ok(None);
                }
                _ => self.seek(next)?,
            }
        }
    }

    /// The next message of a wanted channel, or `None` at the end of the data
    /// (or, salvaging, at the damage).
    pub fn next_message(&mut self) -> Result<Option<MessageRef<'_>>, ReadError> {
        self.next_inner(false)
    }

    fn next_inner(&mut self, stop_on_channel: bool) -> Result<Option<MessageRef<'_>>, ReadError> {
        let last = match self.advance(stop_on_channel) {
            Ok(Some(l)) => l,
            Ok(None) => return Ok(None),
            Err(e) if self.mode == ReadMode::Salvage && e.is_damage() => {
                self.damage = Some(e);
                self.done = true;
                self.in_chunk = false;
                return Ok(None);
            }
            Err(e) => return Err(e),
        };
        let data = if last.in_chunk {
            &self.chunk
        } else {
            &self.body
        };
        let channel = self.channels[usize::from(last.channel)]
            .as_ref()
            .ok_or_else(|| self.corrupt(last.offset, "channel vanished"))?;
        Ok(Some(MessageRef {
            channel,
            sequence: last.sequence,
            log_time: last.log_time,
            offset: last.offset,
            data: &data[last.start..last.end],
        }))
    }

    /// Reads records until camera `index`'s channel is declared (before its
    /// first message, in any valid file); messages passed on the way are lost,
    /// so call this before reading.
    pub fn find_camera(&mut self, index: usize) -> Result<Option<ChannelInfo>, ReadError> {
        loop {
            if let Some(c) = self.channels().find(|c| c.camera == Some(index)) {
                return Ok(Some(c.clone()));
            }
            let got = self.next_inner(true)?.is_some();
            if !got && self.done {
                return Ok(None);
            }
        }
    }
}

pub use super::frameset::{FrameSet, FrameSetReader, FrameSlot};
