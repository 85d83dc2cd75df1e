//! Typed, validated configuration. Every value here has passed its rule in
//! [`crate::spec`]; stages can use it without re-checking.

use crate::LinkAddress;
use std::path::PathBuf;

/// One airframe: everything the daemon needs to fly this vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Airframe {
    /// The top-level file this was loaded from.
    pub file: PathBuf,
    pub vehicle: Vehicle,
    pub link: Link,
    /// The ring: cameras stitched into the panorama (`role = "ring"`), first
    /// in the file, so ring camera i is camera i of the file and of a recording.
    pub cameras: Vec<Camera>,
    /// `role = "survey"` cameras, after the ring in the file: survey camera j
    /// is camera `cameras.len() + j` of the file and of a recording. Never
    /// stitched, ranged or counted in the sectors.
    pub survey_cameras: Vec<Camera>,
    pub panorama: Panorama,
    pub detector: Detector,
    pub avoidance: Avoidance,
    pub recording: Recording,
    pub supervisor: Supervisor,
    pub frame_sets: FrameSets,
    pub live: Live,
    /// `[swarm]`: `None` = this vehicle joins no swarm.
    pub swarm: Option<Swarm>,
}

impl Airframe {
    /// Every camera in file (= recording) order: the ring, then the survey cameras.
    pub fn file_cameras(&self) -> impl Iterator<Item = &Camera> {
        self.cameras.iter().chain(&self.survey_cameras)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    pub name: String,
    /// Radius of the sphere that encloses the vehicle, props included.
    pub radius_m: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    pub address: LinkAddress,
    /// Autopilot system id; `None` = learn it from the autopilot's HEARTBEAT.
    pub system_id: Option<u8>,
    pub component_id: u8,
    pub heartbeat_hz: f64,
    pub obstacle_hz: f64,
    /// Autopilot counts as lost after this long without its HEARTBEAT.
    pub heartbeat_timeout_ms: u32,
    pub signing: Option<Signing>,
    /// How sectors halo cannot see go out when the followed autopilot is ArduPilot.
    pub ardupilot_unknown: ArduPilotUnknown,
}

/// MAVLink 2 message signing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Signing {
    /// The 32-byte secret key (read and checked at load: size and 0600 mode).
    pub key: [u8; 32],
    pub key_file: PathBuf,
    pub link_id: u8,
    /// Accept unsigned messages of every kind (RADIO_STATUS always is). Even then
    /// only signed frames set the UDP reply address.
    pub accept_unsigned: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub name: String,
    pub source: CameraSource,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub pixel_format: PixelFormat,
    pub intrinsics: Intrinsics,
    pub extrinsics: Extrinsics,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraSource {
    /// `v4l2:/dev/videoN`
    V4l2(PathBuf),
    /// `replay:path/to/recording.mcap` — camera i of the file takes camera i of the recording.
    Replay(PathBuf),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PixelFormat {
    Yuyv,
    Mjpeg,
    Nv12,
    Grey,
    Rgb24,
}

impl PixelFormat {
    pub const NAMES: &'static [&'static str] = &["yuyv", "mjpeg", "nv12", "grey", "rgb24"];

    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "yuyv" => Self::Yuyv,
            "mjpeg" => Self::Mjpeg,
            "nv12" => Self::Nv12,
            "grey" => Self::Grey,
            "rgb24" => Self::Rgb24,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Yuyv => "yuyv",
            Self::Mjpeg => "mjpeg",
            Self::Nv12 => "nv12",
            Self::Grey => "grey",
            Self::Rgb24 => "rgb24",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub lens: Lens,
}

/// Lens model and its distortion coefficients (OpenCV conventions).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lens {
    /// Radial-tangential: k1 k2 p1 p2 k3.
    Pinhole {
        k1: f64,
        k2: f64,
        p1: f64,
        p2: f64,
        k3: f64,
    },
    /// Equidistant: k1 k2 k3 k4.
    Fisheye { k1: f64, k2: f64, k3: f64, k4: f64 },
}

/// Camera pose in the body frame (FRD): yaw, then pitch, then roll.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extrinsics {
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub position_m: [f64; 3],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Panorama {
    pub width: u32,
    pub height: u32,
    pub top_deg: f64,
    pub bottom_deg: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Detector {
    pub model: PathBuf,
    pub format: DetectorFormat,
    pub input_width: u32,
    pub input_height: u32,
    /// Class names in model output order.
    pub classes: Vec<String>,
    /// Nominal real-world height per class (same order as `classes`), for ranging.
    pub class_height_m: Vec<f64>,
    /// Height assumed for a class the model reports but the file does not name.
    pub default_height_m: f64,
    /// Classes that count as obstacles (indices into `classes`); all when the file lists none.
    pub obstacle_classes: Vec<usize>,
    pub score_threshold: f64,
    pub nms_iou_threshold: f64,
    pub max_detections: u32,
    pub execution_providers: Vec<ExecutionProvider>,
    pub threads: u32,
    pub resize: Resize,
    pub layout: Layout,
    pub channel_order: ChannelOrder,
    /// Multiplier from 0..255 pixel values to model input values.
    pub input_scale: f64,
    pub fp16: bool,
    pub tile_overlap_px: u32,
    /// Degrees of azimuth per panorama tile.
    pub panorama_tile_deg: f64,
    /// Where to find libonnxruntime when `ORT_DYLIB_PATH` is not set.
    pub onnxruntime: Option<PathBuf>,
    /// TensorRT's engine (and timing) cache directory; `None`: rebuild every start.
    pub tensorrt_cache_dir: Option<PathBuf>,
    /// TensorRT may use FP16 / INT8 kernels.
    pub tensorrt_fp16: bool,
    pub tensorrt_int8: bool,
}

macro_rules! named_enum {
    ($(#[$m:meta])* $name:ident { $($var:ident = $s:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name { $($var),+ }
        impl $name {
            pub const NAMES: &'static [&'static str] = &[$($s),+];
            pub fn parse(s: &str) -> Option<Self> {
                match s { $($s => Some(Self::$var),)+ _ => None }
            }
            pub fn name(self) -> &'static str {
                match self { $(Self::$var => $s),+ }
            }
        }
    };
}

named_enum!(
    /// Layout of the model's output tensor.
    DetectorFormat { Yolov8 = "yolov8", Yolov5 = "yolov5", End2end = "end2end" }
);
named_enum!(ExecutionProvider { TensorRt = "tensorrt", Cuda = "cuda", Cpu = "cpu" });
named_enum!(Resize { Letterbox = "letterbox", Stretch = "stretch" });
named_enum!(Layout { Nchw = "nchw", Nhwc = "nhwc" });
named_enum!(ChannelOrder { Rgb = "rgb", Bgr = "bgr" });
named_enum!(
    /// ArduPilot's MAVLink proximity backend drops UINT16_MAX and anything outside
    /// [min, max], so "unknown" would read as "clear" there. `MinDistance` sends an
    /// unknown sector as an obstacle at `min_distance` (unseen sectors block motion);
    /// `Ignore` sends UINT16_MAX as for PX4 (ArduPilot then treats it as clear).
    ArduPilotUnknown { MinDistance = "min-distance", Ignore = "ignore" }
);
named_enum!(
    /// Frame of the velocity setpoints sent in offboard avoidance.
    SetpointFrame { LocalNed = "local-ned", BodyNed = "body-ned" }
);

#[derive(Debug, Clone, PartialEq)]
pub struct Avoidance {
    pub min_distance_m: f64,
    pub max_distance_m: f64,
    /// Margin added to `vehicle.radius-m` when inflating obstacles into sectors.
    pub sector_inflation_m: f64,
    pub stale_after_ms: u32,
    pub offboard: bool,
    pub max_speed_mps: f64,
    pub max_vertical_speed_mps: f64,
    pub max_yaw_rate_dps: f64,
    /// Desired velocity when the autopilot gives none (body FRD, m/s).
    pub cruise_velocity_mps: Option<[f64; 3]>,
    pub guide_angle_deg: f64,
    /// Seconds of travel a direction must be clear for.
    pub lookahead_s: f64,
    /// Seconds of travel at max speed over which the setpoint brakes.
    pub brake_time_s: f64,
    pub ttc_slow_s: f64,
    pub ttc_stop_s: f64,
    pub setpoint_hz: f64,
    pub setpoint_frame: SetpointFrame,
    pub confirm_hits: u32,
    pub coast_misses: u32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    pub enabled: bool,
    pub dir: PathBuf,
    pub max_file_mb: u32,
    pub jpeg_quality: u8,
    pub queue_frames: u32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Supervisor {
    pub restart_backoff_min_ms: u32,
    pub restart_backoff_max_ms: u32,
    /// A stage with no progress for this long is stalled (health CRITICAL, no watchdog ping).
    pub stage_stall_ms: u32,
    pub status_interval_ms: u32,
    /// Stages not all ready this long after start: health CRITICAL, READY sent anyway.
    pub boot_timeout_ms: u32,
}

/// How camera frames are grouped into frame sets by capture time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameSets {
    /// Widest spread of capture times within a set.
    pub tolerance_ms: f64,
    /// A camera that sent nothing for this long is lost.
    pub lost_after_ms: u32,
    /// Frames queued per camera.
    pub queue_depth: u8,
}

/// The Foxglove WebSocket live view (`[live]`, or `--live ADDR`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Live {
    /// Where to serve it; `None` = no live view.
    pub address: Option<std::net::SocketAddr>,
    /// Panorama size sent, as a fraction of `panorama.width`/`height`.
    pub panorama_scale: f64,
    /// Frame sets published per second (by capture time), at most.
    pub rate_hz: f64,
    pub jpeg_quality: u8,
    /// Messages queued per client; beyond it the oldest are dropped.
    pub client_queue: u32,
}

named_enum!(
    /// Zenoh session mode of a swarm vehicle.
    SwarmMode { Peer = "peer", Client = "client" }
);
named_enum!(
    /// Where the swarm's geo-referenced targets come from.
    TargetsFrom { Tracks = "tracks", GroundTruth = "ground-truth" }
);

/// `[swarm]`: this vehicle in a Zenoh swarm (README "Swarm").
#[derive(Debug, Clone, PartialEq)]
pub struct Swarm {
    pub vehicle_id: String,
    pub mode: SwarmMode,
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    pub multicast_scouting: bool,
    pub keyframe_hz: f64,
    pub budget_kbps: f64,
    pub keyframe_width: u32,
    pub keyframe_quality: u8,
    pub pose_hz: f64,
    pub targets_from: TargetsFrom,
}
