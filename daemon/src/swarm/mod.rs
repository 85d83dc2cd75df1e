//! `[swarm]`: this vehicle in a Zenoh swarm. Publishes
//! `halo/<vehicle>/status` (1 Hz), `pose` (`swarm.pose-hz`), `targets`
//! (confirmed tracks geo-referenced, at the pose rate by capture time) and
//! `keyframe` (a downscaled JPEG of the survey camera, else the panorama, at
//! `swarm.keyframe-hz`), and answers `halo/<vehicle>/config`. Wire format:
//! [`messages`] and docs/swarm.md.
//!
//! Perception never waits on it: an offer is a `try_lock` and a copy into
//! preallocated slots (the targets of one frame set, one keyframe's pixels);
//! one the worker has not taken yet is replaced and counted. JSON, JPEG and
//! Zenoh are the worker thread's. Zenoh's own queues drop rather than block
//! (congestion control `Drop`), and the radio budget drops what does not
//! fit, by kind, before it is handed to Zenoh.

pub mod messages;
pub mod session;
mod truth;
mod worker;

use crate::health::Health;
use crate::pace::Due;
use crate::pipeline::replay::ReplayStart;
use crate::pipeline::Counters;
use halo_hal::link::{LinkState, VehicleSnapshot};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError, TryLockError};

pub use session::{Budget, Join, SessionError};

/// Targets sent per frame set at most.
pub const MAX_TARGETS: usize = 32;

#[derive(Debug, thiserror::Error)]
pub enum SwarmError {
    #[error("swarm: {0}")]
    Session(#[from] SessionError),
    #[error("swarm: declaring {key}: {reason}")]
    Declare { key: String, reason: String },
    #[error("swarm worker: {0}")]
    Thread(std::io::Error),
}

/// One confirmed track (or simulated truth) in the body frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RawTarget {
    pub track: u32,
    pub class_id: u16,
    pub score: f32,
    pub bearing_deg: f32,
    pub range_m: f32,
    pub range_sigma_m: f32,
}

/// The targets of one frame set, waiting for the worker.
#[derive(Debug, Default)]
struct FrameSlot {
    pending: bool,
    frame: u64,
    stamp_ns: u64,
    vehicle: VehicleSnapshot,
    targets: heapless::Vec<RawTarget, MAX_TARGETS>,
}

/// One keyframe's pixels (full size; the worker downscales), waiting.
#[derive(Debug, Default)]
pub(crate) struct KeyframeSlot {
    pending: bool,
    stamp_ns: u64,
    /// Index into the airframe's survey cameras; `None` = the panorama.
    survey: Option<usize>,
    width: u32,
    height: u32,
    rgb: Vec<u8>,
    vehicle: VehicleSnapshot,
}

/// What the worker reads besides the offers (set at each pipeline start).
#[derive(Clone)]
pub struct Attached {
    pub counters: Arc<Counters>,
    pub health: tokio::sync::watch::Receiver<Health>,
    pub link: Arc<LinkState>,
    /// `halo replay`/`run --replay`: the recording and its clock origin
    /// (`targets-from = "ground-truth"` reads the recording's truth).
    pub replay: Option<(PathBuf, Arc<ReplayStart>)>,
}

impl std::fmt::Debug for Attached {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Attached").finish_non_exhaustive()
    }
}

struct Shared {
    frame: Mutex<FrameSlot>,
    keyframe: Mutex<KeyframeSlot>,
    ready: Condvar,
    wake: Mutex<bool>,
    stop: AtomicBool,
    /// Offers replaced before the worker took them.
    busy: AtomicU64,
    attached: Mutex<Option<Attached>>,
}

/// The running swarm member: one per process, outliving reloads.
pub struct SwarmTap {
    shared: Arc<Shared>,
    targets_due: Due,
    keyframe_due: Due,
    /// Keyframes come from the panorama (no survey camera).
    from_panorama: bool,
    ground_truth: bool,
    worker: Mutex<Option<std::thread::JoinHandle<()>>>,
    vehicle_id: String,
}

impl std::fmt::Debug for SwarmTap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SwarmTap")
            .field("vehicle", &self.vehicle_id)
            .finish_non_exhaustive()
    }
}

/// What the perception stage hands over for one frame set.
#[derive(Debug, Clone, Copy)]
pub struct Offer<'a> {
    pub frame: u64,
    pub stamp_ns: u64,
    pub vehicle: &'a VehicleSnapshot,
    /// Confirmed tracks.
    pub targets: &'a [RawTarget],
    /// The panorama, for keyframes when there is no survey camera.
    pub pano_rgb: &'a [u8],
}

impl SwarmTap {
    /// Opens the Zenoh session (so a bad endpoint fails the start), declares
    /// the config queryable and starts the worker. `None` without `[swarm]`.
    pub fn start(cfg: &halo_config::Airframe) -> Result<Option<Arc<Self>>, SwarmError> {
        let Some(sw) = &cfg.swarm else {
            return Ok(None);
        };
        let shared = Arc::new(Shared {
            frame: Mutex::new(FrameSlot::default()),
            keyframe: Mutex::new(KeyframeSlot::default()),
            ready: Condvar::new(),
            wake: Mutex::new(false),
            stop: AtomicBool::new(false),
            busy: AtomicU64::new(0),
            attached: Mutex::new(None),
        });
        let w = worker::Worker::open(cfg, Arc::clone(&shared))?;
        let handle = std::thread::Builder::new()
            .name("halo-swarm".into())
            .spawn(move || w.run())
            .map_err(SwarmError::Thread)?;
        tracing::info!(
            vehicle = %sw.vehicle_id,
            mode = sw.mode.name(),
            connect = ?sw.connect,
            listen = ?sw.listen,
            "swarm: publishing halo/{}/{{status,pose,targets,keyframe}}",
            sw.vehicle_id
        );
        Ok(Some(Arc::new(Self {
            shared,
            targets_due: Due::new(sw.pose_hz),
            keyframe_due: Due::new(sw.keyframe_hz),
            from_panorama: cfg.survey_cameras.is_empty(),
            ground_truth: sw.targets_from == halo_config::TargetsFrom::GroundTruth,
            worker: Mutex::new(Some(handle)),
            vehicle_id: sw.vehicle_id.clone(),
        })))
    }

    pub fn attach(&self, a: Attached) {
        *self
            .shared
            .attached
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = Some(a);
    }

    fn notify(&self) {
        *self
            .shared
            .wake
            .lock()
            .unwrap_or_else(PoisonError::into_inner) = true;
        self.shared.ready.notify_one();
    }

    /// One processed frame set. Never waits.
    pub fn offer(&self, o: &Offer<'_>) {
        if self.targets_due.is_due(o.stamp_ns) {
            if let Some(mut g) = try_lock(&self.shared.frame, &self.shared.busy) {
                if g.pending {
                    self.shared.busy.fetch_add(1, Ordering::Relaxed);
                }
                g.pending = true;
                g.frame = o.frame;
                g.stamp_ns = o.stamp_ns;
                g.vehicle = *o.vehicle;
                g.targets.clear();
                if !self.ground_truth {
                    for t in o.targets.iter().take(MAX_TARGETS) {
                        let _ = g.targets.push(*t);
                    }
                }
                drop(g);
                self.targets_due.taken(o.stamp_ns);
                self.notify();
            }
        }
        if self.from_panorama {
            self.offer_keyframe(None, o.stamp_ns, 0, 0, o.pano_rgb, o.vehicle);
        }
    }

    /// Whether a keyframe captured at `stamp_ns` would be taken.
    pub fn keyframe_due(&self, stamp_ns: u64) -> bool {
        self.keyframe_due.is_due(stamp_ns)
    }

    /// A frame of survey camera `survey` (RGB24, `width`×`height`), or the
    /// panorama (`survey = None`: size from the airframe). Taken when due.
    pub fn offer_keyframe(
        &self,
        survey: Option<usize>,
        stamp_ns: u64,
        width: u32,
        height: u32,
        rgb: &[u8],
        vehicle: &VehicleSnapshot,
    ) {
        if !self.keyframe_due.is_due(stamp_ns) {
            return;
        }
        let Some(mut g) = try_lock(&self.shared.keyframe, &self.shared.busy) else {
            return;
        };
        if g.pending {
            // The worker is still encoding the last one: this one is dropped.
            self.shared.busy.fetch_add(1, Ordering::Relaxed);
            return;
        }
        // Sized once (the first keyframe); the same camera every time after.
        if g.rgb.len() != rgb.len() {
            g.rgb.resize(rgb.len(), 0);
        }
        g.rgb.copy_from_slice(rgb);
        g.pending = true;
        g.stamp_ns = stamp_ns;
        g.survey = survey;
        g.width = width;
        g.height = height;
        g.vehicle = *vehicle;
        drop(g);
        self.keyframe_due.taken(stamp_ns);
        self.notify();
    }

    /// Stop the worker (once; later calls do nothing): it sends a last status.
    pub fn close(&self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.notify();
        let w = self
            .worker
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take();
        if let Some(w) = w {
            let _ = w.join();
        }
    }
}

fn try_lock<'a, T>(m: &'a Mutex<T>, busy: &AtomicU64) -> Option<std::sync::MutexGuard<'a, T>> {
    match m.try_lock() {
        Ok(g) => Some(g),
        Err(TryLockError::Poisoned(p)) => Some(p.into_inner()),
        Err(TryLockError::WouldBlock) => {
            busy.fetch_add(1, Ordering::Relaxed);
            None
        }
    }
}

impl Drop for SwarmTap {
    fn drop(&mut self) {
        self.close();
    }
}
