//! The daemon's clocks, in nanoseconds. Stages take time only from a [`Clock`]
//! and wait only through it, so one stage graph runs in flight (the kernel's
//! monotonic clock), in real-time replay (optionally faster or slower), and in
//! virtual time (a [`SimClock`] that the replay moves from event to event).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// Monotonic time source in nanoseconds.
pub trait Clock: Send + Sync + std::fmt::Debug {
    fn now_ns(&self) -> u64;

    /// Waits until the clock reads `until_ns`, or at most `max` of real time.
    /// A clock that only moves when told to (virtual time) never waits.
    fn wait_until(&self, until_ns: u64, max: Duration);
}

/// `CLOCK_MONOTONIC`: time since boot, the clock V4L2 kernel timestamps use
/// and what MAVLink's `time_usec` "since boot" means.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }

    fn wait_until(&self, until_ns: u64, max: Duration) {
        let left = Duration::from_nanos(until_ns.saturating_sub(monotonic_ns()));
        std::thread::sleep(left.min(max));
    }
}

/// Wall-clock Unix time in nanoseconds (0 before 1970): what messages that
/// leave the process are stamped with (the live view, the swarm). Stages
/// never take it: their time is a [`Clock`]'s.
pub fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// [`unix_ns`] in seconds.
pub fn unix_s() -> f64 {
    unix_ns() as f64 * 1e-9
}

/// Nanoseconds of `CLOCK_MONOTONIC` (since boot).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        // Never happens on Linux; fall back to a process-local monotonic count.
        static ANCHOR: OnceLock<Instant> = OnceLock::new();
        let anchor = *ANCHOR.get_or_init(Instant::now);
        return u64::try_from(anchor.elapsed().as_nanos()).unwrap_or(u64::MAX);
    }
    let s = u64::try_from(ts.tv_sec).unwrap_or(0);
    let ns = u64::try_from(ts.tv_nsec).unwrap_or(0);
    s.saturating_mul(1_000_000_000).saturating_add(ns)
}

/// The monotonic clock run `speed` times as fast (`halo replay --speed F`):
/// recordings replay at that rate, and every timeout and stream period of
/// the pipeline scales with them.
#[derive(Debug, Clone, Copy)]
pub struct ScaledClock {
    origin_ns: u64,
    speed: f64,
}

impl ScaledClock {
    /// `speed` ≤ 0 or not finite is taken as 1. Reads the monotonic time now.
    pub fn new(speed: f64) -> Self {
        Self {
            origin_ns: monotonic_ns(),
            speed: if speed.is_finite() && speed > 0.0 {
                speed
            } else {
                1.0
            },
        }
    }

    pub fn speed(&self) -> f64 {
        self.speed
    }
}

impl Clock for ScaledClock {
    fn now_ns(&self) -> u64 {
        let dt = monotonic_ns().saturating_sub(self.origin_ns) as f64 * self.speed;
        self.origin_ns.saturating_add(dt as u64)
    }

    fn wait_until(&self, until_ns: u64, max: Duration) {
        let left = until_ns.saturating_sub(self.now_ns()) as f64 / self.speed;
        std::thread::sleep(Duration::from_nanos(left as u64).min(max));
    }
}

/// Virtual time: moves only when told to (`halo replay --speed max`, tests).
#[derive(Debug, Clone, Default)]
pub struct SimClock(Arc<AtomicU64>);

impl SimClock {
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

impl Clock for SimClock {
    fn now_ns(&self) -> u64 {
        self.0.load(Ordering::Acquire)
    }

    /// Virtual time does not pass while a thread waits; whoever drives the
    /// clock moves it. A short real pause keeps a polling caller from spinning.
    fn wait_until(&self, _until_ns: u64, max: Duration) {
        std::thread::sleep(max.min(Duration::from_millis(1)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_is_time_since_boot_and_never_goes_back() {
        let c = MonotonicClock;
        let a = c.now_ns();
        let b = c.now_ns();
        assert!(b >= a);
        // Since boot, not since this process started.
        let uptime: f64 = std::fs::read_to_string("/proc/uptime")
            .unwrap()
            .split_whitespace()
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(
            (a as f64 * 1e-9 - uptime).abs() < 2.0,
            "{a} ns vs {uptime} s"
        );
    }

    #[test]
    fn sim_moves_only_when_told() {
        let c = SimClock::new(5);
        assert_eq!(c.now_ns(), 5);
        c.advance_ns(10);
        assert_eq!(c.now_ns(), 15);
        let shared = c.clone();
        shared.set_ns(100);
        assert_eq!(c.now_ns(), 100);
        c.wait_until(1_000_000_000, Duration::from_secs(5));
        assert_eq!(c.now_ns(), 100);
    }

    #[test]
    fn scaled_clock_runs_at_speed() {
        let c = ScaledClock::new(4.0);
        let t0 = Instant::now();
        let start = c.now_ns();
        c.wait_until(start + 200_000_000, Duration::from_secs(5));
        let wall = t0.elapsed();
        assert!(c.now_ns() >= start + 200_000_000);
        // 200 ms of clock at 4x is 50 ms of wall time (generous upper bound).
        assert!(wall >= Duration::from_millis(45), "{wall:?}");
        assert!(wall < Duration::from_secs(2), "{wall:?}");
        assert!((ScaledClock::new(f64::NAN).speed() - 1.0).abs() < f64::EPSILON);
    }
}
