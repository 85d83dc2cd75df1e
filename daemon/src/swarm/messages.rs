//! What goes over the air: the JSON payloads of `halo/<vehicle>/status`,
//! `pose`, `targets`, the keyframe's JSON attachment, and the `config`
//! reply. One set of serde types for the vehicle (writes) and `halo gcs`
//! (reads), documented field by field in docs/swarm.md. Every key is a
//! plain JSON number or string so that a ROS 2 ground station behind
//! `zenoh-bridge-ros2dds`, or any Zenoh client, decodes it without halo.

use crate::geo::LocalFrame;
use serde::{Deserialize, Serialize};

/// Key expression of one of a vehicle's topics.
pub fn key(vehicle: &str, topic: &str) -> String {
    format!("halo/{vehicle}/{topic}")
}

/// Every vehicle's topics, for the GCS's subscription.
pub const ALL_VEHICLES: &str = "halo/*/*";

/// The vehicle id in a key expression `halo/<vehicle>/<topic>`.
pub fn parse_key(k: &str) -> Option<(&str, &str)> {
    let rest = k.strip_prefix("halo/")?;
    let (v, t) = rest.split_once('/')?;
    (!v.is_empty() && !t.contains('/')).then_some((v, t))
}

/// `halo/<vehicle>/status`, 1 Hz.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub vehicle: String,
    /// Unix time of the message, seconds.
    pub t_s: f64,
    pub uptime_s: f64,
    /// "BOOT", "ACTIVE" or "CRITICAL" (the HEARTBEAT's system status).
    pub status: String,
    pub reason: String,
    /// Frame sets processed per second over the last second.
    pub fps: f64,
    pub cameras: Vec<String>,
    pub cameras_ok: Vec<bool>,
    pub link: LinkStatus,
    /// Messages this vehicle did not send: over the radio budget, or its
    /// queue was full when perception offered them.
    pub dropped: Dropped,
    /// Payload bytes sent so far, all topics.
    pub sent_bytes: u64,
    pub budget_kbps: f64,
    pub version: String,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LinkStatus {
    /// The autopilot's HEARTBEAT is current.
    pub connected: bool,
    pub autopilot: String,
    pub mode: String,
    pub armed: bool,
    /// A GLOBAL_POSITION_INT with a fix has arrived.
    pub gps: bool,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Dropped {
    pub pose: u64,
    pub targets: u64,
    pub keyframes: u64,
    /// Offers perception made while the worker still had the last one.
    pub busy: u64,
}

/// A position and attitude (the `pose` message, and a keyframe's capture pose).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Above mean sea level (GLOBAL_POSITION_INT.alt), metres.
    pub amsl_m: f64,
    /// Above the home/ground (GLOBAL_POSITION_INT.relative_alt), metres.
    pub alt_m: f64,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
    /// NED ground velocity, m/s.
    pub vn: f64,
    pub ve: f64,
    pub vd: f64,
}

/// `halo/<vehicle>/pose`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseMsg {
    pub vehicle: String,
    /// Unix time the autopilot's position was received, seconds.
    pub t_s: f64,
    #[serde(flatten)]
    pub pose: Pose,
}

/// One geo-referenced target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// The vehicle's track id (unique per vehicle and run).
    pub track: u32,
    pub class: String,
    pub class_id: u16,
    pub score: f32,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Above the ground the vehicle's `alt_m` refers to, metres (0 = on it).
    pub alt_m: f64,
    /// Body-frame bearing and horizontal range it was seen at.
    pub bearing_deg: f32,
    pub range_m: f32,
    /// One-sigma horizontal position uncertainty, metres (range and bearing
    /// error of the track, plus the GPS error the vehicle assumes).
    pub uncertainty_m: f32,
}

/// `halo/<vehicle>/targets`: every confirmed track of one frame set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetsMsg {
    pub vehicle: String,
    /// Unix time of the frame set's capture, seconds.
    pub t_s: f64,
    pub frame: u64,
    pub targets: Vec<Target>,
}

/// The keyframe's camera: a pinhole survey camera (intrinsics of the JPEG
/// as sent), or the cylindrical panorama.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "lowercase")]
pub enum CameraModel {
    Pinhole {
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        /// k1 k2 p1 p2 k3 (OpenCV), as in the airframe.
        distortion: Vec<f64>,
        /// Mount on the body (CONTRACT extrinsics).
        yaw_deg: f64,
        pitch_deg: f64,
        roll_deg: f64,
    },
    Cylindrical {
        top_deg: f64,
        bottom_deg: f64,
    },
}

/// The JSON attachment of `halo/<vehicle>/keyframe` (payload: the JPEG).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyframeMeta {
    pub vehicle: String,
    pub seq: u64,
    /// Unix time of capture, seconds.
    pub t_s: f64,
    /// The camera's name, or "panorama".
    pub camera: String,
    pub width: u32,
    pub height: u32,
    pub pose: Pose,
    pub camera_model: CameraModel,
    /// A replaying vehicle: the capture's time in its recording, seconds
    /// (lets a test compare with the recording's truth); absent when flying.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording_t_s: Option<f64>,
}

/// The reply to `halo/<vehicle>/config`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfigReply {
    pub vehicle: String,
    pub version: String,
    pub airframe: String,
    pub vehicle_name: String,
    pub cameras: Vec<ConfigCamera>,
    pub panorama: [u32; 2],
    pub detector: String,
    pub classes: Vec<String>,
    pub link: String,
    pub budget_kbps: f64,
    pub keyframe_hz: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfigCamera {
    pub name: String,
    pub role: String,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub yaw_deg: f64,
    pub pitch_deg: f64,
}

/// Where a target seen at body bearing `bearing_deg` and horizontal range
/// `range_m` is, from the vehicle's position and heading. Bearings are
/// level-frame (avoidance removes roll and pitch), so only yaw turns them.
pub fn geo_reference(pose: &Pose, bearing_deg: f64, range_m: f64) -> (f64, f64) {
    let az = (pose.yaw_deg + bearing_deg).to_radians();
    LocalFrame::new(pose.lat_deg, pose.lon_deg).to_lat_lon([range_m * az.cos(), range_m * az.sin()])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        assert_eq!(key("scout-1", "pose"), "halo/scout-1/pose");
        assert_eq!(parse_key("halo/scout-1/pose"), Some(("scout-1", "pose")));
        assert_eq!(parse_key("halo/scout-1"), None);
        assert_eq!(parse_key("other/scout-1/pose"), None);
        assert_eq!(parse_key("halo/a/b/c"), None);
    }

    #[test]
    fn a_target_ahead_of_a_vehicle_heading_east_is_east_of_it() {
        let pose = Pose {
            lat_deg: 46.0,
            lon_deg: 5.0,
            yaw_deg: 90.0,
            ..Pose::default()
        };
        let (lat, lon) = geo_reference(&pose, 0.0, 100.0);
        let ne = LocalFrame::new(46.0, 5.0).to_ne(lat, lon);
        assert!(ne[0].abs() < 1e-6 && (ne[1] - 100.0).abs() < 1e-6, "{ne:?}");
        // 40° right of a north heading: north-east.
        let pose = Pose {
            yaw_deg: 0.0,
            ..pose
        };
        let (lat, lon) = geo_reference(&pose, 40.0, 10.0);
        let ne = LocalFrame::new(46.0, 5.0).to_ne(lat, lon);
        let want = [
            10.0 * 40f64.to_radians().cos(),
            10.0 * 40f64.to_radians().sin(),
        ];
        assert!((ne[0] - want[0]).abs() < 1e-6 && (ne[1] - want[1]).abs() < 1e-6);
    }

    /// docs/swarm-schema.json and these types name the same keys.
    #[test]
    fn the_schema_file_lists_every_key_the_types_write() {
        let schema: serde_json::Value =
            serde_json::from_str(include_str!("../../../docs/swarm-schema.json"))
                .unwrap_or_default();
        let pose = Pose::default();
        let samples = [
            (
                "Status",
                serde_json::to_value(Status {
                    vehicle: "v".into(),
                    t_s: 0.0,
                    uptime_s: 0.0,
                    status: "ACTIVE".into(),
                    reason: String::new(),
                    fps: 0.0,
                    cameras: vec![],
                    cameras_ok: vec![],
                    link: LinkStatus::default(),
                    dropped: Dropped::default(),
                    sent_bytes: 0,
                    budget_kbps: 0.0,
                    version: String::new(),
                }),
            ),
            (
                "PoseMsg",
                serde_json::to_value(PoseMsg {
                    vehicle: "v".into(),
                    t_s: 0.0,
                    pose,
                }),
            ),
            (
                "TargetsMsg",
                serde_json::to_value(TargetsMsg {
                    vehicle: "v".into(),
                    t_s: 0.0,
                    frame: 0,
                    targets: vec![],
                }),
            ),
            (
                "KeyframeMeta",
                serde_json::to_value(KeyframeMeta {
                    vehicle: "v".into(),
                    seq: 0,
                    t_s: 0.0,
                    camera: "down".into(),
                    width: 1,
                    height: 1,
                    pose,
                    camera_model: CameraModel::Cylindrical {
                        top_deg: 0.0,
                        bottom_deg: 0.0,
                    },
                    recording_t_s: Some(0.0),
                }),
            ),
        ];
        for (name, v) in samples {
            let v = v.unwrap_or_default();
            let def = &schema["$defs"][name];
            let props = def["properties"].as_object().cloned().unwrap_or_default();
            let keys = v.as_object().cloned().unwrap_or_default();
            for k in keys.keys() {
                assert!(
                    props.contains_key(k),
                    "{name}.{k} missing from docs/swarm-schema.json"
                );
            }
            for r in def["required"].as_array().into_iter().flatten() {
                assert!(
                    keys.contains_key(r.as_str().unwrap_or_default()),
                    "{name} lacks required {r}"
                );
            }
        }
        let target = serde_json::to_value(Target {
            track: 0,
            class: String::new(),
            class_id: 0,
            score: 0.0,
            lat_deg: 0.0,
            lon_deg: 0.0,
            alt_m: 0.0,
            bearing_deg: 0.0,
            range_m: 0.0,
            uncertainty_m: 0.0,
        })
        .unwrap_or_default();
        let props = &schema["$defs"]["Target"]["properties"];
        for k in target.as_object().into_iter().flatten().map(|(k, _)| k) {
            assert!(props.get(k).is_some(), "Target.{k} missing from the schema");
        }
    }

    #[test]
    fn keyframe_meta_names_its_camera_model() {
        let m = CameraModel::Cylindrical {
            top_deg: 15.0,
            bottom_deg: -20.0,
        };
        let j = serde_json::to_value(&m).unwrap_or_default();
        assert_eq!(j["model"], "cylindrical");
    }
}
