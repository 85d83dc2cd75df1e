//! Capture-time pacing for the taps hanging off perception (the live view,
//! the swarm): a frame set is due once a period after the last one taken,
//! counted from the last due time while the stamps run steadily, so the
//! rate holds without drift; after a gap it restarts from the new stamp.
//! Atomics: the perception thread reads and writes it without a lock.

use std::sync::atomic::{AtomicU64, Ordering};

#[derive(Debug)]
pub struct Due {
    period_ns: u64,
    next_ns: AtomicU64,
}

impl Due {
    /// Due `hz` times a second (at least once in 100 s).
    pub fn new(hz: f64) -> Self {
        Self {
            period_ns: (1e9 / hz.max(0.01)) as u64,
            next_ns: AtomicU64::new(0),
        }
    }

    /// Whether a frame set captured at `stamp` is due (the first always is).
    pub fn is_due(&self, stamp: u64) -> bool {
        stamp >= self.next_ns.load(Ordering::Relaxed)
    }

    /// The frame set captured at `stamp` was taken.
    pub fn taken(&self, stamp: u64) {
        let next = self.next_ns.load(Ordering::Relaxed);
        let from = if stamp.saturating_sub(next) < self.period_ns {
            next
        } else {
            stamp
        };
        self.next_ns
            .store(from.saturating_add(self.period_ns), Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::Due;

    #[test]
    fn a_steady_stream_keeps_the_rate_and_a_gap_restarts_it() {
        let d = Due::new(2.0); // every 0.5 s
        let ms = 1_000_000;
        let mut taken = Vec::new();
        for t in (0..3000).step_by(100).map(|t| t * ms) {
            if d.is_due(t) {
                d.taken(t);
                taken.push(t / ms);
            }
        }
        assert_eq!(taken, vec![0, 500, 1000, 1500, 2000, 2500]);
        // After a 10 s gap: due at once, then every 0.5 s from there.
        assert!(d.is_due(12_345 * ms));
        d.taken(12_345 * ms);
        assert!(!d.is_due(12_800 * ms));
        assert!(d.is_due(12_845 * ms));
    }
}
