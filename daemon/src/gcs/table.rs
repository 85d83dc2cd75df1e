//! The station's view of each vehicle: the `vehicles.json` rows, the live
//! table printed on stderr, and per-topic traffic figures.

use crate::swarm::messages as msg;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write;

pub use halo_hal::clock::unix_s;

/// Latency samples kept per topic (the newest; enough for p99).
const SAMPLES: usize = 1024;

/// Messages, bytes and latency of one topic of one vehicle.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TopicStats {
    pub messages: u64,
    pub bytes: u64,
    pub first_rx_s: f64,
    pub last_rx_s: f64,
    /// Payload rate over the time this topic has been heard, kbit/s.
    pub kbps: f64,
    pub latency_ms_p50: Option<f64>,
    pub latency_ms_p99: Option<f64>,
    #[serde(skip)]
    samples: Vec<f64>,
    #[serde(skip)]
    next: usize,
}

impl TopicStats {
    pub fn add(&mut self, bytes: usize, latency_ms: Option<f64>, rx_s: f64) {
        if self.messages == 0 {
            self.first_rx_s = rx_s;
        }
        self.messages += 1;
        self.bytes += bytes as u64;
        self.last_rx_s = rx_s;
        let span = (self.last_rx_s - self.first_rx_s).max(1.0);
        self.kbps = self.bytes as f64 * 8.0 / 1000.0 / span;
        if let Some(l) = latency_ms.filter(|l| l.is_finite()) {
            if self.samples.len() < SAMPLES {
                self.samples.push(l);
            } else if let Some(s) = self.samples.get_mut(self.next) {
                *s = l;
            }
            self.next = (self.next + 1) % SAMPLES;
            let mut v = self.samples.clone();
            v.sort_by(f64::total_cmp);
            let q = |p: f64| v.get(((v.len() - 1) as f64 * p).round() as usize).copied();
            self.latency_ms_p50 = q(0.5);
            self.latency_ms_p99 = q(0.99);
        }
    }
}

/// One `vehicles.json` entry (CONTRACT: `id`, `last_seen_s`, `status`).
#[derive(Debug, Clone, Serialize)]
pub struct VehicleRow {
    pub id: String,
    /// Unix time the last message arrived, seconds.
    pub last_seen_s: f64,
    /// "ACTIVE", "CRITICAL" or "STALE" (a booting vehicle is CRITICAL, with reason "starting").
    pub status: String,
    pub reason: String,
    pub age_s: f64,
    pub fps: Option<f64>,
    pub lat_deg: Option<f64>,
    pub lon_deg: Option<f64>,
    pub alt_m: Option<f64>,
    pub yaw_deg: Option<f64>,
    pub mode: Option<String>,
    pub armed: Option<bool>,
    pub cameras_ok: Vec<bool>,
    /// Times it went stale (and came back, if not stale now).
    pub times_stale: u64,
    pub kbps: f64,
    pub dropped: Option<msg::Dropped>,
    pub config: Option<serde_json::Value>,
}

impl VehicleRow {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        id: &str,
        status: Option<&msg::Status>,
        pose: Option<&msg::PoseMsg>,
        stale: bool,
        times_stale: u64,
        last_seen_s: f64,
        now_s: f64,
        topics: &BTreeMap<String, TopicStats>,
    ) -> Self {
        let (st, reason) = match (stale, status) {
            (true, _) => ("STALE".to_string(), "not heard from".to_string()),
            (false, Some(s)) if s.status == "ACTIVE" => ("ACTIVE".into(), s.reason.clone()),
            (false, Some(s)) => ("CRITICAL".into(), s.reason.clone()),
            (false, None) => ("CRITICAL".into(), "no status yet".into()),
        };
        Self {
            id: id.to_string(),
            last_seen_s,
            status: st,
            reason,
            age_s: (now_s - last_seen_s).max(0.0),
            fps: status.map(|s| s.fps),
            lat_deg: pose.map(|p| p.pose.lat_deg),
            lon_deg: pose.map(|p| p.pose.lon_deg),
            alt_m: pose.map(|p| p.pose.alt_m),
            yaw_deg: pose.map(|p| p.pose.yaw_deg),
            mode: status.map(|s| s.link.mode.clone()),
            armed: status.map(|s| s.link.armed),
            cameras_ok: status.map(|s| s.cameras_ok.clone()).unwrap_or_default(),
            times_stale,
            kbps: vehicle_kbps(topics),
            dropped: status.map(|s| s.dropped.clone()),
            config: None,
        }
    }
}

/// A vehicle's payload rate over the time it has been heard on any topic
/// (a sparse topic's own span would overstate it).
pub fn vehicle_kbps(topics: &BTreeMap<String, TopicStats>) -> f64 {
    let first = topics
        .values()
        .map(|t| t.first_rx_s)
        .fold(f64::INFINITY, f64::min);
    let last = topics.values().map(|t| t.last_rx_s).fold(0.0, f64::max);
    let bytes: u64 = topics.values().map(|t| t.bytes).sum();
    bytes as f64 * 8.0 / 1000.0 / (last - first).max(1.0)
}

/// The live table: one line per vehicle.
pub fn render(rows: &[VehicleRow]) -> String {
    let mut s = format!(
        "{:<12} {:<8} {:>6} {:>5} {:>11} {:>11} {:>6} {:>7}  {}\n",
        "vehicle", "status", "age s", "fps", "lat", "lon", "alt m", "kbit/s", "reason"
    );
    for r in rows {
        let f = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |x| format!("{x:.p$}"));
        let _ = writeln!(
            s,
            "{:<12} {:<8} {:>6.1} {:>5} {:>11} {:>11} {:>6} {:>7.1}  {}",
            r.id,
            r.status,
            r.age_s,
            f(r.fps, 1),
            f(r.lat_deg, 6),
            f(r.lon_deg, 6),
            f(r.alt_m, 1),
            r.kbps,
            r.reason
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_stats_give_rate_and_percentiles() {
        let mut t = TopicStats::default();
        for i in 0..100 {
            t.add(125, Some(f64::from(i)), 10.0 + f64::from(i) * 0.1);
        }
        assert_eq!(t.messages, 100);
        // 12 500 bytes over 9.9 s.
        assert!((t.kbps - 12_500.0 * 8.0 / 1000.0 / 9.9).abs() < 1e-6);
        assert_eq!(t.latency_ms_p50, Some(50.0));
        assert_eq!(t.latency_ms_p99, Some(98.0));
    }

    #[test]
    fn a_stale_vehicle_reads_stale_whatever_it_last_said() {
        let r = VehicleRow::new("v1", None, None, true, 1, 5.0, 10.0, &BTreeMap::new());
        assert_eq!(r.status, "STALE");
        assert!((r.age_s - 5.0).abs() < 1e-9);
        assert!(render(&[r]).contains("STALE"));
    }
}
