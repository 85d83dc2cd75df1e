//! The one table of every airframe key: type, unit, range and default.
//! Validation reads its ranges and defaults from here, and
//! `config/airframes/README.md` is generated from it (a test keeps them equal).

/// One key of the airframe file. `camera[]` stands for every camera.
#[derive(Debug, Clone, Copy)]
pub struct KeySpec {
    pub key: &'static str,
    pub ty: &'static str,
    pub unit: &'static str,
    pub min: Option<f64>,
    pub max: Option<f64>,
    /// `None` = required.
    pub default: Option<&'static str>,
    pub doc: &'static str,
}

const fn k(
    key: &'static str,
    ty: &'static str,
    unit: &'static str,
    min: Option<f64>,
    max: Option<f64>,
    default: Option<&'static str>,
    doc: &'static str,
) -> KeySpec {
    KeySpec {
        key,
        ty,
        unit,
        min,
        max,
        default,
        doc,
    }
}

const N: Option<f64> = None;
const fn v(x: f64) -> Option<f64> {
    Some(x)
}
const OPT: Option<&str> = Some("unset");

pub const KEYS: &[KeySpec] = &[
    k("include", "array of path", "", N, N, Some("[]"), "Files merged first, in order; this file overrides them. Tables merge key by key; arrays (e.g. `[[camera]]`) are replaced whole."),
    k("fragment", "bool", "", N, N, Some("false"), "This file is only for `include` (like defaults.toml): keys it leaves out are not errors, and `halo run` refuses it."),
    k("vehicle.name", "string", "", N, N, None, "Airframe name, shown in logs and STATUSTEXT."),
    k("vehicle.radius-m", "float", "m", v(0.05), v(5.0), None, "Radius of the sphere enclosing the vehicle with props; obstacles are inflated by it."),
    k("link.address", "string", "", N, N, None, "`serial:PATH:BAUD`, `udpin:IP:PORT`, `udpout:IP:PORT`, `tcpout:HOST:PORT`, `file:PATH` (raw MAVLink 2 frames appended to a file; relative to this file) or `tlog:PATH` (the same as a telemetry log: each frame after its 8-byte big-endian send time in µs)."),
    k("link.system-id", "int", "", v(1.0), v(255.0), OPT, "Autopilot system id; unset = learn it from the autopilot's HEARTBEAT."),
    k("link.component-id", "int", "", v(1.0), v(255.0), Some("196"), "halo's component id (196 = MAV_COMP_ID_OBSTACLE_AVOIDANCE)."),
    k("link.heartbeat-hz", "float", "Hz", v(1.0), v(50.0), Some("1.0"), "HEARTBEAT rate."),
    k("link.obstacle-hz", "float", "Hz", v(1.0), v(50.0), Some("10.0"), "OBSTACLE_DISTANCE rate."),
    k("link.heartbeat-timeout-ms", "int", "ms", v(500.0), v(60000.0), Some("3000"), "Autopilot counts as lost after this long without its HEARTBEAT."),
    k("link.signing-key-file", "path", "", N, N, OPT, "MAVLink 2 signing key: exactly 32 bytes, mode 0600 or stricter. Unset = no signing."),
    k("link.signing-link-id", "int", "", v(0.0), v(255.0), Some("0"), "Link id put in outgoing signatures."),
    k("link.accept-unsigned", "bool", "", N, N, Some("false"), "With signing on, also accept unsigned messages of every kind as vehicle state (migration to signing; anyone on the link can then spoof the autopilot). Without it only unsigned RADIO_STATUS passes, and it drives nothing. Either way only signed frames set the `udpin` reply address."),
    k("link.ardupilot-unknown", "enum", "", N, N, Some("\"min-distance\""), "How OBSTACLE_DISTANCE carries a sector halo cannot see while the followed autopilot is ArduPilot, whose proximity backend drops UINT16_MAX and values outside [min, max] (so unknown would read as clear): `min-distance` sends it as an obstacle at `avoidance.min-distance-m` (unseen sectors block motion); `ignore` sends UINT16_MAX as for PX4 (ArduPilot then treats it as clear). PX4 always gets UINT16_MAX."),
    k("camera[].name", "string", "", N, N, None, "Unique camera name."),
    k("camera[].role", "enum", "", N, N, Some("\"ring\""), "`ring`: stitched into the panorama. `survey`: a camera for the swarm's keyframes (typically looking down, pitch-deg = -90), never stitched, ranged or counted in the sectors; survey cameras come after every ring camera in the file, so camera i of the file is still camera i of a recording."),
    k("camera[].source", "string", "", N, N, None, "`v4l2:/dev/videoN` or `replay:RECORDING.mcap`."),
    k("camera[].width", "int", "px", v(16.0), v(8192.0), None, "Image width."),
    k("camera[].height", "int", "px", v(16.0), v(8192.0), None, "Image height."),
    k("camera[].fps", "float", "Hz", v(1.0), v(240.0), None, "Frame rate requested from the camera."),
    k("camera[].pixel-format", "enum", "", N, N, Some("\"yuyv\""), "`yuyv`, `mjpeg`, `nv12`, `grey` or `rgb24`."),
    k("camera[].intrinsics.model", "enum", "", N, N, Some("\"pinhole\""), "`pinhole` (radial-tangential distortion) or `fisheye` (equidistant)."),
    k("camera[].intrinsics.fx", "float", "px", v(1.0), v(100000.0), None, "Focal length, x."),
    k("camera[].intrinsics.fy", "float", "px", v(1.0), v(100000.0), None, "Focal length, y."),
    k("camera[].intrinsics.cx", "float", "px", v(0.0), v(8192.0), None, "Principal point, x (within the image)."),
    k("camera[].intrinsics.cy", "float", "px", v(0.0), v(8192.0), None, "Principal point, y (within the image)."),
    k("camera[].intrinsics.distortion", "array of float", "", v(-10.0), v(10.0), Some("zeros"), "Pinhole: k1 k2 p1 p2 k3 (5 values); fisheye: k1 k2 k3 k4 (4 values)."),
    k("camera[].extrinsics.yaw-deg", "float", "deg", v(-360.0), v(360.0), None, "Bearing of the optical axis, clockwise from forward."),
    k("camera[].extrinsics.pitch-deg", "float", "deg", v(-90.0), v(90.0), Some("0.0"), "Optical axis elevation, positive up (applied after yaw)."),
    k("camera[].extrinsics.roll-deg", "float", "deg", v(-180.0), v(180.0), Some("0.0"), "Roll about the optical axis, clockwise seen from behind (applied last)."),
    k("camera[].extrinsics.position-m", "array of 3 float", "m", v(-10.0), v(10.0), Some("[0, 0, 0]"), "Camera position in the body frame (FRD)."),
    k("panorama.width", "int", "px", v(360.0), v(16384.0), Some("2048"), "Panorama width covering 360 degrees; a multiple of 8."),
    k("panorama.height", "int", "px", v(32.0), v(4096.0), Some("512"), "Panorama height."),
    k("panorama.top-deg", "float", "deg", v(-89.0), v(89.0), Some("15.0"), "Elevation of the top edge of row 0; above bottom-deg."),
    k("panorama.bottom-deg", "float", "deg", v(-89.0), v(89.0), Some("-20.0"), "Elevation of the bottom edge of the last row."),
    k("detector.model", "path", "", N, N, None, "ONNX model file."),
    k("detector.format", "enum", "", N, N, None, "`yolov8` ([1,4+nc,N]), `yolov5` ([1,N,5+nc]) or `end2end` ([1,K,6], NMS in graph)."),
    k("detector.input-size", "array of 2 int", "px", v(32.0), v(4096.0), None, "Model input [width, height]; multiples of 32."),
    k("detector.classes", "array of string", "", N, N, None, "Class names in model output order. A file that sets it drops the class-height-m and obstacle-classes it inherits from its includes (they describe another class list)."),
    k("detector.class-height-m", "table of float", "m", v(0.01), v(100.0), Some("{}"), "Nominal real-world height per class name, used for ranging."),
    k("detector.default-height-m", "float", "m", v(0.01), v(100.0), Some("1.0"), "Height assumed for classes without an entry in class-height-m."),
    k("detector.obstacle-classes", "array of string", "", N, N, Some("all classes"), "Classes that count as obstacles."),
    k("detector.score-threshold", "float", "", v(0.01), v(0.99), Some("0.35"), "Minimum detection score."),
    k("detector.nms-iou-threshold", "float", "", v(0.05), v(0.95), Some("0.5"), "IoU above which NMS merges boxes of one class."),
    k("detector.max-detections", "int", "", v(1.0), v(1000.0), Some("100"), "Most detections kept per panorama."),
    k("detector.execution-providers", "array of enum", "", N, N, Some("[\"cpu\"]"), "Tried in order: `tensorrt`, `cuda`, `cpu`."),
    k("detector.threads", "int", "", v(1.0), v(64.0), Some("1"), "onnxruntime intra-op threads."),
    k("detector.resize", "enum", "", N, N, Some("\"letterbox\""), "`letterbox` (pad 114, keep aspect) or `stretch`."),
    k("detector.layout", "enum", "", N, N, Some("\"nchw\""), "Input tensor layout: `nchw` or `nhwc`."),
    k("detector.channel-order", "enum", "", N, N, Some("\"rgb\""), "`rgb` or `bgr`."),
    k("detector.input-scale", "float", "", v(0.000001), v(1.0), Some("0.00392156862745098"), "Multiplier from 0..255 pixel values to model input (1/255)."),
    k("detector.fp16", "bool", "", N, N, Some("false"), "The model takes float16 input."),
    k("detector.tile-overlap-px", "int", "px", v(0.0), v(2048.0), Some("32"), "Overlap between panorama tiles (less than the input width)."),
    k("detector.panorama-tile-deg", "float", "deg", v(10.0), v(360.0), Some("90.0"), "Azimuth one panorama tile spans; tiles keep square angular pixels (squeezed vertically, padded), narrower only when the panorama height would not fit the input."),
    k("detector.onnxruntime", "path", "", N, N, OPT, "libonnxruntime.so used when ORT_DYLIB_PATH is not set."),
    k("detector.tensorrt-cache-dir", "path", "", N, N, OPT, "TensorRT engine and timing caches (created if missing; must be writable, e.g. the unit's StateDirectory). The first start builds the engine (minutes on a Jetson), later starts load it. Unset = no cache: every start rebuilds. Needs `tensorrt` in execution-providers."),
    k("detector.tensorrt-fp16", "bool", "", N, N, Some("false"), "Let TensorRT pick FP16 kernels (about twice FP32 on a Jetson Orin; outputs move slightly). Needs `tensorrt` in execution-providers."),
    k("detector.tensorrt-int8", "bool", "", N, N, Some("false"), "Let TensorRT pick INT8 kernels; only for a model that carries its own quantization (QDQ nodes): halo gives TensorRT no calibration table. Needs `tensorrt` in execution-providers."),
    k("avoidance.min-distance-m", "float", "m", v(0.05), v(100.0), Some("0.3"), "OBSTACLE_DISTANCE min_distance; nearer obstacles are clamped to it."),
    k("avoidance.max-distance-m", "float", "m", v(0.1), v(600.0), Some("20.0"), "OBSTACLE_DISTANCE max_distance; above min-distance-m. Clear sectors report max + 1 cm."),
    k("avoidance.sector-inflation-m", "float", "m", v(0.0), v(10.0), Some("0.3"), "Margin added to vehicle.radius-m when widening obstacles into sectors."),
    k("avoidance.stale-after-ms", "int", "ms", v(20.0), v(5000.0), Some("300"), "Frame sets older than this make every sector unknown (UINT16_MAX)."),
    k("avoidance.offboard", "bool", "", N, N, Some("false"), "Send avoidance velocity setpoints (only in OFFBOARD / GUIDED)."),
    k("avoidance.max-speed-mps", "float", "m/s", v(0.0), v(30.0), Some("2.0"), "Horizontal speed limit of setpoints (safety gate)."),
    k("avoidance.max-vertical-speed-mps", "float", "m/s", v(0.0), v(10.0), Some("1.0"), "Vertical speed limit of setpoints (safety gate)."),
    k("avoidance.max-yaw-rate-dps", "float", "deg/s", v(0.0), v(360.0), Some("45.0"), "Yaw rate limit of setpoints (safety gate)."),
    k("avoidance.cruise-velocity-mps", "array of 3 float", "m/s", v(-30.0), v(30.0), OPT, "Desired body-frame velocity when the autopilot provides no setpoint."),
    k("avoidance.guide-angle-deg", "float", "deg", v(5.0), v(180.0), Some("60.0"), "Largest turn away from the desired direction."),
    k("avoidance.lookahead-s", "float", "s", v(0.1), v(10.0), Some("2.0"), "A direction is free when its sectors are clear for this many seconds of travel at the commanded speed."),
    k("avoidance.brake-time-s", "float", "s", v(0.1), v(20.0), Some("3.0"), "Setpoint speed falls linearly to zero over this many seconds of travel at max-speed-mps before the nearest obstacle."),
    k("avoidance.ttc-slow-s", "float", "s", v(0.5), v(30.0), Some("4.0"), "A track closer than this in time-to-collision slows the setpoint and blocks its bearings; above ttc-stop-s."),
    k("avoidance.ttc-stop-s", "float", "s", v(0.0), v(30.0), Some("1.0"), "Time-to-collision at which the setpoint speed reaches zero."),
    k("avoidance.setpoint-hz", "float", "Hz", v(10.0), v(50.0), Some("20.0"), "Setpoint stream rate (PX4 needs more than 2 Hz, halo keeps at least 10)."),
    k("avoidance.setpoint-frame", "enum", "", N, N, Some("\"local-ned\""), "`local-ned` or `body-ned`."),
    k("avoidance.confirm-hits", "int", "", v(1.0), v(30.0), Some("3"), "Detections needed before a track is confirmed."),
    k("avoidance.coast-misses", "int", "", v(0.0), v(60.0), Some("5"), "Frame sets a confirmed track survives without a detection."),
    k("recording.enabled", "bool", "", N, N, Some("false"), "Record while running (also `halo run --record`)."),
    k("recording.dir", "path", "", N, N, Some("\"recordings\""), "Directory for recordings."),
    k("recording.max-file-mb", "int", "MiB", v(1.0), v(65536.0), Some("1024"), "Rotate to a new file at this size."),
    k("recording.jpeg-quality", "int", "", v(10.0), v(100.0), Some("85"), "JPEG quality of recorded frames."),
    k("recording.queue-frames", "int", "", v(1.0), v(4096.0), Some("64"), "Frames queued for the writer; beyond this frames are dropped and counted."),
    k("swarm.vehicle-id", "string", "", N, N, None, "This vehicle's name in the swarm's key expressions `halo/<vehicle-id>/...`: letters, digits, `-` and `_` only. Required when `[swarm]` is present; without `[swarm]` halo joins no swarm."),
    k("swarm.mode", "enum", "", N, N, Some("\"peer\""), "Zenoh session mode: `peer` or `client` (a client needs a router or peer to connect to)."),
    k("swarm.connect", "array of string", "", N, N, Some("[]"), "Zenoh endpoints to connect to, e.g. `tcp/192.168.1.10:7447` (the ground station's listen endpoint)."),
    k("swarm.listen", "array of string", "", N, N, Some("[]"), "Zenoh endpoints to listen on, e.g. `tcp/0.0.0.0:7447`; none by default (halo then opens no port)."),
    k("swarm.multicast-scouting", "bool", "", N, N, Some("false"), "Find peers by UDP multicast scouting on the local network; off: only `connect`/`listen` endpoints (and gossip over them)."),
    k("swarm.keyframe-hz", "float", "Hz", v(0.01), v(30.0), Some("0.5"), "Keyframes selected per second of capture time (survey camera, else the panorama); the budget may drop some."),
    k("swarm.budget-kbps", "float", "kbit/s", v(1.0), v(100000.0), Some("250.0"), "Radio budget of everything this vehicle publishes (token bucket, 2 s burst): a pose, targets or keyframe message that does not fit is dropped and counted by kind in the status; status is always sent and its bytes charged; a message larger than the whole burst goes when the bucket is full, and its debt is paid first."),
    k("swarm.keyframe-width", "int", "px", v(32.0), v(4096.0), Some("320"), "Keyframes are downscaled to this width (height in proportion, never upscaled)."),
    k("swarm.keyframe-quality", "int", "", v(10.0), v(100.0), Some("60"), "JPEG quality of keyframes."),
    k("swarm.pose-hz", "float", "Hz", v(0.1), v(50.0), Some("2.0"), "Rate of `halo/<vehicle-id>/pose`."),
    k("swarm.targets-from", "enum", "", N, N, Some("\"tracks\""), "`tracks`: the confirmed tracks of avoidance. `ground-truth`: the recording's `/ground_truth` obstacles (simulation only: `halo sim-survey` recordings, when the detector is not what is under test)."),
    k("supervisor.restart-backoff-min-ms", "int", "ms", v(10.0), v(60000.0), Some("100"), "First restart delay of a failed stage; doubles per failure."),
    k("supervisor.restart-backoff-max-ms", "int", "ms", v(10.0), v(600000.0), Some("5000"), "Cap of the restart delay; at least restart-backoff-min-ms."),
    k("supervisor.stage-stall-ms", "int", "ms", v(100.0), v(60000.0), Some("2000"), "A stage with no heartbeat for this long is stalled: health CRITICAL, the stage abandoned and started afresh; the third stall in a row stops the systemd watchdog pings. Not checked while a stage is being built (model load)."),
    k("supervisor.status-interval-ms", "int", "ms", v(100.0), v(60000.0), Some("1000"), "How often health and STATUS= are refreshed."),
    k("supervisor.boot-timeout-ms", "int", "ms", v(1000.0), v(3600000.0), Some("30000"), "Stages not all ready this long after start (a camera that does not exist, a model that will not load): health CRITICAL naming them, and systemd READY anyway so the watchdog applies."),
    k("frame-sets.tolerance-ms", "float", "ms", v(0.1), v(1000.0), Some("one frame period of the slowest camera"), "Widest spread of capture times in one frame set. Tight (a few ms) for hardware-triggered rigs; up to one frame period of the slowest camera (the most allowed) for free-running ones, whose phases differ by up to a period."),
    k("frame-sets.lost-after-ms", "int", "ms", v(10.0), v(10000.0), Some("150"), "A camera that sent no frame for this long, by the clock, is lost: frame sets go on without it (its sectors unknown) until its next frame. At least two frame periods of the slowest camera."),
    k("frame-sets.queue-depth", "int", "", v(3.0), v(16.0), Some("4"), "Frames queued per camera while a set is formed; depth × period must cover the largest delivery delay between cameras."),
    k("live.address", "string", "", N, N, OPT, "Serve the Foxglove WebSocket live view on `IP:PORT` (e.g. `127.0.0.1:8765`; also `halo run|replay --live ADDR`). Unset = no live view. Give a non-loopback address only on purpose: anyone who reaches it sees the cameras (it is logged as a warning). Channels and encodings: docs/live-view.md."),
    k("live.panorama-scale", "float", "", v(0.05), v(1.0), Some("0.25"), "Size of the live panorama JPEG as a fraction of the panorama's width and height."),
    k("live.rate-hz", "float", "Hz", v(0.1), v(30.0), Some("4.0"), "Frame sets sent per second at most, by capture time; the others are skipped (not counted as drops)."),
    k("live.jpeg-quality", "int", "", v(10.0), v(100.0), Some("70"), "JPEG quality of the live panorama."),
    k("live.client-queue", "int", "", v(4.0), v(4096.0), Some("32"), "Messages queued per connected client; a client that reads slower loses the oldest (the pipeline never waits for it)."),
];

/// The spec for a concrete key path (`camera[3].fps` finds `camera[].fps`).
pub fn find(field: &str) -> Option<&'static KeySpec> {
    let mut generic = String::with_capacity(field.len());
    let mut in_index = false;
    for ch in field.chars() {
        match ch {
            '[' => {
                in_index = true;
                generic.push('[');
            }
            ']' => {
                in_index = false;
                generic.push(']');
            }
            _ if in_index => {}
            c => generic.push(c),
        }
    }
    KEYS.iter().find(|s| s.key == generic)
}

fn fmt_num(x: Option<f64>) -> String {
    x.map_or_else(String::new, |x| format!("{x}"))
}

/// The reference table in Markdown, as committed in `config/airframes/README.md`.
pub fn markdown_table() -> String {
    let mut out = String::from(
        "| key | type | unit | min | max | default | meaning |\n|---|---|---|---|---|---|---|\n",
    );
    for s in KEYS {
        out.push_str(&format!(
            "| `{}` | {} | {} | {} | {} | {} | {} |\n",
            s.key,
            s.ty,
            s.unit,
            fmt_num(s.min),
            fmt_num(s.max),
            s.default.unwrap_or("**required**"),
            s.doc
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn find_maps_indices_to_generic_keys() {
        assert_eq!(find("camera[3].fps").map(|s| s.key), Some("camera[].fps"));
        assert_eq!(find("vehicle.radius-m").map(|s| s.unit), Some("m"));
        assert!(find("vehicle.nope").is_none());
    }

    #[test]
    fn keys_are_unique_and_ranges_ordered() {
        for (i, a) in KEYS.iter().enumerate() {
            assert!(KEYS[i + 1..].iter().all(|b| b.key != a.key), "{}", a.key);
            if let (Some(lo), Some(hi)) = (a.min, a.max) {
                assert!(lo < hi, "{}", a.key);
            }
        }
    }
}
