//! Raw serde structs: the file's shape, nothing checked but key names and TOML
//! types. Every field is optional here; [`crate::spec`] holds the defaults and
//! the validation step applies them.

use serde::Deserialize;
use std::collections::BTreeMap;

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawAirframe {
    pub vehicle: Option<RawVehicle>,
    pub link: Option<RawLink>,
    pub camera: Option<Vec<RawCamera>>,
    pub panorama: Option<RawPanorama>,
    pub detector: Option<RawDetector>,
    pub avoidance: Option<RawAvoidance>,
    pub recording: Option<RawRecording>,
    pub supervisor: Option<RawSupervisor>,
    pub frame_sets: Option<RawFrameSets>,
    pub live: Option<RawLive>,
    pub swarm: Option<RawSwarm>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawVehicle {
    pub name: Option<String>,
    pub radius_m: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawLink {
    pub address: Option<String>,
    pub system_id: Option<i64>,
    pub component_id: Option<i64>,
    pub heartbeat_hz: Option<f64>,
    pub obstacle_hz: Option<f64>,
    pub heartbeat_timeout_ms: Option<i64>,
    pub signing_key_file: Option<String>,
    pub signing_link_id: Option<i64>,
    pub accept_unsigned: Option<bool>,
    pub ardupilot_unknown: Option<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawCamera {
    pub name: Option<String>,
    pub source: Option<String>,
    pub role: Option<String>,
    pub width: Option<i64>,
    pub height: Option<i64>,
    pub fps: Option<f64>,
    pub pixel_format: Option<String>,
    pub intrinsics: Option<RawIntrinsics>,
    pub extrinsics: Option<RawExtrinsics>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawIntrinsics {
    pub model: Option<String>,
    pub fx: Option<f64>,
    pub fy: Option<f64>,
    pub cx: Option<f64>,
    pub cy: Option<f64>,
    pub distortion: Option<Vec<f64>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawExtrinsics {
    pub yaw_deg: Option<f64>,
    pub pitch_deg: Option<f64>,
    pub roll_deg: Option<f64>,
    pub position_m: Option<Vec<f64>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawPanorama {
    pub width: Option<i64>,
    pub height: Option<i64>,
    pub top_deg: Option<f64>,
    pub bottom_deg: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawDetector {
    pub model: Option<String>,
    pub format: Option<String>,
    pub input_size: Option<Vec<i64>>,
    pub classes: Option<Vec<String>>,
    pub class_height_m: Option<BTreeMap<String, f64>>,
    pub default_height_m: Option<f64>,
    pub obstacle_classes: Option<Vec<String>>,
    pub score_threshold: Option<f64>,
    pub nms_iou_threshold: Option<f64>,
    pub max_detections: Option<i64>,
    pub execution_providers: Option<Vec<String>>,
    pub threads: Option<i64>,
    pub resize: Option<String>,
    pub layout: Option<String>,
    pub channel_order: Option<String>,
    pub input_scale: Option<f64>,
    pub fp16: Option<bool>,
    pub tile_overlap_px: Option<i64>,
    pub panorama_tile_deg: Option<f64>,
    pub onnxruntime: Option<String>,
    pub tensorrt_cache_dir: Option<String>,
    pub tensorrt_fp16: Option<bool>,
    pub tensorrt_int8: Option<bool>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawAvoidance {
    pub min_distance_m: Option<f64>,
    pub max_distance_m: Option<f64>,
    pub sector_inflation_m: Option<f64>,
    pub stale_after_ms: Option<i64>,
    pub offboard: Option<bool>,
    pub max_speed_mps: Option<f64>,
    pub max_vertical_speed_mps: Option<f64>,
    pub max_yaw_rate_dps: Option<f64>,
    pub cruise_velocity_mps: Option<Vec<f64>>,
    pub guide_angle_deg: Option<f64>,
    pub lookahead_s: Option<f64>,
    pub brake_time_s: Option<f64>,
    pub ttc_slow_s: Option<f64>,
    pub ttc_stop_s: Option<f64>,
    pub setpoint_hz: Option<f64>,
    pub setpoint_frame: Option<String>,
    pub confirm_hits: Option<i64>,
    pub coast_misses: Option<i64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawRecording {
    pub enabled: Option<bool>,
    pub dir: Option<String>,
    pub max_file_mb: Option<i64>,
    pub jpeg_quality: Option<i64>,
    pub queue_frames: Option<i64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawSupervisor {
    pub restart_backoff_min_ms: Option<i64>,
    pub restart_backoff_max_ms: Option<i64>,
    pub stage_stall_ms: Option<i64>,
    pub status_interval_ms: Option<i64>,
    pub boot_timeout_ms: Option<i64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawFrameSets {
    pub tolerance_ms: Option<f64>,
    pub lost_after_ms: Option<i64>,
    pub queue_depth: Option<i64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawLive {
    pub address: Option<String>,
    pub panorama_scale: Option<f64>,
    pub rate_hz: Option<f64>,
    pub jpeg_quality: Option<i64>,
    pub client_queue: Option<i64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RawSwarm {
    pub vehicle_id: Option<String>,
    pub mode: Option<String>,
    pub connect: Option<Vec<String>>,
    pub listen: Option<Vec<String>>,
    pub multicast_scouting: Option<bool>,
    pub keyframe_hz: Option<f64>,
    pub budget_kbps: Option<f64>,
    pub keyframe_width: Option<i64>,
    pub keyframe_quality: Option<i64>,
    pub pose_hz: Option<f64>,
    pub targets_from: Option<String>,
}
