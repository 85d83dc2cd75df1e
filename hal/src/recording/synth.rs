//! A synthetic recording (test pattern) for tests and demos that need a
//! recording without a camera or the simulator.

use super::writer::{RecordingWriter, WriteError, WriterOptions};
use super::{CameraInfo, JsonTopic, RecordingInfo};
use crate::camera::PixelFormat;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The flat colour of the pattern's top-left 64×64 block: camera and frame
/// can be read back from a decoded frame (JPEG keeps flat blocks exact to a
/// few levels).
pub fn marker(camera: usize, frame: u32) -> [u8; 3] {
    [
        (20 + 40 * (camera % 6)) as u8,
        (20 + (frame * 9) % 200) as u8,
        128,
    ]
}

/// Fills `out` (packed RGB24, `w`×`h`) with the pattern of `camera`, `frame`.
pub fn pattern(camera: usize, frame: u32, w: u32, h: u32, out: &mut Vec<u8>) {
    out.clear();
    let m = marker(camera, frame);
    for y in 0..h {
        for x in 0..w {
            if x < 64 && y < 64 {
                out.extend_from_slice(&m);
            } else {
                out.extend_from_slice(&[
                    ((x + frame * 4) % 256) as u8,
                    (y % 256) as u8,
                    ((x + y) % 256) as u8,
                ]);
            }
        }
    }
}

/// Writes `frames` frame sets of `cameras` cameras at `fps`, starting at
/// `t0_ns`, each set with a ground-truth message; returns the files.
pub fn write_pattern(
    path: &Path,
    cameras: usize,
    frames: u32,
    (w, h): (u32, u32),
    fps: f64,
    t0_ns: u64,
) -> Result<Vec<PathBuf>, WriteError> {
    let info = RecordingInfo {
        cameras: (0..cameras)
            .map(|i| CameraInfo {
                name: format!("cam{i}"),
                width: w,
                height: h,
                fps,
            })
            .collect(),
        airframe: BTreeMap::from([("vehicle".to_string(), "test-pattern".to_string())]),
    };
    let mut wr = RecordingWriter::create(path, info, WriterOptions::default())?;
    let mut px = Vec::new();
    for f in 0..frames {
        let t = t0_ns + (f64::from(f) * 1e9 / fps) as u64;
        for c in 0..cameras {
            pattern(c, f, w, h, &mut px);
            wr.write_raw(c, f, t, PixelFormat::Rgb24, w, h, w * 3, &px)?;
        }
        let truth = serde_json::json!({"frame": f, "obstacles": [
            {"bearing_deg": f64::from(f % 360), "elevation_deg": 0.0, "range_m": 5.0}]});
        wr.write_json(JsonTopic::GroundTruth, f, t, truth.to_string().as_bytes())?;
    }
    wr.finish()
}
