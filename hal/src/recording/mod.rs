//! Recordings are MCAP files: camera frames as `foxglove.CompressedImage`
//! (protobuf, JPEG payload), other streams as JSON, the airframe as metadata.
//!
//! Layout every halo recording follows (other writers may follow it too):
//! - camera i on topic `/camera/<i>/image`, channel metadata `camera_index`,
//!   `camera_name`, `width`, `height`, `fps`;
//! - the MCAP message `sequence` of every message is its frame-set number, and
//!   `log_time` its capture time in nanoseconds;
//! - JSON topics listed in [`JsonTopic`];
//! - beside them, the same streams in Foxglove's schemas for its panels
//!   ([`panels::PanelTopic`]: `/obstacle_scan`, `/detections_3d`, `/tf`,
//!   `/location`, `/health_log`), written by halo's writer; readers need not
//!   find them;
//! - metadata record `airframe` (see [`RecordingInfo::from_airframe`]).
//!
//! Messages are written outside chunks so a reader can skip one camera's
//! frames by seeking, and damage is located to the record. The reader also
//! takes chunked files (uncompressed, zstd, lz4) as other tools write them.

pub mod frameset;
pub mod import;
pub mod panels;
pub mod proto;
pub mod reader;
pub mod recorder;
mod recorder_thread;
mod records;
pub mod span;
pub mod synth;
pub mod telemetry;
pub mod writer;

pub use import::{import, import_with_progress, ImportError, ImportReport};
pub use reader::{
    ChannelInfo, FrameSet, FrameSetReader, MessageRef, ReadError, ReadMode, RecordingReader,
};
pub use recorder::{Recorder, RecorderStats};
pub use span::{camera_span, Span};
pub use writer::{RecordingWriter, WriteError, WriterOptions};

use std::collections::BTreeMap;

/// The JSON streams of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum JsonTopic {
    /// Attitude, altitude, velocity, optionally WGS84 position (import: the telemetry CSV columns).
    VehicleState,
    Detections,
    /// The 72 OBSTACLE_DISTANCE sectors as sent.
    ObstacleSectors,
    Health,
    /// Simulator truth: obstacle bearings/ranges per frame set.
    GroundTruth,
}

impl JsonTopic {
    pub const ALL: [JsonTopic; 5] = [
        Self::VehicleState,
        Self::Detections,
        Self::ObstacleSectors,
        Self::Health,
        Self::GroundTruth,
    ];

    pub fn topic(self) -> &'static str {
        match self {
            Self::VehicleState => "/vehicle_state",
            Self::Detections => "/detections",
            Self::ObstacleSectors => "/obstacle_sectors",
            Self::Health => "/health",
            Self::GroundTruth => "/ground_truth",
        }
    }

    pub fn from_topic(t: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|j| j.topic() == t)
    }

    /// Schema name registered for the channel.
    pub fn schema_name(self) -> &'static str {
        match self {
            Self::VehicleState => "halo.VehicleState",
            Self::Detections => "halo.Detections",
            Self::ObstacleSectors => "halo.ObstacleSectors",
            Self::Health => "halo.Health",
            Self::GroundTruth => "halo.GroundTruth",
        }
    }

    /// JSON Schema of the channel (documents the fields; readers are lenient).
    pub fn json_schema(self) -> &'static str {
        match self {
            Self::VehicleState => {
                r#"{"type":"object","properties":{"t_s":{"type":"number"},"roll_deg":{"type":"number"},"pitch_deg":{"type":"number"},"yaw_deg":{"type":"number"},"alt_m":{"type":"number"},"vx":{"type":"number"},"vy":{"type":"number"},"vz":{"type":"number"},"lat_deg":{"type":"number","description":"WGS84 latitude, degrees"},"lon_deg":{"type":"number","description":"WGS84 longitude, degrees"},"amsl_m":{"type":"number","description":"altitude above mean sea level, m"}}}"#
            }
            Self::Detections => {
                r#"{"type":"object","properties":{"frame":{"type":"integer"},"detections":{"type":"array"}}}"#
            }
            Self::ObstacleSectors => {
                r#"{"type":"object","properties":{"frame":{"type":"integer"},"obstacle_distance_cm":{"type":"array","items":{"type":"integer"}},"max_distance_cm":{"type":"integer","description":"avoidance.max-distance-m in cm: a bin above it is clear, 65535 unknown"}}}"#
            }
            Self::Health => {
                r#"{"type":"object","properties":{"status":{"type":"string"},"cameras_ok":{"type":"array","items":{"type":"boolean"}}}}"#
            }
            Self::GroundTruth => {
                r#"{"type":"object","properties":{"frame":{"type":"integer"},"obstacles":{"type":"array","items":{"type":"object","properties":{"bearing_deg":{"type":"number"},"elevation_deg":{"type":"number"},"range_m":{"type":"number"}}}}}}"#
            }
        }
    }
}

/// Topic of camera `index`.
pub fn camera_topic(index: usize) -> String {
    format!("/camera/{index}/image")
}

/// Camera index of a camera topic (`/camera/<i>/image`).
pub fn parse_camera_topic(topic: &str) -> Option<usize> {
    topic
        .strip_prefix("/camera/")?
        .strip_suffix("/image")?
        .parse()
        .ok()
}

/// One camera as the recording describes it.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
}

/// What a new recording holds before its first message.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingInfo {
    pub cameras: Vec<CameraInfo>,
    /// Stored as the `airframe` metadata record.
    pub airframe: BTreeMap<String, String>,
}

impl RecordingInfo {
    /// Cameras and a config snapshot from an airframe: the top-level file's
    /// text (when readable) plus each camera's geometry as JSON, since the
    /// typed config has no serialiser of its own.
    pub fn from_airframe(a: &halo_config::Airframe) -> Self {
        // Ring then survey cameras: camera i of the file is camera i here.
        let cameras = a
            .file_cameras()
            .map(|c| CameraInfo {
                name: c.name.clone(),
                width: c.width,
                height: c.height,
                fps: c.fps,
            })
            .collect();
        let mut airframe = BTreeMap::new();
        airframe.insert("vehicle".into(), a.vehicle.name.clone());
        airframe.insert("file".into(), a.file.display().to_string());
        if let Ok(text) = std::fs::read_to_string(&a.file) {
            airframe.insert("airframe.toml".into(), text);
        }
        let ring = a.cameras.iter().map(|c| camera_json(c, "ring"));
        let survey = a.survey_cameras.iter().map(|c| camera_json(c, "survey"));
        let cams: Vec<serde_json::Value> = ring.chain(survey).collect();
        airframe.insert("cameras".into(), serde_json::Value::Array(cams).to_string());
        let p = &a.panorama;
        airframe.insert(
            "panorama".into(),
            serde_json::json!({"width": p.width, "height": p.height,
                "top_deg": p.top_deg, "bottom_deg": p.bottom_deg})
            .to_string(),
        );
        Self { cameras, airframe }
    }
}

/// A camera's geometry and role, as the `cameras` metadata lists it.
fn camera_json(c: &halo_config::Camera, role: &str) -> serde_json::Value {
    use halo_config::Lens;
    let i = &c.intrinsics;
    let (model, dist) = match i.lens {
        Lens::Pinhole { k1, k2, p1, p2, k3 } => ("pinhole", vec![k1, k2, p1, p2, k3]),
        Lens::Fisheye { k1, k2, k3, k4 } => ("fisheye", vec![k1, k2, k3, k4]),
    };
    let e = &c.extrinsics;
    serde_json::json!({
        "name": c.name, "role": role, "width": c.width, "height": c.height, "fps": c.fps,
        "pixel_format": c.pixel_format.name(),
        "intrinsics": {"model": model, "fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy,
            "distortion": dist},
        "extrinsics": {"yaw_deg": e.yaw_deg, "pitch_deg": e.pitch_deg, "roll_deg": e.roll_deg,
            "position_m": e.position_m},
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_round_trip() {
        assert_eq!(parse_camera_topic(&camera_topic(3)), Some(3));
        assert_eq!(parse_camera_topic("/camera/x/image"), None);
        for t in JsonTopic::ALL {
            assert_eq!(JsonTopic::from_topic(t.topic()), Some(t));
            let v: serde_json::Value = serde_json::from_str(t.json_schema()).unwrap();
            assert_eq!(v["type"], "object");
        }
    }
}
