//! Raw structs → typed config. Every rule is checked and every failure kept.

use crate::load::{lookup, origin, Provenance};
use crate::raw::*;
use crate::spec;
use crate::*;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use toml::Table;

struct Ctx<'a> {
    table: &'a Table,
    prov: &'a Provenance,
    top: &'a Path,
    errors: Vec<FieldError>,
    /// A fragment may leave out anything; what it sets is still checked.
    fragment: bool,
}

impl Ctx<'_> {
    fn err(&mut self, field: &str, rule: impl Into<String>) {
        let value = lookup(self.table, field).map_or("<missing>".into(), |v| v.to_string());
        if self.fragment && value == "<missing>" {
            return;
        }
        self.errors.push(FieldError {
            file: origin(self.prov, field, self.top),
            field: field.to_owned(),
            value,
            rule: rule.into(),
        });
    }

    fn spec(field: &str) -> Option<&'static spec::KeySpec> {
        spec::find(field)
    }

    fn default_num(field: &str) -> Option<f64> {
        Self::spec(field)
            .and_then(|s| s.default)
            .and_then(|d| d.parse().ok())
    }

    /// A float with its spec's default and range. Returns a usable value even
    /// on error (so later cross-checks do not cascade).
    fn float(&mut self, field: &str, v: Option<f64>) -> f64 {
        let Some(x) = v.or_else(|| Self::default_num(field)) else {
            self.err(field, "required");
            return 0.0;
        };
        self.check_range(field, x);
        x
    }

    fn check_range(&mut self, field: &str, x: f64) -> bool {
        if !x.is_finite() {
            self.err(field, "must be a finite number");
            return false;
        }
        let s = Self::spec(field);
        if let Some(min) = s.and_then(|s| s.min) {
            if x < min {
                self.err(field, format!("must be >= {min}"));
                return false;
            }
        }
        if let Some(max) = s.and_then(|s| s.max) {
            if x > max {
                self.err(field, format!("must be <= {max}"));
                return false;
            }
        }
        true
    }

    fn int(&mut self, field: &str, v: Option<i64>) -> i64 {
        let Some(x) = v.or_else(|| Self::default_num(field).map(|d| d as i64)) else {
            self.err(field, "required");
            return 0;
        };
        if self.check_range(field, x as f64) {
            x
        } else {
            Self::spec(field).and_then(|s| s.min).unwrap_or(0.0) as i64
        }
    }

    fn uint<T: TryFrom<i64> + Default>(&mut self, field: &str, v: Option<i64>) -> T {
        T::try_from(self.int(field, v)).unwrap_or_default()
    }

    fn string(&mut self, field: &str, v: Option<String>) -> String {
        match v {
            Some(s) if !s.trim().is_empty() => s,
            Some(_) => {
                self.err(field, "must not be empty");
                String::new()
            }
            None => {
                self.err(field, "required");
                String::new()
            }
        }
    }

    fn choice<T: Copy>(
        &mut self,
        field: &str,
        v: Option<String>,
        parse: impl Fn(&str) -> Option<T>,
        names: &[&str],
        default: T,
    ) -> T {
        match v {
            None => default,
            Some(s) => parse(&s).unwrap_or_else(|| {
                self.err(field, format!("must be one of {}", names.join(", ")));
                default
            }),
        }
    }

    /// Relative paths are relative to the directory of the file that set them.
    fn path(&self, field: &str, p: &str) -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            return p.to_path_buf();
        }
        let file = origin(self.prov, field, self.top);
        file.parent().unwrap_or(Path::new(".")).join(p)
    }

    fn floats<const N: usize>(&mut self, field: &str, v: &[f64]) -> Option<[f64; N]> {
        if v.len() != N {
            self.err(field, format!("must have exactly {N} values"));
            return None;
        }
        let mut out = [0.0; N];
        let mut ok = true;
        for (i, x) in v.iter().enumerate() {
            ok &= self.check_range(field, *x);
            out[i] = *x;
        }
        ok.then_some(out)
    }
}

pub(crate) fn validate(
    raw: RawAirframe,
    table: &Table,
    prov: &Provenance,
    top: &Path,
    fragment: bool,
) -> Result<Airframe, ConfigErrors> {
    let mut c = Ctx {
        table,
        prov,
        top,
        errors: Vec::new(),
        fragment,
    };
    let vehicle = vehicle(&mut c, raw.vehicle.unwrap_or_default());
    let link = link(&mut c, raw.link.unwrap_or_default());
    let (cameras, survey_cameras) = cameras(&mut c, raw.camera.unwrap_or_default());
    let panorama = panorama(&mut c, raw.panorama.unwrap_or_default());
    let detector = detector(&mut c, raw.detector.unwrap_or_default());
    let avoidance = avoidance(&mut c, raw.avoidance.unwrap_or_default());
    let recording = recording(&mut c, raw.recording.unwrap_or_default());
    let supervisor = supervisor(&mut c, raw.supervisor.unwrap_or_default());
    let frame_sets = frame_sets(&mut c, raw.frame_sets.unwrap_or_default(), &cameras);
    let live = live(&mut c, raw.live.unwrap_or_default());
    let swarm = raw.swarm.map(|r| swarm(&mut c, r));
    if !c.errors.is_empty() {
        return Err(ConfigErrors(c.errors));
    }
    Ok(Airframe {
        file: top.to_path_buf(),
        vehicle,
        link,
        cameras,
        survey_cameras,
        panorama,
        detector,
        avoidance,
        recording,
        supervisor,
        frame_sets,
        live,
        swarm,
    })
}

fn vehicle(c: &mut Ctx, r: RawVehicle) -> Vehicle {
    Vehicle {
        name: c.string("vehicle.name", r.name),
        radius_m: c.float("vehicle.radius-m", r.radius_m),
    }
}

fn link(c: &mut Ctx, r: RawLink) -> Link {
    let address = match r.address {
        None => {
            c.err("link.address", "required");
            LinkAddress::UdpOut(std::net::SocketAddr::from(([127, 0, 0, 1], 14540)))
        }
        Some(s) => match s.parse() {
            // Like every path in an airframe file: relative to that file.
            Ok(LinkAddress::Tlog(p)) => {
                LinkAddress::Tlog(c.path("link.address", &p.to_string_lossy()))
            }
            Ok(LinkAddress::File(p)) => {
                LinkAddress::File(c.path("link.address", &p.to_string_lossy()))
            }
            Ok(a) => a,
            Err(e) => {
                c.err("link.address", e.to_string());
                LinkAddress::UdpOut(std::net::SocketAddr::from(([127, 0, 0, 1], 14540)))
            }
        },
    };
    let system_id = r.system_id.map(|v| c.uint::<u8>("link.system-id", Some(v)));
    let link_id = c.uint::<u8>("link.signing-link-id", r.signing_link_id);
    let accept_unsigned = r.accept_unsigned.unwrap_or(false);
    let signing = r.signing_key_file.and_then(|p| {
        let path = c.path("link.signing-key-file", &p);
        signing_key(c, &path).map(|key| Signing {
            key,
            key_file: path,
            link_id,
            accept_unsigned,
        })
    });
    Link {
        address,
        system_id,
        component_id: c.uint("link.component-id", r.component_id),
        heartbeat_hz: c.float("link.heartbeat-hz", r.heartbeat_hz),
        obstacle_hz: c.float("link.obstacle-hz", r.obstacle_hz),
        heartbeat_timeout_ms: c.uint("link.heartbeat-timeout-ms", r.heartbeat_timeout_ms),
        signing,
        ardupilot_unknown: c.choice(
            "link.ardupilot-unknown",
            r.ardupilot_unknown,
            ArduPilotUnknown::parse,
            ArduPilotUnknown::NAMES,
            ArduPilotUnknown::MinDistance,
        ),
    }
}

/// The key must be exactly 32 bytes and readable by its owner only.
fn signing_key(c: &mut Ctx, path: &Path) -> Option<[u8; 32]> {
    use std::os::unix::fs::PermissionsExt;
    const FIELD: &str = "link.signing-key-file";
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) => {
            c.err(FIELD, format!("cannot read {}: {e}", path.display()));
            return None;
        }
    };
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        c.err(FIELD, format!("permissions {mode:o} are wider than 0600"));
        return None;
    }
    match std::fs::read(path) {
        Ok(bytes) => match <[u8; 32]>::try_from(bytes.as_slice()) {
            Ok(k) => Some(k),
            Err(_) => {
                c.err(
                    FIELD,
                    format!("key must be exactly 32 bytes, file has {}", bytes.len()),
                );
                None
            }
        },
        Err(e) => {
            c.err(FIELD, format!("cannot read {}: {e}", path.display()));
            None
        }
    }
}

/// The ring cameras and the survey cameras, each list in file order.
fn cameras(c: &mut Ctx, raws: Vec<RawCamera>) -> (Vec<Camera>, Vec<Camera>) {
    if raws.is_empty() {
        c.err("camera", "at least one [[camera]] is required");
    }
    let mut names = HashSet::new();
    let mut out = Vec::with_capacity(raws.len());
    let mut survey = Vec::new();
    for (i, r) in raws.into_iter().enumerate() {
        let f = |k: &str| format!("camera[{i}].{k}");
        let is_survey = match r.role.as_deref() {
            None | Some("ring") => false,
            Some("survey") => true,
            Some(_) => {
                c.err(&f("role"), "must be one of ring, survey");
                false
            }
        };
        // Survey cameras after the ring keep "camera i of the file is camera
        // i of the recording" true for both lists without an index map.
        if !is_survey && !survey.is_empty() {
            c.err(
                &f("role"),
                "ring cameras must come before every survey camera in the file",
            );
        }
        let name = c.string(&f("name"), r.name);
        if !name.is_empty() && !names.insert(name.clone()) {
            c.err(&f("name"), "camera names must be unique");
        }
        let source = match r.source {
            None => {
                c.err(&f("source"), "required");
                CameraSource::V4l2(PathBuf::new())
            }
            Some(s) => camera_source(c, &f("source"), &s),
        };
        let width = c.uint::<u32>(&f("width"), r.width);
        let height = c.uint::<u32>(&f("height"), r.height);
        let fps = c.float(&f("fps"), r.fps);
        let pixel_format = c.choice(
            &f("pixel-format"),
            r.pixel_format,
            PixelFormat::parse,
            PixelFormat::NAMES,
            PixelFormat::Yuyv,
        );
        let intrinsics = intrinsics(c, i, r.intrinsics.unwrap_or_default(), width, height);
        let e = r.extrinsics.unwrap_or_default();
        let position_m = match e.position_m {
            None => [0.0; 3],
            Some(p) => c
                .floats::<3>(&f("extrinsics.position-m"), &p)
                .unwrap_or([0.0; 3]),
        };
        let extrinsics = Extrinsics {
            yaw_deg: c.float(&f("extrinsics.yaw-deg"), e.yaw_deg),
            pitch_deg: c.float(&f("extrinsics.pitch-deg"), e.pitch_deg),
            roll_deg: c.float(&f("extrinsics.roll-deg"), e.roll_deg),
            position_m,
        };
        let cam = Camera {
            name,
            source,
            width,
            height,
            fps,
            pixel_format,
            intrinsics,
            extrinsics,
        };
        if is_survey {
            survey.push(cam);
        } else {
            out.push(cam);
        }
    }
    if out.is_empty() && !survey.is_empty() {
        c.err(
            "camera",
            "at least one ring camera (role = \"ring\") is required",
        );
    }
    (out, survey)
}

fn swarm(c: &mut Ctx, r: RawSwarm) -> Swarm {
    let vehicle_id = c.string("swarm.vehicle-id", r.vehicle_id);
    let ok = |ch: char| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_';
    if !vehicle_id.is_empty() && !vehicle_id.chars().all(ok) {
        c.err(
            "swarm.vehicle-id",
            "only letters, digits, - and _ (it is one chunk of a Zenoh key expression)",
        );
    }
    let mut endpoints = |field: &str, list: Option<Vec<String>>| {
        let list = list.unwrap_or_default();
        for e in &list {
            // Zenoh's own syntax is `proto/address`; only TCP is built in.
            if !e.starts_with("tcp/") || e.len() <= 4 {
                c.err(field, format!("{e:?} must be a tcp/HOST:PORT endpoint"));
            }
        }
        list
    };
    let connect = endpoints("swarm.connect", r.connect);
    let listen = endpoints("swarm.listen", r.listen);
    Swarm {
        vehicle_id,
        mode: c.choice(
            "swarm.mode",
            r.mode,
            SwarmMode::parse,
            SwarmMode::NAMES,
            SwarmMode::Peer,
        ),
        connect,
        listen,
        multicast_scouting: r.multicast_scouting.unwrap_or(false),
        keyframe_hz: c.float("swarm.keyframe-hz", r.keyframe_hz),
        budget_kbps: c.float("swarm.budget-kbps", r.budget_kbps),
        keyframe_width: c.uint("swarm.keyframe-width", r.keyframe_width),
        keyframe_quality: c.uint("swarm.keyframe-quality", r.keyframe_quality),
        pose_hz: c.float("swarm.pose-hz", r.pose_hz),
        targets_from: c.choice(
            "swarm.targets-from",
            r.targets_from,
            TargetsFrom::parse,
            TargetsFrom::NAMES,
            TargetsFrom::Tracks,
        ),
    }
}

fn camera_source(c: &mut Ctx, field: &str, s: &str) -> CameraSource {
    match s.split_once(':') {
        Some(("v4l2", p)) if p.starts_with("/dev/") => CameraSource::V4l2(PathBuf::from(p)),
        Some(("replay", p)) if !p.is_empty() => CameraSource::Replay(c.path(field, p)),
        _ => {
            c.err(field, "must be v4l2:/dev/videoN or replay:FILE");
            CameraSource::V4l2(PathBuf::new())
        }
    }
}

fn intrinsics(c: &mut Ctx, i: usize, r: RawIntrinsics, width: u32, height: u32) -> Intrinsics {
    let f = |k: &str| format!("camera[{i}].intrinsics.{k}");
    let fx = c.float(&f("fx"), r.fx);
    let fy = c.float(&f("fy"), r.fy);
    let cx = c.float(&f("cx"), r.cx);
    let cy = c.float(&f("cy"), r.cy);
    if cx.is_finite() && width > 0 && cx > f64::from(width) {
        c.err(&f("cx"), format!("must lie within the image width {width}"));
    }
    if cy.is_finite() && height > 0 && cy > f64::from(height) {
        c.err(
            &f("cy"),
            format!("must lie within the image height {height}"),
        );
    }
    let fisheye = match r.model.as_deref() {
        None | Some("pinhole") => false,
        Some("fisheye") => true,
        Some(_) => {
            c.err(&f("model"), "must be one of pinhole, fisheye");
            false
        }
    };
    let dfield = f("distortion");
    let lens = if fisheye {
        let d = match r.distortion {
            None => [0.0; 4],
            Some(d) => c.floats::<4>(&dfield, &d).unwrap_or([0.0; 4]),
        };
        Lens::Fisheye {
            k1: d[0],
            k2: d[1],
            k3: d[2],
            k4: d[3],
        }
    } else {
        let d = match r.distortion {
            None => [0.0; 5],
            Some(d) => c.floats::<5>(&dfield, &d).unwrap_or([0.0; 5]),
        };
        Lens::Pinhole {
            k1: d[0],
            k2: d[1],
            p1: d[2],
            p2: d[3],
            k3: d[4],
        }
    };
    Intrinsics {
        fx,
        fy,
        cx,
        cy,
        lens,
    }
}

fn panorama(c: &mut Ctx, r: RawPanorama) -> Panorama {
    let width = c.uint::<u32>("panorama.width", r.width);
    if !width.is_multiple_of(8) {
        c.err("panorama.width", "must be a multiple of 8");
    }
    let height = c.uint::<u32>("panorama.height", r.height);
    let top_deg = c.float("panorama.top-deg", r.top_deg);
    let bottom_deg = c.float("panorama.bottom-deg", r.bottom_deg);
    if top_deg <= bottom_deg {
        c.err(
            "panorama.top-deg",
            format!("must be above panorama.bottom-deg = {bottom_deg}"),
        );
    }
    Panorama {
        width,
        height,
        top_deg,
        bottom_deg,
    }
}

fn detector(c: &mut Ctx, r: RawDetector) -> Detector {
    let model = match r.model {
        Some(m) if !m.is_empty() => c.path("detector.model", &m),
        _ => {
            c.err("detector.model", "required");
            PathBuf::new()
        }
    };
    let format = match r.format {
        None => {
            c.err("detector.format", "required");
            DetectorFormat::Yolov8
        }
        fmt => c.choice(
            "detector.format",
            fmt,
            DetectorFormat::parse,
            DetectorFormat::NAMES,
            DetectorFormat::Yolov8,
        ),
    };
    let (input_width, input_height) = match r.input_size.as_deref() {
        None => {
            c.err("detector.input-size", "required");
            (0, 0)
        }
        Some([w, h]) => {
            let ok = c.check_range("detector.input-size", *w as f64)
                && c.check_range("detector.input-size", *h as f64);
            if ok && (w % 32 != 0 || h % 32 != 0) {
                c.err("detector.input-size", "both sizes must be multiples of 32");
            }
            (
                u32::try_from(*w).unwrap_or(0),
                u32::try_from(*h).unwrap_or(0),
            )
        }
        Some(_) => {
            c.err("detector.input-size", "must be [width, height]");
            (0, 0)
        }
    };
    let classes = r.classes.unwrap_or_default();
    if classes.is_empty() {
        c.err("detector.classes", "at least one class is required");
    }
    let mut seen = HashSet::new();
    for name in &classes {
        if name.trim().is_empty() || !seen.insert(name.as_str()) {
            c.err(
                "detector.classes",
                format!("class names must be non-empty and unique ({name:?})"),
            );
        }
    }
    let default_height_m = c.float("detector.default-height-m", r.default_height_m);
    let heights = r.class_height_m.unwrap_or_default();
    for (name, h) in &heights {
        let field = format!("detector.class-height-m.{name}");
        if !classes.contains(name) {
            c.err(&field, "not a class listed in detector.classes");
        }
        c.check_range(&field, *h);
    }
    let class_height_m = classes
        .iter()
        .map(|n| heights.get(n).copied().unwrap_or(default_height_m))
        .collect();
    let obstacle_classes = match r.obstacle_classes {
        None => (0..classes.len()).collect(),
        Some(list) => list
            .iter()
            .filter_map(|n| {
                let idx = classes.iter().position(|c| c == n);
                if idx.is_none() {
                    c.err(
                        "detector.obstacle-classes",
                        format!("{n:?} is not a class listed in detector.classes"),
                    );
                }
                idx
            })
            .collect(),
    };
    let execution_providers = match r.execution_providers {
        None => vec![ExecutionProvider::Cpu],
        Some(list) if list.is_empty() => {
            c.err(
                "detector.execution-providers",
                "must list at least one provider",
            );
            vec![ExecutionProvider::Cpu]
        }
        Some(list) => list
            .iter()
            .filter_map(|p| {
                let ep = ExecutionProvider::parse(p);
                if ep.is_none() {
                    c.err(
                        "detector.execution-providers",
                        format!(
                            "{p:?} must be one of {}",
                            ExecutionProvider::NAMES.join(", ")
                        ),
                    );
                }
                ep
            })
            .collect(),
    };
    let tensorrt_cache_dir = match r.tensorrt_cache_dir.as_deref() {
        Some("") => {
            c.err(
                "detector.tensorrt-cache-dir",
                "must not be empty (leave it unset for no cache)",
            );
            None
        }
        d => d.map(|d| c.path("detector.tensorrt-cache-dir", d)),
    };
    let (tensorrt_fp16, tensorrt_int8) = (
        r.tensorrt_fp16.unwrap_or(false),
        r.tensorrt_int8.unwrap_or(false),
    );
    if !execution_providers.contains(&ExecutionProvider::TensorRt) {
        // Set for a provider that is not used: the airframe means something
        // it does not get (a cache that stays empty, FP32 where FP16 was meant).
        let set = [
            (
                "detector.tensorrt-cache-dir",
                r.tensorrt_cache_dir.is_some(),
            ),
            ("detector.tensorrt-fp16", tensorrt_fp16),
            ("detector.tensorrt-int8", tensorrt_int8),
        ];
        for (field, on) in set {
            if on {
                c.err(field, "needs \"tensorrt\" in detector.execution-providers");
            }
        }
    }
    let tile_overlap_px = c.uint::<u32>("detector.tile-overlap-px", r.tile_overlap_px);
    if input_width > 0 && tile_overlap_px >= input_width {
        c.err(
            "detector.tile-overlap-px",
            format!("must be less than the input width {input_width}"),
        );
    }
    Detector {
        model,
        format,
        input_width,
        input_height,
        class_height_m,
        default_height_m,
        obstacle_classes,
        classes,
        score_threshold: c.float("detector.score-threshold", r.score_threshold),
        nms_iou_threshold: c.float("detector.nms-iou-threshold", r.nms_iou_threshold),
        max_detections: c.uint("detector.max-detections", r.max_detections),
        execution_providers,
        threads: c.uint("detector.threads", r.threads),
        resize: c.choice(
            "detector.resize",
            r.resize,
            Resize::parse,
            Resize::NAMES,
            Resize::Letterbox,
        ),
        layout: c.choice(
            "detector.layout",
            r.layout,
            Layout::parse,
            Layout::NAMES,
            Layout::Nchw,
        ),
        channel_order: c.choice(
            "detector.channel-order",
            r.channel_order,
            ChannelOrder::parse,
            ChannelOrder::NAMES,
            ChannelOrder::Rgb,
        ),
        input_scale: c.float("detector.input-scale", r.input_scale),
        fp16: r.fp16.unwrap_or(false),
        tile_overlap_px,
        panorama_tile_deg: c.float("detector.panorama-tile-deg", r.panorama_tile_deg),
        onnxruntime: r.onnxruntime.map(|p| c.path("detector.onnxruntime", &p)),
        tensorrt_cache_dir,
        tensorrt_fp16,
        tensorrt_int8,
    }
}

fn avoidance(c: &mut Ctx, r: RawAvoidance) -> Avoidance {
    let min_distance_m = c.float("avoidance.min-distance-m", r.min_distance_m);
    let max_distance_m = c.float("avoidance.max-distance-m", r.max_distance_m);
    if min_distance_m >= max_distance_m {
        c.err(
            "avoidance.min-distance-m",
            format!("must be less than avoidance.max-distance-m = {max_distance_m}"),
        );
    }
    let cruise_velocity_mps = r
        .cruise_velocity_mps
        .and_then(|v| c.floats::<3>("avoidance.cruise-velocity-mps", &v));
    let ttc_slow_s = c.float("avoidance.ttc-slow-s", r.ttc_slow_s);
    let ttc_stop_s = c.float("avoidance.ttc-stop-s", r.ttc_stop_s);
    if ttc_stop_s >= ttc_slow_s {
        c.err(
            "avoidance.ttc-stop-s",
            format!("must be less than avoidance.ttc-slow-s = {ttc_slow_s}"),
        );
    }
    Avoidance {
        min_distance_m,
        max_distance_m,
        sector_inflation_m: c.float("avoidance.sector-inflation-m", r.sector_inflation_m),
        stale_after_ms: c.uint("avoidance.stale-after-ms", r.stale_after_ms),
        offboard: r.offboard.unwrap_or(false),
        max_speed_mps: c.float("avoidance.max-speed-mps", r.max_speed_mps),
        max_vertical_speed_mps: c
            .float("avoidance.max-vertical-speed-mps", r.max_vertical_speed_mps),
        max_yaw_rate_dps: c.float("avoidance.max-yaw-rate-dps", r.max_yaw_rate_dps),
        cruise_velocity_mps,
        guide_angle_deg: c.float("avoidance.guide-angle-deg", r.guide_angle_deg),
        lookahead_s: c.float("avoidance.lookahead-s", r.lookahead_s),
        brake_time_s: c.float("avoidance.brake-time-s", r.brake_time_s),
        ttc_slow_s,
        ttc_stop_s,
        setpoint_hz: c.float("avoidance.setpoint-hz", r.setpoint_hz),
        setpoint_frame: c.choice(
            "avoidance.setpoint-frame",
            r.setpoint_frame,
            SetpointFrame::parse,
            SetpointFrame::NAMES,
            SetpointFrame::LocalNed,
        ),
        confirm_hits: c.uint("avoidance.confirm-hits", r.confirm_hits),
        coast_misses: c.uint("avoidance.coast-misses", r.coast_misses),
    }
}

fn recording(c: &mut Ctx, r: RawRecording) -> Recording {
    let dir = r.dir.unwrap_or_else(|| "recordings".into());
    Recording {
        enabled: r.enabled.unwrap_or(false),
        dir: c.path("recording.dir", &dir),
        max_file_mb: c.uint("recording.max-file-mb", r.max_file_mb),
        jpeg_quality: c.uint("recording.jpeg-quality", r.jpeg_quality),
        queue_frames: c.uint("recording.queue-frames", r.queue_frames),
    }
}

fn supervisor(c: &mut Ctx, r: RawSupervisor) -> Supervisor {
    let min: u32 = c.uint(
        "supervisor.restart-backoff-min-ms",
        r.restart_backoff_min_ms,
    );
    let max: u32 = c.uint(
        "supervisor.restart-backoff-max-ms",
        r.restart_backoff_max_ms,
    );
    if max < min {
        c.err(
            "supervisor.restart-backoff-max-ms",
            format!("must be at least supervisor.restart-backoff-min-ms = {min}"),
        );
    }
    Supervisor {
        restart_backoff_min_ms: min,
        restart_backoff_max_ms: max,
        stage_stall_ms: c.uint("supervisor.stage-stall-ms", r.stage_stall_ms),
        status_interval_ms: c.uint("supervisor.status-interval-ms", r.status_interval_ms),
        boot_timeout_ms: c.uint("supervisor.boot-timeout-ms", r.boot_timeout_ms),
    }
}

fn frame_sets(c: &mut Ctx, r: RawFrameSets, cameras: &[Camera]) -> FrameSets {
    let slowest = cameras
        .iter()
        .map(|c| c.fps)
        .filter(|f| f.is_finite() && *f > 0.0)
        .fold(f64::INFINITY, f64::min);
    let period_ms = if slowest.is_finite() {
        1000.0 / slowest
    } else {
        33.3
    };
    let tolerance_ms = match r.tolerance_ms {
        None => period_ms,
        Some(t) => {
            if c.check_range("frame-sets.tolerance-ms", t) && t > period_ms + 1e-9 {
                c.err(
                    "frame-sets.tolerance-ms",
                    format!("must be at most one frame period of the slowest camera ({period_ms:.1} ms)"),
                );
            }
            t
        }
    };
    let lost_after_ms: u32 = c.uint("frame-sets.lost-after-ms", r.lost_after_ms);
    if f64::from(lost_after_ms) < 2.0 * period_ms && r.lost_after_ms.is_some() {
        c.err(
            "frame-sets.lost-after-ms",
            format!(
                "must be at least two frame periods of the slowest camera ({:.0} ms)",
                2.0 * period_ms
            ),
        );
    }
    FrameSets {
        tolerance_ms,
        lost_after_ms: lost_after_ms.max((2.0 * period_ms).ceil() as u32),
        queue_depth: c.uint("frame-sets.queue-depth", r.queue_depth),
    }
}

fn live(c: &mut Ctx, r: RawLive) -> Live {
    let address = r
        .address
        .and_then(|a| match a.parse::<std::net::SocketAddr>() {
            Ok(s) => Some(s),
            Err(_) => {
                c.err("live.address", "must be IP:PORT, e.g. 127.0.0.1:8765");
                None
            }
        });
    Live {
        address,
        panorama_scale: c.float("live.panorama-scale", r.panorama_scale),
        rate_hz: c.float("live.rate-hz", r.rate_hz),
        jpeg_quality: c.uint("live.jpeg-quality", r.jpeg_quality),
        client_queue: c.uint("live.client-queue", r.client_queue),
    }
}
