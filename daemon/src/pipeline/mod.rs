//! The daemon's real pipeline: capture → shm → stitch → detect → avoid → link.
//! One capture stage per camera publishes into iceoryx2; the stitch stage
//! assembles frame sets into a panorama slot; the perception stage runs the
//! detector and avoidance and feeds the link.

mod capture;
mod lockstep;
mod perceive;
pub use perceive::to_avoid;
mod record;
pub mod slot;
mod stitching;
pub mod tally;
mod vehicle;

use crate::detect::Detector;
use crate::health::{Health, Status};
use crate::latency::Tracer;
use crate::run::{BoxFuture, Bus, Pipeline, RunError};
use crate::supervisor::{Stage, StageError, StageErrorKind, StageSpec};
use capture::{CaptureStage, Source};
use halo_config::{Airframe, CameraSource};
use halo_hal::camera::{Pacing, ReplayOptions};
use halo_hal::clock::Clock;
use halo_hal::frames::FramesConfig;
use halo_hal::link::{Link, LinkHandle, SystemStatus};
use halo_hal::recording::ReadMode;
pub use lockstep::{lockstep, LockstepError, LockstepReport};
pub use record::RecordTap;
use slot::PanoSlot;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Counters the stages update and the lifecycle reads (STATUS=, health).
#[derive(Debug, Default)]
pub struct Counters {
    pub frame_sets: AtomicU64,
    pub frames_superseded: AtomicU64,
    /// Capture time of the newest stitched frame set (ns, 0 = none yet).
    pub last_set_ns: AtomicU64,
    pub processed: AtomicU64,
    pub last_processed_set_ns: AtomicU64,
    /// Latest detector latency, µs.
    pub detect_us: AtomicU64,
    pub setpoints_rejected: AtomicU64,
    /// Bit i set: camera i delivered a usable frame to the newest frame set.
    pub cameras_ok: AtomicU64,
    /// Capture stages whose recording has ended.
    pub sources_ended: AtomicU64,
    /// The stitch stage has built its tables and takes frames.
    pub stitch_ready: std::sync::atomic::AtomicBool,
    /// Clock time all replay cameras map the recording's first frame to.
    pub replay_start_ns: AtomicU64,
    /// Looped replay: (pass, clock time its first frame maps to).
    pub replay_pass: Mutex<(u64, u64)>,
    /// Heap allocations per frame of the capture threads (all cameras).
    pub capture_allocs: tally::AllocTally,
    /// Heap allocations per stitched frame set of the stitch thread.
    pub stitch_allocs: tally::AllocTally,
}

/// Where `halo replay --out-json` lines go.
#[derive(Clone)]
pub struct JsonSink(Arc<Mutex<Box<dyn Write + Send>>>);

impl std::fmt::Debug for JsonSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("JsonSink")
    }
}

impl JsonSink {
    pub fn new(w: Box<dyn Write + Send>) -> Self {
        Self(Arc::new(Mutex::new(w)))
    }
    pub fn write(&self, line: &crate::avoid::ReplayLine<'_>) {
        let mut w = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if let Err(e) = line.write_to(&mut *w) {
            tracing::error!(error = %e, "cannot write a JSON line");
        }
    }
    pub fn flush(&self) {
        let _ = self.0.lock().unwrap_or_else(|p| p.into_inner()).flush();
    }
}

/// How the pipeline is fed.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// `--replay`: every camera from this recording (else each camera's source).
    pub replay: Option<PathBuf>,
    /// Replay speed factor (1.0 = real time).
    pub speed: Option<f64>,
    pub json: Option<JsonSink>,
    /// Start without a MAVLink link (tools that only want the JSON lines).
    pub no_link: bool,
    /// Counters shared with the caller (e.g. `halo replay` waits on them).
    pub counters: Option<Arc<Counters>>,
    /// `--record`: the running recording (made by the caller, so a bad path
    /// fails before anything starts).
    pub record: Option<Arc<RecordTap>>,
    /// Replay the recording over and over (`halo run --replay-loop`).
    pub replay_loop: bool,
    /// Replay a damaged recording up to the damage (`halo replay --salvage`).
    pub salvage: bool,
    /// Latency tracing shared with the caller (`halo bench` reads it).
    pub tracer: Option<Arc<Tracer>>,
}

/// Builds and owns the running pipeline of one configuration.
#[derive(Debug, Default)]
pub struct Daemon {
    opts: Options,
    link: Option<Arc<LinkHandle>>,
    forwarder: Option<tokio::task::JoinHandle<()>>,
    /// Writes the latency line once a minute.
    latency_log: Option<tokio::task::JoinHandle<()>>,
    tracer: Option<Arc<Tracer>>,
    counters: Arc<Counters>,
    stale_ns: u64,
    clock: Option<Arc<dyn Clock>>,
    cameras: Vec<String>,
    /// (processed count, time) at the previous STATUS=, for the rate.
    rate: Mutex<Option<(u64, std::time::Instant)>>,
}

impl Daemon {
    pub fn new(opts: Options) -> Self {
        Self {
            opts,
            ..Self::default()
        }
    }
}

fn frames_config() -> FramesConfig {
    let mut f = FramesConfig::from_env();
    // One daemon's services must not collide with another's (tests run many).
    f.service_prefix = format!("halo-{}", std::process::id());
    f
}

fn sources(
    cfg: &Airframe,
    opts: &Options,
    clock: &Arc<dyn Clock>,
) -> Result<Vec<Source>, RunError> {
    let pacing = Pacing::RealTime {
        speed: opts.speed.unwrap_or(1.0),
        clock: Arc::clone(clock),
    };
    cfg.cameras
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let replay = |path: PathBuf| Source::Replay {
                path,
                index: i,
                opts: ReplayOptions {
                    pacing: pacing.clone(),
                    mode: if opts.salvage {
                        ReadMode::Salvage
                    } else {
                        ReadMode::Strict
                    },
                    pixel_format: if c.pixel_format == halo_config::PixelFormat::Grey {
                        halo_config::PixelFormat::Grey
                    } else {
                        halo_config::PixelFormat::Rgb24
                    },
                    expect_size: Some((c.width, c.height)),
                },
            };
            match (&opts.replay, &c.source) {
                (Some(p), _) => Ok(replay(p.clone())),
                (None, CameraSource::Replay(p)) => Ok(replay(p.clone())),
                (None, CameraSource::V4l2(_)) => {
                    halo_hal::camera::v4l2::V4l2Options::from_config(c, &cfg.supervisor)
                        .map(Source::V4l2)
                        .ok_or_else(|| {
                            RunError::Config(format!("camera {}: no usable V4L2 settings", c.name))
                        })
                }
            }
        })
        .collect()
}

/// A stage built once per start; restarts build it again from the airframe.
fn once<S: Stage + 'static>(
    first: S,
    mut rebuild: impl FnMut() -> Result<S, StageError> + Send + 'static,
) -> crate::supervisor::StageFactory {
    let mut first = Some(first);
    Box::new(move || match first.take() {
        Some(s) => Ok(Box::new(s) as Box<dyn Stage>),
        None => Ok(Box::new(rebuild()?) as Box<dyn Stage>),
    })
}

impl Pipeline for Daemon {
    fn start<'a>(
        &'a mut self,
        cfg: &'a Airframe,
        bus: &'a Bus,
    ) -> BoxFuture<'a, Result<Vec<StageSpec>, RunError>> {
        Box::pin(async move {
            let cfg = Arc::new(cfg.clone());
            let clock: Arc<dyn Clock> = Arc::new(halo_hal::clock::MonotonicClock);
            self.clock = Some(Arc::clone(&clock));
            self.stale_ns = u64::from(cfg.avoidance.stale_after_ms) * 1_000_000;
            self.counters = self.opts.counters.clone().unwrap_or_default();
            self.cameras = cfg.cameras.iter().map(|c| c.name.clone()).collect();
            // Things that can be checked before any stage runs fail here (exit 78).
            let detector = Detector::new(&cfg.detector)
                .map_err(|e| RunError::Config(format!("detector: {e}")))?;
            let avoider = crate::avoid::Avoider::from_airframe(&cfg)
                .map_err(|e| RunError::Config(format!("avoidance: {e}")))?;
            let sources = sources(&cfg, &self.opts, &clock)?;
            let tracer = match (&self.tracer, &self.opts.tracer) {
                (Some(t), _) | (None, Some(t)) => Arc::clone(t),
                (None, None) => {
                    Arc::new(Tracer::new(0).map_err(|e| RunError::Config(format!("latency: {e}")))?)
                }
            };
            self.tracer = Some(Arc::clone(&tracer));
            self.latency_log = Some(tokio::spawn(log_latency(Arc::clone(&tracer))));
            if !self.opts.no_link {
                let link = Link::start(&cfg, Arc::clone(&clock))
                    .await
                    .map_err(|e| RunError::Config(format!("link {}: {e}", cfg.link.address)))?;
                let link = Arc::new(link);
                link.observe_obstacles(Arc::clone(&tracer) as _);
                self.link = Some(Arc::clone(&link));
                let mut health = bus.health.clone();
                self.forwarder = Some(tokio::spawn(async move {
                    loop {
                        let h = health.borrow_and_update().clone();
                        link.set_health(system_status(h.status), &h.reason);
                        if health.changed().await.is_err() {
                            return;
                        }
                    }
                }));
            }
            let frames = frames_config();
            let slot = Arc::new(PanoSlot::new(cfg.panorama.width, cfg.panorama.height));
            let status = Arc::new(Mutex::new(Status::Boot));
            {
                let status = Arc::clone(&status);
                let mut health = bus.health.clone();
                tokio::spawn(async move {
                    loop {
                        *status.lock().unwrap_or_else(|p| p.into_inner()) =
                            health.borrow_and_update().status;
                        if health.changed().await.is_err() {
                            return;
                        }
                    }
                });
            }
            let mut specs = Vec::new();
            let n_cameras = sources.len() as u64;
            let looped = self.opts.replay_loop;
            for (i, source) in sources.into_iter().enumerate() {
                let frames = frames.clone();
                let counters = Arc::clone(&self.counters);
                let camera = u32::try_from(i).unwrap_or(u32::MAX);
                specs.push(StageSpec {
                    name: CAPTURE_NAMES.get(i).copied().unwrap_or("capture"),
                    factory: Box::new(move || {
                        Ok(Box::new(CaptureStage {
                            camera,
                            source: source.clone(),
                            frames: frames.clone(),
                            counters: Arc::clone(&counters),
                            looped,
                            cameras: n_cameras,
                        }) as Box<dyn Stage>)
                    }),
                });
            }
            {
                let (cfg, frames, slot, counters, record) = (
                    Arc::clone(&cfg),
                    frames.clone(),
                    Arc::clone(&slot),
                    Arc::clone(&self.counters),
                    self.opts.record.clone(),
                );
                // Leave one core for the detector.
                let threads = std::thread::available_parallelism()
                    .map_or(1, |n| n.get().saturating_sub(1).max(1));
                specs.push(StageSpec {
                    name: "stitch",
                    factory: Box::new(move || {
                        Ok(Box::new(stitching::StitchStage {
                            cfg: Arc::clone(&cfg),
                            frames: frames.clone(),
                            slot: Arc::clone(&slot),
                            counters: Arc::clone(&counters),
                            threads,
                            record: record.clone(),
                        }) as Box<dyn Stage>)
                    }),
                });
            }
            let make = {
                let (cfg, slot, counters, link, json, record) = (
                    Arc::clone(&cfg),
                    Arc::clone(&slot),
                    Arc::clone(&self.counters),
                    self.link.clone(),
                    self.opts.json.clone(),
                    self.opts.record.clone(),
                );
                move |detector: Detector, avoider: crate::avoid::Avoider| perceive::PerceiveStage {
                    perception: perceive::Perception::new(Arc::clone(&cfg), detector, avoider),
                    slot: Arc::clone(&slot),
                    link: link.clone(),
                    counters: Arc::clone(&counters),
                    json: json.clone(),
                    record: record.clone(),
                    status: Arc::clone(&status),
                    tracer: Arc::clone(&tracer),
                }
            };
            let first = make(detector, avoider);
            let rebuild_cfg = Arc::clone(&cfg);
            specs.push(StageSpec {
                name: "perceive",
                factory: once(first, move || {
                    let setup = |e: &dyn std::fmt::Display| {
                        StageError::new(StageErrorKind::Setup, e.to_string())
                    };
                    let d = Detector::new(&rebuild_cfg.detector).map_err(|e| setup(&e))?;
                    let a = crate::avoid::Avoider::from_airframe(&rebuild_cfg)
                        .map_err(|e| setup(&e))?;
                    Ok(make(d, a))
                }),
            });
            Ok(specs)
        })
    }

    fn stop(&mut self) -> BoxFuture<'_, ()> {
        Box::pin(async move {
            if let Some(f) = self.forwarder.take() {
                f.abort();
            }
            if let Some(l) = self.latency_log.take() {
                l.abort();
            }
            if let Some(json) = &self.opts.json {
                json.flush();
            }
            if let Some(link) = self.link.take() {
                match Arc::try_unwrap(link) {
                    Ok(l) => l.shutdown().await,
                    // A stage thread that did not stop still holds it: dropping stops the task.
                    Err(_) => tracing::warn!("link still referenced at stop"),
                }
            }
        })
    }

    fn status(&self) -> String {
        let c = &self.counters;
        let processed = c.processed.load(Ordering::Relaxed);
        let now = std::time::Instant::now();
        let mut rate = self.rate.lock().unwrap_or_else(|p| p.into_inner());
        let fps = rate.map_or(0.0, |(n, t)| {
            let dt = now.duration_since(t).as_secs_f64();
            if dt > 0.0 {
                processed.saturating_sub(n) as f64 / dt
            } else {
                0.0
            }
        });
        *rate = Some((processed, now));
        let mut s = format!(
            "{fps:.1} fps, frame sets {}, processed {processed}, detector {:.0} ms",
            c.frame_sets.load(Ordering::Relaxed),
            c.detect_us.load(Ordering::Relaxed) as f64 / 1000.0
        );
        if let Some(r) = self.opts.record.as_ref().and_then(|r| r.stats()) {
            s.push_str(&format!(", recorded {} (dropped {})", r.written, r.dropped));
        }
        s
    }

    fn health(&self) -> Option<Health> {
        let clock = self.clock.as_ref()?;
        let last = self.counters.last_set_ns.load(Ordering::Relaxed);
        if last == 0 {
            return None;
        }
        let age = clock.now_ns().saturating_sub(last);
        if age > self.stale_ns {
            return Some(Health {
                status: Status::Critical,
                reason: "frame sets stale".into(),
            });
        }
        cameras_health(
            &self.cameras,
            self.counters.cameras_ok.load(Ordering::Relaxed),
        )
    }
}

/// Critical when a camera gave no usable frame to the newest frame set
/// (bit i of `ok`: camera i did).
fn cameras_health(cameras: &[String], ok: u64) -> Option<Health> {
    let lost: Vec<&str> = cameras
        .iter()
        .enumerate()
        .filter(|(i, _)| ok & (1 << i) == 0)
        .map(|(_, n)| n.as_str())
        .collect();
    (!lost.is_empty()).then(|| Health {
        status: Status::Critical,
        reason: format!("camera lost: {}", lost.join(", ")),
    })
}

/// Once a minute: p50/p99/max of every stage over that minute.
async fn log_latency(tracer: Arc<Tracer>) {
    let period = std::time::Duration::from_secs(60);
    let mut tick = tokio::time::interval_at(tokio::time::Instant::now() + period, period);
    loop {
        tick.tick().await;
        let s = tracer.take_interval();
        tracing::info!("latency ms p50/p99/max: {}", crate::latency::log_line(&s));
    }
}

const CAPTURE_NAMES: [&str; 8] = [
    "capture-0",
    "capture-1",
    "capture-2",
    "capture-3",
    "capture-4",
    "capture-5",
    "capture-6",
    "capture-7",
];

fn system_status(s: Status) -> SystemStatus {
    match s {
        Status::Boot => SystemStatus::Boot,
        Status::Active => SystemStatus::Active,
        Status::Critical => SystemStatus::Critical,
    }
}
