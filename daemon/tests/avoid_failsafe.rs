//! Scenario: camera loss and a stalled pipeline must never read as "clear".
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod avoid_support;

use avoid_support::*;
use halo::avoid::{
    Avoider, Cause, FrameSetInput, HealthInput, HealthMonitor, SectorMap, StageLiveness, Status,
    UNKNOWN_CM,
};

const DT: f64 = 0.1;
/// Bins only camera 2 (rear-right, 144°) sees in sim-5cam: its neighbours
/// reach 121.9° and 166.1°.
const CAM2_ONLY: std::ops::RangeInclusive<usize> = 24..=33;

struct Rig {
    av: Avoider,
    health: HealthMonitor,
    noise: Noise,
}

impl Rig {
    fn new() -> Self {
        let a = sim_airframe();
        Self {
            av: Avoider::from_airframe(&a).unwrap(),
            health: HealthMonitor::from_airframe(&a),
            noise: Noise::new(11),
        }
    }

    /// One frame set at `t`, processed at `now`; returns the map and any status change.
    fn step(
        &mut self,
        f: u64,
        t: f64,
        now: f64,
        cams: &[bool],
        scene: &[Obstacle],
    ) -> (SectorMap, Option<(Status, Cause)>) {
        let dets: Vec<_> = scene
            .iter()
            .map(|o| detect(o, 1.5, 0.1, &mut self.noise))
            .collect();
        let map = self
            .av
            .process(&FrameSetInput {
                frame: f,
                t_s: t,
                now_s: now,
                detections: &dets,
                cameras_ok: cams,
                vehicle: state(1.5, [0.0; 3]),
            })
            .sectors;
        let ch = self.tick(now, Some(t), Some((now - t) as f32), cams);
        (map, ch)
    }

    fn tick(
        &mut self,
        now: f64,
        last: Option<f64>,
        age: Option<f32>,
        cams: &[bool],
    ) -> Option<(Status, Cause)> {
        let stages = ["capture", "stitch", "detect", "avoid"].map(|name| StageLiveness {
            name,
            last_progress_s: last,
        });
        let ch = self.health.update(&HealthInput {
            now_s: now,
            stages: &stages,
            frame_set_age_s: age,
            cameras_ok: cams,
            detector_latency_ms: Some(40.0),
        });
        ch.map(|c| (c.to, c.cause))
    }
}

#[test]
fn camera_2_lost_and_back() {
    let mut rig = Rig::new();
    // Something only camera 2 sees, and the person at 40°.
    let scene = [person(140.0, 6.0), person(40.0, 8.0)];
    let all = [true; 5];
    let lost = [true, true, false, true, true];
    let mut last = None;
    for f in 0..10 {
        let t = f as f64 * DT;
        let (map, ch) = rig.step(f, t, t + 0.05, &all, &scene);
        if f == 0 {
            assert_eq!(ch, Some((Status::Active, Cause::AllHealthy)));
        }
        last = Some(map);
    }
    let before = last.unwrap();
    assert!((450..=750).contains(&before.0[28]), "{:?}", before.0);

    // First frame set without camera 2: its bins go dark in that same output.
    let (map, ch) = rig.step(10, 1.0, 1.05, &lost, &scene[1..]);
    assert_eq!(
        ch,
        Some((Status::Critical, Cause::CameraLost { camera: 2 }))
    );
    for b in 0..72 {
        if CAM2_ONLY.contains(&b) {
            assert_eq!(map.0[b], UNKNOWN_CM, "bin {b}");
        } else {
            let (now, was) = (f32::from(map.0[b]), f32::from(before.0[b]));
            // Other bins keep what they showed (the person at 40° only jitters).
            assert!((now - was).abs() <= 0.1 * was, "bin {b}: {now} was {was}");
        }
    }
    for f in 11..20 {
        let t = f as f64 * DT;
        let (map, ch) = rig.step(f, t, t + 0.05, &lost, &scene[1..]);
        assert_eq!(ch, None);
        assert!(CAM2_ONLY.clone().all(|b| map.0[b] == UNKNOWN_CM));
        assert_eq!(rig.health.status(), Status::Critical);
    }

    // Camera 2 returns: ACTIVE again, its bins report what it sees.
    let mut seen_again = None;
    for f in 20..25 {
        let t = f as f64 * DT;
        let (map, ch) = rig.step(f, t, t + 0.05, &all, &scene);
        if f == 20 {
            assert_eq!(ch, Some((Status::Active, Cause::AllHealthy)));
            // Nothing confirmed there yet: seen and empty, never unknown.
            assert!(CAM2_ONLY.clone().all(|b| map.0[b] != UNKNOWN_CM));
        }
        seen_again = Some(map);
    }
    let map = seen_again.unwrap();
    assert!((450..=750).contains(&map.0[28]), "{:?}", map.0);
}

#[test]
fn stalled_pipeline_is_all_unknown_and_critical() {
    let mut rig = Rig::new();
    let scene = [person(40.0, 8.0)];
    for f in 0..10 {
        let t = f as f64 * DT;
        rig.step(f, t, t + 0.05, &[true; 5], &scene);
    }
    assert_eq!(rig.health.status(), Status::Active);
    // The detector stops delivering after the frame set of t = 0.9.
    let fresh = rig.av.sectors_at(1.15);
    assert!((600..=1000).contains(&fresh.0[8]), "{:?}", fresh.0);
    assert_eq!(rig.av.sectors_at(1.21), SectorMap::UNKNOWN);
    let ch = rig.tick(1.21, Some(0.95), Some(0.31), &[true; 5]);
    assert_eq!(ch, Some((Status::Critical, Cause::FrameSetStale)));
}

#[test]
fn frame_set_processed_too_late_is_all_unknown() {
    let mut rig = Rig::new();
    let scene = [person(40.0, 8.0)];
    for f in 0..5 {
        let t = f as f64 * DT;
        rig.step(f, t, t + 0.05, &[true; 5], &scene);
    }
    // Detector delayed beyond stale-after (300 ms).
    let (map, ch) = rig.step(5, 0.5, 0.85, &[true; 5], &scene);
    assert_eq!(map, SectorMap::UNKNOWN);
    assert_eq!(ch, Some((Status::Critical, Cause::FrameSetStale)));
    // Back on time: map and status recover.
    let (map, ch) = rig.step(6, 0.9, 0.95, &[true; 5], &scene);
    assert_ne!(map.0[8], UNKNOWN_CM);
    assert_eq!(ch, Some((Status::Active, Cause::AllHealthy)));
}

#[test]
fn nothing_seen_before_the_first_frame_set() {
    let rig = Rig::new();
    assert_eq!(rig.av.sectors_at(0.0), SectorMap::UNKNOWN);
    assert_eq!(rig.health.status(), Status::Boot);
}
