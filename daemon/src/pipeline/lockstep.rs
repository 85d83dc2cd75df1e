//! `halo replay --speed max`: every frame set of a recording, in file order,
//! through the daemon's own stitch and perception code on one thread, with
//! time taken from the recording. Nothing is paced or dropped and nothing
//! reads the wall clock, so the same recording gives the same JSON lines and
//! the same MAVLink bytes. The iceoryx2 path is for real-time replay and
//! `halo run`; its stages and this loop share [`stitching::stitch_into`] and
//! [`Perception`].

use super::perceive::Perception;
use super::slot::PanoFrame;
use super::{cameras_health, stitching, system_status, JsonSink};
use crate::detect::Detector;
use crate::health::Status;
use crate::stitch::{InputFormat, InputImage, StitchError, Stitcher};
use halo_config::{Airframe, PixelFormat};
use halo_hal::camera::{min_stride, mjpeg};
use halo_hal::frames::MAX_CAMERAS;
use halo_hal::link::LockstepLink;
use halo_hal::recording::{FrameSetReader, ReadError, ReadMode};
use std::path::Path;
use std::sync::Arc;

/// What a lockstep replay did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LockstepReport {
    pub frame_sets: u64,
    pub mavlink_frames: u64,
}

/// Why a lockstep replay stopped.
#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    /// A stage cannot be built from the airframe (exit 78).
    #[error("{0}")]
    Setup(String),
    #[error(transparent)]
    Recording(#[from] ReadError),
    #[error("frame set {set}, camera {camera}: {reason}")]
    BadFrame {
        set: u32,
        camera: usize,
        reason: String,
    },
    #[error("stitch: {0}")]
    Stitch(#[from] StitchError),
    #[error("detector: {0}")]
    Detect(#[from] crate::detect::RunError),
    #[error("link: {0}")]
    Link(#[from] halo_hal::link::LockstepError),
}

/// One camera's decode target, sized once.
struct Plane {
    format: PixelFormat,
    width: u32,
    height: u32,
    buf: Vec<u8>,
}

fn planes(cfg: &Airframe) -> Vec<Plane> {
    cfg.cameras
        .iter()
        .map(|c| {
            // As the replay cameras decode: grey stays grey, the rest is RGB.
            let format = if c.pixel_format == PixelFormat::Grey {
                PixelFormat::Grey
            } else {
                PixelFormat::Rgb24
            };
            let len = min_stride(format, c.width) as usize * c.height as usize;
            Plane {
                format,
                width: c.width,
                height: c.height,
                buf: vec![0; len],
            }
        })
        .collect()
}

/// Replay `recording` in lockstep; JSON lines to `json`, MAVLink to the
/// airframe's link address when `link` (only `file:` and `udpout:`).
pub fn lockstep(
    cfg: &Airframe,
    recording: &Path,
    mode: ReadMode,
    json: Option<&JsonSink>,
    link: bool,
) -> Result<LockstepReport, LockstepError> {
    let cfg = Arc::new(cfg.clone());
    let setup =
        |what: &str, e: &dyn std::fmt::Display| LockstepError::Setup(format!("{what}: {e}"));
    let detector = Detector::new(&cfg.detector).map_err(|e| setup("detector", &e))?;
    let avoider = crate::avoid::Avoider::from_airframe(&cfg).map_err(|e| setup("avoidance", &e))?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut stitcher =
        Stitcher::new(&cfg.cameras, &cfg.panorama, threads).map_err(|e| setup("stitch", &e))?;
    let mut link = if link {
        Some(LockstepLink::open(&cfg)?)
    } else {
        None
    };
    let mut reader = FrameSetReader::open(recording, mode)?;
    let names: Vec<String> = cfg.cameras.iter().map(|c| c.name.clone()).collect();
    let mut planes = planes(&cfg);
    let mut pano = PanoFrame::new(cfg.panorama.width, cfg.panorama.height);
    let mut perception = Perception::new(Arc::clone(&cfg), detector, avoider);
    let mut report = LockstepReport::default();
    let mut stamp = 0u64;
    // Camera mask of the previous set; the health is rebuilt only on a change.
    let mut last_mask = None;
    let mut status = Status::Active;
    while let Some(set) = reader.next_set()? {
        for (i, p) in planes.iter_mut().enumerate() {
            let Some(f) = set.frames.get(i).filter(|f| f.present) else {
                continue;
            };
            // Recording time, never 0 (a map stamped 0 means "none yet").
            stamp = stamp.max(f.timestamp_ns.max(1));
            mjpeg::decode_into(&f.jpeg, p.format, p.width, p.height, &mut p.buf).map_err(|e| {
                LockstepError::BadFrame {
                    set: set.index,
                    camera: i,
                    reason: e.to_string(),
                }
            })?;
        }
        let mut inputs: heapless::Vec<Option<InputImage<'_>>, MAX_CAMERAS> = heapless::Vec::new();
        for (i, p) in planes.iter().enumerate() {
            let present = set.frames.get(i).is_some_and(|f| f.present);
            let img = present
                .then(|| {
                    Some(InputImage {
                        format: InputFormat::from_pixel_format(p.format)?,
                        width: p.width,
                        height: p.height,
                        stride: min_stride(p.format, p.width) as usize,
                        data: &p.buf,
                    })
                })
                .flatten();
            let _ = inputs.push(img);
        }
        let seq = report.frame_sets + 1;
        let mask = stitching::stitch_into(&mut stitcher, &inputs, &mut pano, seq, stamp)?;
        if last_mask != Some(mask) {
            last_mask = Some(mask);
            let h = cameras_health(&names, mask);
            status = h.as_ref().map_or(Status::Active, |h| h.status);
            if let Some(l) = &mut link {
                let reason = h.as_ref().map_or("cameras ok", |h| h.reason.as_str());
                l.set_health(system_status(status), reason);
            }
        }
        let sinks = super::perceive::Outputs { json, record: None };
        let map = perception
            .process(&pano, &|| stamp, None, status, sinks)?
            .map;
        if let Some(l) = &mut link {
            l.publish_obstacles(&map);
            l.advance(stamp)?;
        }
        report.frame_sets = seq;
    }
    if let Some(j) = json {
        j.flush();
    }
    if let Some(l) = link {
        report.mavlink_frames = l.finish()?;
    }
    Ok(report)
}
