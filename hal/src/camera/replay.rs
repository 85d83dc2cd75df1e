//! A camera that plays camera i of a recording: paced in real time on a
//! clock, or as fast as the caller reads (deterministic, for `--speed max`).

use super::{mjpeg, Camera, CameraError, CameraStats, FrameMeta, PixelFormat, StreamFormat};
use crate::clock::{Clock, MockClock, MonotonicClock};
use crate::recording::proto::decode_compressed_image;
use crate::recording::{ReadError, ReadMode, RecordingReader};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

/// How fast frames come out.
#[derive(Debug, Clone)]
pub enum Pacing {
    /// Frame gaps as recorded, divided by `speed`, on `clock`.
    RealTime { speed: f64, clock: Arc<dyn Clock> },
    /// No waiting. Timestamps are the recorded gaps added to `clock`'s time at
    /// open; a shared mock clock is moved forward to each frame's timestamp.
    Max { clock: MockClock },
}

impl Pacing {
    /// Real time on the daemon's monotonic clock.
    pub fn real_time() -> Self {
        Self::RealTime {
            speed: 1.0,
            clock: Arc::new(MonotonicClock),
        }
    }
}

/// Options of [`ReplayCamera::open`].
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub pacing: Pacing,
    pub mode: ReadMode,
    /// RGB24 or GREY.
    pub pixel_format: PixelFormat,
    /// Size the airframe expects; a recording of another size is rejected.
    pub expect_size: Option<(u32, u32)>,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            pacing: Pacing::real_time(),
            mode: ReadMode::Strict,
            pixel_format: PixelFormat::Rgb24,
            expect_size: None,
        }
    }
}

/// Camera `index` of a recording.
#[derive(Debug)]
pub struct ReplayCamera {
    name: String,
    reader: RecordingReader,
    /// Rotated recordings go on in `<stem>.<part>.mcap`.
    base: PathBuf,
    part: usize,
    index: usize,
    mode: ReadMode,
    format: StreamFormat,
    pacing: Pacing,
    /// Clock time that recording time `rec0` maps to (set at the first frame).
    origin: Option<(u64, u64)>,
    base_ns: u64,
    last_seq: Option<u32>,
    stats: CameraStats,
    ended: bool,
    decoder: mjpeg::Decoder,
}

fn meta_u32(c: &crate::recording::reader::ChannelInfo, k: &str) -> Option<u32> {
    c.metadata.get(k).and_then(|v| v.parse().ok())
}

impl ReplayCamera {
    pub fn open(path: &Path, index: usize, opts: ReplayOptions) -> Result<Self, CameraError> {
        let now = match &opts.pacing {
            Pacing::RealTime { clock, .. } => clock.now_ns(),
            Pacing::Max { clock } => clock.now_ns(),
        };
        Self::open_at(path, index, opts, now)
    }

    /// Like [`Self::open`], with the recording's first frame mapped to clock
    /// time `start_ns`: cameras of one recording opened at slightly different
    /// moments keep their frames aligned (the frame-set window is half a frame).
    pub fn open_at(
        path: &Path,
        index: usize,
        opts: ReplayOptions,
        start_ns: u64,
    ) -> Result<Self, CameraError> {
        let name = format!("replay:{}#{index}", path.display());
        let rec = |source: ReadError| CameraError::Recording {
            camera: name.clone(),
            source,
        };
        let mut reader = RecordingReader::open(path, opts.mode).map_err(rec)?;
        reader.set_filter(move |c| c.camera == Some(index));
        let ch =
            reader
                .find_camera(index)
                .map_err(rec)?
                .ok_or_else(|| CameraError::Disconnected {
                    camera: name.clone(),
                    reason: format!("recording has no camera {index}"),
                })?;
        let size = match (
            meta_u32(&ch, "width"),
            meta_u32(&ch, "height"),
            opts.expect_size,
        ) {
            (Some(w), Some(h), Some(e)) if (w, h) != e => {
                return Err(CameraError::FormatRejected {
                    camera: name,
                    reason: format!("recording is {w}x{h}, airframe wants {}x{}", e.0, e.1),
                })
            }
            (Some(w), Some(h), _) => (w, h),
            (_, _, Some(e)) => e,
            _ => {
                return Err(CameraError::FormatRejected {
                    camera: name,
                    reason: "recording gives no frame size and none was expected".into(),
                })
            }
        };
        let pixel_format = match opts.pixel_format {
            f @ (PixelFormat::Rgb24 | PixelFormat::Grey) => f,
            other => {
                return Err(CameraError::FormatRejected {
                    camera: name,
                    reason: format!("replay decodes to rgb24 or grey, not {}", other.name()),
                })
            }
        };
        let fps = ch
            .metadata
            .get("fps")
            .and_then(|v| v.parse().ok())
            .unwrap_or(0.0);
        let format = StreamFormat {
            pixel_format,
            width: size.0,
            height: size.1,
            stride: super::min_stride(pixel_format, size.0),
            fps,
        };
        let base_ns = start_ns;
        Ok(Self {
            name,
            reader,
            base: path.to_path_buf(),
            part: 0,
            index,
            mode: opts.mode,
            format,
            pacing: opts.pacing,
            origin: None,
            base_ns,
            last_seq: None,
            stats: CameraStats::default(),
            ended: false,
            decoder: mjpeg::Decoder::new(size.0, size.1),
        })
    }

    /// In salvage mode, the damage that ended the replay early.
    pub fn damage(&self) -> Option<&ReadError> {
        self.reader.damage()
    }

    /// At the end of one file of a rotated recording, moves to the next;
    /// false when there is none.
    fn next_part(&mut self) -> Result<bool, CameraError> {
        let next = crate::recording::writer::part_path(&self.base, self.part + 1);
        if self.reader.damage().is_some() || !next.is_file() {
            return Ok(false);
        }
        let rec = |source| CameraError::Recording {
            camera: self.name.clone(),
            source,
        };
        let mut reader = RecordingReader::open(&next, self.mode).map_err(rec)?;
        let index = self.index;
        reader.set_filter(move |c| c.camera == Some(index));
        if reader.find_camera(index).map_err(rec)?.is_none() {
            return Ok(false);
        }
        self.reader = reader;
        self.part += 1;
        Ok(true)
    }

    /// Maps recording time to clock time, waiting when pacing in real time.
    fn pace(&mut self, rec_ns: u64) -> u64 {
        let (clock0, rec0) = *self.origin.get_or_insert((self.base_ns, rec_ns));
        let dt = rec_ns.saturating_sub(rec0);
        match &self.pacing {
            Pacing::RealTime { speed, clock } => {
                let speed = if *speed > 0.0 { *speed } else { 1.0 };
                let target = clock0 + (dt as f64 / speed) as u64;
                let now = clock.now_ns();
                if target > now {
                    std::thread::sleep(Duration::from_nanos(target - now));
                }
                target
            }
            Pacing::Max { clock } => {
                let t = clock0 + dt;
                if t > clock.now_ns() {
                    clock.set_ns(t);
                }
                t
            }
        }
    }
}

impl Camera for ReplayCamera {
    fn format(&self) -> StreamFormat {
        self.format
    }

    fn next_frame(&mut self, buf: &mut [u8]) -> Result<FrameMeta, CameraError> {
        let need = self.format.frame_len();
        if buf.len() < need {
            return Err(CameraError::BufferTooSmall {
                camera: self.name.clone(),
                got: buf.len(),
                need,
            });
        }
        if self.ended {
            return Err(CameraError::Ended {
                camera: self.name.clone(),
            });
        }
        let msg = match self.reader.next_message() {
            Ok(Some(m)) => m,
            Ok(None) => {
                if self.next_part()? {
                    return self.next_frame(buf);
                }
                self.ended = true;
                return Err(CameraError::Ended {
                    camera: self.name.clone(),
                });
            }
            Err(source) => {
                self.ended = true;
                return Err(CameraError::Recording {
                    camera: self.name.clone(),
                    source,
                });
            }
        };
        let (seq, log_time) = (msg.sequence, msg.log_time);
        let f = self.format;
        let decoder = &mut self.decoder;
        let decoded = decode_compressed_image(msg.data)
            .ok_or_else(|| "not a foxglove.CompressedImage".to_string())
            .and_then(|img| {
                decoder
                    .decode_into(img.data, f.pixel_format, f.width, f.height, buf)
                    .map_err(|e| e.to_string())
            });
        if let Err(reason) = decoded {
            return Err(CameraError::BadFrame {
                camera: self.name.clone(),
                reason,
            });
        }
        if let Some(prev) = self.last_seq {
            self.stats.dropped += u64::from(seq.saturating_sub(prev).saturating_sub(1));
        }
        self.last_seq = Some(seq);
        self.stats.frames += 1;
        let timestamp_ns = self.pace(log_time);
        Ok(FrameMeta {
            sequence: u64::from(seq),
            timestamp_ns,
            len: need,
        })
    }

    fn stats(&self) -> CameraStats {
        self.stats
    }
}

/// Opens camera i of the airframe as camera i of a recording: `recording`
/// when given (`--replay`), else each camera's own `replay:` source. Frames
/// are RGB24 (GREY where the airframe asks for grey) at the airframe's size.
pub fn open_airframe(
    airframe: &halo_config::Airframe,
    recording: Option<&Path>,
    pacing: Pacing,
    mode: ReadMode,
) -> Result<Vec<ReplayCamera>, CameraError> {
    let mut cams = Vec::with_capacity(airframe.cameras.len());
    for (i, c) in airframe.cameras.iter().enumerate() {
        let path = match (recording, &c.source) {
            (Some(p), _) => p,
            (None, halo_config::CameraSource::Replay(p)) => p.as_path(),
            (None, halo_config::CameraSource::V4l2(dev)) => {
                return Err(CameraError::FormatRejected {
                    camera: c.name.clone(),
                    reason: format!("source is {}, and no recording was given", dev.display()),
                })
            }
        };
        let opts = ReplayOptions {
            pacing: pacing.clone(),
            mode,
            pixel_format: if c.pixel_format == PixelFormat::Grey {
                PixelFormat::Grey
            } else {
                PixelFormat::Rgb24
            },
            expect_size: Some((c.width, c.height)),
        };
        cams.push(ReplayCamera::open(path, i, opts)?);
    }
    Ok(cams)
}
