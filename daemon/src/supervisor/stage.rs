//! What a stage is to the supervisor: a factory, a thread, and a heartbeat.

use halo_hal::clock::Clock;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// Per-frame work running on its own thread until told to stop.
pub trait Stage: Send {
    /// Run until [`StageContext::should_stop`]; call [`StageContext::beat`] at
    /// least every few hundred ms (also while waiting for input). Return
    /// `Ok(())` when the stage has finished its work for good (e.g. a
    /// recording ended), `Err` to be restarted with backoff.
    fn run(&mut self, ctx: &StageContext) -> Result<(), StageError>;
}

/// Why a stage stopped: the supervisor reacts to the kind, logs the message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{kind:?}: {message}")]
pub struct StageError {
    pub kind: StageErrorKind,
    pub message: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum StageErrorKind {
    /// A device (camera, link) failed or vanished.
    Device,
    /// An upstream channel closed or produced bad data.
    Input,
    /// The stage could not be built (bad model, missing file).
    Setup,
    /// The stage panicked.
    Panicked,
    Other,
}

impl StageError {
    pub fn new(kind: StageErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            message: message.into(),
        }
    }
}

/// Builds a fresh stage for each (re)start, so a restart drops broken state.
pub type StageFactory = Box<dyn FnMut() -> Result<Box<dyn Stage>, StageError> + Send>;

/// A named stage the supervisor runs.
pub struct StageSpec {
    pub name: &'static str,
    pub factory: StageFactory,
}

impl std::fmt::Debug for StageSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StageSpec")
            .field("name", &self.name)
            .finish()
    }
}

/// Shared between a stage thread and the supervisor.
#[derive(Debug, Default)]
pub(crate) struct Shared {
    pub(crate) last_beat_ns: AtomicU64,
    pub(crate) beats: AtomicU64,
    pub(crate) ready: AtomicBool,
    pub(crate) stop: AtomicBool,
}

/// The stage's view of the supervisor.
#[derive(Debug, Clone)]
pub struct StageContext {
    name: &'static str,
    clock: Arc<dyn Clock>,
    shared: Arc<Shared>,
}

impl StageContext {
    pub(crate) fn new(name: &'static str, clock: Arc<dyn Clock>, shared: Arc<Shared>) -> Self {
        Self {
            name,
            clock,
            shared,
        }
    }

    pub fn name(&self) -> &'static str {
        self.name
    }

    /// "I am alive": the watchdog is fed only while every stage beats.
    pub fn beat(&self) {
        self.shared
            .last_beat_ns
            .store(self.clock.now_ns(), Ordering::Release);
        self.shared.beats.fetch_add(1, Ordering::Relaxed);
    }

    /// The stage's device or input is up (gates systemd READY).
    pub fn set_ready(&self) {
        self.shared.ready.store(true, Ordering::Release);
        self.beat();
    }

    pub fn should_stop(&self) -> bool {
        self.shared.stop.load(Ordering::Acquire)
    }

    pub fn clock(&self) -> &Arc<dyn Clock> {
        &self.clock
    }
}
