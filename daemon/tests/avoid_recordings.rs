//! Avoidance scenarios on `halo sim-rig` recordings (real landscape photo,
//! obstacles cut from real photos, ground truth per frame set), through the
//! daemon's own stitcher, COCO detector and avoider, one frame set in three
//! (10 Hz, the daemon's target rate).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod recording_support;

use halo::avoid::{BinMask, Coverage, Status, UNKNOWN_CM};
use recording_support::*;

/// Each scenario loads both cores; run them one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

const CLEAR_CM: u16 = 2001; // avoidance.max-distance-m = 20 m, + 1 cm
/// Steps before tracks are confirmed (avoidance.confirm-hits = 3).
const WARM_UP: usize = 3;

fn steady(extra: &str, rec: &str, vehicle_h: f32) -> Vec<Step> {
    let dir = tempfile::tempdir().unwrap();
    let af = airframe(dir.path(), extra);
    replay(
        &af,
        &recording(rec),
        &Replay {
            every: 3,
            camera_lost: &|_, _| false,
            vehicle: hover(vehicle_h),
            latency_s: &|_| 0.1,
            limit: usize::MAX,
        },
    )
}

#[test]
fn person_at_40_deg_8_m_and_car_at_200_deg_15_m() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let steps = steady("", "sim-5cam.mcap", 1.0);
    assert!(steps.len() >= 25, "{} steps", steps.len());
    for s in &steps[WARM_UP..] {
        let map = &s.sectors;
        assert_eq!(s.status, Status::Active, "frame {}", s.frame);
        for o in &s.truth {
            let b = bin_of(o.bearing_deg);
            let truth_cm = o.range_m * 100.0;
            for bin in [b + 71, b, b + 1] {
                let d = f64::from(map[bin % 72]);
                assert!(
                    (d - truth_cm).abs() <= 0.25 * truth_cm,
                    "frame {}: {} at {}°/{} m: bin {} = {d} cm; detections {:?}; map {map:?}",
                    s.frame,
                    o.class,
                    o.bearing_deg,
                    o.range_m,
                    bin % 72,
                    s.detections
                );
            }
        }
        for (bin, &d) in map.iter().enumerate() {
            let far = s
                .truth
                .iter()
                .all(|o| angle_between(bin as f64 * 5.0, o.bearing_deg) > 20.0);
            if far {
                assert_eq!(d, CLEAR_CM, "frame {}: bin {bin}: {map:?}", s.frame);
            }
        }
    }
    // The person is named as one; the pickup billboard is ranged wherever it is
    // seen (the COCO teacher sometimes calls it a boat at this size).
    let last = steps.last().unwrap();
    let person = last
        .detections
        .iter()
        .find(|(_, b, _)| angle_between(f64::from(*b), 40.0) < 3.0)
        .unwrap_or_else(|| panic!("no detection at 40°: {:?}", last.detections));
    assert_eq!(person.0, "person");
    assert!(
        last.detections
            .iter()
            .any(|(_, b, _)| angle_between(f64::from(*b), 200.0) < 3.0),
        "no detection at 200°: {:?}",
        last.detections
    );
}

#[test]
fn approach_at_2_mps_gives_ttc_within_15_percent_and_the_setpoint_turns_away_and_slows() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let steps = steady(
        "[avoidance]\noffboard = true\ncruise-velocity-mps = [2.0, 0.0, 0.0]\n",
        "approach.mcap",
        1.0,
    );
    assert!(steps.len() >= 25, "{} steps", steps.len());
    // Before the track is confirmed the cruise vector passes unchanged.
    let first = steps[0].setpoint.unwrap();
    let speed = |v: [f32; 3]| v[0].hypot(v[1]);
    assert!((speed(first.velocity_mps) - 2.0).abs() < 0.05, "{first:?}");
    assert!(first.velocity_mps[1].abs() < 0.05, "{first:?}");
    // TTC over the last second (8 m → 6 m): the filter starts from a static
    // prior and needs about 1.5 s of a 10 Hz approach to converge.
    let mut checked = 0;
    for s in steps.iter().skip(steps.len() - 10) {
        let o = &s.truth[0];
        let truth_ttc = o.range_m / -o.velocity_mps;
        let t = s
            .tracks
            .iter()
            .find(|t| angle_between(f64::from(t.bearing_deg), o.bearing_deg) < 10.0)
            .unwrap_or_else(|| panic!("frame {}: no track ahead: {:?}", s.frame, s.tracks));
        let ttc = f64::from(t.ttc_s.unwrap_or_else(|| panic!("no TTC: {t:?}")));
        assert!(
            (ttc - truth_ttc).abs() <= 0.15 * truth_ttc,
            "frame {}: TTC {ttc:.2} s vs truth {truth_ttc:.2} s (range {} m vs {} m)",
            s.frame,
            t.range_m,
            o.range_m
        );
        checked += 1;
    }
    assert_eq!(checked, 10);
    let last = steps.last().unwrap().setpoint.unwrap();
    let heading = f64::from(last.velocity_mps[1].atan2(last.velocity_mps[0])).to_degrees();
    assert!(
        speed(last.velocity_mps) < 0.9 * speed(first.velocity_mps),
        "not slowed: {last:?}"
    );
    assert!(
        heading.abs() > 5.0,
        "not turned away: {heading:.1}° {last:?}"
    );
}

#[test]
fn camera_2_lost_mid_run_goes_unknown_at_once_and_recovers() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let af = airframe(dir.path(), "");
    let cov = Coverage::from_airframe(&af).unwrap();
    let others = (0..af.cameras.len())
        .filter(|&i| i != 2)
        .fold(BinMask::EMPTY, |m, i| m.union(cov.camera_bins(i)));
    let exclusive = cov.camera_bins(2).difference(others);
    assert!(exclusive.count() > 0);
    let lost = 30..60;
    let steps = replay(
        &af,
        &recording("sim-5cam.mcap"),
        &Replay {
            every: 3,
            camera_lost: &|f, c| c == 2 && lost.contains(&f),
            vehicle: hover(1.0),
            latency_s: &|_| 0.1,
            limit: usize::MAX,
        },
    );
    let mut seen_lost = false;
    for s in &steps {
        let gone = lost.contains(&s.frame);
        seen_lost |= gone;
        for b in exclusive.bins() {
            if gone {
                // The first frame set without camera 2 already reports it unknown.
                assert_eq!(s.sectors[b], UNKNOWN_CM, "frame {} bin {b}", s.frame);
            } else {
                assert_ne!(s.sectors[b], UNKNOWN_CM, "frame {} bin {b}", s.frame);
            }
        }
        let want = if gone {
            Status::Critical
        } else {
            Status::Active
        };
        assert_eq!(s.status, want, "frame {}", s.frame);
        assert_eq!(s.cameras_ok[2], !gone);
    }
    assert!(seen_lost);
}

#[test]
fn stalled_pipeline_reports_every_sector_unknown_and_critical() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let af = airframe(dir.path(), "");
    let stale_s = f64::from(af.avoidance.stale_after_ms) / 1000.0;
    let steps = replay(
        &af,
        &recording("sim-5cam.mcap"),
        &Replay {
            every: 3,
            camera_lost: &|_, _| false,
            vehicle: hover(1.0),
            // From frame 15 on the detector's output lands later than stale-after.
            latency_s: &|f| if f < 15 { 0.1 } else { stale_s + 0.05 },
            limit: 10,
        },
    );
    assert_eq!(steps.len(), 10);
    for s in steps.iter().filter(|s| s.frame < 15) {
        assert_eq!(s.status, Status::Active, "frame {}", s.frame);
        assert!(
            s.sectors.iter().all(|&d| d != UNKNOWN_CM),
            "frame {}",
            s.frame
        );
    }
    for s in steps.iter().filter(|s| s.frame >= 15) {
        assert!(
            s.sectors.iter().all(|&d| d == UNKNOWN_CM),
            "frame {}: {:?}",
            s.frame,
            s.sectors
        );
        assert_eq!(s.status, Status::Critical, "frame {}", s.frame);
    }
}
