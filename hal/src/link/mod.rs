//! The MAVLink 2 link to the autopilot (PX4 or ArduPilot): halo's companion
//! identity (HEARTBEAT, STATUSTEXT, ONBOARD_COMPUTER_STATUS), vehicle-state
//! intake, OBSTACLE_DISTANCE and gated velocity setpoints.
//!
//! [`Link::start`] spawns one task on the current tokio runtime; the daemon
//! talks to it through [`LinkHandle`], whose calls never block on the network.

pub mod error;
pub mod frame;
pub mod gate;
pub mod intake;
pub mod lockstep;
pub mod metrics;
pub mod mode;
mod notice;
pub mod outgoing;
pub mod seqlock;
pub mod streams;
pub mod sysinfo;
mod task;
mod transport;
pub mod types;
pub mod vehicle;

pub use error::{ErrorKind, LinkError, TransportError};
pub use gate::{Envelope, Reject};
pub use lockstep::{LockstepError, LockstepLink};
pub use metrics::LinkMetrics;
pub use mode::Autopilot;
pub use types::{ObstacleMap, SystemStatus, VelocitySetpoint, OBSTACLE_BINS, UNKNOWN_CM};
pub use vehicle::{AglSource, Attitude, LocalPosition, Stamped, VehicleSnapshot};

use crate::clock::Clock;
use metrics::Counters;
use seqlock::SeqLock;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use types::{Health, MAP_WORDS};
use vehicle::VEHICLE_WORDS;

/// State shared between the handle and the link task.
#[derive(Debug)]
pub(crate) struct Shared {
    pub health: SeqLock<Health, 8>,
    pub map: SeqLock<ObstacleMap, MAP_WORDS>,
    pub setpoint: SeqLock<VelocitySetpoint, 3>,
    pub vehicle: SeqLock<VehicleSnapshot, VEHICLE_WORDS>,
    pub counters: Counters,
    pub connected: AtomicBool,
    pub envelope: Envelope,
    pub clock: Arc<dyn Clock>,
    /// Told of the first send of every fresh sector map (latency tracing).
    pub observer: std::sync::OnceLock<Arc<dyn ObstacleObserver>>,
}

/// Sees each new sector map go out: `stamp_ns` is the map's capture time,
/// `latency_ns` the capture→send time, `stale` whether it was already older
/// than `avoidance.stale-after-ms` (sent as all unknown). Called on the link
/// task: keep it short.
pub trait ObstacleObserver: Send + Sync {
    fn obstacle_sent(&self, stamp_ns: u64, latency_ns: u64, stale: bool);
}

impl std::fmt::Debug for dyn ObstacleObserver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ObstacleObserver")
    }
}

/// Entry point.
#[derive(Debug)]
pub struct Link;

impl Link {
    /// Bind / connect per `cfg.link.address` and start the link task on the
    /// current tokio runtime (which needs its time and I/O drivers enabled).
    /// Stream transports that are not reachable yet are retried in the background.
    pub async fn start(
        cfg: &halo_config::Airframe,
        clock: Arc<dyn Clock>,
    ) -> Result<LinkHandle, LinkError> {
        let tc = task::TaskConfig::from_airframe(cfg)?;
        let udp = transport::Transport::bind_udp(&cfg.link.address).await?;
        let cm = |m: f64| (m * 100.0).clamp(0.0, f64::from(u16::MAX - 1)) as u16;
        let initial = ObstacleMap::unknown(
            cm(cfg.avoidance.min_distance_m),
            cm(cfg.avoidance.max_distance_m),
        );
        let shared = Arc::new(Shared {
            health: SeqLock::new(Health::new(SystemStatus::Boot, "starting")),
            map: SeqLock::new(initial),
            setpoint: SeqLock::new(VelocitySetpoint::default()),
            vehicle: SeqLock::new(VehicleSnapshot::default()),
            counters: Counters::default(),
            connected: AtomicBool::new(false),
            envelope: Envelope::from_config(&cfg.avoidance),
            clock,
            observer: std::sync::OnceLock::new(),
        });
        let (stop, stop_rx) = tokio::sync::watch::channel(false);
        let join = tokio::spawn(task::run(tc, shared.clone(), udp, stop_rx));
        Ok(LinkHandle { shared, stop, join })
    }
}

/// The daemon's side of the link. Dropping it stops the task too.
#[derive(Debug)]
pub struct LinkHandle {
    shared: Arc<Shared>,
    stop: tokio::sync::watch::Sender<bool>,
    join: tokio::task::JoinHandle<()>,
}

impl LinkHandle {
    /// Set the HEARTBEAT `system_status`; a change also goes out as a STATUSTEXT
    /// (rate-limited; `reason` is cut to 50 bytes).
    pub fn set_health(&self, status: SystemStatus, reason: &str) {
        let now = self.shared.health.load();
        let new = Health::new(status, reason);
        if now != new {
            self.shared.health.store(&new);
        }
    }

    /// Latest sector map wins; copied, never allocates.
    pub fn publish_obstacles(&self, map: &ObstacleMap) {
        self.shared.map.store(map);
    }

    /// Offer a velocity setpoint. It is streamed only when offboard avoidance is
    /// enabled and the vehicle is in OFFBOARD/GUIDED. Returns the gate's verdict;
    /// rejected commands are dropped and counted.
    pub fn publish_setpoint(&self, sp: &VelocitySetpoint) -> Result<(), Reject> {
        match gate::check(sp, &self.shared.envelope) {
            Ok(()) => {
                self.shared.setpoint.store(sp);
                Ok(())
            }
            Err(r) => {
                Counters::bump(&self.shared.counters.dropped_by_gate);
                Err(r)
            }
        }
    }

    /// Install the observer of OBSTACLE_DISTANCE sends; false if one is set already.
    pub fn observe_obstacles(&self, observer: Arc<dyn ObstacleObserver>) -> bool {
        self.shared.observer.set(observer).is_ok()
    }

    /// Lock-free copy of what the link knows about the vehicle.
    pub fn vehicle(&self) -> VehicleSnapshot {
        self.shared.vehicle.load()
    }

    pub fn metrics(&self) -> LinkMetrics {
        self.shared.counters.snapshot()
    }

    /// The transport is open (UDP: bound; TCP/serial: connected).
    pub fn is_connected(&self) -> bool {
        self.shared.connected.load(Ordering::Acquire)
    }

    /// Stop the link task; returns within 200 ms.
    pub async fn shutdown(self) {
        let _ = self.stop.send(true);
        let mut join = self.join;
        if tokio::time::timeout(Duration::from_millis(200), &mut join)
            .await
            .is_err()
        {
            join.abort();
        }
    }
}
