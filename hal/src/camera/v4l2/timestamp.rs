//! Kernel buffer timestamps → the daemon's monotonic clock.
//!
//! V4L2 stamps buffers with `CLOCK_MONOTONIC` when the flag says so; the
//! daemon's clock counts from its own origin, so the two differ by a fixed
//! offset, measured once per stream.

use crate::clock::Clock;

/// `clock_gettime(CLOCK_MONOTONIC)` in nanoseconds.
pub fn kernel_monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    timeval_ns(ts.tv_sec, ts.tv_nsec / 1000) + (ts.tv_nsec % 1000) as u64
}

/// Seconds + microseconds → nanoseconds (negative parts clamp to 0).
pub fn timeval_ns(sec: i64, usec: i64) -> u64 {
    let s = u64::try_from(sec).unwrap_or(0);
    let us = u64::try_from(usec).unwrap_or(0);
    s.saturating_mul(1_000_000_000)
        .saturating_add(us.saturating_mul(1000))
}

/// `kernel − daemon` clock offset, from a kernel reading taken between two
/// daemon readings (the midpoint halves the sampling error).
pub fn offset_from(daemon_before: u64, kernel: u64, daemon_after: u64) -> i64 {
    let mid = daemon_before / 2 + daemon_after / 2 + (daemon_before % 2 + daemon_after % 2) / 2;
    (i128::from(kernel) - i128::from(mid)).clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64
}

/// Measures the offset against `clock` now.
pub fn measure_offset(clock: &dyn Clock) -> i64 {
    let a = clock.now_ns();
    let k = kernel_monotonic_ns();
    let b = clock.now_ns();
    offset_from(a, k, b)
}

/// Frames stamped earlier than this before their dequeue are not trusted.
const MAX_AGE_NS: u64 = 1_000_000_000;

/// Capture time of a buffer on the daemon clock. Uses the kernel stamp when
/// it is monotonic and plausible (not after the dequeue, not older than a
/// second); otherwise the dequeue time.
pub fn frame_time(monotonic_flag: bool, kernel_ns: u64, offset: i64, dequeued_ns: u64) -> u64 {
    if !monotonic_flag || kernel_ns == 0 {
        return dequeued_ns;
    }
    let t = i128::from(kernel_ns) - i128::from(offset);
    match u64::try_from(t) {
        Ok(t) if t <= dequeued_ns && dequeued_ns - t <= MAX_AGE_NS => t,
        _ => dequeued_ns,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::MonotonicClock;

    #[test]
    fn timeval_conversion() {
        assert_eq!(timeval_ns(2, 500_000), 2_500_000_000);
        assert_eq!(timeval_ns(-1, 5), 5_000);
    }

    #[test]
    fn offset_uses_the_midpoint() {
        assert_eq!(offset_from(1000, 51_000, 1002), 50_000 - 1);
        assert_eq!(offset_from(7, 3, 9), 3 - 8);
    }

    #[test]
    fn kernel_stamps_map_onto_the_daemon_clock() {
        let offset = 5_000_000_000i64; // kernel clock is 5 s ahead
                                       // Captured 10 ms before a dequeue at daemon time 2 s.
        let kernel = 2_000_000_000u64 - 10_000_000 + 5_000_000_000;
        assert_eq!(
            frame_time(true, kernel, offset, 2_000_000_000),
            1_990_000_000
        );
    }

    #[test]
    fn implausible_or_non_monotonic_stamps_fall_back() {
        let deq = 2_000_000_000;
        // Not CLOCK_MONOTONIC (e.g. TIMESTAMP_COPY from a mem2mem device).
        assert_eq!(frame_time(false, 123, 0, deq), deq);
        // In the future.
        assert_eq!(frame_time(true, deq + 1, 0, deq), deq);
        // Too old.
        assert_eq!(frame_time(true, deq - 2 * MAX_AGE_NS, 0, deq), deq);
        assert_eq!(frame_time(true, 0, 0, deq), deq);
    }

    #[test]
    fn real_clocks_agree() {
        // The daemon clock and CLOCK_MONOTONIC run at the same rate: an
        // offset measured twice barely moves.
        let c = MonotonicClock;
        let a = measure_offset(&c);
        std::thread::sleep(std::time::Duration::from_millis(20));
        let b = measure_offset(&c);
        assert!((a - b).abs() < 2_000_000, "{a} vs {b}");
        let now = kernel_monotonic_ns();
        let t = frame_time(true, now, a, c.now_ns());
        assert!(c.now_ns() - t < 50_000_000);
    }
}
