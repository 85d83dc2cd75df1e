//! Supervisor status per CONTRACT: BOOT while starting, ACTIVE while every
//! stage is healthy, CRITICAL when any stage is stale or a camera is lost.
//!
//! A pure state machine: the supervisor feeds it liveness once per tick and
//! logs / sends as STATUSTEXT every [`StatusChange`] it returns.

use core::fmt::Write as _;
use halo_config::Airframe;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum Status {
    Boot,
    Active,
    Critical,
}

impl core::fmt::Display for Status {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

impl Status {
    pub fn name(self) -> &'static str {
        match self {
            Self::Boot => "BOOT",
            Self::Active => "ACTIVE",
            Self::Critical => "CRITICAL",
        }
    }
}

/// Why the status is what it is; indices point into the caller's slices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    Starting,
    AllHealthy,
    StageStalled { stage: usize },
    FrameSetStale,
    CameraLost { camera: usize },
    DetectorSlow,
    BootTimeout,
}

/// One pipeline stage's last progress (monotonic seconds), `None` before its first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageLiveness {
    pub name: &'static str,
    pub last_progress_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthInput<'a> {
    pub now_s: f64,
    pub stages: &'a [StageLiveness],
    /// Age of the newest complete frame set, `None` before the first.
    pub frame_set_age_s: Option<f32>,
    /// Per configured camera; missing entries count as lost.
    pub cameras_ok: &'a [bool],
    /// Latest detector latency.
    pub detector_latency_ms: Option<f32>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthParams {
    /// `supervisor.stage-stall-ms`.
    pub stage_stall_s: f64,
    /// `avoidance.stale-after-ms`.
    pub stale_after_s: f32,
    /// Slower than this the detections are stale by the time they land.
    pub max_detector_latency_ms: f32,
    /// BOOT turns CRITICAL if the pipeline is not up by then (model load included).
    pub boot_timeout_s: f64,
}

impl HealthParams {
    pub fn from_airframe(a: &Airframe) -> Self {
        Self {
            stage_stall_s: f64::from(a.supervisor.stage_stall_ms) / 1000.0,
            stale_after_s: a.avoidance.stale_after_ms as f32 / 1000.0,
            max_detector_latency_ms: a.avoidance.stale_after_ms as f32,
            boot_timeout_s: 60.0,
        }
    }
}

pub type Reason = heapless::String<96>;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatusChange {
    pub from: Status,
    pub to: Status,
    pub cause: Cause,
    /// Human-readable, fits a STATUSTEXT (50 chars may truncate it).
    pub reason: Reason,
}

#[derive(Debug, Clone)]
pub struct HealthMonitor {
    params: HealthParams,
    camera_names: Vec<String>,
    status: Status,
    cause: Cause,
    started_s: Option<f64>,
}

impl HealthMonitor {
    pub fn new(params: HealthParams, camera_names: Vec<String>) -> Self {
        Self {
            params,
            camera_names,
            status: Status::Boot,
            cause: Cause::Starting,
            started_s: None,
        }
    }

    pub fn from_airframe(a: &Airframe) -> Self {
        let names = a.cameras.iter().map(|c| c.name.clone()).collect();
        Self::new(HealthParams::from_airframe(a), names)
    }

    pub fn status(&self) -> Status {
        self.status
    }

    pub fn cause(&self) -> Cause {
        self.cause
    }

    /// Evaluate one tick; returns the change, if status or cause changed.
    pub fn update(&mut self, input: &HealthInput<'_>) -> Option<StatusChange> {
        let started = *self.started_s.get_or_insert(input.now_s);
        let booting = self.status == Status::Boot;
        let problem = self.problem(input, booting);
        let (status, cause) = match problem {
            None if booting && !self.all_up(input) => {
                if input.now_s - started > self.params.boot_timeout_s {
                    (Status::Critical, Cause::BootTimeout)
                } else {
                    (Status::Boot, Cause::Starting)
                }
            }
            None => (Status::Active, Cause::AllHealthy),
            // Cameras and stages still coming up are part of booting.
            Some(_) if booting && input.now_s - started <= self.params.boot_timeout_s => {
                (Status::Boot, Cause::Starting)
            }
            Some(c) => (Status::Critical, c),
        };
        if status == self.status && cause == self.cause {
            return None;
        }
        let change = StatusChange {
            from: self.status,
            to: status,
            cause,
            reason: self.reason(cause, input),
        };
        self.status = status;
        self.cause = cause;
        Some(change)
    }

    fn all_up(&self, input: &HealthInput<'_>) -> bool {
        input.stages.iter().all(|s| s.last_progress_s.is_some()) && input.frame_set_age_s.is_some()
    }

    /// The first thing wrong, in order of how much it blinds the vehicle.
    fn problem(&self, input: &HealthInput<'_>, booting: bool) -> Option<Cause> {
        let p = &self.params;
        for (i, s) in input.stages.iter().enumerate() {
            let stalled = match s.last_progress_s {
                Some(t) => {
                    let idle = input.now_s - t;
                    idle.is_nan() || idle > p.stage_stall_s
                }
                None => !booting,
            };
            if stalled {
                return Some(Cause::StageStalled { stage: i });
            }
        }
        match input.frame_set_age_s {
            Some(a) if a.is_nan() || a > p.stale_after_s => return Some(Cause::FrameSetStale),
            None if !booting => return Some(Cause::FrameSetStale),
            _ => {}
        }
        for i in 0..self.camera_names.len().max(input.cameras_ok.len()) {
            if !input.cameras_ok.get(i).copied().unwrap_or(false) {
                return Some(Cause::CameraLost { camera: i });
            }
        }
        match input.detector_latency_ms {
            Some(l) if l.is_nan() || l > p.max_detector_latency_ms => Some(Cause::DetectorSlow),
            _ => None,
        }
    }

    fn reason(&self, cause: Cause, input: &HealthInput<'_>) -> Reason {
        let mut r = Reason::new();
        // Overlong text is truncated by the bounded string; that is acceptable.
        let _ = match cause {
            Cause::Starting => write!(r, "starting"),
            Cause::AllHealthy => write!(r, "all stages healthy"),
            Cause::StageStalled { stage } => {
                let s = input.stages.get(stage);
                let name = s.map_or("?", |s| s.name);
                match s.and_then(|s| s.last_progress_s) {
                    Some(t) => write!(r, "stage {name} stalled {:.1} s", input.now_s - t),
                    None => write!(r, "stage {name} never started"),
                }
            }
            Cause::FrameSetStale => match input.frame_set_age_s {
                Some(a) => write!(r, "frame set stale {:.0} ms", a * 1000.0),
                None => write!(r, "no frame set"),
            },
            Cause::CameraLost { camera } => {
                let name = self.camera_names.get(camera).map_or("?", String::as_str);
                write!(r, "camera {camera} ({name}) lost")
            }
            Cause::DetectorSlow => write!(
                r,
                "detector latency {:.0} ms > {:.0} ms",
                input.detector_latency_ms.unwrap_or(f32::NAN),
                self.params.max_detector_latency_ms
            ),
            Cause::BootTimeout => write!(r, "not up after {:.0} s", self.params.boot_timeout_s),
        };
        r
    }
}

#[cfg(test)]
mod tests;
