//! Recording from the running pipeline without ever blocking it: the caller
//! copies into a preallocated buffer and hands it to a writer thread; when
//! the writer falls behind (slow disk, JPEG encoding) there is no free buffer
//! and the message is dropped and counted.
//!
//! JSON messages (detections, sectors, health, vehicle state) have a pool of
//! their own: a backlog of camera frames to encode must not take the small
//! records of what halo decided with it.
//!
//! A stop (SIGTERM) must not wait for a long queue of JPEG encodes:
//! [`Recorder::finish_quickly`] drops the camera frames still queued (counted)
//! and writes the rest, so the file closes valid up to the stop.

use super::recorder_thread::{write_loop, Counters, Job, Kind};
use super::writer::{RecordingWriter, WriteError, WriterOptions};
use super::{JsonTopic, RecordingInfo};
use crate::camera::PixelFormat;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

/// Counters of a recorder, readable while it runs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecorderStats {
    pub written: u64,
    /// Messages dropped because the writer was behind.
    pub dropped: u64,
    /// Messages the writer failed to write.
    pub failed: u64,
}

/// Runs on the writer thread before each message is written: tests inject a
/// slow disk with it.
pub type WriteGate = Box<dyn FnMut() + Send>;

/// JSON buffers: 4 messages a frame set, so about 1.6 s at 10 Hz of a writer
/// busy with frames.
const JSON_QUEUE: usize = 64;
/// Initial capacity of a JSON buffer (a frame set's detections; it grows once
/// if a message is larger).
const JSON_BYTES: usize = 16 << 10;

/// Handle the pipeline records through.
#[derive(Debug)]
pub struct Recorder {
    jobs: Option<SyncSender<Job>>,
    free: Receiver<Vec<u8>>,
    json_free: Receiver<Vec<u8>>,
    counters: Arc<Counters>,
    thread: Option<JoinHandle<Result<Vec<PathBuf>, WriteError>>>,
}

impl Recorder {
    /// Creates the first file now (so a bad path fails here), then writes on
    /// a thread. `queue` buffers of `max_frame_bytes` each are preallocated.
    pub fn start(
        path: &Path,
        info: RecordingInfo,
        opts: WriterOptions,
        queue: usize,
        max_frame_bytes: usize,
    ) -> Result<Self, WriteError> {
        Self::start_gated(path, info, opts, queue, max_frame_bytes, None)
    }

    /// [`Self::start`] with a [`WriteGate`] before every write.
    pub fn start_gated(
        path: &Path,
        info: RecordingInfo,
        opts: WriterOptions,
        queue: usize,
        max_frame_bytes: usize,
        gate: Option<WriteGate>,
    ) -> Result<Self, WriteError> {
        let mut writer = RecordingWriter::create(path, info, opts)?;
        let queue = queue.max(1);
        // As many buffers as queue slots: a free buffer always finds a slot,
        // so sending never blocks.
        let (jobs_tx, jobs_rx) = mpsc::sync_channel::<Job>(queue + JSON_QUEUE);
        let (free_tx, free_rx) = mpsc::channel::<Vec<u8>>();
        for _ in 0..queue {
            let _ = free_tx.send(Vec::with_capacity(max_frame_bytes));
        }
        let (json_tx, json_rx) = mpsc::channel::<Vec<u8>>();
        for _ in 0..JSON_QUEUE {
            let _ = json_tx.send(Vec::with_capacity(JSON_BYTES));
        }
        let counters = Arc::new(Counters::default());
        let c = counters.clone();
        let thread = std::thread::Builder::new()
            .name("halo-recorder".into())
            .spawn(move || {
                let pools = [free_tx, json_tx];
                write_loop(&mut writer, &jobs_rx, &pools, &c, gate).and(writer.finish())
            })
            .map_err(|source| WriteError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Self {
            jobs: Some(jobs_tx),
            free: free_rx,
            json_free: json_rx,
            counters,
            thread: Some(thread),
        })
    }

    /// A recorder for `airframe`'s cameras with its `[recording]` settings
    /// (rotation size, JPEG quality, queue length).
    pub fn for_airframe(airframe: &halo_config::Airframe, path: &Path) -> Result<Self, WriteError> {
        Self::for_airframe_gated(airframe, path, None)
    }

    /// [`Self::for_airframe`] with a [`WriteGate`].
    pub fn for_airframe_gated(
        airframe: &halo_config::Airframe,
        path: &Path,
        gate: Option<WriteGate>,
    ) -> Result<Self, WriteError> {
        let r = &airframe.recording;
        let max_frame = airframe
            .file_cameras()
            .map(|c| c.width as usize * c.height as usize * 3)
            .max()
            .unwrap_or(0);
        let opts = WriterOptions {
            max_file_bytes: Some(u64::from(r.max_file_mb) << 20),
            jpeg_quality: r.jpeg_quality,
        };
        Self::start_gated(
            path,
            RecordingInfo::from_airframe(airframe),
            opts,
            r.queue_frames as usize,
            max_frame,
            gate,
        )
    }

    /// Queues a frame as the transport carries it (see [`Self::try_frame`]),
    /// its sequence taken as the frame-set number; when recording assembled
    /// sets, call [`Self::try_frame`] with the set's number instead.
    pub fn try_frame_header(&mut self, h: &crate::frames::FrameHeader, pixels: &[u8]) -> bool {
        let Some(format) = h.format() else {
            self.counters.failed.fetch_add(1, Ordering::Relaxed);
            return false;
        };
        self.try_frame(
            h.camera_id as usize,
            u32::try_from(h.sequence).unwrap_or(u32::MAX),
            h.timestamp_ns,
            format,
            h.width,
            h.height,
            h.stride,
            pixels,
        )
    }

    fn submit(
        &mut self,
        kind: Kind,
        sequence: u32,
        ts: u64,
        fill: impl FnOnce(&mut Vec<u8>),
    ) -> bool {
        let pool = match kind {
            Kind::Camera { .. } => &self.free,
            Kind::Json(_) => &self.json_free,
        };
        let (Some(jobs), Ok(mut buf)) = (self.jobs.as_ref(), pool.try_recv()) else {
            self.counters.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        };
        buf.clear();
        fill(&mut buf);
        let job = Job {
            kind,
            sequence,
            timestamp_ns: ts,
            buf,
        };
        match jobs.try_send(job) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Queues one raw camera frame (JPEG-encoded on the writer thread).
    /// Returns false when it was dropped. Never blocks.
    #[allow(clippy::too_many_arguments)]
    pub fn try_frame(
        &mut self,
        camera: usize,
        sequence: u32,
        timestamp_ns: u64,
        format: PixelFormat,
        width: u32,
        height: u32,
        stride: u32,
        pixels: &[u8],
    ) -> bool {
        let kind = Kind::Camera {
            index: camera,
            format,
            width,
            height,
            stride,
        };
        self.submit(kind, sequence, timestamp_ns, |b| {
            b.extend_from_slice(pixels)
        })
    }

    /// Queues one JSON message (serialised here, into a pooled buffer).
    pub fn try_json<T: serde::Serialize + ?Sized>(
        &mut self,
        topic: JsonTopic,
        sequence: u32,
        timestamp_ns: u64,
        value: &T,
    ) -> bool {
        let mut ok = true;
        let queued = self.submit(Kind::Json(topic), sequence, timestamp_ns, |b| {
            ok = serde_json::to_writer(&mut *b, value).is_ok();
        });
        if !ok {
            self.counters.failed.fetch_add(1, Ordering::Relaxed);
        }
        queued
    }

    pub fn stats(&self) -> RecorderStats {
        RecorderStats {
            written: self.counters.written.load(Ordering::Relaxed),
            dropped: self.counters.dropped.load(Ordering::Relaxed),
            failed: self.counters.failed.load(Ordering::Relaxed),
        }
    }

    /// Like [`Self::finish`], but camera frames still queued are dropped
    /// (and counted) rather than encoded.
    pub fn finish_quickly(self) -> Result<(Vec<PathBuf>, RecorderStats), WriteError> {
        self.hurry();
        self.finish()
    }

    /// From now on, camera frames the writer has not started on are dropped.
    pub fn hurry(&self) {
        self.counters.hurry.store(true, Ordering::Relaxed);
    }

    /// Writes what is queued, closes the files and returns them with the final counts.
    pub fn finish(mut self) -> Result<(Vec<PathBuf>, RecorderStats), WriteError> {
        self.jobs = None;
        let paths = match self.thread.take().map(JoinHandle::join) {
            Some(Ok(r)) => r?,
            Some(Err(_)) | None => {
                return Err(WriteError::Io {
                    path: PathBuf::new(),
                    source: std::io::Error::other("recorder thread died"),
                })
            }
        };
        Ok((paths, self.stats()))
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
