//! Survey stage: the `role = "survey"` cameras' frames, each handed to the
//! recorder (`--record`) and the newest offered to the swarm as a keyframe
//! when one is due. Survey cameras are captured like the ring (their own
//! iceoryx2 services, camera index = file index) but never join a frame
//! set: a downward camera has nothing to stitch.

use super::RecordTap;
use crate::supervisor::{Stage, StageContext, StageError, StageErrorKind, Step};
use crate::swarm::SwarmTap;
use halo_hal::camera::convert::to_packed;
use halo_hal::frames::{FrameBus, FrameSubscriber, FramesConfig};
use halo_hal::link::LinkState;
use std::sync::Arc;

pub struct SurveyStage {
    /// (survey index, subscriber) of every survey camera.
    subs: Vec<(usize, FrameSubscriber)>,
    swarm: Option<Arc<SwarmTap>>,
    record: Option<Arc<RecordTap>>,
    link: Arc<LinkState>,
    rgb: Vec<u8>,
    bad: u64,
    _bus: FrameBus,
}

impl std::fmt::Debug for SurveyStage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SurveyStage").finish_non_exhaustive()
    }
}

fn ipc(e: impl std::fmt::Display) -> StageError {
    StageError::new(StageErrorKind::Device, e.to_string())
}

impl SurveyStage {
    pub fn open(
        cfg: &halo_config::Airframe,
        frames: &FramesConfig,
        swarm: Option<Arc<SwarmTap>>,
        record: Option<Arc<RecordTap>>,
        link: Arc<LinkState>,
    ) -> Result<Self, StageError> {
        let bus = FrameBus::new(frames).map_err(ipc)?;
        let ring = cfg.cameras.len();
        let mut subs = Vec::with_capacity(cfg.survey_cameras.len());
        for j in 0..cfg.survey_cameras.len() {
            let camera = u32::try_from(ring + j).unwrap_or(u32::MAX);
            subs.push((j, bus.subscriber(camera).map_err(ipc)?));
        }
        Ok(Self {
            subs,
            swarm,
            record,
            link,
            rgb: Vec::new(),
            bad: 0,
            _bus: bus,
        })
    }
}

impl Stage for SurveyStage {
    fn step(&mut self, ctx: &StageContext) -> Result<Step, StageError> {
        ctx.set_ready();
        let mut busy = false;
        for j in 0..self.subs.len() {
            let sub = &mut self.subs[j].1;
            // Recording takes every frame (a skipped one reads as a drop on
            // replay); the swarm only the newest.
            let f = if let Some(rec) = &self.record {
                let mut newest = None;
                while let Some(f) = sub.receive().map_err(ipc)? {
                    let h = f.header();
                    rec.frame(h.sequence, h, f.pixels());
                    newest = Some(f);
                }
                newest
            } else {
                sub.receive_newest().map_err(ipc)?
            };
            let Some(f) = f else {
                continue;
            };
            busy = true;
            let h = *f.header();
            let Some(swarm) = self
                .swarm
                .as_ref()
                .filter(|s| s.keyframe_due(h.timestamp_ns))
            else {
                continue;
            };
            let Some(format) = h.format() else {
                self.bad += 1;
                continue;
            };
            match to_packed(
                format,
                h.width,
                h.height,
                h.stride,
                f.pixels(),
                &mut self.rgb,
            ) {
                // Grey survey frames would need a 3-channel copy; the
                // keyframe is RGB only, so they are counted and skipped.
                Ok(false) => {
                    let vehicle = self.link.vehicle();
                    swarm.offer_keyframe(
                        Some(self.subs[j].0),
                        h.timestamp_ns,
                        h.width,
                        h.height,
                        &self.rgb,
                        &vehicle,
                    );
                }
                Ok(true) | Err(_) => {
                    self.bad += 1;
                    if self.bad.is_power_of_two() {
                        tracing::warn!(
                            camera = self.subs[j].0,
                            bad = self.bad,
                            "survey frame not usable as a keyframe"
                        );
                    }
                }
            }
        }
        Ok(if busy { Step::Busy } else { Step::IDLE })
    }
}
