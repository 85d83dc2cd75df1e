//! The daemon's health as the autopilot sees it (HEARTBEAT `system_status`).

pub use crate::avoid::Status;

/// Status plus the reason a person reads in logs and STATUSTEXT.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Health {
    pub status: Status,
    pub reason: String,
}

impl Health {
    pub fn boot() -> Self {
        Self {
            status: Status::Boot,
            reason: "starting".into(),
        }
    }
}

/// Stage-level health: BOOT until every stage has been ready once, then
/// CRITICAL whenever a stage is stalled or restarting.
pub fn from_liveness(l: &crate::supervisor::Liveness, been_ready: bool) -> Health {
    if !l.unhealthy.is_empty() {
        return Health {
            status: if been_ready {
                Status::Critical
            } else {
                Status::Boot
            },
            reason: format!("stage not healthy: {}", l.unhealthy.join(", ")),
        };
    }
    if !been_ready {
        return Health::boot();
    }
    Health {
        status: Status::Active,
        reason: format!("{} stages healthy", l.stages),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervisor::Liveness;

    #[test]
    fn boot_then_active_then_critical() {
        let ok = Liveness {
            all_alive: true,
            all_ready: true,
            unhealthy: vec![],
            stages: 2,
        };
        assert_eq!(from_liveness(&ok, false).status, Status::Boot);
        assert_eq!(from_liveness(&ok, true).status, Status::Active);
        let bad = Liveness {
            unhealthy: vec!["detect"],
            all_alive: false,
            ..ok
        };
        let h = from_liveness(&bad, true);
        assert_eq!(h.status, Status::Critical);
        assert!(h.reason.contains("detect"));
    }

    #[test]
    fn status_serialises_as_contract_strings() {
        assert_eq!(
            serde_json::to_string(&Status::Critical).unwrap(),
            "\"CRITICAL\""
        );
        assert_eq!(Status::Boot.to_string(), "BOOT");
    }
}
