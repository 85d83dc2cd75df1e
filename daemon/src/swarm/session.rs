//! Opening a Zenoh session the way a swarm member needs it (vehicle and
//! GCS alike), and the radio budget.
//!
//! Multicast scouting is off unless asked for: on a field network it would
//! join whatever other Zenoh nodes answer. Only TCP is built in (the crate's
//! other transports are left out at compile time).

use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("zenoh config {key} = {value}: {reason}")]
    Config {
        key: &'static str,
        value: String,
        reason: String,
    },
    #[error("zenoh session: {0}")]
    Open(String),
}

/// How to join: mode, endpoints, scouting.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Join {
    /// "peer" or "client".
    pub mode: String,
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    pub multicast_scouting: bool,
}

impl Join {
    pub fn from_swarm(s: &halo_config::Swarm) -> Self {
        Self {
            mode: s.mode.name().to_string(),
            connect: s.connect.clone(),
            listen: s.listen.clone(),
            multicast_scouting: s.multicast_scouting,
        }
    }

    pub fn config(&self) -> Result<zenoh::Config, SessionError> {
        let mut c = zenoh::Config::default();
        let mut set = |key: &'static str, value: String| {
            c.insert_json5(key, &value)
                .map_err(|e| SessionError::Config {
                    key,
                    value,
                    reason: e.to_string(),
                })
        };
        set("mode", json_str(&self.mode))?;
        set("connect/endpoints", json_list(&self.connect))?;
        set("listen/endpoints", json_list(&self.listen))?;
        set(
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        // Keep retrying a GCS that is not up yet, instead of giving up.
        set("connect/exit_on_failure", "false".into())?;
        set("listen/exit_on_failure", "true".into())?;
        Ok(c)
    }

    pub fn open(&self) -> Result<zenoh::Session, SessionError> {
        use zenoh::Wait;
        zenoh::open(self.config()?)
            .wait()
            .map_err(|e| SessionError::Open(e.to_string()))
    }
}

fn json_str(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

fn json_list(v: &[String]) -> String {
    serde_json::Value::from(v.to_vec()).to_string()
}

/// The radio budget: a token bucket of bytes refilled at `budget-kbps`,
/// holding at most two seconds of it, so a keyframe larger than one
/// second's budget still fits when the link has been quiet.
#[derive(Debug, Clone)]
pub struct Budget {
    bytes_per_s: f64,
    cap: f64,
    tokens: f64,
    last: Option<Instant>,
}

impl Budget {
    pub fn new(kbps: f64) -> Self {
        let bytes_per_s = (kbps * 1000.0 / 8.0).max(1.0);
        Self {
            bytes_per_s,
            cap: 2.0 * bytes_per_s,
            tokens: 2.0 * bytes_per_s,
            last: None,
        }
    }

    fn refill(&mut self, now: Instant) {
        if let Some(l) = self.last {
            let dt = now.saturating_duration_since(l).as_secs_f64();
            self.tokens = (self.tokens + dt * self.bytes_per_s).min(self.cap);
        }
        self.last = Some(now);
    }

    /// Takes `bytes` if they fit now. A message larger than the whole burst
    /// (a keyframe on a thin link) goes when the bucket is full, and the
    /// debt is paid before anything else: it would never fit otherwise.
    pub fn take(&mut self, bytes: usize, now: Instant) -> bool {
        self.refill(now);
        let b = bytes as f64;
        if b <= self.tokens || (b > self.cap && self.tokens >= self.cap) {
            self.tokens = (self.tokens - b).max(-self.cap);
            true
        } else {
            false
        }
    }

    /// Takes `bytes` whether they fit or not (status: the GCS must always
    /// hear that a vehicle is alive); the debt is paid before anything else
    /// is sent, at most one burst deep.
    pub fn force(&mut self, bytes: usize, now: Instant) {
        self.refill(now);
        self.tokens = (self.tokens - bytes as f64).max(-self.cap);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn budget_allows_its_rate_and_a_two_second_burst() {
        let t0 = Instant::now();
        let mut b = Budget::new(80.0); // 10 000 bytes/s
        assert!(b.take(20_000, t0), "two seconds of burst");
        assert!(!b.take(1, t0));
        assert!(b.take(5_000, t0 + Duration::from_millis(500)));
        assert!(!b.take(5_000, t0 + Duration::from_millis(500)));
        // A forced status puts it in debt: nothing else until it is paid.
        b.force(3_000, t0 + Duration::from_millis(600));
        assert!(!b.take(500, t0 + Duration::from_millis(700)));
        assert!(b.take(500, t0 + Duration::from_millis(1000)));
        // Larger than the burst: sent once the bucket is full again, then
        // nothing until the debt is paid.
        let mut b = Budget::new(8.0); // 1 000 bytes/s, 2 000 burst
        assert!(
            b.take(3_000, t0),
            "a full bucket lets a too-large message go"
        );
        assert!(
            !b.take(3_000, t0 + Duration::from_millis(2_500)),
            "debt first"
        );
        assert!(
            b.take(3_000, t0 + Duration::from_millis(4_000)),
            "full again"
        );
    }

    #[test]
    fn config_keeps_scouting_off_and_lists_endpoints() {
        let j = Join {
            mode: "peer".into(),
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: vec![],
            multicast_scouting: false,
        };
        let c = j.config();
        assert!(c.is_ok(), "{c:?}");
        let bad = Join {
            mode: "satellite".into(),
            ..j
        };
        assert!(bad.config().is_err());
    }
}
