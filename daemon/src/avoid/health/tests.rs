use super::*;

const P: HealthParams = HealthParams {
    stage_stall_s: 2.0,
    stale_after_s: 0.3,
    max_detector_latency_ms: 300.0,
    boot_timeout_s: 10.0,
};

fn monitor() -> HealthMonitor {
    HealthMonitor::new(P, vec!["front".into(), "right".into(), "rear".into()])
}

fn stages(t: Option<f64>) -> [StageLiveness; 3] {
    ["capture", "stitch", "detect"].map(|name| StageLiveness {
        name,
        last_progress_s: t,
    })
}

fn input<'a>(now_s: f64, st: &'a [StageLiveness], cams: &'a [bool]) -> HealthInput<'a> {
    HealthInput {
        now_s,
        stages: st,
        frame_set_age_s: Some(0.05),
        cameras_ok: cams,
        detector_latency_ms: Some(40.0),
    }
}

#[test]
fn boot_then_active() {
    let mut m = monitor();
    let none = stages(None);
    let inp = HealthInput {
        frame_set_age_s: None,
        ..input(0.0, &none, &[true; 3])
    };
    assert_eq!(m.update(&inp), None);
    assert_eq!(m.status(), Status::Boot);
    let up = stages(Some(1.0));
    let ch = m.update(&input(1.0, &up, &[true; 3])).unwrap();
    assert_eq!(
        (ch.from, ch.to, ch.cause),
        (Status::Boot, Status::Active, Cause::AllHealthy)
    );
    assert_eq!(ch.reason.as_str(), "all stages healthy");
    // No change, no event.
    assert_eq!(m.update(&input(1.1, &up, &[true; 3])), None);
}

#[test]
fn camera_loss_is_critical_and_recovers() {
    let mut m = monitor();
    let up = stages(Some(0.0));
    m.update(&input(0.0, &up, &[true; 3]));
    let ch = m.update(&input(0.1, &up, &[true, true, false])).unwrap();
    assert_eq!(
        (ch.to, ch.cause),
        (Status::Critical, Cause::CameraLost { camera: 2 })
    );
    assert_eq!(ch.reason.as_str(), "camera 2 (rear) lost");
    // A short status slice counts the missing cameras as lost too.
    assert_eq!(m.update(&input(0.2, &up, &[true, true])), None);
    let ch = m.update(&input(0.3, &up, &[true; 3])).unwrap();
    assert_eq!((ch.from, ch.to), (Status::Critical, Status::Active));
}

#[test]
fn stalled_stage_and_stale_frames_are_critical() {
    let mut m = monitor();
    let up = stages(Some(0.0));
    m.update(&input(0.0, &up, &[true; 3]));
    let mut st = stages(Some(3.0));
    st[2].last_progress_s = Some(0.5);
    let ch = m.update(&input(3.0, &st, &[true; 3])).unwrap();
    assert_eq!(ch.cause, Cause::StageStalled { stage: 2 });
    assert_eq!(ch.reason.as_str(), "stage detect stalled 2.5 s");

    let fresh = stages(Some(3.1));
    let stale = HealthInput {
        frame_set_age_s: Some(0.45),
        ..input(3.1, &fresh, &[true; 3])
    };
    let ch = m.update(&stale).unwrap();
    assert_eq!((ch.to, ch.cause), (Status::Critical, Cause::FrameSetStale));
    assert_eq!(ch.reason.as_str(), "frame set stale 450 ms");
}

#[test]
fn slow_detector_is_critical() {
    let mut m = monitor();
    let up = stages(Some(0.0));
    m.update(&input(0.0, &up, &[true; 3]));
    let slow = HealthInput {
        detector_latency_ms: Some(420.0),
        ..input(0.1, &up, &[true; 3])
    };
    let ch = m.update(&slow).unwrap();
    assert_eq!(ch.cause, Cause::DetectorSlow);
    assert_eq!(ch.reason.as_str(), "detector latency 420 ms > 300 ms");
}

#[test]
fn boot_problems_wait_for_the_timeout() {
    let mut m = monitor();
    let up = stages(Some(0.0));
    assert_eq!(m.update(&input(0.0, &up, &[true, false, true])), None);
    assert_eq!(m.update(&input(9.0, &up, &[true, false, true])), None);
    let st = stages(Some(10.5));
    let ch = m.update(&input(10.5, &st, &[true, false, true])).unwrap();
    assert_eq!(
        (ch.from, ch.to, ch.cause),
        (
            Status::Boot,
            Status::Critical,
            Cause::CameraLost { camera: 1 }
        )
    );

    let mut m = monitor();
    let none = stages(None);
    m.update(&input(0.0, &none, &[true; 3]));
    let ch = m.update(&input(11.0, &none, &[true; 3])).unwrap();
    assert_eq!(ch.cause, Cause::BootTimeout);
}

#[test]
fn status_names_follow_the_contract() {
    assert_eq!(
        serde_json::to_string(&Status::Critical).unwrap(),
        "\"CRITICAL\""
    );
    assert_eq!(Status::Boot.name(), "BOOT");
    assert_eq!(Status::Active.name(), "ACTIVE");
}
