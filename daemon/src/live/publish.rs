//! The live view's channels, in Foxglove's well-known schemas (encoded by the
//! `foxglove` crate, which advertises each schema to the clients):
//! `/halo/panorama` CompressedImage (JPEG), `/halo/detections`
//! ImageAnnotations on it, `/halo/sectors` LaserScan (72 bins), `/tf`
//! FrameTransform (attitude), `/halo/health` Log and `/halo/latency` JSON.
//! Runs on the live worker thread only.

use super::{LiveError, LiveFrame};
use crate::health::{Health, Status};
use crate::pipeline::Counters;
use foxglove::messages::{
    log, points_annotation, Color, CompressedImage, FrameTransform, ImageAnnotations, LaserScan,
    Log, Point2, PointsAnnotation, TextAnnotation, Timestamp, Vector3,
};
use foxglove::{Channel, ChannelBuilder, Context, RawChannel, Schema};
use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::sync::Arc;

// The conventions recordings use too (sectors as metres with NaN/+inf,
// attitude as ned → body), so a recording and the live view look alike.
use halo_hal::recording::panels::{laser_scan, quaternion};
pub use halo_hal::recording::panels::{FRAME_BODY, FRAME_WORLD};
use halo_hal::recording::proto::stamp;

pub const TOPIC_PANORAMA: &str = "/halo/panorama";
/// The frame of the panorama image (cylindrical, CONTRACT "Panorama").
pub const FRAME_PANORAMA: &str = "panorama";

const LATENCY_SCHEMA: &str = r#"{"type":"object","properties":{"frame":{"type":"integer"},"t_s":{"type":"number"},"assemble_ms":{"type":"number"},"stitch_ms":{"type":"number"},"detect_ms":{"type":"number"},"avoid_ms":{"type":"number"},"end_to_end_ms":{"type":"number"},"frame_sets":{"type":"integer"},"processed":{"type":"integer"},"frames_dropped":{"type":"integer"},"live_dropped":{"type":"integer"}}}"#;

#[derive(serde::Serialize)]
struct Latency {
    frame: u64,
    t_s: f64,
    /// Capture → whole frame set at the stitcher.
    assemble_ms: f64,
    stitch_ms: f64,
    detect_ms: f64,
    /// Detector done → sector map out.
    avoid_ms: f64,
    /// Capture → sector map out.
    end_to_end_ms: f64,
    frame_sets: u64,
    processed: u64,
    frames_dropped: u64,
    /// Frame sets the live view could not take (its worker was busy).
    live_dropped: u64,
}

pub struct Publisher {
    _ctx: Arc<Context>,
    classes: Vec<String>,
    /// Live image size over full panorama size.
    sx: f64,
    sy: f64,
    width: u32,
    height: u32,
    quality: u8,
    jpeg: Vec<u8>,
    json: Vec<u8>,
    panorama: Channel<CompressedImage>,
    detections: Channel<ImageAnnotations>,
    sectors: Channel<LaserScan>,
    tf: Channel<FrameTransform>,
    health: Channel<Log>,
    latency: Arc<RawChannel>,
}

fn ms(a: u64, b: u64) -> f64 {
    b.saturating_sub(a) as f64 * 1e-6
}

impl Publisher {
    pub fn start(
        cfg: &halo_config::Airframe,
        addr: SocketAddr,
        width: u32,
        height: u32,
    ) -> Result<(Self, foxglove::WebSocketServerHandle), LiveError> {
        let ctx = Context::new();
        let server = foxglove::WebSocketServer::new()
            .name(format!("halo {}", cfg.vehicle.name))
            .context(&ctx)
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(cfg.live.client_queue as usize)
            .start_blocking()
            .map_err(|source| LiveError::Bind { addr, source })?;
        let latency = ChannelBuilder::new("/halo/latency")
            .context(&ctx)
            .message_encoding("json")
            .schema(Schema::new(
                "halo.Latency",
                "jsonschema",
                LATENCY_SCHEMA.as_bytes(),
            ))
            .build_raw()
            .map_err(|source| LiveError::Bind { addr, source })?;
        let p = Self {
            classes: cfg.detector.classes.clone(),
            sx: f64::from(width) / f64::from(cfg.panorama.width),
            sy: f64::from(height) / f64::from(cfg.panorama.height),
            width,
            height,
            quality: cfg.live.jpeg_quality,
            jpeg: Vec::new(),
            json: Vec::new(),
            panorama: ChannelBuilder::new(TOPIC_PANORAMA).context(&ctx).build(),
            detections: ChannelBuilder::new("/halo/detections")
                .context(&ctx)
                .build(),
            sectors: ChannelBuilder::new("/halo/sectors").context(&ctx).build(),
            tf: ChannelBuilder::new("/tf").context(&ctx).build(),
            health: ChannelBuilder::new("/halo/health").context(&ctx).build(),
            latency,
            _ctx: ctx,
        };
        Ok((p, server))
    }

    pub fn health(&mut self, h: &Health) {
        let (level, name) = match h.status {
            Status::Boot => (log::Level::Info, "BOOT"),
            Status::Active => (log::Level::Info, "ACTIVE"),
            Status::Critical => (log::Level::Warning, "CRITICAL"),
        };
        self.health.log(&Log {
            timestamp: stamp(halo_hal::clock::unix_ns()),
            level: level as i32,
            message: format!("{name}: {}", h.reason),
            name: "halo".into(),
            file: String::new(),
            line: 0,
        });
    }

    pub fn frame(&mut self, f: &LiveFrame, counters: Option<&Counters>, live_dropped: u64) {
        let ts = stamp(f.stamp_ns);
        if self.panorama.has_sinks() {
            self.jpeg.clear();
            let (w, h) = (
                u16::try_from(self.width).unwrap_or(u16::MAX),
                u16::try_from(self.height).unwrap_or(u16::MAX),
            );
            let enc = jpeg_encoder::Encoder::new(&mut self.jpeg, self.quality);
            match enc.encode(&f.rgb, w, h, jpeg_encoder::ColorType::Rgb) {
                Ok(()) => self.panorama.log(&CompressedImage {
                    timestamp: ts,
                    frame_id: FRAME_PANORAMA.into(),
                    data: self.jpeg.clone().into(),
                    format: "jpeg".into(),
                }),
                Err(e) => tracing::warn!(error = %e, "live view: JPEG encoding failed"),
            }
        }
        if self.detections.has_sinks() {
            self.detections.log(&self.annotations(f, ts));
        }
        if self.sectors.has_sinks() {
            self.sectors.log(&laser_scan(ts, &f.sectors_cm, f.max_cm));
        }
        if let (Some(att), true) = (f.attitude, self.tf.has_sinks()) {
            self.tf.log(&FrameTransform {
                timestamp: ts,
                parent_frame_id: FRAME_WORLD.into(),
                child_frame_id: FRAME_BODY.into(),
                translation: Some(Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                }),
                rotation: Some(quaternion(att.map(f64::from))),
            });
        }
        if self.latency.has_sinks() {
            let load = |a: Option<&std::sync::atomic::AtomicU64>| {
                a.map_or(0, |a| a.load(Ordering::Relaxed))
            };
            let l = Latency {
                frame: f.seq,
                t_s: f.stamp_ns as f64 * 1e-9,
                assemble_ms: ms(f.stamp_ns, f.assembled_ns),
                stitch_ms: ms(f.assembled_ns, f.stitched_ns),
                detect_ms: f.detect_ns as f64 * 1e-6,
                avoid_ms: ms(f.stitched_ns.saturating_add(f.detect_ns), f.done_ns),
                end_to_end_ms: ms(f.stamp_ns, f.done_ns),
                frame_sets: load(counters.map(|c| &c.frame_sets)),
                processed: load(counters.map(|c| &c.processed)),
                frames_dropped: load(counters.map(|c| &c.frames_dropped)),
                live_dropped,
            };
            self.json.clear();
            if serde_json::to_writer(&mut self.json, &l).is_ok() {
                self.latency.log(&self.json);
            }
        }
    }

    fn annotations(&self, f: &LiveFrame, ts: Option<Timestamp>) -> ImageAnnotations {
        let full_w = f64::from(self.width) / self.sx;
        let color = Color {
            r: 1.0,
            g: 0.3,
            b: 0.1,
            a: 1.0,
        };
        let mut points = Vec::with_capacity(f.boxes.len());
        let mut texts = Vec::with_capacity(f.boxes.len());
        for b in &f.boxes {
            let [mut x1, y1, mut x2, y2] = b.bbox.map(f64::from);
            // Boxes may run past the seam; start them inside the image.
            if x1 >= full_w {
                x1 -= full_w;
                x2 -= full_w;
            }
            let (x1, x2, y1, y2) = (x1 * self.sx, x2 * self.sx, y1 * self.sy, y2 * self.sy);
            let p = |x, y| Point2 { x, y };
            points.push(PointsAnnotation {
                timestamp: ts,
                r#type: points_annotation::Type::LineLoop as i32,
                points: vec![p(x1, y1), p(x2, y1), p(x2, y2), p(x1, y2)],
                outline_color: Some(color),
                outline_colors: Vec::new(),
                fill_color: None,
                thickness: 2.0,
                metadata: Vec::new(),
            });
            let class = self
                .classes
                .get(usize::from(b.class_id))
                .map_or("?", String::as_str);
            let range = if b.range_m.is_finite() {
                format!(" {:.1} m", b.range_m)
            } else {
                String::new()
            };
            texts.push(TextAnnotation {
                timestamp: ts,
                position: Some(p(x1, (y1 - 2.0).max(10.0))),
                text: format!("{class} {:.2} {:.0}°{range}", b.score, b.bearing_deg),
                font_size: 12.0,
                text_color: Some(color),
                background_color: Some(Color {
                    r: 0.0,
                    g: 0.0,
                    b: 0.0,
                    a: 0.6,
                }),
                metadata: Vec::new(),
            });
        }
        ImageAnnotations {
            timestamp: ts,
            circles: Vec::new(),
            points,
            texts,
            metadata: Vec::new(),
        }
    }
}
