//! Perception stage: detector on the newest panorama, then avoidance, then
//! the link state (sector map), the planner's tracks, the replay JSON line
//! and the recording. One step is one panorama; the detector beats the
//! supervisor after every tile, so a slow pass is never taken for a hang.

use super::record::RecordTap;
use super::replay::ReplayStart;
use super::slot::{PanoFrame, PanoSlot};
use super::{vehicle, Counters, JsonSink};
use crate::avoid::{self, Avoider, DetectionReport, FrameSetInput, ReplayLine};
use crate::detect::{self, Detector, Mask, PanoDetection, PanoramaGeometry, RgbImage};
use crate::health::{Health, Status};
use crate::supervisor::{Stage, StageContext, StageError, StageErrorKind, Step};
use halo_config::Airframe;
use halo_hal::link::{LinkState, ObstacleMap, VehicleSnapshot};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

/// Where a processed frame set's results go besides the link.
#[derive(Debug, Clone, Copy, Default)]
pub struct Outputs<'a> {
    pub json: Option<&'a JsonSink>,
    pub record: Option<&'a RecordTap>,
    /// Replay: JSON `t_s` is recording time.
    pub replay: Option<&'a ReplayStart>,
    /// `--live`: offered every frame set (takes what it can, never waits).
    pub live: Option<&'a crate::live::LiveTap>,
    /// `[swarm]`: offered every frame set's confirmed tracks (never waits).
    pub swarm: Option<&'a crate::swarm::SwarmTap>,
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

fn ns_to_s(ns: u64) -> f64 {
    ns as f64 * 1e-9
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
        }
    }

    pub fn detector_mut(&mut self) -> &mut Detector {
        &mut self.detector
    }

    pub fn avoider(&self) -> &Avoider {
        &self.avoider
    }

    /// Detect and range one panorama with the vehicle as it was at capture
    /// time; `now` gives the clock time once the detector is done (the frame
    /// set's age then is what the sectors must answer for). Writes its JSON
    /// line (with `status`) and its recording messages when asked.
    pub fn process(
        &mut self,
        pano: &PanoFrame,
        now: &dyn Fn() -> u64,
        vehicle: avoid::VehicleState,
        snapshot: Option<&VehicleSnapshot>,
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
        let attitude = vehicle
            .attitude
            .map(|a| [a.value.roll_rad, a.value.pitch_rad, a.value.yaw_rad]);
        let av = self.avoider.process(&FrameSetInput {
            frame: pano.seq,
            t_s: ns_to_s(pano.stamp_ns),
            now_s: ns_to_s(now_ns),
            detections: &self.dets,
            cameras_ok: &pano.cameras_ok,
            vehicle,
        });
        let map = ObstacleMap {
            distances_cm: av.sectors.0,
            min_cm: self.min_cm,
            max_cm: self.max_cm,
            stamp_ns: pano.stamp_ns,
        };
        let detect = timing.pre + timing.infer + timing.post;
        // Copied out for the swarm, whose targets are the tracker's (read
        // once `av`, borrowed from the avoider, is done with).
        let mut scores: heapless::Vec<(u16, f32, f32), { avoid::MAX_DETECTIONS }> =
            heapless::Vec::new();
        if out.swarm.is_some() {
            for r in &av.ranged {
                let _ = scores.push((r.detection.class_id, r.bearing_deg, r.detection.score));
            }
        }
        if let Some(live) = out.live {
            live.offer(&crate::live::Offer {
                pano,
                found: &self.found,
                ranged: &av.ranged,
                sectors_cm: &av.sectors.0,
                max_cm: self.max_cm,
                attitude,
                detect_ns: u64::try_from(detect.as_nanos()).unwrap_or(u64::MAX),
                done_ns: now(),
            });
        }
        if out.json.is_some() || out.record.is_some() {
            let classes = &self.cfg.detector.classes;
            let reports: heapless::Vec<DetectionReport<'_>, { avoid::MAX_DETECTIONS }> = av
                .ranged
                .iter()
                .map(|r| DetectionReport::new(r, classes))
                .collect();
            let frame = pano.seq.saturating_sub(1);
            let status = crate::health::frame_status(status, &pano.cameras_ok, &av.sectors.0);
            if let Some(json) = out.json {
                let t_ns = out
                    .replay
                    .map_or(i128::from(pano.stamp_ns), |r| r.recording_ns(pano.stamp_ns));
                json.write(&ReplayLine::new(
                    frame,
                    t_ns as f64 * 1e-9,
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
                    snapshot,
                    now_ns,
                );
            }
        }
        if let Some(sw) = out.swarm {
            let targets = swarm_targets(self.avoider.tracker().confirmed(), &scores);
            sw.offer(&crate::swarm::Offer {
                frame: pano.seq.saturating_sub(1),
                stamp_ns: pano.stamp_ns,
                vehicle: &snapshot.copied().unwrap_or_default(),
                targets: &targets,
                pano_rgb: &pano.rgb,
            });
        }
        Ok(Processed {
            map,
            detect,
            now_ns,
        })
    }
}

/// The confirmed tracks as swarm targets; a track's score is that of this
/// frame set's best detection of its class within its width (0 while it
/// coasts on prediction).
fn swarm_targets<'t>(
    tracks: impl Iterator<Item = &'t avoid::Track>,
    scores: &[(u16, f32, f32)],
) -> heapless::Vec<crate::swarm::RawTarget, { crate::swarm::MAX_TARGETS }> {
    let mut out = heapless::Vec::new();
    for t in tracks {
        let near = |b: f32| {
            let d = (b - t.bearing_deg).rem_euclid(360.0);
            d.min(360.0 - d) <= t.half_width_deg + 5.0
        };
        let score = scores
            .iter()
            .filter(|(c, b, _)| *c == t.class_id && near(*b))
            .map(|s| s.2)
            .fold(0.0, f32::max);
        let _ = out.push(crate::swarm::RawTarget {
            track: t.id,
            class_id: t.class_id,
            score,
            bearing_deg: t.bearing_deg,
            range_m: t.range_m,
            range_sigma_m: t.range_sigma_m,
        });
    }
    out
}

/// Fault injection for the tests: `HALO_TEST_DETECT_DELAY_MS` holds every
/// detector pass that long without a heartbeat (a hung detector);
/// `HALO_TEST_DETECT_SLOW_MS` adds that much to every tile, beating as it goes
/// (a slow one). Read at every stage start; unset (as the shipped unit leaves
/// them) they add nothing, and a set value is logged as a warning.
pub const TEST_DELAY_ENV: &str = "HALO_TEST_DETECT_DELAY_MS";
pub const TEST_SLOW_ENV: &str = "HALO_TEST_DETECT_SLOW_MS";

fn test_ms(var: &str) -> Option<Duration> {
    let ms: u64 = std::env::var(var).ok()?.trim().parse().ok()?;
    if ms > 0 {
        tracing::warn!(ms, "{var} set: every detector pass is slowed (test only)");
    }
    (ms > 0).then(|| Duration::from_millis(ms))
}

/// Waits `d` of real time, calling `tick` every 20 ms, unless `stop` says so.
fn hold(d: Duration, stop: &dyn Fn() -> bool, tick: &dyn Fn()) {
    let until = std::time::Instant::now() + d;
    while std::time::Instant::now() < until && !stop() {
        tick();
        std::thread::sleep(Duration::from_millis(20).min(d));
    }
}

pub struct PerceiveStage {
    pub perception: Perception,
    pub slot: Arc<PanoSlot>,
    pub link: Arc<LinkState>,
    pub counters: Arc<Counters>,
    pub json: Option<JsonSink>,
    pub record: Option<Arc<RecordTap>>,
    pub replay: Option<Arc<ReplayStart>>,
    pub live: Option<Arc<crate::live::LiveTap>>,
    pub swarm: Option<Arc<crate::swarm::SwarmTap>>,
    pub health: tokio::sync::watch::Receiver<Health>,
    pub tracer: Arc<crate::latency::Tracer>,
    /// Where the planner finds the tracks (offboard avoidance).
    pub tracks: Option<Arc<super::plan::TrackShare>>,
    /// Where `halo run --summary` finds the latest results.
    pub summary: Option<Arc<super::summary::SummaryShare>>,
    hang: Option<Duration>,
    hooked: bool,
}

impl std::fmt::Debug for PerceiveStage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PerceiveStage").finish_non_exhaustive()
    }
}

impl PerceiveStage {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        perception: Perception,
        slot: Arc<PanoSlot>,
        link: Arc<LinkState>,
        counters: Arc<Counters>,
        json: Option<JsonSink>,
        record: Option<Arc<RecordTap>>,
        replay: Option<Arc<ReplayStart>>,
        health: tokio::sync::watch::Receiver<Health>,
        tracer: Arc<crate::latency::Tracer>,
        tracks: Option<Arc<super::plan::TrackShare>>,
    ) -> Self {
        Self {
            perception,
            slot,
            link,
            counters,
            json,
            record,
            replay,
            live: None,
            swarm: None,
            health,
            tracer,
            tracks,
            summary: None,
            hang: test_ms(TEST_DELAY_ENV),
            hooked: false,
        }
    }

    /// The detector beats the supervisor after every tile.
    fn hook(&mut self, ctx: &StageContext) {
        let slow = test_ms(TEST_SLOW_ENV);
        let c = ctx.clone();
        self.perception.detector_mut().on_tile(Box::new(move || {
            if let Some(d) = slow {
                hold(d, &|| c.should_stop(), &|| c.beat());
            }
            c.beat();
        }));
        self.hooked = true;
    }
}

impl Stage for PerceiveStage {
    fn step(&mut self, ctx: &StageContext) -> Result<Step, StageError> {
        if !self.hooked {
            self.hook(ctx);
        }
        let slot = Arc::clone(&self.slot);
        let Some(pano) = slot.take_ready() else {
            return Ok(Step::IDLE);
        };
        if let Some(d) = self.hang {
            hold(d, &|| ctx.should_stop(), &|| {});
        }
        let snapshot = self.link.vehicle();
        let state = vehicle::state_at(&self.link, &snapshot, pano.stamp_ns);
        let status = self.health.borrow().status;
        let done = self.perception.process(
            &pano,
            &|| ctx.now_ns(),
            state,
            Some(&snapshot),
            status,
            Outputs {
                json: self.json.as_ref(),
                record: self.record.as_deref(),
                replay: self.replay.as_deref(),
                live: self.live.as_deref(),
                swarm: self.swarm.as_deref(),
            },
        );
        let Processed {
            map,
            detect: latency,
            now_ns,
        } = done.map_err(|e| StageError::new(StageErrorKind::Device, e.to_string()))?;
        self.link.publish_obstacles(&map);
        if let Some(t) = &self.tracks {
            t.update(self.perception.avoider(), pano.stamp_ns);
        }
        if let Some(s) = &self.summary {
            s.update(self.perception.avoider(), &map.distances_cm, pano.stamp_ns);
        }
        self.tracer.frame(&crate::latency::FrameTimes {
            stamp_ns: pano.stamp_ns,
            assembled_ns: pano.assembled_ns,
            stitched_ns: pano.stitched_ns,
            detect_ns: u64::try_from(latency.as_nanos()).unwrap_or(u64::MAX),
            avoid_ns: ctx.now_ns().saturating_sub(now_ns),
        });
        let c = &self.counters;
        c.processed.fetch_add(1, Ordering::Relaxed);
        c.detect_us.store(
            u64::try_from(latency.as_micros()).unwrap_or(u64::MAX),
            Ordering::Relaxed,
        );
        c.last_processed_set_ns
            .store(pano.stamp_ns, Ordering::Relaxed);
        Ok(Step::Busy)
    }
}

#[cfg(test)]
mod tests {
    use super::swarm_targets;
    use crate::avoid::Track;

    fn track(id: u32, class_id: u16, bearing_deg: f32) -> Track {
        Track {
            id,
            class_id,
            hits: 5,
            misses: 0,
            confirmed: true,
            position_m: [0.0, 0.0],
            relative_velocity_mps: [0.0, 0.0],
            bearing_deg,
            range_m: 7.7,
            range_sigma_m: 0.4,
            half_width_deg: 2.0,
            ttc_s: None,
        }
    }

    #[test]
    fn a_track_takes_the_score_of_its_own_detection_across_the_seam() {
        let tracks = [track(3, 0, 359.0), track(4, 2, 200.0)];
        // Person at 1° (the other side of 0°), a car elsewhere, a person far off.
        let scores = [(0, 1.0, 0.8), (2, 120.0, 0.9), (0, 90.0, 0.95)];
        let t = swarm_targets(tracks.iter(), &scores);
        assert_eq!(t.len(), 2);
        assert_eq!((t[0].track, t[0].score), (3, 0.8));
        assert_eq!(
            (t[0].bearing_deg, t[0].range_m, t[0].range_sigma_m),
            (359.0, 7.7, 0.4)
        );
        // No detection near the car's track this frame: it coasts, score 0.
        assert_eq!((t[1].track, t[1].score), (4, 0.0));
    }
}
