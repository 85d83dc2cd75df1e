//! Stitch stage: subscribe to every camera, assemble frame sets, stitch them
//! into the panorama slot.

use super::slot::{PanoFrame, PanoSlot};
use super::Counters;
use crate::stitch::{InputFormat, InputImage, StitchError, Stitcher};
use crate::supervisor::{Stage, StageContext, StageError, StageErrorKind};
use halo_config::Airframe;
use halo_hal::frames::{Frame, FrameBus, FrameSetAssembler, FramesConfig, MAX_CAMERAS};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug)]
pub struct StitchStage {
    pub cfg: Arc<Airframe>,
    pub frames: FramesConfig,
    pub slot: Arc<PanoSlot>,
    pub counters: Arc<Counters>,
    pub threads: usize,
    pub record: Option<Arc<super::record::RecordTap>>,
}

fn err(kind: StageErrorKind) -> impl Fn(&dyn std::fmt::Display) -> StageError {
    move |e| StageError::new(kind, e.to_string())
}

impl Stage for StitchStage {
    fn run(&mut self, ctx: &StageContext) -> Result<(), StageError> {
        let cfg = &self.cfg;
        let n = cfg.cameras.len();
        let mut stitcher = Stitcher::new(&cfg.cameras, &cfg.panorama, self.threads)
            .map_err(|e| err(StageErrorKind::Setup)(&e))?;
        tracing::info!(
            kernels = stitcher.kernels(),
            threads = stitcher.threads(),
            "stitcher ready"
        );
        let bus = FrameBus::new(&self.frames).map_err(|e| err(StageErrorKind::Device)(&e))?;
        let mut subs = Vec::with_capacity(n);
        for i in 0..n {
            let id = u32::try_from(i).unwrap_or(u32::MAX);
            subs.push(
                bus.subscriber(id)
                    .map_err(|e| err(StageErrorKind::Device)(&e))?,
            );
        }
        let fps = cfg.cameras.iter().map(|c| c.fps).fold(f64::MAX, f64::min);
        // A camera silent for this long is lost: its region goes invalid.
        let lost_ns = u64::from(cfg.avoidance.stale_after_ms) * 1_000_000 / 2;
        let mut asm: FrameSetAssembler<Frame> =
            FrameSetAssembler::new(n, fps, lost_ns).map_err(|e| err(StageErrorKind::Setup)(&e))?;
        let mut seq = 0u64;
        let mut allocs = super::tally::ThreadTally::start();
        self.counters.stitch_ready.store(true, Ordering::Release);
        ctx.set_ready();
        while !ctx.should_stop() {
            ctx.beat();
            let mut got = false;
            for (i, s) in subs.iter_mut().enumerate() {
                while let Some(f) = s.receive().map_err(|e| err(StageErrorKind::Input)(&e))? {
                    got = true;
                    let ts = f.header().timestamp_ns;
                    if asm.push(i, ts, f).is_some() {
                        self.counters
                            .frames_superseded
                            .fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            let Some(set) = asm.take() else {
                if !got {
                    std::thread::sleep(Duration::from_millis(2));
                }
                continue;
            };
            let assembled_ns = ctx.clock().now_ns();
            let Some(mut out) = self.slot.take_spare() else {
                continue;
            };
            let mut inputs: heapless::Vec<Option<InputImage<'_>>, MAX_CAMERAS> =
                heapless::Vec::new();
            let mut stamp = 0u64;
            for m in set.iter() {
                let img = m.as_ref().and_then(|m| {
                    stamp = stamp.max(m.timestamp_ns);
                    let h = m.item.header();
                    let format = InputFormat::from_pixel_format(h.format()?)?;
                    Some(InputImage {
                        format,
                        width: h.width,
                        height: h.height,
                        stride: h.stride as usize,
                        data: m.item.pixels(),
                    })
                });
                let _ = inputs.push(img);
            }
            seq += 1;
            if let Some(rec) = &self.record {
                for m in set.iter().flatten() {
                    rec.frame(seq - 1, m.item.header(), m.item.pixels());
                }
            }
            match stitch_into(&mut stitcher, &inputs, &mut out, seq, stamp) {
                Ok(mask) => {
                    self.counters.cameras_ok.store(mask, Ordering::Relaxed);
                    out.assembled_ns = assembled_ns;
                    out.stitched_ns = ctx.clock().now_ns();
                    self.counters.frame_sets.fetch_add(1, Ordering::Relaxed);
                    self.counters.last_set_ns.store(stamp, Ordering::Relaxed);
                    self.slot.publish(out);
                    allocs.frame(&self.counters.stitch_allocs);
                }
                Err(e) => {
                    self.slot.give_back(out);
                    return Err(err(StageErrorKind::Input)(&e));
                }
            }
        }
        Ok(())
    }
}

/// Stitch one frame set (`None`: camera missing) into `out` as frame set
/// `seq` captured at `stamp_ns`; returns the mask of cameras that delivered a
/// usable frame (bit i: camera i).
pub(super) fn stitch_into(
    stitcher: &mut Stitcher,
    inputs: &[Option<InputImage<'_>>],
    out: &mut PanoFrame,
    seq: u64,
    stamp_ns: u64,
) -> Result<u64, StitchError> {
    out.cameras_ok.clear();
    for i in inputs {
        let _ = out.cameras_ok.push(i.is_some());
    }
    let stats = stitcher.stitch(inputs, &mut out.rgb, &mut out.mask)?;
    let mut mask = 0u64;
    for (i, ok) in out.cameras_ok.iter_mut().enumerate() {
        *ok &= stats.rejected_inputs & (1 << i) == 0;
        mask |= u64::from(*ok) << i;
    }
    out.seq = seq;
    out.stamp_ns = stamp_ns;
    Ok(mask)
}
