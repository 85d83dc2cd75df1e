//! Recordings for the HIL suite: ground truth out of a sim-rig recording, and
//! faulted copies of one (a camera's frames stopping, a corrupt frame, a
//! longer loop) written with halo's own recording writer.

use halo_hal::recording::proto::decode_compressed_image;
use halo_hal::recording::{
    JsonTopic, ReadMode, RecordingInfo, RecordingReader, RecordingWriter, WriterOptions,
};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// One true obstacle of a frame set (CONTRACT bearings, degrees).
#[derive(Debug, Clone)]
pub struct Obstacle {
    pub class: String,
    pub bearing_deg: f64,
    pub width_deg: f64,
    pub range_m: f64,
}

/// Ground truth per frame set (`/ground_truth`), empty for recordings without.
#[derive(Debug, Clone, Default)]
pub struct Truth(pub BTreeMap<u64, Vec<Obstacle>>);

impl Truth {
    pub fn read(rec: &Path) -> Self {
        let mut r = RecordingReader::open(rec, ReadMode::Strict).unwrap();
        let mut out = BTreeMap::new();
        while let Some(m) = r.next_message().unwrap() {
            if m.channel.json != Some(JsonTopic::GroundTruth) {
                continue;
            }
            let v: Value = serde_json::from_slice(m.data).unwrap();
            let obs = v["obstacles"]
                .as_array()
                .unwrap()
                .iter()
                .map(|o| Obstacle {
                    class: o["class"].as_str().unwrap_or("?").to_string(),
                    bearing_deg: o["bearing_deg"].as_f64().unwrap(),
                    width_deg: o["width_deg"].as_f64().unwrap(),
                    range_m: o["range_m"].as_f64().unwrap(),
                })
                .collect();
            out.insert(v["frame"].as_u64().unwrap(), obs);
        }
        Self(out)
    }

    /// The truth of frame set `n`. A JSON line's `frame` counts stitched sets,
    /// which can lag the recording's numbering by a few; the shipped scenes
    /// keep every bearing fixed, so the nearest earlier set is as good.
    pub fn at(&self, n: u64) -> &[Obstacle] {
        self.0
            .range(..=n)
            .next_back()
            .or_else(|| self.0.iter().next())
            .map_or(&[], |(_, v)| v.as_slice())
    }
}

/// One frame set of a source recording: each camera's JPEG and the truth.
#[derive(Debug, Clone, Default)]
pub struct SetData {
    pub jpegs: Vec<Option<Vec<u8>>>,
    pub truth: Option<Value>,
}

pub fn load_sets(rec: &Path, cameras: usize) -> Vec<SetData> {
    let mut r = RecordingReader::open(rec, ReadMode::Strict).unwrap();
    let mut sets: BTreeMap<u32, SetData> = BTreeMap::new();
    while let Some(m) = r.next_message().unwrap() {
        let s = sets.entry(m.sequence).or_insert_with(|| SetData {
            jpegs: vec![None; cameras],
            truth: None,
        });
        if let Some(i) = m.channel.camera {
            let img = decode_compressed_image(m.data).unwrap();
            assert_eq!(img.format, b"jpeg");
            if i < cameras {
                s.jpegs[i] = Some(img.data.to_vec());
            }
        } else if m.channel.json == Some(JsonTopic::GroundTruth) {
            s.truth = Some(serde_json::from_slice(m.data).unwrap());
        }
    }
    sets.into_values().collect()
}

/// What happens to one camera's frame in a rewritten recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame {
    Keep,
    /// Not recorded: the camera is silent at this time.
    Drop,
    /// Recorded as bytes that are not a JPEG.
    Corrupt,
}

/// Writes `sets` frame sets at the airframe's camera rate (30 fps sources
/// subsampled to it) to `out`, frame set j taken from source set j·step mod
/// (source length) of `src` (so a scene can run longer than its 3 s), camera
/// i of set j as `plan(i, j)` says. Truth is renumbered to j.
pub fn rewrite(
    airframe: &Path,
    src: &Path,
    out: &Path,
    sets: u32,
    plan: impl Fn(usize, u32) -> Frame,
) {
    let af = halo_config::load(airframe).unwrap();
    let n = af.cameras.len();
    let source = load_sets(src, n);
    assert!(!source.is_empty());
    let opts = WriterOptions::default();
    let mut w = RecordingWriter::create(out, RecordingInfo::from_airframe(&af), opts).unwrap();
    let fps = af.cameras[0].fps.round() as u32;
    assert!(fps > 0 && 30 % fps == 0, "sources are 30 fps");
    let step = (30 / fps) as usize;
    let period_ns = 1_000_000_000u64 / u64::from(fps);
    let start_ns = 1_000_000_000u64;
    for j in 0..sets {
        let s = &source[(j as usize * step) % source.len()];
        let t = start_ns + u64::from(j) * period_ns;
        for (i, jpeg) in s.jpegs.iter().enumerate() {
            let Some(jpeg) = jpeg else { continue };
            match plan(i, j) {
                Frame::Keep => w.write_jpeg(i, j, t, jpeg).unwrap(),
                Frame::Drop => {}
                Frame::Corrupt => {
                    // A JPEG start marker, then noise: the container is fine, the image is not.
                    let mut bad = vec![0xFF, 0xD8, 0xFF, 0xE0];
                    bad.extend((0..4096u32).map(|k| (k.wrapping_mul(2_654_435_761) >> 13) as u8));
                    w.write_jpeg(i, j, t, &bad).unwrap();
                }
            }
        }
        if let Some(truth) = &s.truth {
            let mut v = truth.clone();
            v["frame"] = j.into();
            v["t_s"] = (f64::from(j) / f64::from(fps)).into();
            w.write_json(JsonTopic::GroundTruth, j, t, v.to_string().as_bytes())
                .unwrap();
        }
    }
    w.finish().unwrap();
}

/// opencv-doc's `vtest.avi` (768×576 pedestrians), the first `frames` frames
/// as camera 0 of a one-camera airframe at 10 fps; returns (airframe, recording).
pub fn vtest(dir: &Path, frames: u32) -> (std::path::PathBuf, std::path::PathBuf) {
    let root = super::root();
    let raw = dir.join("vtest");
    let script = root.join("tests/recording-tools/extract-vtest.sh");
    let out = std::process::Command::new("sh")
        .arg(&script)
        .arg(&raw)
        .arg(frames.to_string())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{} failed (needs opencv-doc and ffmpeg): {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let defaults = root.join("config/airframes/defaults.toml");
    let text = format!(
        "include = [{:?}]\n[vehicle]\nname = \"vtest\"\nradius-m = 0.3\n\
         [link]\naddress = \"udpout:127.0.0.1:14540\"\n\
         [avoidance]\nstale-after-ms = 5000\nconfirm-hits = 1\n\
         [[camera]]\nname = \"front\"\nsource = \"v4l2:/dev/video0\"\nwidth = 768\n\
         height = 576\nfps = 10\npixel-format = \"rgb24\"\n[camera.intrinsics]\nfx = 600.0\nfy = 600.0\n\
         cx = 384.0\ncy = 288.0\n[camera.extrinsics]\nyaw-deg = 0.0\npitch-deg = 0.0\n\
         roll-deg = 0.0\n",
        defaults.display().to_string()
    );
    let af_path = dir.join("vtest.toml");
    std::fs::write(&af_path, text).unwrap();
    let af = halo_config::load(&af_path).unwrap();
    let rec = dir.join("vtest.mcap");
    halo_hal::recording::import(&af, &raw, 10.0, &rec).unwrap();
    (af_path, rec)
}
