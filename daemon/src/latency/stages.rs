//! One fixed-bounds histogram per stage. Bounds are fixed (no auto-resize) so
//! that recording is a few index computations and never allocates.

use hdrhistogram::Histogram;

/// What the pipeline times, in CONTRACT order, then the end-to-end figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Capture timestamp → frame set assembled at the stitcher (decode, shm, assembly wait).
    Capture,
    /// Stitching the frame set into the panorama.
    Stitch,
    /// The detector on the panorama (pre, inference, post).
    Detect,
    /// Avoidance: ranging, tracking, sector map, hand-off to the link.
    Avoid,
    /// Capture timestamp → OBSTACLE_DISTANCE written to the link.
    EndToEnd,
}

impl Stage {
    pub const ALL: [Stage; 5] = [
        Stage::Capture,
        Stage::Stitch,
        Stage::Detect,
        Stage::Avoid,
        Stage::EndToEnd,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Capture => "capture",
            Stage::Stitch => "stitch",
            Stage::Detect => "detect",
            Stage::Avoid => "avoid",
            Stage::EndToEnd => "e2e",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Slowest value kept exactly (µs): two minutes; anything longer saturates.
const HIGH_US: u64 = 120_000_000;

#[derive(Debug, thiserror::Error)]
#[error("cannot create a latency histogram: {0}")]
pub struct HistogramError(#[from] hdrhistogram::CreationError);

/// Percentiles of one stage, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Summary {
    pub count: u64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.count == 0 {
            return f.write_str("-");
        }
        write!(
            f,
            "{:.1}/{:.1}/{:.1}",
            self.p50_ms, self.p99_ms, self.max_ms
        )
    }
}

/// Histograms of every [`Stage`] in microseconds.
#[derive(Debug, Clone)]
pub struct StageHistograms {
    hists: [Histogram<u64>; 5],
}

fn us_to_ms(us: u64) -> f64 {
    us as f64 / 1000.0
}

impl StageHistograms {
    pub fn new() -> Result<Self, HistogramError> {
        let h = || Histogram::<u64>::new_with_bounds(1, HIGH_US, 3);
        Ok(Self {
            hists: [h()?, h()?, h()?, h()?, h()?],
        })
    }

    /// Record one duration; values beyond the bounds clamp to them.
    pub fn record_ns(&mut self, stage: Stage, ns: u64) {
        if let Some(h) = self.hists.get_mut(stage.index()) {
            h.saturating_record((ns / 1000).max(1));
        }
    }

    pub fn summary(&self, stage: Stage) -> Summary {
        let Some(h) = self.hists.get(stage.index()) else {
            return Summary::default();
        };
        if h.is_empty() {
            return Summary::default();
        }
        Summary {
            count: h.len(),
            p50_ms: us_to_ms(h.value_at_quantile(0.50)),
            p99_ms: us_to_ms(h.value_at_quantile(0.99)),
            max_ms: us_to_ms(h.max()),
        }
    }

    pub fn summaries(&self) -> [Summary; 5] {
        Stage::ALL.map(|s| self.summary(s))
    }

    pub fn reset(&mut self) {
        for h in &mut self.hists {
            h.reset();
        }
    }
}

/// The stage that bounds the frame rate: stitching runs on its own thread,
/// detection and avoidance share the perception thread, so the slower of
/// the two threads (by median) sets the pace.
pub fn bounding_stage(s: &[Summary; 5]) -> Stage {
    let get = |st: Stage| s.get(st as usize).map_or(0.0, |x| x.p50_ms);
    let perceive = get(Stage::Detect) + get(Stage::Avoid);
    if get(Stage::Stitch) > perceive {
        Stage::Stitch
    } else if get(Stage::Avoid) > get(Stage::Detect) {
        Stage::Avoid
    } else {
        Stage::Detect
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_values() {
        let mut h = StageHistograms::new().unwrap();
        for ms in 1..=100u64 {
            h.record_ns(Stage::Detect, ms * 1_000_000);
        }
        let s = h.summary(Stage::Detect);
        assert_eq!(s.count, 100);
        // Three significant digits: within 0.1 %.
        assert!((s.p50_ms - 50.0).abs() < 0.1, "{s:?}");
        assert!((s.p99_ms - 99.0).abs() < 0.1, "{s:?}");
        assert!((s.max_ms - 100.0).abs() < 0.1, "{s:?}");
        assert_eq!(h.summary(Stage::Stitch), Summary::default());
    }

    #[test]
    fn out_of_range_values_clamp_and_reset_empties() {
        let mut h = StageHistograms::new().unwrap();
        h.record_ns(Stage::EndToEnd, 0);
        h.record_ns(Stage::EndToEnd, u64::MAX);
        let s = h.summary(Stage::EndToEnd);
        assert_eq!(s.count, 2);
        assert!(s.max_ms >= 119_000.0, "{s:?}");
        h.reset();
        assert_eq!(h.summary(Stage::EndToEnd).count, 0);
        assert_eq!(format!("{}", h.summary(Stage::EndToEnd)), "-");
    }

    #[test]
    fn the_slower_thread_bounds() {
        let mk = |p50_ms| Summary {
            count: 1,
            p50_ms,
            p99_ms: p50_ms,
            max_ms: p50_ms,
        };
        let s = [mk(5.0), mk(40.0), mk(900.0), mk(2.0), mk(1000.0)];
        assert_eq!(bounding_stage(&s), Stage::Detect);
        let s = [mk(5.0), mk(400.0), mk(300.0), mk(2.0), mk(1000.0)];
        assert_eq!(bounding_stage(&s), Stage::Stitch);
    }
}
