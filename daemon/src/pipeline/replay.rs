//! Replay sources besides the cameras: the one time origin every replayed
//! camera shares, and the recorded `/vehicle_state` fed to the link state
//! exactly where the link's intake puts the live vehicle in flight.

use crate::supervisor::{Stage, StageContext, StageError, StageErrorKind, Step};
use halo_hal::link::{
    Attitude, GlobalPosition, LinkState, LocalPosition, Stamped, VehicleSnapshot,
};
use halo_hal::recording::{JsonTopic, ReadMode, RecordingReader, Span};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::Arc;

/// In virtual time, clock = recording time + this: a recording that starts
/// at 0 never gives a frame set stamped 0 (which means "none").
pub const VIRTUAL_EPOCH_NS: i64 = 1_000_000_000;
/// Real-time replay starts this long after the graph takes frames.
const LEAD_NS: u64 = 100_000_000;

/// Clock time = log time + epoch, the same for every camera of a recording,
/// fixed by the first camera to start (or up front, in virtual time).
#[derive(Debug)]
pub struct ReplayStart {
    span: Span,
    epoch: AtomicI64,
    set: AtomicBool,
}

impl ReplayStart {
    /// Real time: the epoch is fixed when the first camera starts.
    pub fn new(span: Span) -> Self {
        Self {
            span,
            epoch: AtomicI64::new(0),
            set: AtomicBool::new(false),
        }
    }

    /// Virtual time: the recording plays from the clock's start.
    pub fn fixed(span: Span) -> Self {
        let s = Self::new(span);
        s.epoch.store(VIRTUAL_EPOCH_NS, Ordering::Release);
        s.set.store(true, Ordering::Release);
        s
    }

    /// Where a virtual clock starts: the first frame's time.
    pub fn virtual_start_ns(span: &Span) -> u64 {
        span.first_ns.saturating_add(VIRTUAL_EPOCH_NS as u64)
    }

    pub fn span(&self) -> Span {
        self.span
    }

    /// The epoch; the first caller fixes it so the first frame falls due
    /// shortly after `now_ns`.
    pub fn epoch(&self, now_ns: u64) -> i64 {
        if self.set.load(Ordering::Acquire) {
            return self.epoch.load(Ordering::Acquire);
        }
        let want = i128::from(now_ns + LEAD_NS) - i128::from(self.span.first_ns);
        let want = i64::try_from(want).unwrap_or(0);
        // The first camera to arrive wins; the others read its epoch.
        match self
            .epoch
            .compare_exchange(0, want, Ordering::AcqRel, Ordering::Acquire)
        {
            Ok(_) => {
                self.set.store(true, Ordering::Release);
                want
            }
            Err(e) => {
                while !self.set.load(Ordering::Acquire) {
                    std::hint::spin_loop();
                }
                e
            }
        }
    }

    /// The epoch, once a camera has fixed it.
    pub fn get(&self) -> Option<i64> {
        self.set
            .load(Ordering::Acquire)
            .then(|| self.epoch.load(Ordering::Acquire))
    }

    /// The epoch of pass `pass` of a looped replay.
    pub fn epoch_of_pass(&self, pass: u64) -> i64 {
        let loop_ns = i64::try_from(self.span.loop_ns()).unwrap_or(i64::MAX);
        self.epoch
            .load(Ordering::Acquire)
            .saturating_add(loop_ns.saturating_mul(i64::try_from(pass).unwrap_or(i64::MAX)))
    }

    /// The pass of a looped replay that clock time `now_ns` falls in.
    pub fn pass_at(&self, now_ns: u64) -> u64 {
        let Some(epoch) = self.get() else {
            return 0;
        };
        let into = i128::from(now_ns) - i128::from(epoch) - i128::from(self.span.first_ns);
        let loop_ns = i128::from(self.span.loop_ns().max(1));
        u64::try_from(into.max(0) / loop_ns).unwrap_or(0)
    }

    /// Recording time of a clock time, for the JSON lines (`t_s`).
    pub fn recording_ns(&self, clock_ns: u64) -> i128 {
        i128::from(clock_ns) - i128::from(self.epoch.load(Ordering::Acquire))
    }
}

/// One `/vehicle_state` record (halo import's telemetry, or any writer's).
#[derive(Debug, Clone, Copy, Default, serde::Deserialize)]
struct Record {
    #[serde(default)]
    roll_deg: f32,
    #[serde(default)]
    pitch_deg: f32,
    #[serde(default)]
    yaw_deg: f32,
    alt_m: Option<f32>,
    #[serde(default)]
    vx: f32,
    #[serde(default)]
    vy: f32,
    #[serde(default)]
    vz: f32,
    /// The vehicle was armed (halo's own recordings and `sim-rig --armed`).
    #[serde(default)]
    armed: bool,
    /// WGS84 position (import's optional columns): played as GLOBAL_POSITION_INT.
    lat_deg: Option<f64>,
    lon_deg: Option<f64>,
    amsl_m: Option<f64>,
}

/// Plays the recording's `/vehicle_state` into the link state on the clock.
pub struct VehicleReplay {
    reader: RecordingReader,
    start: Arc<ReplayStart>,
    link: Arc<LinkState>,
    state: VehicleSnapshot,
    /// Read and waiting for its time.
    pending: Option<(u64, Record)>,
    bad: u64,
}

impl std::fmt::Debug for VehicleReplay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VehicleReplay").finish_non_exhaustive()
    }
}

impl VehicleReplay {
    pub fn open(
        path: &Path,
        mode: ReadMode,
        start: Arc<ReplayStart>,
        link: Arc<LinkState>,
    ) -> Result<Self, StageError> {
        let mut reader = RecordingReader::open(path, mode)
            .map_err(|e| StageError::new(StageErrorKind::Device, e.to_string()))?;
        reader.set_filter(|c| c.json == Some(JsonTopic::VehicleState));
        Ok(Self {
            reader,
            start,
            link,
            state: VehicleSnapshot::default(),
            pending: None,
            bad: 0,
        })
    }

    /// The next record and its clock time; `None` at the end.
    fn next(&mut self, epoch: i64) -> Result<Option<(u64, Record)>, StageError> {
        if let Some(p) = self.pending {
            return Ok(Some(p));
        }
        let epoch = i128::from(epoch);
        loop {
            let m = self
                .reader
                .next_message()
                .map_err(|e| StageError::new(StageErrorKind::Input, e.to_string()))?;
            let Some(m) = m else {
                return Ok(None);
            };
            let t = u64::try_from(i128::from(m.log_time) + epoch).unwrap_or(0);
            match serde_json::from_slice::<Record>(m.data) {
                Ok(r) => {
                    self.pending = Some((t, r));
                    return Ok(self.pending);
                }
                Err(e) => {
                    self.bad += 1;
                    if self.bad.is_power_of_two() {
                        tracing::warn!(error = %e, bad = self.bad, "unreadable /vehicle_state record skipped");
                    }
                }
            }
        }
    }

    fn apply(&mut self, t: u64, r: &Record) {
        let rx = t.max(1);
        // The recording stands for the autopilot: present, armed as recorded.
        self.state.alive = true;
        self.state.armed = r.armed;
        self.state.heartbeat_rx_ns = rx;
        self.state.attitude = Stamped {
            value: Attitude {
                roll: r.roll_deg.to_radians(),
                pitch: r.pitch_deg.to_radians(),
                yaw: r.yaw_deg.to_radians(),
                ..Attitude::default()
            },
            rx_ns: rx,
        };
        self.state.local_position = Stamped {
            value: LocalPosition {
                vx: r.vx,
                vy: r.vy,
                vz: r.vz,
                ..LocalPosition::default()
            },
            rx_ns: rx,
        };
        if let Some(alt) = r.alt_m.filter(|a| a.is_finite()) {
            self.state.altitude_relative_m = Stamped {
                value: alt,
                rx_ns: rx,
            };
        }
        if let (Some(lat), Some(lon)) = (r.lat_deg, r.lon_deg) {
            if lat.is_finite() && lon.is_finite() {
                self.state.global = Stamped {
                    value: global_position(lat, lon, r),
                    rx_ns: rx,
                };
            }
        }
        self.link.store_vehicle(&self.state);
    }
}

/// A recorded position in GLOBAL_POSITION_INT's units (saturating, as an
/// autopilot's own encoder would).
fn global_position(lat: f64, lon: f64, r: &Record) -> GlobalPosition {
    let e7 = |d: f64| (d * 1e7).round() as i32;
    let mm = |m: f64| (m * 1000.0).round() as i32;
    let cms = |v: f32| (v * 100.0).round() as i16;
    let yaw = f64::from(r.yaw_deg).rem_euclid(360.0);
    GlobalPosition {
        lat_e7: e7(lat),
        lon_e7: e7(lon),
        alt_mm: r.amsl_m.map_or(0, mm),
        relative_alt_mm: r.alt_m.map_or(0, |a| mm(f64::from(a))),
        vx_cms: cms(r.vx),
        vy_cms: cms(r.vy),
        vz_cms: cms(r.vz),
        hdg_cdeg: ((yaw * 100.0).round() as u16).min(35_999),
    }
}

impl Stage for VehicleReplay {
    fn step(&mut self, ctx: &StageContext) -> Result<Step, StageError> {
        let now = ctx.now_ns();
        // The cameras fix the recording's epoch when they start.
        let Some(epoch) = self.start.get() else {
            return Ok(Step::IDLE);
        };
        let Some((t, r)) = self.next(epoch)? else {
            return Ok(Step::Done);
        };
        if t > now {
            return Ok(Step::until(t));
        }
        self.pending = None;
        self.apply(t, &r);
        Ok(Step::Busy)
    }
}
