//! When to announce a health change as STATUSTEXT: at once, but at most once
//! per gap; changes inside the gap coalesce into one notice of the latest state.

#[derive(Debug)]
pub(crate) struct HealthNotice {
    gap_ns: u64,
    seen_version: u64,
    last_ns: Option<u64>,
}

impl HealthNotice {
    pub fn new(gap_ns: u64) -> Self {
        Self {
            gap_ns,
            seen_version: 0,
            last_ns: None,
        }
    }

    /// `version` counts health stores; true when a notice should go out now.
    pub fn due(&mut self, version: u64, now_ns: u64) -> bool {
        if version == self.seen_version {
            return false;
        }
        if let Some(last) = self.last_ns {
            if now_ns.saturating_sub(last) < self.gap_ns {
                return false;
            }
        }
        self.seen_version = version;
        self.last_ns = Some(now_ns);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn changes_inside_the_gap_coalesce() {
        let mut n = HealthNotice::new(1_000);
        assert!(!n.due(0, 0), "no change yet");
        assert!(n.due(1, 10), "first change goes out at once");
        assert!(!n.due(2, 500), "rate-limited");
        assert!(!n.due(3, 900));
        assert!(n.due(3, 1_010), "latest state once the gap has passed");
        assert!(!n.due(3, 5_000), "nothing new");
    }
}
