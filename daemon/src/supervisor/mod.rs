//! Runs stages on threads, watches their heartbeats, restarts the ones that
//! fail with capped exponential backoff, and reports every change.

mod stage;

pub use stage::{Stage, StageContext, StageError, StageErrorKind, StageFactory, StageSpec};

use halo_hal::clock::Clock;
use stage::Shared;
use std::panic::AssertUnwindSafe;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Supervisor timing, from `[supervisor]` of the airframe file.
#[derive(Debug, Clone, Copy)]
pub struct SupervisorConfig {
    pub backoff_min: Duration,
    pub backoff_max: Duration,
    pub stall_after: Duration,
}

impl From<&halo_config::Supervisor> for SupervisorConfig {
    fn from(s: &halo_config::Supervisor) -> Self {
        Self {
            backoff_min: Duration::from_millis(s.restart_backoff_min_ms.into()),
            backoff_max: Duration::from_millis(s.restart_backoff_max_ms.into()),
            stall_after: Duration::from_millis(s.stage_stall_ms.into()),
        }
    }
}

/// Something the daemon must log and may report to the autopilot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    Started {
        stage: &'static str,
        attempt: u32,
    },
    Failed {
        stage: &'static str,
        error: StageError,
        restart_in: Duration,
    },
    Finished {
        stage: &'static str,
    },
    Stalled {
        stage: &'static str,
        silent_for: Duration,
    },
    Recovered {
        stage: &'static str,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SlotState {
    Running,
    Backoff { until_ns: u64 },
    Finished,
}

struct Slot {
    spec: StageSpec,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<Result<(), StageError>>>,
    state: SlotState,
    failures: u32,
    started_ns: u64,
    stalled: bool,
}

impl Slot {
    /// Schedule a restart after the next backoff step and report why.
    fn fail(&mut self, cfg: &SupervisorConfig, now: u64, error: StageError) -> Event {
        let restart_in = backoff(cfg, self.failures);
        self.failures = self.failures.saturating_add(1);
        self.state = SlotState::Backoff {
            until_ns: now.saturating_add(dur_ns(restart_in)),
        };
        Event::Failed {
            stage: self.spec.name,
            error,
            restart_in,
        }
    }
}

/// Liveness of all stages at one instant.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Liveness {
    /// Every stage that should run is running and has beaten recently.
    pub all_alive: bool,
    /// Every running stage has reported ready.
    pub all_ready: bool,
    /// Stages that are stalled, failed or waiting to restart.
    pub unhealthy: Vec<&'static str>,
    pub stages: usize,
}

pub struct Supervisor {
    slots: Vec<Slot>,
    clock: Arc<dyn Clock>,
    cfg: SupervisorConfig,
}

impl std::fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<_> = self.slots.iter().map(|s| s.spec.name).collect();
        f.debug_struct("Supervisor")
            .field("stages", &names)
            .finish()
    }
}

/// A run of healthy operation this long forgives earlier failures.
const BACKOFF_RESET: Duration = Duration::from_secs(10);

impl Supervisor {
    pub fn new(specs: Vec<StageSpec>, clock: Arc<dyn Clock>, cfg: SupervisorConfig) -> Self {
        let slots = specs
            .into_iter()
            .map(|spec| Slot {
                spec,
                shared: Arc::new(Shared::default()),
                thread: None,
                state: SlotState::Backoff { until_ns: 0 },
                failures: 0,
                started_ns: 0,
                stalled: false,
            })
            .collect();
        Self { slots, clock, cfg }
    }

    pub fn stage_names(&self) -> Vec<&'static str> {
        self.slots.iter().map(|s| s.spec.name).collect()
    }

    /// Start due stages, reap finished ones, detect stalls. Call periodically.
    pub fn poll(&mut self) -> Vec<Event> {
        let now = self.clock.now_ns();
        let mut events = Vec::new();
        for i in 0..self.slots.len() {
            self.reap(i, now, &mut events);
            self.start_if_due(i, now, &mut events);
            self.check_stall(i, now, &mut events);
        }
        events
    }

    fn reap(&mut self, i: usize, now: u64, events: &mut Vec<Event>) {
        let slot = &mut self.slots[i];
        if !slot.thread.as_ref().is_some_and(JoinHandle::is_finished) {
            return;
        }
        let Some(handle) = slot.thread.take() else {
            return;
        };
        let result = handle.join().unwrap_or_else(|_| {
            Err(StageError::new(
                StageErrorKind::Panicked,
                "stage thread panicked",
            ))
        });
        match result {
            Ok(()) => {
                slot.state = SlotState::Finished;
                events.push(Event::Finished {
                    stage: slot.spec.name,
                });
            }
            Err(error) => {
                if now.saturating_sub(slot.started_ns) > dur_ns(BACKOFF_RESET) {
                    slot.failures = 0;
                }
                events.push(slot.fail(&self.cfg, now, error));
            }
        }
    }

    fn start_if_due(&mut self, i: usize, now: u64, events: &mut Vec<Event>) {
        let slot = &mut self.slots[i];
        let SlotState::Backoff { until_ns } = slot.state else {
            return;
        };
        if now < until_ns {
            return;
        }
        let shared = Arc::new(Shared::default());
        shared.last_beat_ns.store(now, Ordering::Release);
        slot.shared = Arc::clone(&shared);
        slot.started_ns = now;
        slot.stalled = false;
        let ctx = StageContext::new(slot.spec.name, Arc::clone(&self.clock), shared);
        match (slot.spec.factory)() {
            Err(error) => events.push(slot.fail(&self.cfg, now, error)),
            Ok(mut stage) => {
                let spawned = std::thread::Builder::new()
                    .name(format!("halo-{}", slot.spec.name))
                    .spawn(move || {
                        std::panic::catch_unwind(AssertUnwindSafe(|| stage.run(&ctx)))
                            .unwrap_or_else(|p| Err(panic_error(p.as_ref())))
                    });
                match spawned {
                    Ok(h) => {
                        slot.thread = Some(h);
                        slot.state = SlotState::Running;
                        events.push(Event::Started {
                            stage: slot.spec.name,
                            attempt: slot.failures,
                        });
                    }
                    Err(e) => events.push(slot.fail(
                        &self.cfg,
                        now,
                        StageError::new(StageErrorKind::Other, e.to_string()),
                    )),
                }
            }
        }
    }

    fn check_stall(&mut self, i: usize, now: u64, events: &mut Vec<Event>) {
        let stall_ns = dur_ns(self.cfg.stall_after);
        let slot = &mut self.slots[i];
        if slot.state != SlotState::Running {
            return;
        }
        let silent = now.saturating_sub(slot.shared.last_beat_ns.load(Ordering::Acquire));
        if silent > stall_ns && !slot.stalled {
            slot.stalled = true;
            events.push(Event::Stalled {
                stage: slot.spec.name,
                silent_for: Duration::from_nanos(silent),
            });
        } else if silent <= stall_ns && slot.stalled {
            slot.stalled = false;
            events.push(Event::Recovered {
                stage: slot.spec.name,
            });
        }
    }

    pub fn liveness(&self) -> Liveness {
        let mut l = Liveness {
            all_alive: true,
            all_ready: true,
            unhealthy: Vec::new(),
            stages: self.slots.len(),
        };
        for s in &self.slots {
            match s.state {
                SlotState::Finished => {}
                SlotState::Backoff { .. } => {
                    l.all_alive = false;
                    l.all_ready = false;
                    l.unhealthy.push(s.spec.name);
                }
                SlotState::Running => {
                    if s.stalled {
                        l.all_alive = false;
                        l.unhealthy.push(s.spec.name);
                    }
                    if !s.shared.ready.load(Ordering::Acquire) {
                        l.all_ready = false;
                    }
                }
            }
        }
        l
    }

    /// Ask every stage to stop and wait for them until `deadline`. Returns the
    /// names of stages that did not stop in time (their threads are left to
    /// die with the process).
    pub fn stop(&mut self, deadline: Duration) -> Vec<&'static str> {
        for s in &self.slots {
            s.shared.stop.store(true, Ordering::Release);
        }
        let until = std::time::Instant::now() + deadline;
        loop {
            let pending = self
                .slots
                .iter()
                .filter(|s| s.thread.as_ref().is_some_and(|h| !h.is_finished()))
                .count();
            if pending == 0 || std::time::Instant::now() >= until {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let mut stuck = Vec::new();
        for s in &mut self.slots {
            match s.thread.take() {
                Some(h) if h.is_finished() => {
                    let _ = h.join();
                }
                Some(_) => stuck.push(s.spec.name),
                None => {}
            }
            s.state = SlotState::Finished;
        }
        stuck
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        for s in &self.slots {
            s.shared.stop.store(true, Ordering::Release);
        }
    }
}

fn dur_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// min · 2^failures, capped at max.
fn backoff(cfg: &SupervisorConfig, failures: u32) -> Duration {
    let factor = 1u32.checked_shl(failures.min(20)).unwrap_or(u32::MAX);
    cfg.backoff_min
        .checked_mul(factor)
        .unwrap_or(cfg.backoff_max)
        .min(cfg.backoff_max)
}

fn panic_error(p: &(dyn std::any::Any + Send)) -> StageError {
    let msg = p
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "panic".into());
    StageError::new(StageErrorKind::Panicked, msg)
}

#[cfg(test)]
mod tests;
