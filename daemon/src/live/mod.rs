//! `halo run|replay --live ADDR` (or `[live] address`): the Foxglove WebSocket
//! live view, served with the `foxglove` crate.
//!
//! The perception stage offers every processed frame set to the [`LiveTap`].
//! The tap takes one only when the live rate is due (by capture time, so
//! virtual-time replay stays deterministic; nothing here feeds back into the
//! JSON or MAVLink outputs) and its worker is free; a frame set it cannot
//! take is dropped and counted. Taking one is a `try_lock` and a copy into
//! preallocated buffers (the downscaled panorama, boxes, sectors): no heap
//! allocation and no waiting on the perception thread. JPEG, protobuf and the
//! sockets are the worker's and foxglove's, whose per-client queue is bounded
//! (`live.client-queue`) and loses its oldest messages to a slow client. So a
//! stuck client never slows the pipeline. Channels: docs/live-view.md.

mod publish;

use crate::avoid::RangedDetection;
use crate::detect::PanoDetection;
use crate::health::Health;
use crate::pipeline::slot::PanoFrame;
use crate::pipeline::Counters;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError, TryLockError};
use std::time::Duration;

/// Boxes sent per frame set at most (the detector's own cap is higher; a
/// view needs no more).
pub const MAX_BOXES: usize = 32;

#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("live view on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: foxglove::FoxgloveError,
    },
    #[error("live view worker: {0}")]
    Thread(std::io::Error),
}

/// One box of a frame set, in full-panorama pixels.
#[derive(Debug, Clone, Copy, Default)]
pub struct LiveBox {
    pub class_id: u16,
    pub score: f32,
    pub bbox: [f32; 4],
    pub bearing_deg: f32,
    /// Horizontal range; NaN where avoidance did not range it.
    pub range_m: f32,
}

/// What one frame set leaves for the worker (preallocated, swapped whole).
#[derive(Debug)]
pub struct LiveFrame {
    pub seq: u64,
    pub stamp_ns: u64,
    pub assembled_ns: u64,
    pub stitched_ns: u64,
    pub detect_ns: u64,
    pub done_ns: u64,
    /// Downscaled RGB24 panorama, `width × height`.
    pub rgb: Vec<u8>,
    pub boxes: heapless::Vec<LiveBox, MAX_BOXES>,
    pub sectors_cm: [u16; 72],
    pub max_cm: u16,
    /// Roll, pitch, yaw (rad) at capture time, where known.
    pub attitude: Option<[f32; 3]>,
}

/// What the perception stage hands over for one frame set.
#[derive(Debug, Clone, Copy)]
pub struct Offer<'a> {
    pub pano: &'a PanoFrame,
    pub found: &'a [PanoDetection],
    pub ranged: &'a [RangedDetection],
    pub sectors_cm: &'a [u16; 72],
    pub max_cm: u16,
    pub attitude: Option<[f32; 3]>,
    pub detect_ns: u64,
    pub done_ns: u64,
}

struct Slot {
    pending: bool,
    frame: LiveFrame,
}

/// What the worker reads besides the frames (set at each pipeline start).
struct Attached {
    counters: Arc<Counters>,
    health: tokio::sync::watch::Receiver<Health>,
}

struct Shared {
    slot: Mutex<Slot>,
    ready: Condvar,
    stop: AtomicBool,
    taken: AtomicU64,
    dropped: AtomicU64,
    attached: Mutex<Option<Attached>>,
}

/// Downscaling table: source column of every live column, source row of every live row.
#[derive(Debug)]
struct Scale {
    src_width: usize,
    cols: Vec<u32>,
    rows: Vec<u32>,
}

impl Scale {
    fn new(w: u32, h: u32, scale: f64) -> Self {
        let dim = |n: u32| ((f64::from(n) * scale).round() as u32).clamp(8, n.max(8));
        let (lw, lh) = (dim(w), dim(h));
        let map = |n: u32, src: u32| -> Vec<u32> {
            (0..n)
                .map(|i| {
                    ((u64::from(i) * u64::from(src) + u64::from(src) / 2) / u64::from(n)) as u32
                })
                .map(|s| s.min(src.saturating_sub(1)))
                .collect()
        };
        Self {
            src_width: w as usize,
            cols: map(lw, w),
            rows: map(lh, h),
        }
    }

    fn width(&self) -> u32 {
        self.cols.len() as u32
    }

    fn height(&self) -> u32 {
        self.rows.len() as u32
    }

    /// Nearest-neighbour copy of `src` (full panorama, RGB24) into `dst`.
    fn copy(&self, src: &[u8], dst: &mut [u8]) {
        let mut o = 0;
        for &r in &self.rows {
            let row = r as usize * self.src_width;
            for &c in &self.cols {
                let i = (row + c as usize) * 3;
                if let (Some(s), Some(d)) = (src.get(i..i + 3), dst.get_mut(o..o + 3)) {
                    d.copy_from_slice(s);
                }
                o += 3;
            }
        }
    }
}

/// The running live view: one per process, outliving reloads.
pub struct LiveTap {
    shared: Arc<Shared>,
    scale: Scale,
    /// When the next frame set is due, by capture time.
    due: crate::pace::Due,
    addr: SocketAddr,
    worker: Mutex<Option<std::thread::JoinHandle<()>>>,
    server: Mutex<Option<foxglove::WebSocketServerHandle>>,
}

impl std::fmt::Debug for LiveTap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveTap")
            .field("addr", &self.addr)
            .finish_non_exhaustive()
    }
}

fn frame_buffers(scale: &Scale) -> LiveFrame {
    LiveFrame {
        seq: 0,
        stamp_ns: 0,
        assembled_ns: 0,
        stitched_ns: 0,
        detect_ns: 0,
        done_ns: 0,
        rgb: vec![0; scale.width() as usize * scale.height() as usize * 3],
        boxes: heapless::Vec::new(),
        sectors_cm: [0; 72],
        max_cm: 0,
        attitude: None,
    }
}

impl LiveTap {
    /// Bind the server now (so a taken port fails the start) and start the
    /// worker. Call from outside any tokio runtime (foxglove runs its own).
    pub fn start(cfg: &halo_config::Airframe, addr: SocketAddr) -> Result<Self, LiveError> {
        if !addr.ip().is_loopback() {
            tracing::warn!(%addr, "live view on a non-loopback address: whoever reaches it sees the cameras");
        }
        let live = &cfg.live;
        let scale = Scale::new(cfg.panorama.width, cfg.panorama.height, live.panorama_scale);
        let (publisher, server) =
            publish::Publisher::start(cfg, addr, scale.width(), scale.height())?;
        let bound = SocketAddr::new(addr.ip(), server.port());
        tracing::info!("live view at ws://{bound} (Foxglove: Open connection, Foxglove WebSocket)");
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                pending: false,
                frame: frame_buffers(&scale),
            }),
            ready: Condvar::new(),
            stop: AtomicBool::new(false),
            taken: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            attached: Mutex::new(None),
        });
        let spare = frame_buffers(&scale);
        let s = Arc::clone(&shared);
        let worker = std::thread::Builder::new()
            .name("halo-live".into())
            .spawn(move || work(&s, publisher, spare))
            .map_err(LiveError::Thread)?;
        Ok(Self {
            shared,
            scale,
            due: crate::pace::Due::new(live.rate_hz),
            addr: bound,
            worker: Mutex::new(Some(worker)),
            server: Mutex::new(Some(server)),
        })
    }

    /// The address it serves (with the port the system chose for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Frame sets handed to the worker, and those dropped because it was busy.
    pub fn stats(&self) -> (u64, u64) {
        (
            self.shared.taken.load(Ordering::Relaxed),
            self.shared.dropped.load(Ordering::Relaxed),
        )
    }

    /// The pipeline's counters and health, for the latency channel and the log.
    pub fn attach(&self, counters: Arc<Counters>, health: tokio::sync::watch::Receiver<Health>) {
        *self
            .shared
            .attached
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = Some(Attached { counters, health });
    }

    /// One processed frame set: taken if due and the worker is free, else
    /// skipped (not due) or dropped and counted (worker busy). Never waits.
    pub fn offer(&self, o: &Offer<'_>) {
        let stamp = o.pano.stamp_ns;
        if !self.due.is_due(stamp) {
            return;
        }
        let mut g = match self.shared.slot.try_lock() {
            Ok(g) => g,
            Err(TryLockError::Poisoned(p)) => p.into_inner(),
            Err(TryLockError::WouldBlock) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                return;
            }
        };
        if g.pending {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        self.due.taken(stamp);
        fill(&mut g.frame, o, &self.scale);
        g.pending = true;
        drop(g);
        self.shared.taken.fetch_add(1, Ordering::Relaxed);
        self.shared.ready.notify_one();
    }

    /// Stop the worker and the server (once; later calls do nothing).
    pub fn close(&self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.shared.ready.notify_one();
        let worker = self
            .worker
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        if let Some(w) = worker {
            let _ = w.join();
        }
        let server = self
            .server
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        if let Some(s) = server {
            // Cancels the client tasks; nothing to wait for at exit.
            drop(s.stop());
        }
    }
}

fn fill(f: &mut LiveFrame, o: &Offer<'_>, scale: &Scale) {
    let p = o.pano;
    f.seq = p.seq.saturating_sub(1);
    f.stamp_ns = p.stamp_ns;
    f.assembled_ns = p.assembled_ns;
    f.stitched_ns = p.stitched_ns;
    f.detect_ns = o.detect_ns;
    f.done_ns = o.done_ns;
    scale.copy(&p.rgb, &mut f.rgb);
    f.boxes.clear();
    for d in o.found {
        // The ranged detection made of this box (same class and score).
        let range_m = o
            .ranged
            .iter()
            .find(|r| {
                r.detection.class_id == d.class_id
                    && r.detection.score.to_bits() == d.score.to_bits()
            })
            .map_or(f32::NAN, |r| r.range_m);
        let _ = f.boxes.push(LiveBox {
            class_id: d.class_id,
            score: d.score,
            bbox: d.bbox,
            bearing_deg: d.bearing_deg as f32,
            range_m,
        });
    }
    f.sectors_cm = *o.sectors_cm;
    f.max_cm = o.max_cm;
    f.attitude = o.attitude;
}

/// The worker: waits for a frame set (or a health change), publishes it.
fn work(s: &Shared, mut publisher: publish::Publisher, mut frame: LiveFrame) {
    let mut last_health: Option<Health> = None;
    while !s.stop.load(Ordering::Relaxed) {
        let mut got = false;
        {
            let g = s.slot.lock().unwrap_or_else(PoisonError::into_inner);
            let (mut g, _) = s
                .ready
                .wait_timeout_while(g, Duration::from_millis(250), |g| {
                    !g.pending && !s.stop.load(Ordering::Relaxed)
                })
                .unwrap_or_else(PoisonError::into_inner);
            if g.pending {
                std::mem::swap(&mut g.frame, &mut frame);
                g.pending = false;
                got = true;
            }
        }
        let (counters, health) = {
            let a = s.attached.lock().unwrap_or_else(PoisonError::into_inner);
            a.as_ref().map_or((None, None), |a| {
                (
                    Some(Arc::clone(&a.counters)),
                    Some(a.health.borrow().clone()),
                )
            })
        };
        if let Some(h) = health {
            if last_health.as_ref() != Some(&h) {
                publisher.health(&h);
                last_health = Some(h);
            }
        }
        if got {
            let dropped = s.dropped.load(Ordering::Relaxed);
            publisher.frame(&frame, counters.as_deref(), dropped);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Scale;

    #[test]
    fn scale_maps_columns_evenly() {
        let s = Scale::new(2048, 512, 0.25);
        assert_eq!((s.width(), s.height()), (512, 128));
        assert_eq!(s.cols.first().copied(), Some(2));
        assert_eq!(s.cols.last().copied(), Some(2046));
        let src: Vec<u8> = (0..2048 * 512 * 3).map(|i| (i % 251) as u8).collect();
        let mut dst = vec![0; 512 * 128 * 3];
        s.copy(&src, &mut dst);
        let at = |v: &[u8], i: usize| [v[i * 3], v[i * 3 + 1], v[i * 3 + 2]];
        assert_eq!(at(&dst, 0), at(&src, 2 * 2048 + 2));
    }
}
