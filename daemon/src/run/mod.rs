//! The daemon's lifecycle: build the pipeline from a validated config, run it
//! under the supervisor, keep systemd informed, reload on request, and stop
//! cleanly within a second.

use crate::health::{self, Health};
use crate::notify::Notifier;
use crate::shutdown::Shutdown;
use crate::supervisor::{Event, StageSpec, Supervisor, SupervisorConfig};
use halo_config::{Airframe, ConfigErrors};
use halo_hal::clock::Clock;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{mpsc, watch};

/// How long stage threads get to finish after shutdown (the whole stop must
/// fit in the 1 s the CONTRACT promises).
const STOP_DEADLINE: Duration = Duration::from_millis(700);
/// Supervisor poll period.
const TICK: Duration = Duration::from_millis(20);

/// Everything the daemon gets from outside: clock, service manager, the
/// pipeline to run, and where reloads come from. Tests inject their own.
pub struct Platform {
    pub clock: Arc<dyn Clock>,
    pub notifier: Notifier,
    /// systemd's `WATCHDOG_USEC`, if it asked for pings.
    pub watchdog: Option<Duration>,
    pub pipeline: Box<dyn Pipeline>,
    pub reload: Option<Reload>,
}

impl std::fmt::Debug for Platform {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Platform")
            .field("watchdog", &self.watchdog)
            .finish_non_exhaustive()
    }
}

/// SIGHUP → `requests`; `load` re-reads and validates the airframe file.
pub struct Reload {
    pub requests: mpsc::UnboundedReceiver<()>,
    pub load: Box<dyn Fn() -> Result<Airframe, ConfigErrors> + Send>,
}

impl std::fmt::Debug for Reload {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reload").finish_non_exhaustive()
    }
}

/// What the stages share with the lifecycle.
#[derive(Debug, Clone)]
pub struct Bus {
    /// The current health, for the link's HEARTBEAT and STATUSTEXT.
    pub health: watch::Receiver<Health>,
}

/// A boxed future, so [`Pipeline`] stays object-safe.
pub type BoxFuture<'a, T> = std::pin::Pin<Box<dyn std::future::Future<Output = T> + Send + 'a>>;

/// Builds the stages for a config: at start and on every reload. Async parts
/// (the MAVLink link) start in `start` and end in `stop`.
pub trait Pipeline: Send {
    fn start<'a>(
        &'a mut self,
        cfg: &'a Airframe,
        bus: &'a Bus,
    ) -> BoxFuture<'a, Result<Vec<StageSpec>, RunError>>;
    /// Called after the stage threads have stopped.
    fn stop(&mut self) -> BoxFuture<'_, ()> {
        Box::pin(async {})
    }
    /// Extra `STATUS=` text (fps and the like).
    fn status(&self) -> String {
        String::new()
    }
    /// A pipeline-level problem (stale frame sets, a lost camera) that the
    /// stage heartbeats cannot show.
    fn health(&self) -> Option<Health> {
        None
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The config was valid but something it names cannot be used (exit 78).
    #[error("configuration cannot be used: {0}")]
    Config(String),
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// Run the daemon until `shutdown` fires.
pub async fn run(
    cfg: Airframe,
    mut platform: Platform,
    mut shutdown: Shutdown,
) -> Result<(), RunError> {
    let (health_tx, health_rx) = watch::channel(Health::boot());
    let bus = Bus { health: health_rx };
    let mut cfg = cfg;
    let mut sup = start(&cfg, &mut platform, &bus).await?;
    let mut life = Lifecycle::new(&cfg, platform.watchdog);
    let mut tick = tokio::time::interval(TICK);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        let reload_req = async {
            match platform.reload.as_mut() {
                Some(r) => r.requests.recv().await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            _ = shutdown.wait() => break,
            Some(()) = reload_req => {
                if let Some(new_cfg) = try_reload(&platform) {
                    send(&platform.notifier, "RELOADING=1");
                    stop(sup, &mut platform).await;
                    cfg = new_cfg;
                    sup = start(&cfg, &mut platform, &bus).await?;
                    life = Lifecycle::new(&cfg, platform.watchdog);
                    tracing::info!(airframe = %cfg.vehicle.name, "configuration reloaded, stages restarted");
                }
            }
            _ = tick.tick() => {
                let events = sup.poll();
                log_events(&events);
                life.step(&sup, &platform, &health_tx);
            }
        }
    }
    send(&platform.notifier, "STOPPING=1");
    tracing::info!("stopping");
    stop(sup, &mut platform).await;
    Ok(())
}

async fn start(cfg: &Airframe, platform: &mut Platform, bus: &Bus) -> Result<Supervisor, RunError> {
    let stages = platform.pipeline.start(cfg, bus).await?;
    if stages.is_empty() {
        tracing::warn!("this build has no pipeline stages yet: nothing is captured or sent");
    }
    let mut sup = Supervisor::new(
        stages,
        Arc::clone(&platform.clock),
        SupervisorConfig::from(&cfg.supervisor),
    );
    log_events(&sup.poll());
    Ok(sup)
}

async fn stop(mut sup: Supervisor, platform: &mut Platform) {
    let stuck = tokio::task::spawn_blocking(move || sup.stop(STOP_DEADLINE))
        .await
        .unwrap_or_default();
    for s in stuck {
        tracing::error!(
            stage = s,
            "stage did not stop in time; abandoning its thread"
        );
    }
    platform.pipeline.stop().await;
}

fn try_reload(platform: &Platform) -> Option<Airframe> {
    let r = platform.reload.as_ref()?;
    match (r.load)() {
        Ok(cfg) => Some(cfg),
        Err(errors) => {
            for e in &errors.0 {
                tracing::error!(error = %e, "reload rejected; keeping the running configuration");
            }
            send(
                &platform.notifier,
                "STATUS=reload rejected: invalid configuration",
            );
            None
        }
    }
}

/// READY, STATUS= and WATCHDOG= bookkeeping, one step per tick.
struct Lifecycle {
    ready_sent: bool,
    been_ready: bool,
    status_every: Duration,
    last_status: Option<tokio::time::Instant>,
    watchdog_every: Option<Duration>,
    last_ping: Option<tokio::time::Instant>,
}

impl Lifecycle {
    fn new(cfg: &Airframe, watchdog: Option<Duration>) -> Self {
        Self {
            ready_sent: false,
            been_ready: false,
            status_every: Duration::from_millis(cfg.supervisor.status_interval_ms.into()),
            last_status: None,
            // Ping at half the period systemd asked for.
            watchdog_every: watchdog.map(|w| w / 2),
            last_ping: None,
        }
    }

    fn step(&mut self, sup: &Supervisor, platform: &Platform, health_tx: &watch::Sender<Health>) {
        let now = tokio::time::Instant::now();
        let l = sup.liveness();
        if l.all_ready && l.all_alive {
            self.been_ready = true;
            if !self.ready_sent {
                send(&platform.notifier, "READY=1");
                self.ready_sent = true;
                tracing::info!(stages = l.stages, "ready");
            }
        }
        let mut h = health::from_liveness(&l, self.been_ready);
        if let Some(p) = platform.pipeline.health() {
            if self.been_ready && p.status == crate::health::Status::Critical {
                h = if h.status == crate::health::Status::Critical {
                    Health {
                        status: h.status,
                        reason: format!("{}; {}", h.reason, p.reason),
                    }
                } else {
                    p
                };
            }
        }
        health_tx.send_if_modified(|cur| {
            if *cur == h {
                return false;
            }
            tracing::warn!(status = %h.status, reason = %h.reason, "health changed");
            *cur = h.clone();
            true
        });
        if self
            .last_status
            .is_none_or(|t| now - t >= self.status_every)
        {
            self.last_status = Some(now);
            let extra = platform.pipeline.status();
            let text = format!("{} {}", h.status, h.reason);
            let text = if extra.is_empty() {
                text
            } else {
                format!("{text}; {extra}")
            };
            send(&platform.notifier, &format!("STATUS={text}"));
        }
        // A hung stage stops the pings, so systemd restarts the service.
        if let Some(every) = self.watchdog_every {
            if l.all_alive && self.last_ping.is_none_or(|t| now - t >= every) {
                self.last_ping = Some(now);
                send(&platform.notifier, "WATCHDOG=1");
            }
        }
    }
}

fn send(n: &Notifier, msg: &str) {
    if let Err(e) = n.send(msg) {
        tracing::debug!(error = %e, msg, "notify message not delivered");
    }
}

fn log_events(events: &[Event]) {
    for e in events {
        match e {
            Event::Started { stage, attempt: 0 } => tracing::info!(stage, "stage started"),
            Event::Started { stage, attempt } => {
                tracing::warn!(stage, attempt, "stage restarted")
            }
            Event::Failed {
                stage,
                error,
                restart_in,
            } => {
                tracing::error!(stage, %error, restart_in_ms = restart_in.as_millis() as u64, "stage failed")
            }
            Event::Finished { stage } => tracing::info!(stage, "stage finished"),
            Event::Stalled { stage, silent_for } => {
                tracing::error!(
                    stage,
                    silent_ms = silent_for.as_millis() as u64,
                    "stage stalled"
                )
            }
            Event::Recovered { stage } => tracing::info!(stage, "stage recovered"),
        }
    }
}

#[cfg(test)]
mod tests;
