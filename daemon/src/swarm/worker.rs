//! The swarm's worker thread: builds the messages from what perception
//! left in the slots and from the link state, charges them to the radio
//! budget and hands them to Zenoh. Nothing here feeds back into perception.

use super::messages::{self as msg, key};
use super::session::{Budget, Join};
use super::truth::TruthTable;
use super::{Attached, KeyframeSlot, RawTarget, Shared, SwarmError, MAX_TARGETS};
use crate::health::Status;
use halo_hal::clock::unix_s;
use halo_hal::link::VehicleSnapshot;
use std::sync::atomic::Ordering;
use std::sync::{Arc, PoisonError};
use std::time::{Duration, Instant};
use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// GPS error a vehicle assumes in its targets' uncertainty (a consumer
/// GNSS fix, one sigma, metres).
const GPS_SIGMA_M: f32 = 2.0;

type Publisher = zenoh::pubsub::Publisher<'static>;

pub struct Worker {
    shared: Arc<Shared>,
    _session: zenoh::Session,
    _config: zenoh::query::Queryable<()>,
    status: Publisher,
    pose: Publisher,
    targets: Publisher,
    keyframe: Publisher,
    budget: Budget,
    vehicle: String,
    budget_kbps: f64,
    pose_period: Duration,
    cfg: Arc<halo_config::Airframe>,
    started: Instant,
    sent_bytes: u64,
    dropped: msg::Dropped,
    seq: u64,
    truth: Option<TruthTable>,
    /// The slots' contents, swapped out under the lock.
    frame: super::FrameSlot,
    kf: KeyframeSlot,
    small: Vec<u8>,
    jpeg: Vec<u8>,
    last_processed: (Instant, u64),
    fps: f64,
}

fn declare(
    s: &zenoh::Session,
    k: String,
    enc: Encoding,
    prio: Priority,
) -> Result<Publisher, SwarmError> {
    s.declare_publisher(k.clone())
        .encoding(enc)
        .priority(prio)
        // Never block the worker on a slow link: Zenoh drops instead.
        .congestion_control(CongestionControl::Drop)
        .wait()
        .map_err(|e| SwarmError::Declare {
            key: k,
            reason: e.to_string(),
        })
}

impl Worker {
    pub fn open(cfg: &halo_config::Airframe, shared: Arc<Shared>) -> Result<Self, SwarmError> {
        let sw = cfg.swarm.as_ref().ok_or_else(|| SwarmError::Declare {
            key: "halo/<vehicle>".into(),
            reason: "no [swarm] section".into(),
        })?;
        let session = Join::from_swarm(sw).open()?;
        let v = sw.vehicle_id.clone();
        let json = || Encoding::APPLICATION_JSON;
        let status = declare(
            &session,
            key(&v, "status"),
            json(),
            Priority::InteractiveHigh,
        )?;
        let pose = declare(&session, key(&v, "pose"), json(), Priority::DataHigh)?;
        let targets = declare(&session, key(&v, "targets"), json(), Priority::DataHigh)?;
        let keyframe = declare(
            &session,
            key(&v, "keyframe"),
            Encoding::IMAGE_JPEG,
            Priority::DataLow,
        )?;
        let reply = serde_json::to_vec(&config_reply(cfg, sw)).unwrap_or_default();
        let ck = key(&v, "config");
        let config = session
            .declare_queryable(ck.clone())
            .callback(move |q| {
                if let Err(e) = q.reply(q.key_expr().clone(), reply.clone()).wait() {
                    tracing::warn!(error = %e, "swarm: config query not answered");
                }
            })
            .wait()
            .map_err(|e| SwarmError::Declare {
                key: ck,
                reason: e.to_string(),
            })?;
        Ok(Self {
            shared,
            _session: session,
            _config: config,
            status,
            pose,
            targets,
            keyframe,
            budget: Budget::new(sw.budget_kbps),
            vehicle: v,
            budget_kbps: sw.budget_kbps,
            pose_period: Duration::from_secs_f64(1.0 / sw.pose_hz.max(0.01)),
            cfg: Arc::new(cfg.clone()),
            started: Instant::now(),
            sent_bytes: 0,
            dropped: msg::Dropped::default(),
            seq: 0,
            truth: None,
            frame: super::FrameSlot::default(),
            kf: KeyframeSlot::default(),
            small: Vec::new(),
            jpeg: Vec::new(),
            last_processed: (Instant::now(), 0),
            fps: 0.0,
        })
    }

    pub fn run(mut self) {
        let mut next_status = Instant::now();
        let mut next_pose = Instant::now();
        loop {
            self.wait(Duration::from_millis(50));
            let stop = self.shared.stop.load(Ordering::Relaxed);
            let attached = self
                .shared
                .attached
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .clone();
            let now = Instant::now();
            if now >= next_status || stop {
                self.send_status(attached.as_ref(), now);
                next_status = now + Duration::from_secs(1);
            }
            if stop {
                return;
            }
            let Some(a) = attached else { continue };
            if now >= next_pose {
                self.send_pose(&a, now);
                next_pose = now + self.pose_period;
            }
            if self.take_frame() {
                self.send_targets(&a, now);
            }
            if self.take_keyframe() {
                self.send_keyframe(&a, now);
            }
        }
    }

    fn wait(&self, d: Duration) {
        let g = self
            .shared
            .wake
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        let (mut g, _) = self
            .shared
            .ready
            .wait_timeout_while(g, d, |w| !*w)
            .unwrap_or_else(PoisonError::into_inner);
        *g = false;
    }

    fn take_frame(&mut self) -> bool {
        let mut g = self
            .shared
            .frame
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        if !g.pending {
            return false;
        }
        std::mem::swap(&mut *g, &mut self.frame);
        g.pending = false;
        true
    }

    fn take_keyframe(&mut self) -> bool {
        let mut g = self
            .shared
            .keyframe
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        if !g.pending {
            return false;
        }
        std::mem::swap(&mut *g, &mut self.kf);
        g.pending = false;
        true
    }

    fn put(&mut self, which: Kind, payload: Vec<u8>, attachment: Option<Vec<u8>>, now: Instant) {
        let bytes = payload.len() + attachment.as_ref().map_or(0, Vec::len);
        if which == Kind::Status {
            self.budget.force(bytes, now);
        } else if !self.budget.take(bytes, now) {
            match which {
                Kind::Pose => self.dropped.pose += 1,
                Kind::Targets => self.dropped.targets += 1,
                Kind::Keyframe => self.dropped.keyframes += 1,
                Kind::Status => {}
            }
            return;
        }
        let p = match which {
            Kind::Status => &self.status,
            Kind::Pose => &self.pose,
            Kind::Targets => &self.targets,
            Kind::Keyframe => &self.keyframe,
        };
        let mut b = p.put(payload);
        if let Some(a) = attachment {
            b = b.attachment(a);
        }
        match b.wait() {
            Ok(()) => self.sent_bytes += bytes as u64,
            Err(e) => tracing::debug!(error = %e, "swarm: put failed"),
        }
    }

    fn send_status(&mut self, a: Option<&Attached>, now: Instant) {
        let (status, reason) = a.map_or((Status::Boot, "starting".to_string()), |a| {
            let h = a.health.borrow();
            (h.status, h.reason.clone())
        });
        let mut cameras_ok = vec![false; self.cfg.cameras.len()];
        let mut link = msg::LinkStatus::default();
        if let Some(a) = a {
            let processed = a.counters.processed.load(Ordering::Relaxed);
            let (t0, n0) = self.last_processed;
            let dt = now.saturating_duration_since(t0).as_secs_f64();
            if dt > 0.2 {
                self.fps = processed.saturating_sub(n0) as f64 / dt;
                self.last_processed = (now, processed);
            }
            let bits = a.counters.cameras_ok.load(Ordering::Relaxed);
            for (i, ok) in cameras_ok.iter_mut().enumerate() {
                *ok = i < 64 && bits & (1 << i) != 0;
            }
            let v = a.link.vehicle();
            link = msg::LinkStatus {
                connected: v.alive,
                autopilot: format!("{:?}", v.autopilot),
                mode: v.mode_name().to_string(),
                armed: v.armed,
                gps: v.global.rx_ns != 0 && v.global.value.has_fix(),
            };
        }
        let mut dropped = self.dropped.clone();
        dropped.busy = self.shared.busy.load(Ordering::Relaxed);
        let m = msg::Status {
            vehicle: self.vehicle.clone(),
            t_s: unix_s(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            status: status.name().to_string(),
            reason,
            fps: self.fps,
            cameras: self.cfg.cameras.iter().map(|c| c.name.clone()).collect(),
            cameras_ok,
            link,
            dropped,
            sent_bytes: self.sent_bytes,
            budget_kbps: self.budget_kbps,
            version: env!("CARGO_PKG_VERSION").to_string(),
        };
        if let Ok(j) = serde_json::to_vec(&m) {
            self.put(Kind::Status, j, None, now);
        }
    }

    fn send_pose(&mut self, a: &Attached, now: Instant) {
        let v = a.link.vehicle();
        let Some(pose) = pose_of(&v) else { return };
        let age = a.link.clock().now_ns().saturating_sub(v.global.rx_ns);
        let m = msg::PoseMsg {
            vehicle: self.vehicle.clone(),
            t_s: unix_s() - age as f64 * 1e-9,
            pose,
        };
        if let Ok(j) = serde_json::to_vec(&m) {
            self.put(Kind::Pose, j, None, now);
        }
    }

    fn send_targets(&mut self, a: &Attached, now: Instant) {
        let Some(pose) = pose_of(&self.frame.vehicle) else {
            return;
        };
        if self.cfg.swarm.as_ref().map(|s| s.targets_from)
            == Some(halo_config::TargetsFrom::GroundTruth)
        {
            self.fill_truth(a);
        }
        let classes = &self.cfg.detector.classes;
        let targets = self
            .frame
            .targets
            .iter()
            .map(|t| target(&pose, t, classes))
            .collect();
        let m = msg::TargetsMsg {
            vehicle: self.vehicle.clone(),
            t_s: unix_of(a, self.frame.stamp_ns),
            frame: self.frame.frame,
            targets,
        };
        if let Ok(j) = serde_json::to_vec(&m) {
            self.put(Kind::Targets, j, None, now);
        }
    }

    /// Replaces the slot's targets with the recording's truth at its time.
    fn fill_truth(&mut self, a: &Attached) {
        let Some((path, start)) = &a.replay else {
            return;
        };
        if self.truth.is_none() {
            match TruthTable::load(path, &self.cfg.detector.classes) {
                Ok(t) => self.truth = Some(t),
                Err(e) => {
                    tracing::warn!(error = %e, "swarm: no ground truth in the recording");
                    self.truth = Some(TruthTable::default());
                }
            }
        }
        let span = start.span();
        let rec = start.recording_ns(self.frame.stamp_ns).max(0) as u64;
        // A looped replay: the time within the pass.
        let loop_ns = span.loop_ns().max(1);
        let t = span.first_ns + rec.saturating_sub(span.first_ns) % loop_ns;
        let src = self.truth.as_ref().map_or(&[][..], |tt| tt.at(t));
        self.frame.targets.clear();
        for r in src.iter().take(MAX_TARGETS) {
            let _ = self.frame.targets.push(*r);
        }
    }

    fn send_keyframe(&mut self, a: &Attached, now: Instant) {
        let Some(pose) = pose_of(&self.kf.vehicle) else {
            return;
        };
        let Some(sw) = self.cfg.swarm.clone() else {
            return;
        };
        let (name, w, h, model) = match self.kf.survey.and_then(|i| self.cfg.survey_cameras.get(i))
        {
            Some(c) => (c.name.clone(), c.width, c.height, Some(c.clone())),
            None => (
                "panorama".to_string(),
                self.cfg.panorama.width,
                self.cfg.panorama.height,
                None,
            ),
        };
        let (sw_w, sw_h) = scaled(w, h, sw.keyframe_width);
        if self.kf.rgb.len() < w as usize * h as usize * 3 {
            return;
        }
        downscale(&self.kf.rgb, w, h, &mut self.small, sw_w, sw_h);
        self.jpeg.clear();
        let enc = jpeg_encoder::Encoder::new(&mut self.jpeg, sw.keyframe_quality);
        if let Err(e) = enc.encode(
            &self.small,
            sw_w as u16,
            sw_h as u16,
            jpeg_encoder::ColorType::Rgb,
        ) {
            tracing::warn!(error = %e, "swarm: keyframe not encoded");
            return;
        }
        let s = f64::from(sw_w) / f64::from(w);
        let camera_model = match model {
            Some(c) => msg::CameraModel::Pinhole {
                fx: c.intrinsics.fx * s,
                fy: c.intrinsics.fy * s,
                cx: (c.intrinsics.cx + 0.5) * s - 0.5,
                cy: (c.intrinsics.cy + 0.5) * s - 0.5,
                distortion: match c.intrinsics.lens {
                    halo_config::Lens::Pinhole { k1, k2, p1, p2, k3 } => vec![k1, k2, p1, p2, k3],
                    // Equidistant k1..k4 (the GCS treats the keyframe as pinhole).
                    halo_config::Lens::Fisheye { k1, k2, k3, k4 } => vec![k1, k2, k3, k4],
                },
                yaw_deg: c.extrinsics.yaw_deg,
                pitch_deg: c.extrinsics.pitch_deg,
                roll_deg: c.extrinsics.roll_deg,
            },
            None => msg::CameraModel::Cylindrical {
                top_deg: self.cfg.panorama.top_deg,
                bottom_deg: self.cfg.panorama.bottom_deg,
            },
        };
        let meta = msg::KeyframeMeta {
            vehicle: self.vehicle.clone(),
            seq: self.seq,
            t_s: unix_of(a, self.kf.stamp_ns),
            camera: name,
            width: sw_w,
            height: sw_h,
            pose,
            camera_model,
            recording_t_s: a.replay.as_ref().map(|(_, s)| {
                let span = s.span();
                let rec = s.recording_ns(self.kf.stamp_ns).max(0) as u64;
                let t = rec.saturating_sub(span.first_ns) % span.loop_ns().max(1) + span.first_ns;
                t as f64 * 1e-9
            }),
        };
        self.seq += 1;
        if let Ok(j) = serde_json::to_vec(&meta) {
            let jpeg = std::mem::take(&mut self.jpeg);
            self.put(Kind::Keyframe, jpeg, Some(j), now);
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Status,
    Pose,
    Targets,
    Keyframe,
}

/// Unix time of a clock stamp (now, less its age on the link's clock).
fn unix_of(a: &Attached, stamp_ns: u64) -> f64 {
    let age = a.link.clock().now_ns().saturating_sub(stamp_ns);
    unix_s() - age as f64 * 1e-9
}

/// The pose in a snapshot, if it has a GPS fix.
pub fn pose_of(v: &VehicleSnapshot) -> Option<msg::Pose> {
    let g = &v.global;
    if g.rx_ns == 0 || !g.value.has_fix() {
        return None;
    }
    let g = g.value;
    let a = v.attitude.value;
    Some(msg::Pose {
        lat_deg: g.lat_deg(),
        lon_deg: g.lon_deg(),
        amsl_m: f64::from(g.alt_mm) * 1e-3,
        alt_m: f64::from(g.relative_alt_mm) * 1e-3,
        roll_deg: f64::from(a.roll).to_degrees(),
        pitch_deg: f64::from(a.pitch).to_degrees(),
        yaw_deg: f64::from(a.yaw).to_degrees().rem_euclid(360.0),
        vn: f64::from(g.vx_cms) * 0.01,
        ve: f64::from(g.vy_cms) * 0.01,
        vd: f64::from(g.vz_cms) * 0.01,
    })
}

fn target(pose: &msg::Pose, t: &RawTarget, classes: &[String]) -> msg::Target {
    let (lat, lon) = msg::geo_reference(pose, f64::from(t.bearing_deg), f64::from(t.range_m));
    // Cross-range error of ~2° of bearing at that range, the range sigma
    // and the vehicle's own GPS error, added in quadrature.
    let cross = t.range_m * 2f32.to_radians();
    let unc = (t.range_sigma_m.powi(2) + cross.powi(2) + GPS_SIGMA_M.powi(2)).sqrt();
    msg::Target {
        track: t.track,
        class: classes
            .get(usize::from(t.class_id))
            .cloned()
            .unwrap_or_else(|| format!("class{}", t.class_id)),
        class_id: t.class_id,
        score: t.score,
        lat_deg: lat,
        lon_deg: lon,
        alt_m: 0.0,
        bearing_deg: t.bearing_deg,
        range_m: t.range_m,
        uncertainty_m: unc,
    }
}

/// Keyframe size: `max_w` wide at most, aspect kept, never upscaled.
pub fn scaled(w: u32, h: u32, max_w: u32) -> (u32, u32) {
    if w <= max_w || w == 0 {
        return (w.max(1), h.max(1));
    }
    let nh = (u64::from(h) * u64::from(max_w) / u64::from(w)).max(1) as u32;
    (max_w, nh)
}

/// Box-filter downscale of RGB24 (keyframes are small; aliasing would
/// hurt the GCS's feature matching more than the few ms this costs).
pub fn downscale(src: &[u8], w: u32, h: u32, dst: &mut Vec<u8>, dw: u32, dh: u32) {
    let (w, h, dw, dh) = (w as usize, h as usize, dw as usize, dh as usize);
    dst.resize(dw * dh * 3, 0);
    for y in 0..dh {
        let (y0, y1) = (y * h / dh, ((y + 1) * h / dh).max(y * h / dh + 1));
        for x in 0..dw {
            let (x0, x1) = (x * w / dw, ((x + 1) * w / dw).max(x * w / dw + 1));
            let mut acc = [0u32; 3];
            let mut n = 0u32;
            for sy in y0..y1.min(h) {
                for sx in x0..x1.min(w) {
                    let i = (sy * w + sx) * 3;
                    if let Some(p) = src.get(i..i + 3) {
                        acc[0] += u32::from(p[0]);
                        acc[1] += u32::from(p[1]);
                        acc[2] += u32::from(p[2]);
                        n += 1;
                    }
                }
            }
            let o = (y * dw + x) * 3;
            for c in 0..3 {
                dst[o + c] = (acc[c] / n.max(1)) as u8;
            }
        }
    }
}

fn config_reply(cfg: &halo_config::Airframe, sw: &halo_config::Swarm) -> msg::ConfigReply {
    let cam = |c: &halo_config::Camera, role: &str| msg::ConfigCamera {
        name: c.name.clone(),
        role: role.to_string(),
        width: c.width,
        height: c.height,
        fps: c.fps,
        yaw_deg: c.extrinsics.yaw_deg,
        pitch_deg: c.extrinsics.pitch_deg,
    };
    msg::ConfigReply {
        vehicle: sw.vehicle_id.clone(),
        version: env!("CARGO_PKG_VERSION").to_string(),
        airframe: cfg.file.display().to_string(),
        vehicle_name: cfg.vehicle.name.clone(),
        cameras: cfg
            .cameras
            .iter()
            .map(|c| cam(c, "ring"))
            .chain(cfg.survey_cameras.iter().map(|c| cam(c, "survey")))
            .collect(),
        panorama: [cfg.panorama.width, cfg.panorama.height],
        detector: cfg.detector.model.display().to_string(),
        classes: cfg.detector.classes.clone(),
        link: cfg.link.address.to_string(),
        budget_kbps: sw.budget_kbps,
        keyframe_hz: sw.keyframe_hz,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keyframes_shrink_to_the_configured_width_and_keep_their_aspect() {
        assert_eq!(scaled(640, 480, 320), (320, 240));
        assert_eq!(scaled(200, 100, 320), (200, 100), "never upscaled");
        let src: Vec<u8> = (0..4 * 2 * 3).map(|i| (i * 10) as u8).collect();
        let mut dst = Vec::new();
        downscale(&src, 4, 2, &mut dst, 2, 1);
        // Pixel 0 averages source pixels (0,0) (1,0) (0,1) (1,1), channel 0.
        let want = (30 + 120 + 150) / 4; // (0 + 30 + 120 + 150) / 4
        assert_eq!(dst.len(), 6);
        assert_eq!(u32::from(dst[0]), want);
    }
}
