//! Latency tracing: every frame set carries its capture timestamp through the
//! stages; the perception stage records the per-stage times of each frame set
//! and the link records capture→OBSTACLE_DISTANCE send. Everything is
//! preallocated: recording takes a mutex and writes into fixed storage.

mod stages;

pub use stages::{bounding_stage, HistogramError, Stage, StageHistograms, Summary};

use std::sync::{Mutex, MutexGuard, PoisonError};

/// Times of one frame set, clock ns (the pipeline's monotonic clock).
#[derive(Debug, Clone, Copy, Default)]
pub struct FrameTimes {
    /// Capture time of the frame set (newest camera frame).
    pub stamp_ns: u64,
    /// The stitcher had the whole set.
    pub assembled_ns: u64,
    /// The panorama was ready.
    pub stitched_ns: u64,
    pub detect_ns: u64,
    pub avoid_ns: u64,
}

/// One point of the latency-over-time series, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// Capture time relative to the first traced frame set.
    pub t_ms: f64,
    pub stamp_ns: u64,
    pub capture_ms: f64,
    pub stitch_ms: f64,
    pub detect_ms: f64,
    pub avoid_ms: f64,
    /// Capture→send; NaN until (or unless) the link sends this frame set.
    pub e2e_ms: f64,
}

#[derive(Debug)]
struct Inner {
    total: StageHistograms,
    /// Since the last periodic log line.
    interval: StageHistograms,
    /// Fixed capacity; full means later frame sets are not kept in the series.
    series: Vec<Sample>,
    first_stamp_ns: Option<u64>,
    /// Maps that were already stale at their first send.
    stale_sends: u64,
}

/// Shared by the perception stage, the link observer and the reporters.
#[derive(Debug)]
pub struct Tracer {
    inner: Mutex<Inner>,
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

impl Tracer {
    /// `series_capacity` frame sets are kept for plotting (0: none).
    pub fn new(series_capacity: usize) -> Result<Self, HistogramError> {
        Ok(Self {
            inner: Mutex::new(Inner {
                total: StageHistograms::new()?,
                interval: StageHistograms::new()?,
                series: Vec::with_capacity(series_capacity),
                first_stamp_ns: None,
                stale_sends: 0,
            }),
        })
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // Plain numbers behind the lock: still valid after a panicking holder.
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// One processed frame set (perception stage).
    pub fn frame(&self, t: &FrameTimes) {
        let capture = t.assembled_ns.saturating_sub(t.stamp_ns);
        let stitch = t.stitched_ns.saturating_sub(t.assembled_ns);
        let mut guard = self.lock();
        let g = &mut *guard;
        for h in [&mut g.total, &mut g.interval] {
            h.record_ns(Stage::Capture, capture);
            h.record_ns(Stage::Stitch, stitch);
            h.record_ns(Stage::Detect, t.detect_ns);
            h.record_ns(Stage::Avoid, t.avoid_ns);
        }
        let first = *g.first_stamp_ns.get_or_insert(t.stamp_ns);
        if g.series.len() < g.series.capacity() {
            g.series.push(Sample {
                t_ms: ms(t.stamp_ns.saturating_sub(first)),
                stamp_ns: t.stamp_ns,
                capture_ms: ms(capture),
                stitch_ms: ms(stitch),
                detect_ms: ms(t.detect_ns),
                avoid_ms: ms(t.avoid_ns),
                e2e_ms: f64::NAN,
            });
        }
    }

    /// The link sent the sector map of the frame set captured at `stamp_ns`
    /// for the first time; `stale`: as all unknown, being too old by then.
    pub fn sent(&self, stamp_ns: u64, latency_ns: u64, stale: bool) {
        let mut g = self.lock();
        g.stale_sends += u64::from(stale);
        g.total.record_ns(Stage::EndToEnd, latency_ns);
        g.interval.record_ns(Stage::EndToEnd, latency_ns);
        // The map just sent is nearly always the newest frame set.
        if let Some(s) = g
            .series
            .iter_mut()
            .rev()
            .take(4)
            .find(|s| s.stamp_ns == stamp_ns)
        {
            s.e2e_ms = ms(latency_ns);
        }
    }

    /// Sector maps that were already stale when first sent.
    pub fn stale_sends(&self) -> u64 {
        self.lock().stale_sends
    }

    /// Everything since start.
    pub fn totals(&self) -> [Summary; 5] {
        self.lock().total.summaries()
    }

    /// Since the previous call (for the periodic log), then starts afresh.
    pub fn take_interval(&self) -> [Summary; 5] {
        let mut g = self.lock();
        let s = g.interval.summaries();
        g.interval.reset();
        s
    }

    /// A copy of the series (for the plot; not on the frame path).
    pub fn series(&self) -> Vec<Sample> {
        self.lock().series.clone()
    }
}

impl halo_hal::link::ObstacleObserver for Tracer {
    fn obstacle_sent(&self, stamp_ns: u64, latency_ns: u64, stale: bool) {
        self.sent(stamp_ns, latency_ns, stale);
    }
}

/// The periodic log line: `stage=p50/p99/max` in ms for every stage.
pub fn log_line(s: &[Summary; 5]) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    for (st, sum) in Stage::ALL.iter().zip(s) {
        let _ = write!(
            out,
            "{}{}={sum}",
            if out.is_empty() { "" } else { " " },
            st.name()
        );
    }
    let _ = write!(out, " frames={}", s.first().map_or(0, |x| x.count));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn times(stamp_ms: u64) -> FrameTimes {
        let s = stamp_ms * 1_000_000;
        FrameTimes {
            stamp_ns: s,
            assembled_ns: s + 2_000_000,
            stitched_ns: s + 12_000_000,
            detect_ns: 100_000_000,
            avoid_ns: 1_000_000,
        }
    }

    #[test]
    fn frames_and_sends_fill_histograms_and_series() {
        let t = Tracer::new(2).unwrap();
        t.frame(&times(1000));
        t.sent(1_000_000_000, 150_000_000, true);
        t.frame(&times(1100));
        t.frame(&times(1200)); // beyond the series capacity: histograms only
        let s = t.totals();
        assert_eq!(s[Stage::Capture as usize].count, 3);
        assert!((s[Stage::Capture as usize].p50_ms - 2.0).abs() < 0.01);
        assert!((s[Stage::Stitch as usize].p50_ms - 10.0).abs() < 0.01);
        assert_eq!(s[Stage::EndToEnd as usize].count, 1);
        assert_eq!(t.stale_sends(), 1);
        let series = t.series();
        assert_eq!(series.len(), 2);
        assert!((series[0].e2e_ms - 150.0).abs() < 1e-9);
        assert!(series[1].e2e_ms.is_nan());
        assert!((series[1].t_ms - 100.0).abs() < 1e-9);
    }

    #[test]
    fn interval_resets_but_totals_keep() {
        let t = Tracer::new(0).unwrap();
        t.frame(&times(1));
        let first = t.take_interval();
        assert_eq!(first[0].count, 1);
        assert_eq!(t.take_interval()[0].count, 0);
        assert_eq!(t.totals()[0].count, 1);
        let line = log_line(&first);
        assert!(
            line.starts_with("capture=2.0/2.0/2.0 stitch=10.0/10.0/10.0"),
            "{line}"
        );
        assert!(line.ends_with("e2e=- frames=1"), "{line}");
    }
}
