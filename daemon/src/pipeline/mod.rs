//! The daemon's one stage graph: capture → shm → frame sets → stitch →
//! perceive (→ plan) → link. The same stages run on threads in flight and in
//! real-time replay, and inline on virtual time in `halo replay --speed max`;
//! only the clock and the link's driver differ (tokio task, or a stage).

mod capture;
mod link_stage;
mod perceive;
pub use perceive::to_avoid;
pub mod plan;
mod record;
pub mod replay;
mod services;
pub mod slot;
mod stitching;
pub mod summary;
mod survey;
pub mod tally;
mod vehicle;

use crate::detect::Detector;
use crate::health::{CameraView, Health, PipelineView, Status};
use crate::latency::Tracer;
use crate::run::{BoxFuture, Bus, Pipeline, RunError};
use crate::supervisor::{Exec, Role, Stage, StageError, StageErrorKind, StageSpec};
use capture::{CaptureStage, Source};
use halo_config::{Airframe, CameraSource};
use halo_hal::camera::{Pacing, ReplayOptions};
use halo_hal::clock::Clock;
use halo_hal::link::{Link, LinkHandle, LinkState, ReplayLink, SystemStatus};
use halo_hal::recording::{camera_span, ReadMode};
pub use record::RecordTap;
use replay::ReplayStart;
pub use services::{frames_config, stable_prefix, SERVICE_PREFIX_ENV};
use slot::PanoSlot;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
pub use stitching::sync_params;

/// Counters the stages update and the lifecycle reads (STATUS=, health).
#[derive(Debug, Default)]
pub struct Counters {
    pub frame_sets: AtomicU64,
    /// Frames the frame-set assembler dropped (all reasons).
    pub frames_dropped: AtomicU64,
    pub partial_sets: AtomicU64,
    /// Bit i set: the assembler counts camera i as lost.
    pub cameras_lost: AtomicU64,
    /// Capture time of the newest stitched frame set (ns, 0 = none yet).
    pub last_set_ns: AtomicU64,
    pub processed: AtomicU64,
    pub last_processed_set_ns: AtomicU64,
    /// Latest detector latency, µs.
    pub detect_us: AtomicU64,
    /// Bit i set: camera i delivered a usable frame to the newest frame set.
    pub cameras_ok: AtomicU64,
    /// Capture time of the newest frame set camera i delivered to (0 = none).
    pub camera_ok_ns: [AtomicU64; 8],
    /// Replay passes ended, all cameras together.
    pub sources_ended: AtomicU64,
    /// Capture stages the graph runs (ring and survey; 0 until it starts).
    pub capture_stages: AtomicU64,
    /// The stitch stage has subscribed and takes frames.
    pub stitch_ready: AtomicBool,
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
    /// `halo replay --speed max`: inline on virtual time (the caller's clock
    /// is a `SimClock`); the link, if any, is a stage writing `file:`/`udpout:`.
    pub virtual_time: bool,
    pub json: Option<JsonSink>,
    /// Start without a MAVLink link (tools that only want the JSON lines).
    pub no_link: bool,
    /// Take the vehicle from the recording's `/vehicle_state` (`halo replay`),
    /// where `halo run` takes it from the autopilot.
    pub recorded_vehicle: bool,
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
    /// `--live`: the Foxglove live view (made by the caller, so a taken
    /// port fails before anything starts).
    pub live: Option<Arc<crate::live::LiveTap>>,
    /// `halo run --summary`: a human line on stdout once a second.
    pub summary: bool,
    /// `[swarm]`: the Zenoh publisher (made by the caller, once per process).
    pub swarm: Option<Arc<crate::swarm::SwarmTap>>,
}

/// Builds and owns the running pipeline of one configuration.
#[derive(Debug, Default)]
pub struct Daemon {
    opts: Options,
    /// The link task, kept across reloads that leave `[link]` as it was.
    link: Option<(halo_config::Link, LinkHandle)>,
    state: Option<Arc<LinkState>>,
    /// Writes the latency line once a minute.
    latency_log: Option<tokio::task::JoinHandle<()>>,
    /// `--summary`: the perceive stage's latest results, and the task printing them.
    summary: Option<(Arc<summary::SummaryShare>, tokio::task::JoinHandle<()>)>,
    tracer: Option<Arc<Tracer>>,
    counters: Arc<Counters>,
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

    /// The state the stages share with the link (after `start`).
    pub fn link_state(&self) -> Option<&Arc<LinkState>> {
        self.state.as_ref()
    }
}

fn read_mode(salvage: bool) -> ReadMode {
    if salvage {
        ReadMode::Salvage
    } else {
        ReadMode::Strict
    }
}

/// Whether a recording holds frames of camera `index`.
fn has_camera(path: &std::path::Path, index: usize, opts: &Options) -> bool {
    halo_hal::recording::RecordingReader::open(path, read_mode(opts.salvage))
        .and_then(|mut r| r.find_camera(index))
        .is_ok_and(|c| c.is_some())
}

/// Where camera i comes from, and the replay epoch shared by a recording.
fn sources(
    cfg: &Airframe,
    opts: &Options,
    clock: &Arc<dyn Clock>,
    start: &mut Option<(PathBuf, Arc<ReplayStart>)>,
) -> Result<Vec<Source>, RunError> {
    // Ring then survey cameras: camera i of the file is camera i of a recording.
    let mut out = Vec::with_capacity(cfg.cameras.len() + cfg.survey_cameras.len());
    for (i, c) in cfg.file_cameras().enumerate() {
        let path = match (&opts.replay, &c.source) {
            (Some(p), _) | (None, CameraSource::Replay(p))
                if i >= cfg.cameras.len() && !has_camera(p, i, opts) =>
            {
                // A recording made without the survey camera (by another
                // airframe, or before `--record` kept survey cameras):
                // replay it without one.
                tracing::warn!(camera = %c.name, recording = %p.display(), "the recording has no frames of this survey camera: no keyframes from it");
                continue;
            }
            (Some(p), _) | (None, CameraSource::Replay(p)) => p.clone(),
            (None, CameraSource::V4l2(_)) => {
                let mut o = halo_hal::camera::v4l2::V4l2Options::from_config(c, &cfg.supervisor)
                    .ok_or_else(|| {
                        RunError::Config(format!("camera {}: no usable V4L2 settings", c.name))
                    })?;
                o.clock = Arc::clone(clock);
                out.push(Source::V4l2(o));
                continue;
            }
        };
        // One time origin per recording: every camera of it shares the epoch.
        let shared = match start {
            Some((p, s)) if *p == path => Arc::clone(s),
            _ => {
                let span = camera_span(&path, read_mode(opts.salvage))
                    .map_err(|e| RunError::Input(e.to_string()))?
                    .ok_or_else(|| {
                        RunError::Input(format!("{}: no camera frames", path.display()))
                    })?;
                let s = Arc::new(if opts.virtual_time {
                    ReplayStart::fixed(span)
                } else {
                    ReplayStart::new(span)
                });
                *start = Some((path.clone(), Arc::clone(&s)));
                s
            }
        };
        out.push(Source::Replay {
            path,
            index: i,
            opts: ReplayOptions {
                pacing: Pacing::Clock(Arc::clone(clock)),
                mode: read_mode(opts.salvage),
                pixel_format: if c.pixel_format == halo_config::PixelFormat::Grey {
                    halo_config::PixelFormat::Grey
                } else {
                    halo_config::PixelFormat::Rgb24
                },
                expect_size: Some((c.width, c.height)),
                epoch_ns: None,
            },
            start: shared,
            looped: opts.replay_loop,
            // A third of the assembler's loss time: caught up before its
            // frames would count as lost. Virtual time never falls behind.
            catch_up_ns: (!opts.virtual_time)
                .then(|| u64::from(cfg.frame_sets.lost_after_ms) * 1_000_000 / 3),
        });
    }
    Ok(out)
}

fn setup(e: &dyn std::fmt::Display) -> StageError {
    StageError::new(StageErrorKind::Setup, e.to_string())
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

fn boxed<S: Stage + 'static>(s: S) -> Box<dyn Stage> {
    Box::new(s)
}

impl Daemon {
    /// The link's driver: the tokio task (kept when `[link]` is unchanged), or
    /// in virtual time a stage; `None` without a link.
    async fn link(
        &mut self,
        cfg: &Airframe,
        clock: &Arc<dyn Clock>,
    ) -> Result<(Arc<LinkState>, Option<StageSpec>), RunError> {
        if let Some((old, h)) = self.link.take() {
            if old == cfg.link && !self.opts.no_link && !self.opts.virtual_time {
                let state = Arc::clone(h.state());
                self.link = Some((old, h));
                return Ok((state, None));
            }
            h.shutdown().await;
        }
        let state = LinkState::new(cfg, Arc::clone(clock));
        if self.opts.no_link {
            return Ok((state, None));
        }
        if self.opts.virtual_time {
            let link = ReplayLink::open(cfg, Arc::clone(&state))
                .map_err(|e| RunError::Usage(format!("link {}: {e}", cfg.link.address)))?;
            let mut once = Some(link);
            let spec = StageSpec::new(
                "link",
                Role::Background,
                Box::new(move || {
                    once.take()
                        .map(|link| boxed(link_stage::LinkStage { link }))
                        .ok_or_else(|| setup(&"the link cannot be reopened on virtual time"))
                }),
            );
            return Ok((state, Some(spec)));
        }
        let h = Link::start_shared(cfg, Arc::clone(&state))
            .await
            .map_err(|e| RunError::Config(format!("link {}: {e}", cfg.link.address)))?;
        self.link = Some((cfg.link.clone(), h));
        Ok((state, None))
    }
}

impl Pipeline for Daemon {
    fn exec(&self) -> Exec {
        if self.opts.virtual_time {
            Exec::Inline
        } else {
            Exec::Threads
        }
    }

    fn start<'a>(
        &'a mut self,
        cfg: &'a Airframe,
        bus: &'a Bus,
    ) -> BoxFuture<'a, Result<Vec<StageSpec>, RunError>> {
        Box::pin(async move {
            let cfg = Arc::new(cfg.clone());
            let clock = Arc::clone(&bus.clock);
            self.counters = self.opts.counters.clone().unwrap_or_default();
            self.cameras = cfg.cameras.iter().map(|c| c.name.clone()).collect();
            // Checked before any stage runs (exit 78); the model loads on its stage.
            crate::avoid::Avoider::from_airframe(&cfg)
                .map_err(|e| RunError::Config(format!("avoidance: {e}")))?;
            let mut start = None;
            let sources = sources(&cfg, &self.opts, &clock, &mut start)?;
            let tracer = match (&self.tracer, &self.opts.tracer) {
                (Some(t), _) | (None, Some(t)) => Arc::clone(t),
                (None, None) => {
                    Arc::new(Tracer::new(0).map_err(|e| RunError::Config(format!("latency: {e}")))?)
                }
            };
            self.tracer = Some(Arc::clone(&tracer));
            if self.latency_log.is_none() && !self.opts.virtual_time {
                self.latency_log = Some(tokio::spawn(log_latency(Arc::clone(&tracer))));
            }
            // The link first: HEARTBEAT (BOOT) goes out while models load.
            let (state, link_stage) = self.link(&cfg, &clock).await?;
            state.observe_obstacles(Arc::clone(&tracer) as _);
            self.state = Some(Arc::clone(&state));
            let summary = self.summary_share(&cfg, bus);
            let live_cameras = self.opts.replay.is_none()
                && cfg
                    .cameras
                    .iter()
                    .all(|c| matches!(c.source, CameraSource::V4l2(_)));
            let frames = frames_config(&cfg, live_cameras);
            tracing::info!(
                services = %format!("{}/camera/<i>/frames", frames.service_prefix),
                "camera frames on iceoryx2 (halo frames attaches by this prefix)"
            );
            let slot = Arc::new(PanoSlot::new(cfg.panorama.width, cfg.panorama.height));
            let mut specs = Vec::new();
            self.counters
                .capture_stages
                .store(sources.len() as u64, Ordering::Relaxed);
            for (i, source) in sources.into_iter().enumerate() {
                let (frames, counters) = (frames.clone(), Arc::clone(&self.counters));
                // A replayed camera's own index (a skipped survey camera
                // leaves a gap); V4L2 sources are never skipped.
                let i = match &source {
                    Source::Replay { index, .. } => *index,
                    Source::V4l2(_) => i,
                };
                let camera = u32::try_from(i).unwrap_or(u32::MAX);
                let what = match &source {
                    Source::V4l2(o) => o.path.display().to_string(),
                    Source::Replay { path, .. } => format!("{}#{i}", path.display()),
                };
                let role = Role::Source;
                let spec = StageSpec::new(
                    CAPTURE_NAMES.get(i).copied().unwrap_or("capture"),
                    role,
                    Box::new(move || {
                        CaptureStage::open(camera, source.clone(), &frames, Arc::clone(&counters))
                            .map(boxed)
                    }),
                )
                .what(what)
                .idle_poll(Duration::from_millis(50));
                specs.push(spec);
            }
            if let (true, Some(rec), Some((_, s))) =
                (self.opts.recorded_vehicle, &self.opts.replay, &start)
            {
                let (rec, s, st, mode) = (
                    rec.clone(),
                    Arc::clone(s),
                    Arc::clone(&state),
                    read_mode(self.opts.salvage),
                );
                specs.push(
                    StageSpec::new(
                        "vehicle",
                        Role::Source,
                        Box::new(move || {
                            replay::VehicleReplay::open(&rec, mode, Arc::clone(&s), Arc::clone(&st))
                                .map(boxed)
                        }),
                    )
                    .idle_poll(Duration::from_millis(20)),
                );
            }
            {
                let (cfg, frames, slot, counters, record) = (
                    Arc::clone(&cfg),
                    frames.clone(),
                    Arc::clone(&slot),
                    Arc::clone(&self.counters),
                    self.opts.record.clone(),
                );
                // Leave one core for the detector (all of them in virtual time).
                let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
                let threads = if self.opts.virtual_time {
                    cores
                } else {
                    cores.saturating_sub(1).max(1)
                };
                specs.push(
                    StageSpec::new(
                        "stitch",
                        Role::Worker,
                        Box::new(move || {
                            stitching::StitchStage::open(
                                &cfg,
                                &frames,
                                Arc::clone(&slot),
                                Arc::clone(&counters),
                                threads,
                                record.clone(),
                            )
                            .map(boxed)
                        }),
                    )
                    .idle_poll(Duration::from_millis(1)),
                );
            }
            let offboard = cfg.avoidance.offboard && !self.opts.no_link;
            let tracks = offboard.then(|| Arc::new(plan::TrackShare::default()));
            {
                let (cfg, slot, counters, st, json, record, health, tracks) = (
                    Arc::clone(&cfg),
                    Arc::clone(&slot),
                    Arc::clone(&self.counters),
                    Arc::clone(&state),
                    self.opts.json.clone(),
                    self.opts.record.clone(),
                    bus.health.clone(),
                    tracks.clone(),
                );
                let replay = start.as_ref().map(|(_, s)| Arc::clone(s));
                let live = self.opts.live.clone();
                if let Some(l) = &live {
                    l.attach(Arc::clone(&self.counters), bus.health.clone());
                }
                let swarm = self.opts.swarm.clone();
                if let Some(sw) = &swarm {
                    sw.attach(crate::swarm::Attached {
                        counters: Arc::clone(&self.counters),
                        health: bus.health.clone(),
                        link: Arc::clone(&state),
                        replay: self
                            .opts
                            .replay
                            .clone()
                            .zip(start.as_ref().map(|(_, s)| Arc::clone(s))),
                    });
                }
                // Survey cameras feed keyframes (swarm) and the recording.
                if !cfg.survey_cameras.is_empty() && (swarm.is_some() || record.is_some()) {
                    let (cfg, frames, sw, rec, st) = (
                        Arc::clone(&cfg),
                        frames.clone(),
                        swarm.clone(),
                        record.clone(),
                        Arc::clone(&state),
                    );
                    specs.push(
                        StageSpec::new(
                            "survey",
                            Role::Background,
                            Box::new(move || {
                                survey::SurveyStage::open(
                                    &cfg,
                                    &frames,
                                    sw.clone(),
                                    rec.clone(),
                                    Arc::clone(&st),
                                )
                                .map(boxed)
                            }),
                        )
                        .idle_poll(Duration::from_millis(20)),
                    );
                }
                specs.push(StageSpec::new(
                    "perceive",
                    Role::Worker,
                    Box::new(move || {
                        let detector = Detector::new(&cfg.detector)
                            .map_err(|e| setup(&format!("detector: {e}")))?;
                        let avoider =
                            crate::avoid::Avoider::from_airframe(&cfg).map_err(|e| setup(&e))?;
                        let mut stage = perceive::PerceiveStage::new(
                            perceive::Perception::new(Arc::clone(&cfg), detector, avoider),
                            Arc::clone(&slot),
                            Arc::clone(&st),
                            Arc::clone(&counters),
                            json.clone(),
                            record.clone(),
                            replay.clone(),
                            health.clone(),
                            Arc::clone(&tracer),
                            tracks.clone(),
                        );
                        stage.live = live.clone();
                        stage.swarm = swarm.clone();
                        stage.summary = summary.clone();
                        Ok(boxed(stage))
                    }),
                ));
            }
            if let Some(tracks) = tracks {
                let (cfg, st) = (Arc::clone(&cfg), Arc::clone(&state));
                specs.push(StageSpec::new(
                    "plan",
                    Role::Background,
                    Box::new(move || {
                        Ok(boxed(plan::PlanStage::new(
                            &cfg,
                            Arc::clone(&tracks),
                            Arc::clone(&st),
                        )))
                    }),
                ));
            }
            specs.extend(link_stage);
            Ok(specs)
        })
    }

    fn stop(&mut self, last: bool) -> BoxFuture<'_, ()> {
        Box::pin(async move {
            if let Some(json) = &self.opts.json {
                json.flush();
            }
            if !last {
                return;
            }
            if let Some(l) = self.latency_log.take() {
                l.abort();
            }
            if let Some((_, task)) = self.summary.take() {
                task.abort();
            }
            if let Some((_, link)) = self.link.take() {
                link.shutdown().await;
            }
        })
    }

    fn set_health(&self, h: &Health) {
        if let Some(s) = &self.state {
            s.set_health(system_status(h.status), &h.reason);
        }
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
            "{fps:.1} fps, frame sets {}, processed {processed}, frames dropped {}, detector {:.0} ms",
            c.frame_sets.load(Ordering::Relaxed),
            c.frames_dropped.load(Ordering::Relaxed),
            c.detect_us.load(Ordering::Relaxed) as f64 / 1000.0
        );
        if let Some(r) = self.opts.record.as_ref().and_then(|r| r.stats()) {
            s.push_str(&format!(", recorded {} (dropped {})", r.written, r.dropped));
        }
        if let Some(l) = &self.opts.live {
            let (sent, dropped) = l.stats();
            s.push_str(&format!(", live {sent} (dropped {dropped})"));
        }
        s
    }

    fn health(&self, f: &mut dyn FnMut(&PipelineView<'_>)) {
        let c = &self.counters;
        let lost = c.cameras_lost.load(Ordering::Relaxed);
        let mut cams: heapless::Vec<CameraView<'_>, 8> = heapless::Vec::new();
        for (i, (name, ok)) in self.cameras.iter().zip(&c.camera_ok_ns).enumerate() {
            let ok = ok.load(Ordering::Relaxed);
            let _ = cams.push(CameraView {
                name,
                last_ok_ns: (ok != 0).then_some(ok),
                lost: lost & (1 << i) != 0,
            });
        }
        let last = c.last_set_ns.load(Ordering::Relaxed);
        f(&PipelineView {
            cameras: &cams,
            last_set_ns: (last != 0).then_some(last),
            map: self.state.as_ref().map(|s| s.obstacles()),
        });
    }
}

impl Daemon {
    /// `--summary` (threads only: it reads the wall clock): the share the
    /// perceive stage writes, with its printing task started once and kept
    /// across reloads (a reload's new class list and staleness are taken).
    fn summary_share(&mut self, cfg: &Airframe, bus: &Bus) -> Option<Arc<summary::SummaryShare>> {
        if !self.opts.summary || self.opts.virtual_time {
            return None;
        }
        if let Some((old, task)) = self.summary.take() {
            task.abort();
            drop(old);
        }
        let share = Arc::new(summary::SummaryShare::default());
        let task = tokio::spawn(summary::print(summary::SummarySources {
            share: Arc::clone(&share),
            counters: Arc::clone(&self.counters),
            health: bus.health.clone(),
            clock: Arc::clone(&bus.clock),
            classes: cfg.detector.classes.clone(),
            stale_after_ns: u64::from(cfg.avoidance.stale_after_ms) * 1_000_000,
        }));
        self.summary = Some((Arc::clone(&share), task));
        Some(share)
    }
}

/// Once a minute: p50/p99/max of every stage over that minute.
async fn log_latency(tracer: Arc<Tracer>) {
    let period = Duration::from_secs(60);
    let mut tick = tokio::time::interval_at(tokio::time::Instant::now() + period, period);
    loop {
        tick.tick().await;
        let s = tracer.take_interval();
        tracing::info!("latency ms p50/p99/max: {}", crate::latency::log_line(&s));
    }
}

fn system_status(s: Status) -> SystemStatus {
    match s {
        Status::Boot => SystemStatus::Boot,
        Status::Active => SystemStatus::Active,
        Status::Critical => SystemStatus::Critical,
    }
}
