//! Frame sets: every camera's frame of one frame-set number, in file order.

use super::proto::decode_compressed_image;
use super::reader::{MessageRef, ReadError, ReadMode, RecordingReader};
use super::JsonTopic;
use std::path::Path;

/// One camera's frame within a set; buffers are reused from set to set.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FrameSlot {
    pub present: bool,
    pub timestamp_ns: u64,
    /// The JPEG bytes (the `data` of the `foxglove.CompressedImage`).
    pub jpeg: Vec<u8>,
}

/// All messages of one frame-set number.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FrameSet {
    pub index: u32,
    /// By camera index; `present` is false for a camera missing from this set.
    pub frames: Vec<FrameSlot>,
    /// The `/ground_truth` JSON of this set, empty when none.
    pub ground_truth: Vec<u8>,
    /// The `/vehicle_state` JSON of this set, empty when none.
    pub vehicle_state: Vec<u8>,
    started: bool,
}

impl FrameSet {
    fn clear(&mut self) {
        self.started = false;
        self.ground_truth.clear();
        self.vehicle_state.clear();
        for f in &mut self.frames {
            f.present = false;
            f.jpeg.clear();
        }
    }

    fn take(&mut self, m: &MessageRef<'_>) -> Result<(), String> {
        self.index = m.sequence;
        self.started = true;
        if let Some(cam) = m.channel.camera {
            let img = decode_compressed_image(m.data)
                .ok_or_else(|| "camera message is not a CompressedImage".to_string())?;
            if self.frames.len() <= cam {
                self.frames.resize(cam + 1, FrameSlot::default());
            }
            let slot = &mut self.frames[cam];
            slot.present = true;
            slot.timestamp_ns = m.log_time;
            slot.jpeg.clear();
            slot.jpeg.extend_from_slice(img.data);
        } else if m.channel.json == Some(JsonTopic::GroundTruth) {
            self.ground_truth.clear();
            self.ground_truth.extend_from_slice(m.data);
        } else if m.channel.json == Some(JsonTopic::VehicleState) {
            self.vehicle_state.clear();
            self.vehicle_state.extend_from_slice(m.data);
        }
        Ok(())
    }
}

/// Iterates the frame sets of a recording in file order.
#[derive(Debug)]
pub struct FrameSetReader {
    reader: RecordingReader,
    cur: FrameSet,
    next: FrameSet,
    finished: bool,
}

impl FrameSetReader {
    pub fn open(path: &Path, mode: ReadMode) -> Result<Self, ReadError> {
        let mut reader = RecordingReader::open(path, mode)?;
        reader.set_filter(|c| {
            c.camera.is_some()
                || matches!(
                    c.json,
                    Some(JsonTopic::GroundTruth | JsonTopic::VehicleState)
                )
        });
        Ok(Self {
            reader,
            cur: FrameSet::default(),
            next: FrameSet::default(),
            finished: false,
        })
    }

    /// The underlying reader (channels, metadata, damage).
    pub fn reader(&self) -> &RecordingReader {
        &self.reader
    }

    /// The next set, or `None` at the end (or, salvaging, at the damage).
    pub fn next_set(&mut self) -> Result<Option<&FrameSet>, ReadError> {
        std::mem::swap(&mut self.cur, &mut self.next);
        self.next.clear();
        if self.finished {
            return Ok(None);
        }
        loop {
            let Some(m) = self.reader.next_message()? else {
                self.finished = true;
                return Ok(self.cur.started.then_some(&self.cur));
            };
            let done = self.cur.started && m.sequence != self.cur.index;
            let target = if done { &mut self.next } else { &mut self.cur };
            let offset = m.offset;
            if let Err(reason) = target.take(&m) {
                return Err(ReadError::Corrupt {
                    path: self.reader.path().to_path_buf(),
                    offset,
                    reason,
                });
            }
            if done {
                let n = self.cur.frames.len().max(self.next.frames.len());
                self.cur.frames.resize(n, FrameSlot::default());
                return Ok(Some(&self.cur));
            }
        }
    }
}
