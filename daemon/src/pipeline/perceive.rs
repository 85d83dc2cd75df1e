//! Perception stage: detector on the newest panorama, then avoidance, then
//! the link (sector map, setpoints) and the replay JSON line.

use super::slot::PanoSlot;
use super::{vehicle, Counters, JsonSink};
use crate::avoid::{self, Avoider, DetectionReport, FrameSetInput, ReplayLine};
use crate::detect::{self, Detector, Mask, PanoDetection, PanoramaGeometry, RgbImage};
use crate::supervisor::{Stage, StageContext, StageError, StageErrorKind};
use halo_config::Airframe;
use halo_hal::link::{LinkHandle, ObstacleMap, VelocitySetpoint};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

pub struct PerceiveStage {
    pub cfg: Arc<Airframe>,
    pub detector: Detector,
    pub avoider: Avoider,
    pub slot: Arc<PanoSlot>,
    pub link: Option<Arc<LinkHandle>>,
    pub counters: Arc<Counters>,
    pub json: Option<JsonSink>,
    pub status: Arc<Mutex<crate::health::Status>>,
}

impl std::fmt::Debug for PerceiveStage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PerceiveStage").finish_non_exhaustive()
    }
}

fn to_avoid(d: &PanoDetection) -> avoid::Detection {
    avoid::Detection {
        class_id: d.class_id,
        score: d.score,
        bearing_deg: d.bearing_deg as f32,
        elevation_deg: d.elevation_deg as f32,
        width_deg: d.width_deg as f32,
        height_deg: d.height_deg as f32,
        bottom_elevation_deg: d.bottom_elevation_deg as f32,
    }
}

impl Stage for PerceiveStage {
    fn run(&mut self, ctx: &StageContext) -> Result<(), StageError> {
        let cfg = Arc::clone(&self.cfg);
        let geometry = PanoramaGeometry::from_config(&cfg.panorama);
        let (w, h) = (cfg.panorama.width, cfg.panorama.height);
        let min_cm = (cfg.avoidance.min_distance_m * 100.0).round() as u16;
        let max_cm = (cfg.avoidance.max_distance_m * 100.0).round() as u16;
        let mut found: heapless::Vec<PanoDetection, { detect::MAX_DETECTIONS }> =
            heapless::Vec::new();
        let mut dets: heapless::Vec<avoid::Detection, { avoid::MAX_DETECTIONS }> =
            heapless::Vec::new();
        let clock = Arc::clone(ctx.clock());
        let delay = test_delay();
        ctx.set_ready();
        while !ctx.should_stop() {
            ctx.beat();
            let Some(pano) = self.slot.wait(Duration::from_millis(100)) else {
                continue;
            };
            let rgb = RgbImage {
                width: w,
                height: h,
                data: &pano.rgb,
            };
            let mask = Mask {
                width: w,
                height: h,
                data: &pano.mask,
            };
            let timing = self.detector.detect_panorama(
                &rgb,
                Some(&mask),
                &geometry,
                &cfg.detector.obstacle_classes,
                &mut found,
            );
            if let Some(d) = delay {
                // Fault injection only: no heartbeat while "detecting" longer.
                let until = std::time::Instant::now() + d;
                while std::time::Instant::now() < until && !ctx.should_stop() {
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
            let timing = match timing {
                Ok(t) => t,
                Err(e) => {
                    self.slot.give_back(pano);
                    return Err(StageError::new(StageErrorKind::Device, e.to_string()));
                }
            };
            dets.clear();
            for d in &found {
                let _ = dets.push(to_avoid(d));
            }
            let now_ns = clock.now_ns();
            let snapshot = self.link.as_ref().map(|l| l.vehicle());
            let state = snapshot
                .as_ref()
                .map_or_else(avoid::VehicleState::default, |s| vehicle::state(s, now_ns));
            let out = self.avoider.process(&FrameSetInput {
                frame: pano.seq,
                t_s: ns_to_s(pano.stamp_ns),
                now_s: ns_to_s(now_ns),
                detections: &dets,
                cameras_ok: &pano.cameras_ok,
                vehicle: state,
            });
            let map = ObstacleMap {
                distances_cm: out.sectors.0,
                min_cm,
                max_cm,
                stamp_ns: pano.stamp_ns,
            };
            if let Some(link) = &self.link {
                link.publish_obstacles(&map);
            }
            if let Some(json) = &self.json {
                let status = *self.status.lock().unwrap_or_else(|p| p.into_inner());
                let classes = &cfg.detector.classes;
                let reports: heapless::Vec<DetectionReport<'_>, { avoid::MAX_DETECTIONS }> = out
                    .ranged
                    .iter()
                    .map(|r| DetectionReport::new(r, classes))
                    .collect();
                let line = ReplayLine::new(
                    pano.seq.saturating_sub(1),
                    ns_to_s(pano.stamp_ns),
                    &reports,
                    &out.sectors,
                    status,
                    &pano.cameras_ok,
                );
                json.write(&line);
            }
            self.counters.processed.fetch_add(1, Ordering::Relaxed);
            let lat = timing.pre + timing.infer + timing.post;
            self.counters.detect_us.store(
                u64::try_from(lat.as_micros()).unwrap_or(u64::MAX),
                Ordering::Relaxed,
            );
            self.counters
                .last_processed_set_ns
                .store(pano.stamp_ns, Ordering::Relaxed);
            self.slot.give_back(pano);
            if let (Some(link), Some(_)) = (&self.link, snapshot) {
                if let Some(Ok(cmd)) = self.avoider.plan(ns_to_s(now_ns), &state) {
                    let sp = VelocitySetpoint {
                        vx: cmd.velocity_mps[0],
                        vy: cmd.velocity_mps[1],
                        vz: cmd.velocity_mps[2],
                        yaw_rate: cmd.yaw_rate_dps.to_radians(),
                        stamp_ns: now_ns,
                    };
                    if link.publish_setpoint(&sp).is_err() {
                        self.counters
                            .setpoints_rejected
                            .fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }
        Ok(())
    }
}

/// `HALO_TEST_DETECT_DELAY_MS`: extra time added to every detector pass, for
/// the fault-injection tests (a slow or hung detector). Read once per stage
/// start; unset (as the shipped unit leaves it) adds nothing, and a set value
/// is logged as a warning at every stage start so it cannot go unnoticed.
pub const TEST_DELAY_ENV: &str = "HALO_TEST_DETECT_DELAY_MS";

fn test_delay() -> Option<Duration> {
    let ms: u64 = std::env::var(TEST_DELAY_ENV).ok()?.trim().parse().ok()?;
    if ms > 0 {
        tracing::warn!(
            ms,
            "{TEST_DELAY_ENV} set: every detector pass is slowed (test only)"
        );
    }
    (ms > 0).then(|| Duration::from_millis(ms))
}

fn ns_to_s(ns: u64) -> f64 {
    ns as f64 * 1e-9
}
