//! Record-level pieces of the reader: opcodes, errors, channel and message
//! views.

use super::JsonTopic;
use std::collections::BTreeMap;
use std::path::PathBuf;

pub(super) mod op {
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const METADATA: u8 = 0x0c;
    pub const DATA_END: u8 = 0x0f;
}

/// Message record header: channel u16, sequence u32, log and publish time u64.
pub(super) const MESSAGE_HEADER: usize = 22;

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

pub(super) fn le_u16(b: &[u8], at: usize) -> u16 {
    let mut a = [0u8; 2];
    a.copy_from_slice(&b[at..at + 2]);
    u16::from_le_bytes(a)
}
pub(super) fn le_u32(b: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}
pub(super) fn le_u64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

pub(super) fn known_opcode(op: u8) -> bool {
    (0x01..=0x0f).contains(&op) || op >= 0x80
}
