//! The daemon's clock: monotonic nanoseconds since an arbitrary origin.
//! Stages take time from a [`Clock`] so replay and tests can drive it.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Monotonic time source in nanoseconds.
pub trait Clock: Send + Sync + std::fmt::Debug {
    fn now_ns(&self) -> u64;
}

/// `CLOCK_MONOTONIC`, the clock V4L2 kernel timestamps use.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }
}

/// Nanoseconds of `CLOCK_MONOTONIC` (via `Instant`, which is that clock on Linux).
pub fn monotonic_ns() -> u64 {
    // Instant has no public epoch; anchor once and add elapsed.
    static ANCHOR: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    let anchor = *ANCHOR.get_or_init(Instant::now);
    u64::try_from(anchor.elapsed().as_nanos()).unwrap_or(u64::MAX)
}

/// A clock that moves only when told to: for replay at `--speed max` and tests.
#[derive(Debug, Clone, Default)]
pub struct MockClock(Arc<AtomicU64>);

impl MockClock {
    pub fn new(start_ns: u64) -> Self {
        Self(Arc::new(AtomicU64::new(start_ns)))
    }
    pub fn set_ns(&self, ns: u64) {
        self.0.store(ns, Ordering::Release);
    }
    pub fn advance_ns(&self, d: u64) {
        self.0.fetch_add(d, Ordering::AcqRel);
    }
}

impl Clock for MockClock {
    fn now_ns(&self) -> u64 {
        self.0.load(Ordering::Acquire)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_never_goes_back() {
        let c = MonotonicClock;
        let a = c.now_ns();
        let b = c.now_ns();
        assert!(b >= a);
    }

    #[test]
    fn mock_moves_only_when_told() {
        let c = MockClock::new(5);
        assert_eq!(c.now_ns(), 5);
        c.advance_ns(10);
        assert_eq!(c.now_ns(), 15);
        let shared = c.clone();
        shared.set_ns(100);
        assert_eq!(c.now_ns(), 100);
    }
}
