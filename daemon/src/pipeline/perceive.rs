//! Perception stage: detector on the newest panorama, then avoidance, then
//! the link (sector map, setpoints) and the replay JSON line. The per-panorama
//! work is [`Perception`], which lockstep replay drives directly.

use super::record::RecordTap;
use super::slot::{PanoFrame, PanoSlot};
use super::{vehicle, Counters, JsonSink};
use crate::avoid::{self, Avoider, DetectionReport, FrameSetInput, ReplayLine};
use crate::detect::{self, Detector, Mask, PanoDetection, PanoramaGeometry, RgbImage};
use crate::health::Status;
use crate::supervisor::{Stage, StageContext, StageError, StageErrorKind};
use halo_config::Airframe;
use halo_hal::link::{LinkHandle, ObstacleMap, VehicleSnapshot, VelocitySetpoint};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Where a processed frame set's results go besides the link.
#[derive(Debug, Clone, Copy, Default)]
pub struct Outputs<'a> {
    pub json: Option<&'a JsonSink>,
    pub record: Option<&'a RecordTap>,
}

/// What [`Perception::process`] made of one panorama.
#[derive(Debug, Clone, Copy)]
pub struct Processed {
    /// The sector map for the link.
    pub map: ObstacleMap,
    /// The detector's latency.
    pub detect: Duration,
    /// The clock time avoidance ran at.
    pub now_ns: u64,
}

/// Detector and avoidance with their preallocated scratch.
pub struct Perception {
    cfg: Arc<Airframe>,
    detector: Detector,
    avoider: Avoider,
    geometry: PanoramaGeometry,
    min_cm: u16,
    max_cm: u16,
    found: heapless::Vec<PanoDetection, { detect::MAX_DETECTIONS }>,
    dets: heapless::Vec<avoid::Detection, { avoid::MAX_DETECTIONS }>,
    state: avoid::VehicleState,
}

impl std::fmt::Debug for Perception {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Perception").finish_non_exhaustive()
    }
}

/// A panorama detection as the avoidance stage takes it.
pub fn to_avoid(d: &PanoDetection) -> avoid::Detection {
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

impl Perception {
    pub fn new(cfg: Arc<Airframe>, detector: Detector, avoider: Avoider) -> Self {
        let geometry = PanoramaGeometry::from_config(&cfg.panorama);
        let min_cm = (cfg.avoidance.min_distance_m * 100.0).round() as u16;
        let max_cm = (cfg.avoidance.max_distance_m * 100.0).round() as u16;
        Self {
            cfg,
            detector,
            avoider,
            geometry,
            min_cm,
            max_cm,
            found: heapless::Vec::new(),
            dets: heapless::Vec::new(),
            state: avoid::VehicleState::default(),
        }
    }

    /// Detect and range one panorama; `now` gives the clock time once the
    /// detector is done (the frame set's age then is what the sectors must
    /// answer for). Writes its JSON line (with `status`) and its recording
    /// messages when asked.
    pub fn process(
        &mut self,
        pano: &PanoFrame,
        now: &dyn Fn() -> u64,
        vehicle: Option<&VehicleSnapshot>,
        status: Status,
        out: Outputs<'_>,
    ) -> Result<Processed, detect::RunError> {
        let (w, h) = (self.cfg.panorama.width, self.cfg.panorama.height);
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
            &self.geometry,
            &self.cfg.detector.obstacle_classes,
            &mut self.found,
        )?;
        self.dets.clear();
        for d in &self.found {
            let _ = self.dets.push(to_avoid(d));
        }
        let now_ns = now();
        self.state =
            vehicle.map_or_else(avoid::VehicleState::default, |s| vehicle::state(s, now_ns));
        let av = self.avoider.process(&FrameSetInput {
            frame: pano.seq,
            t_s: ns_to_s(pano.stamp_ns),
            now_s: ns_to_s(now_ns),
            detections: &self.dets,
            cameras_ok: &pano.cameras_ok,
            vehicle: self.state,
        });
        let map = ObstacleMap {
            distances_cm: av.sectors.0,
            min_cm: self.min_cm,
            max_cm: self.max_cm,
            stamp_ns: pano.stamp_ns,
        };
        if out.json.is_some() || out.record.is_some() {
            let classes = &self.cfg.detector.classes;
            let reports: heapless::Vec<DetectionReport<'_>, { avoid::MAX_DETECTIONS }> = av
                .ranged
                .iter()
                .map(|r| DetectionReport::new(r, classes))
                .collect();
            let frame = pano.seq.saturating_sub(1);
            if let Some(json) = out.json {
                json.write(&ReplayLine::new(
                    frame,
                    ns_to_s(pano.stamp_ns),
                    &reports,
                    &av.sectors,
                    status,
                    &pano.cameras_ok,
                ));
            }
            if let Some(rec) = out.record {
                rec.perception(
                    frame,
                    pano.stamp_ns,
                    &reports,
                    &av.sectors,
                    status,
                    &pano.cameras_ok,
                    vehicle,
                    now_ns,
                );
            }
        }
        Ok(Processed {
            map,
            detect: timing.pre + timing.infer + timing.post,
            now_ns,
        })
    }

    /// The avoidance setpoint for the state of the last `process`, if any.
    pub fn plan(&mut self, now_ns: u64) -> Option<VelocitySetpoint> {
        let cmd = self.avoider.plan(ns_to_s(now_ns), &self.state)?.ok()?;
        Some(VelocitySetpoint {
            vx: cmd.velocity_mps[0],
            vy: cmd.velocity_mps[1],
            vz: cmd.velocity_mps[2],
            yaw_rate: cmd.yaw_rate_dps.to_radians(),
            stamp_ns: now_ns,
        })
    }
}

#[derive(Debug)]
pub struct PerceiveStage {
    pub perception: Perception,
    pub slot: Arc<PanoSlot>,
    pub link: Option<Arc<LinkHandle>>,
    pub counters: Arc<Counters>,
    pub json: Option<JsonSink>,
    pub record: Option<Arc<RecordTap>>,
    pub status: Arc<Mutex<Status>>,
    pub tracer: Arc<crate::latency::Tracer>,
}

impl Stage for PerceiveStage {
    fn run(&mut self, ctx: &StageContext) -> Result<(), StageError> {
        let clock = Arc::clone(ctx.clock());
        let delay = test_delay();
        ctx.set_ready();
        while !ctx.should_stop() {
            ctx.beat();
            let Some(pano) = self.slot.wait(Duration::from_millis(100)) else {
                continue;
            };
            let snapshot = self.link.as_ref().map(|l| l.vehicle());
            let status = *self.status.lock().unwrap_or_else(|p| p.into_inner());
            // Read once the detector is done; the test-only delay lands there
            // too, without a heartbeat, as a slow detector would.
            let now = || {
                if let Some(d) = delay {
                    let until = std::time::Instant::now() + d;
                    while std::time::Instant::now() < until && !ctx.should_stop() {
                        std::thread::sleep(Duration::from_millis(20));
                    }
                }
                clock.now_ns()
            };
            let done = self.perception.process(
                &pano,
                &now,
                snapshot.as_ref(),
                status,
                Outputs {
                    json: self.json.as_ref(),
                    record: self.record.as_deref(),
                },
            );
            let Processed {
                map,
                detect: latency,
                now_ns,
            } = match done {
                Ok(r) => r,
                Err(e) => {
                    self.slot.give_back(pano);
                    return Err(StageError::new(StageErrorKind::Device, e.to_string()));
                }
            };
            if let Some(link) = &self.link {
                link.publish_obstacles(&map);
            }
            self.tracer.frame(&crate::latency::FrameTimes {
                stamp_ns: pano.stamp_ns,
                assembled_ns: pano.assembled_ns,
                stitched_ns: pano.stitched_ns,
                detect_ns: u64::try_from(latency.as_nanos()).unwrap_or(u64::MAX),
                avoid_ns: clock.now_ns().saturating_sub(now_ns),
            });
            self.counters.processed.fetch_add(1, Ordering::Relaxed);
            self.counters.detect_us.store(
                u64::try_from(latency.as_micros()).unwrap_or(u64::MAX),
                Ordering::Relaxed,
            );
            self.counters
                .last_processed_set_ns
                .store(pano.stamp_ns, Ordering::Relaxed);
            self.slot.give_back(pano);
            if let (Some(link), Some(_)) = (&self.link, snapshot) {
                if let Some(sp) = self.perception.plan(now_ns) {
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
