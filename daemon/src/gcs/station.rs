//! `halo gcs`: the ground station. Subscribes to `halo/*/*` over Zenoh and
//! keeps the CONTRACT's files in its output directory up to date:
//! `vehicles.json`, `targets.geojson`, `mosaic.png` + `mosaic.pgw`, and
//! beside them `keyframes.json` (per-keyframe registration) and
//! `stats.json` (messages, bytes and latency per vehicle and topic, the
//! station's CPU).
//!
//! Zenoh's callbacks only parse the key and queue the payload (bounded;
//! what does not fit is dropped and counted), so a burst never stalls the
//! session. Status, pose and targets are handled on the station thread;
//! keyframes on a mosaic thread of their own, since registering one takes
//! far longer than a target message.

use super::fusion::{Fusion, FusionParams, Observation};
use super::mosaic::{Keyframe, KeyframeCamera, KeyframePose, Mosaic, MosaicParams};
use super::table::{self, VehicleRow};
use crate::swarm::messages::{self as msg, parse_key, CameraModel, KeyframeMeta};
use crate::swarm::Join;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(Debug, thiserror::Error)]
pub enum GcsError {
    #[error("{0}")]
    Session(#[from] crate::swarm::SessionError),
    #[error("subscribing to {key}: {reason}")]
    Subscribe { key: String, reason: String },
    #[error("{path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("mosaic thread: {0}")]
    Thread(std::io::Error),
}

#[derive(Debug, Clone)]
pub struct StationParams {
    pub join: Join,
    pub out: PathBuf,
    /// A vehicle not heard from for this long is STALE, seconds.
    pub stale_after_s: f64,
    pub fusion: FusionParams,
    pub mosaic: MosaicParams,
    /// Print the vehicle table every second (a terminal), else every 10 s.
    pub tty: bool,
    /// `--live`: the Foxglove view of targets, vehicles and the mosaic.
    pub live: Option<Arc<super::live::GcsLive>>,
    /// `--keyframe-queue`: keyframes waiting for the mosaic thread; one that
    /// arrives when it is full is dropped and counted.
    pub keyframe_queue: usize,
}

/// A message off the air, as the callback queued it.
struct Incoming {
    vehicle: String,
    topic: String,
    payload: Vec<u8>,
    attachment: Option<Vec<u8>>,
    /// Bytes on the air (payload + attachment), also for a keyframe whose
    /// JPEG went to the mosaic thread.
    bytes: usize,
    rx_unix: f64,
}

/// Counters the callbacks and threads share.
#[derive(Debug, Default)]
pub struct Drops {
    pub queue: AtomicU64,
    pub keyframe_queue: AtomicU64,
    /// Keyframes queued for the mosaic (not counting those dropped).
    pub keyframes_queued: AtomicU64,
    /// Keyframes still queued when the station stopped (not registered).
    pub at_stop: AtomicU64,
    pub undecodable: AtomicU64,
}

/// What a finished run reports.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub vehicles: usize,
    pub targets: usize,
    pub keyframes: usize,
    pub messages: u64,
}

/// Queues `m`, or counts it dropped; true when queued.
fn enqueue(tx: &SyncSender<Incoming>, m: Incoming, dropped: &AtomicU64) -> bool {
    match tx.try_send(m) {
        Ok(()) => true,
        Err(TrySendError::Full(_)) => {
            dropped.fetch_add(1, Ordering::Relaxed);
            false
        }
        // The receiving thread is gone: the station is stopping.
        Err(TrySendError::Disconnected(_)) => false,
    }
}

/// Runs until `stop` (SIGTERM) or `duration`; writes the files a last time.
pub fn run(
    p: &StationParams,
    stop: &AtomicBool,
    duration: Option<Duration>,
) -> Result<Summary, GcsError> {
    std::fs::create_dir_all(&p.out).map_err(|source| GcsError::Write {
        path: p.out.clone(),
        source,
    })?;
    let session = p.join.open()?;
    let drops = Arc::new(Drops::default());
    let (tx, rx) = sync_channel::<Incoming>(4096);
    let (ktx, krx) = sync_channel::<Incoming>(p.keyframe_queue.max(1));
    let d = Arc::clone(&drops);
    let sub = session
        .declare_subscriber(msg::ALL_VEHICLES)
        .callback(move |s| {
            let key = s.key_expr().as_str();
            let Some((vehicle, topic)) = parse_key(key) else {
                return;
            };
            let attachment = s.attachment().map(|a| a.to_bytes().into_owned());
            let payload = s.payload().to_bytes().into_owned();
            let m = Incoming {
                vehicle: vehicle.to_string(),
                topic: topic.to_string(),
                bytes: payload.len() + attachment.as_ref().map_or(0, Vec::len),
                payload,
                attachment,
                rx_unix: table::unix_s(),
            };
            if topic == "keyframe" {
                // The station counts it (and sees the vehicle alive); the
                // mosaic thread gets the pixels.
                let note = Incoming {
                    vehicle: m.vehicle.clone(),
                    topic: m.topic.clone(),
                    payload: Vec::new(),
                    attachment: m.attachment.clone(),
                    bytes: m.bytes,
                    rx_unix: m.rx_unix,
                };
                enqueue(&tx, note, &d.queue);
                if enqueue(&ktx, m, &d.keyframe_queue) {
                    d.keyframes_queued.fetch_add(1, Ordering::Relaxed);
                }
            } else {
                enqueue(&tx, m, &d.queue);
            }
        })
        .wait()
        .map_err(|e| GcsError::Subscribe {
            key: msg::ALL_VEHICLES.into(),
            reason: e.to_string(),
        })?;
    let kf_count = Arc::new(AtomicU64::new(0));
    let mosaic_stop = Arc::new(AtomicBool::new(false));
    let mosaic = {
        let (params, out, drops, count, stop, live) = (
            p.mosaic,
            p.out.clone(),
            Arc::clone(&drops),
            Arc::clone(&kf_count),
            Arc::clone(&mosaic_stop),
            p.live.clone(),
        );
        std::thread::Builder::new()
            .name("halo-gcs-mosaic".into())
            .spawn(move || mosaic_loop(&krx, params, &out, &drops, &count, &stop, live.as_deref()))
            .map_err(GcsError::Thread)?
    };
    let mut st = State::new(p, Arc::clone(&drops));
    let configs = Arc::new(Mutex::new(BTreeMap::<String, serde_json::Value>::new()));
    let started = Instant::now();
    let mut next_write = Instant::now();
    let mut next_table = Instant::now();
    loop {
        let done = stop.load(Ordering::Relaxed) || duration.is_some_and(|d| started.elapsed() >= d);
        if let Ok(m) = rx.recv_timeout(Duration::from_millis(100)) {
            st.handle(m);
            while let Ok(m) = rx.try_recv() {
                st.handle(m);
            }
        }
        for v in st.new_vehicles.drain(..) {
            ask_config(&session, &v, Arc::clone(&configs));
        }
        let now = Instant::now();
        if now >= next_write || done {
            st.kf_received = kf_count.load(Ordering::Relaxed);
            let cfgs = configs
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .clone();
            st.write(&cfgs, started.elapsed().as_secs_f64())?;
            if let Some(l) = &p.live {
                st.publish(l);
            }
            next_write = now + Duration::from_secs(1);
        }
        if now >= next_table && !done {
            eprint!("{}", table::render(&st.rows(table::unix_s())));
            next_table = now + Duration::from_secs(if p.tty { 1 } else { 10 });
        }
        if done {
            break;
        }
    }
    drop(sub);
    mosaic_stop.store(true, Ordering::Relaxed);
    let keyframes = mosaic.join().unwrap_or(0);
    // Once more, with what the mosaic thread did last.
    st.kf_received = kf_count.load(Ordering::Relaxed);
    let cfgs = configs
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .clone();
    st.write(&cfgs, started.elapsed().as_secs_f64())?;
    Ok(Summary {
        vehicles: st.vehicles.len(),
        targets: st.fusion.targets().len(),
        keyframes,
        messages: st.messages,
    })
}

/// Asks a new vehicle's `config` queryable, off the station thread.
fn ask_config(
    session: &zenoh::Session,
    vehicle: &str,
    into: Arc<Mutex<BTreeMap<String, serde_json::Value>>>,
) {
    let key = msg::key(vehicle, "config");
    let replies = match session.get(&key).timeout(Duration::from_secs(3)).wait() {
        Ok(r) => r,
        Err(e) => {
            tracing::warn!(%key, error = %e, "config query not sent");
            return;
        }
    };
    let vehicle = vehicle.to_string();
    let spawned = std::thread::Builder::new()
        .name("halo-gcs-config".into())
        .spawn(move || {
            while let Ok(r) = replies.recv() {
                if let Ok(s) = r.result() {
                    let v = serde_json::from_slice(&s.payload().to_bytes()).unwrap_or_default();
                    into.lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .insert(vehicle.clone(), v);
                }
            }
        });
    if let Err(e) = spawned {
        tracing::warn!(error = %e, "config query thread not started");
    }
}

/// Per-vehicle state of the station.
#[derive(Debug, Default)]
struct Vehicle {
    last_rx: Option<Instant>,
    last_seen_unix: f64,
    status: Option<msg::Status>,
    pose: Option<msg::PoseMsg>,
    stale: bool,
    times_stale: u64,
    /// Per topic: messages, payload bytes, latency samples (ms).
    topics: BTreeMap<String, table::TopicStats>,
}

struct State {
    stale_after: Duration,
    fusion: Fusion,
    vehicles: BTreeMap<String, Vehicle>,
    new_vehicles: Vec<String>,
    out: PathBuf,
    drops: Arc<Drops>,
    messages: u64,
    kf_received: u64,
    cpu0: Option<f64>,
}

impl State {
    fn new(p: &StationParams, drops: Arc<Drops>) -> Self {
        Self {
            stale_after: Duration::from_secs_f64(p.stale_after_s.max(0.1)),
            fusion: Fusion::new(p.fusion),
            vehicles: BTreeMap::new(),
            new_vehicles: Vec::new(),
            out: p.out.clone(),
            drops,
            messages: 0,
            kf_received: 0,
            cpu0: crate::bench::procstat::cpu_seconds(),
        }
    }

    fn handle(&mut self, m: Incoming) {
        self.messages += 1;
        if !self.vehicles.contains_key(&m.vehicle) {
            tracing::info!(vehicle = %m.vehicle, "vehicle joined");
            self.new_vehicles.push(m.vehicle.clone());
        }
        let v = self.vehicles.entry(m.vehicle.clone()).or_default();
        if v.stale {
            tracing::info!(vehicle = %m.vehicle, "vehicle back");
            v.stale = false;
        }
        v.last_rx = Some(Instant::now());
        v.last_seen_unix = m.rx_unix;
        let bytes = m.bytes;
        let mut latency = None;
        match m.topic.as_str() {
            "status" => match serde_json::from_slice::<msg::Status>(&m.payload) {
                Ok(s) => {
                    latency = Some(m.rx_unix - s.t_s);
                    v.status = Some(s);
                }
                Err(_) => self.bad(),
            },
            "pose" => match serde_json::from_slice::<msg::PoseMsg>(&m.payload) {
                Ok(p) => {
                    latency = Some(m.rx_unix - p.t_s);
                    v.pose = Some(p);
                }
                Err(_) => self.bad(),
            },
            "targets" => match serde_json::from_slice::<msg::TargetsMsg>(&m.payload) {
                Ok(t) => {
                    latency = Some(m.rx_unix - t.t_s);
                    for x in &t.targets {
                        self.fusion.add(&Observation {
                            vehicle: &t.vehicle,
                            track: x.track,
                            class: &x.class,
                            score: x.score,
                            lat_deg: x.lat_deg,
                            lon_deg: x.lon_deg,
                            uncertainty_m: f64::from(x.uncertainty_m),
                            t_s: t.t_s,
                        });
                    }
                }
                Err(_) => self.bad(),
            },
            "keyframe" => {
                let meta = m
                    .attachment
                    .as_deref()
                    .and_then(|a| serde_json::from_slice::<KeyframeMeta>(a).ok());
                latency = meta.map(|k| m.rx_unix - k.t_s);
            }
            _ => {}
        }
        if let Some(v) = self.vehicles.get_mut(&m.vehicle) {
            v.topics
                .entry(m.topic)
                .or_default()
                .add(bytes, latency.map(|l| l * 1e3), m.rx_unix);
        }
    }

    fn publish(&self, live: &super::live::GcsLive) {
        live.targets(&self.fusion.geojson());
        for (id, v) in &self.vehicles {
            if let Some(p) = &v.pose {
                live.vehicle(
                    id,
                    p.pose.lat_deg,
                    p.pose.lon_deg,
                    p.pose.amsl_m,
                    p.pose.yaw_deg,
                );
            }
        }
    }

    fn bad(&self) {
        self.drops.undecodable.fetch_add(1, Ordering::Relaxed);
    }

    fn rows(&mut self, now_unix: f64) -> Vec<VehicleRow> {
        let now = Instant::now();
        self.vehicles
            .iter_mut()
            .map(|(id, v)| {
                let stale = v
                    .last_rx
                    .is_none_or(|t| now.saturating_duration_since(t) > self.stale_after);
                if stale && !v.stale {
                    tracing::warn!(vehicle = %id, "vehicle stale");
                    v.times_stale += 1;
                }
                v.stale = stale;
                VehicleRow::new(
                    id,
                    v.status.as_ref(),
                    v.pose.as_ref(),
                    stale,
                    v.times_stale,
                    v.last_seen_unix,
                    now_unix,
                    &v.topics,
                )
            })
            .collect()
    }

    fn write(
        &mut self,
        configs: &BTreeMap<String, serde_json::Value>,
        elapsed_s: f64,
    ) -> Result<(), GcsError> {
        let now = table::unix_s();
        let mut rows = self.rows(now);
        for r in &mut rows {
            r.config = configs.get(&r.id).cloned();
        }
        write_json(
            &self.out.join("vehicles.json"),
            &serde_json::to_value(&rows).unwrap_or_default(),
        )?;
        write_json(&self.out.join("targets.geojson"), &self.fusion.geojson())?;
        let cpu = crate::bench::procstat::cpu_seconds()
            .zip(self.cpu0)
            .map(|(c, c0)| 100.0 * (c - c0) / elapsed_s.max(1e-3));
        let per_vehicle: BTreeMap<&String, &BTreeMap<String, table::TopicStats>> =
            self.vehicles.iter().map(|(k, v)| (k, &v.topics)).collect();
        let stats = serde_json::json!({
            "elapsed_s": elapsed_s,
            "messages": self.messages,
            "keyframes_received": self.kf_received,
            // Waiting for the mosaic thread now (a caller that wants every
            // keyframe registered waits for 0 before stopping the station).
            "keyframes_waiting": self
                .drops
                .keyframes_queued
                .load(Ordering::Relaxed)
                .saturating_sub(self.kf_received),
            "cpu_percent": cpu,
            "dropped": {
                "queue": self.drops.queue.load(Ordering::Relaxed),
                "keyframe_queue": self.drops.keyframe_queue.load(Ordering::Relaxed),
                "keyframes_at_stop": self.drops.at_stop.load(Ordering::Relaxed),
                "undecodable": self.drops.undecodable.load(Ordering::Relaxed),
            },
            "vehicles": per_vehicle,
        });
        write_json(&self.out.join("stats.json"), &stats)
    }
}

/// Writes beside the target and renames, so a reader never sees half a file.
pub fn write_json(path: &Path, v: &serde_json::Value) -> Result<(), GcsError> {
    let tmp = path.with_extension("tmp");
    let text = serde_json::to_vec_pretty(v).unwrap_or_default();
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|source| GcsError::Write {
            path: path.to_path_buf(),
            source,
        })
}

/// The mosaic thread: decode, register, paint; write at most once a second.
fn mosaic_loop(
    rx: &Receiver<Incoming>,
    params: MosaicParams,
    out: &Path,
    drops: &Drops,
    count: &AtomicU64,
    stop: &AtomicBool,
    live: Option<&super::live::GcsLive>,
) -> usize {
    let mut mosaic = Mosaic::new(params);
    let corrupt = corrupt_target();
    // keyframes.json: each registration with what the keyframe said of itself.
    let mut log: Vec<serde_json::Value> = Vec::new();
    let mut dirty = false;
    let mut last_write = Instant::now();
    loop {
        let m = rx.recv_timeout(Duration::from_millis(200));
        if let Ok(m) = m {
            count.fetch_add(1, Ordering::Relaxed);
            match keyframe_of(&m) {
                Some((kf, recording_t_s)) => {
                    let forced = corrupt
                        .as_ref()
                        .filter(|(v, s)| *v == kf.vehicle && *s == kf.seq)
                        .and_then(|_| mosaic.pose_homography(&kf).ok())
                        .map(|mut h| {
                            // Far past the D/P bound: P ≈ 0.01 > 0.002.
                            h[2][0] += 0.01;
                            h
                        });
                    if forced.is_some() {
                        tracing::warn!(vehicle = %kf.vehicle, seq = kf.seq, "HALO_TEST_GCS_CORRUPT: corrupted homography offered");
                    }
                    let r = mosaic.add_with_candidate(&kf, forced);
                    tracing::debug!(vehicle = %r.vehicle, seq = r.seq, method = ?r.method, inliers = r.inliers, "keyframe registered");
                    let mut j = serde_json::to_value(&r).unwrap_or_default();
                    if let Some(o) = j.as_object_mut() {
                        o.insert("recording_t_s".into(), recording_t_s.into());
                        o.insert(
                            "pose".into(),
                            serde_json::to_value(kf.pose).unwrap_or_default(),
                        );
                        let mut camera = serde_json::to_value(kf.camera).unwrap_or_default();
                        if let Some(c) = camera.as_object_mut() {
                            c.insert("width".into(), kf.width.into());
                            c.insert("height".into(), kf.height.into());
                        }
                        o.insert("camera".into(), camera);
                    }
                    log.push(j);
                    dirty = true;
                }
                None => {
                    drops.undecodable.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        let stopping = stop.load(Ordering::Relaxed);
        if dirty && (stopping || last_write.elapsed() >= Duration::from_secs(1)) {
            if let Err(e) = mosaic.write(out) {
                tracing::warn!(error = %e, "mosaic not written");
            }
            if let Some(l) = live {
                match mosaic.png_bytes() {
                    Ok(png) => l.mosaic(png),
                    Err(e) => tracing::debug!(error = %e, "mosaic not sent"),
                }
            }
            if let Err(e) = write_json(
                &out.join("keyframes.json"),
                &serde_json::Value::from(log.clone()),
            ) {
                tracing::warn!(error = %e, "keyframes.json not written");
            }
            dirty = false;
            last_write = Instant::now();
        }
        if stopping {
            // Left in the queue: counted, not registered (a prompt exit).
            while rx.try_recv().is_ok() {
                drops.at_stop.fetch_add(1, Ordering::Relaxed);
            }
            return mosaic.registrations().len();
        }
    }
}

/// `HALO_TEST_GCS_CORRUPT=VEHICLE:SEQ` (tests only): that keyframe's
/// homography candidate is corrupted, to show the D/P test refusing it.
fn corrupt_target() -> Option<(String, u64)> {
    let v = std::env::var("HALO_TEST_GCS_CORRUPT").ok()?;
    let (id, seq) = v.rsplit_once(':')?;
    Some((id.to_string(), seq.parse().ok()?))
}

/// A keyframe message as the mosaic takes it, with its recording time; `None`
/// if it cannot be used (bad JSON or JPEG, or a panorama, which is not a
/// view of the ground).
fn keyframe_of(m: &Incoming) -> Option<(Keyframe, Option<f64>)> {
    let meta: KeyframeMeta = serde_json::from_slice(m.attachment.as_deref()?).ok()?;
    let CameraModel::Pinhole {
        fx,
        fy,
        cx,
        cy,
        yaw_deg,
        pitch_deg,
        roll_deg,
        ..
    } = meta.camera_model
    else {
        return None;
    };
    let img = image::load_from_memory_with_format(&m.payload, image::ImageFormat::Jpeg).ok()?;
    let rgb = img.into_rgb8();
    let (width, height) = rgb.dimensions();
    let kf = Keyframe {
        vehicle: meta.vehicle,
        seq: meta.seq,
        t_s: meta.t_s,
        width,
        height,
        rgb: rgb.into_raw(),
        pose: KeyframePose {
            lat_deg: meta.pose.lat_deg,
            lon_deg: meta.pose.lon_deg,
            alt_m: meta.pose.alt_m,
            roll_deg: meta.pose.roll_deg,
            pitch_deg: meta.pose.pitch_deg,
            yaw_deg: meta.pose.yaw_deg,
        },
        camera: KeyframeCamera {
            fx,
            fy,
            cx,
            cy,
            yaw_deg,
            pitch_deg,
            roll_deg,
        },
    };
    Some((kf, meta.recording_t_s))
}
