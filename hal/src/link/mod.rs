//! The MAVLink 2 link to the autopilot (PX4 or ArduPilot): halo's companion
//! identity (HEARTBEAT, STATUSTEXT, ONBOARD_COMPUTER_STATUS), vehicle-state
//! intake, OBSTACLE_DISTANCE and gated velocity setpoints.
//!
//! The stages talk to the link through [`LinkState`], whose calls never block
//! or allocate. What is sent when is the I/O-free [`schedule::Schedule`]:
//! [`Link::start`] drives it from a tokio task in flight, [`ReplayLink`] on
//! the caller's (virtual) clock in `halo replay --speed max`.

pub mod error;
pub mod frame;
pub mod gate;
pub mod history;
pub mod intake;
pub mod metrics;
pub mod mode;
mod notice;
pub mod outgoing;
pub mod replay;
pub mod schedule;
pub mod seqlock;
pub mod state;
pub mod streams;
pub mod sysinfo;
mod task;
mod transport;
pub mod types;
pub mod vehicle;

pub use error::{ErrorKind, LinkError, TransportError};
pub use gate::{Envelope, Reject};
pub use metrics::LinkMetrics;
pub use mode::Autopilot;
pub use replay::{ReplayLink, ReplayLinkError};
pub use state::LinkState;
pub use types::{ObstacleMap, SystemStatus, VelocitySetpoint, OBSTACLE_BINS, UNKNOWN_CM};
pub use vehicle::{AglSource, Attitude, GlobalPosition, LocalPosition, Stamped, VehicleSnapshot};

use std::sync::Arc;
use std::time::Duration;

/// Sees each new sector map go out: `stamp_ns` is the map's capture time,
/// `latency_ns` the capture→send time, `stale` whether it was already older
/// than `avoidance.stale-after-ms` (sent as all unknown). Called on the link
/// driver: keep it short.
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
        clock: Arc<dyn crate::clock::Clock>,
    ) -> Result<LinkHandle, LinkError> {
        Self::start_shared(cfg, LinkState::new(cfg, clock)).await
    }

    /// [`Self::start`], sharing `state` with the stages that made it.
    pub async fn start_shared(
        cfg: &halo_config::Airframe,
        state: Arc<LinkState>,
    ) -> Result<LinkHandle, LinkError> {
        let tc = task::TaskConfig::from_airframe(cfg)?;
        let udp = transport::Transport::bind_udp(&cfg.link.address).await?;
        let (stop, stop_rx) = tokio::sync::watch::channel(false);
        let join = tokio::spawn(task::run(tc, Arc::clone(&state), udp, stop_rx));
        Ok(LinkHandle { state, stop, join })
    }
}

/// The running link task. Dropping it stops the task too.
#[derive(Debug)]
pub struct LinkHandle {
    state: Arc<LinkState>,
    stop: tokio::sync::watch::Sender<bool>,
    join: tokio::task::JoinHandle<()>,
}

impl std::ops::Deref for LinkHandle {
    type Target = LinkState;
    fn deref(&self) -> &LinkState {
        &self.state
    }
}

impl LinkHandle {
    /// The state the stages share with this task.
    pub fn state(&self) -> &Arc<LinkState> {
        &self.state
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
