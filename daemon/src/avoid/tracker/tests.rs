use super::*;
use crate::avoid::{Aged, Attitude, Detection, RangeMethod};

fn ranged(class_id: u16, bearing_deg: f32, range_m: f32) -> RangedDetection {
    RangedDetection {
        detection: Detection {
            class_id,
            score: 0.9,
            bearing_deg,
            elevation_deg: 0.0,
            width_deg: 4.0,
            height_deg: 10.0,
            bottom_elevation_deg: -5.0,
        },
        bearing_deg,
        elevation_deg: 0.0,
        range_m,
        sigma_m: 0.1 * range_m,
        noise_sigma_m: 0.1 * range_m,
        method: RangeMethod::ClassHeight,
    }
}

fn moving(vn: f32) -> VehicleState {
    VehicleState {
        attitude: Some(Aged::new(Attitude::LEVEL, 0.0)),
        velocity_ned_mps: Some(Aged::new([vn, 0.0, 0.0], 0.0)),
        ..VehicleState::default()
    }
}

#[test]
fn confirms_after_n_hits_and_keeps_its_id() {
    let mut t = Tracker::new(TrackerParams::default());
    let s = VehicleState::default();
    for k in 0..3 {
        let st = t.update(k as f64 * 0.1, &[ranged(0, 40.0, 8.0)], &s);
        assert_eq!(t.tracks().count(), 1);
        assert_eq!(t.confirmed().count(), usize::from(k == 2), "frame {k}");
        assert_eq!(st.created, usize::from(k == 0));
    }
    let tr = t.confirmed().next().unwrap();
    assert_eq!(tr.id, 1);
    assert!(
        (tr.range_m - 8.0).abs() < 0.1 && (tr.bearing_deg - 40.0).abs() < 0.5,
        "{tr:?}"
    );
}

#[test]
fn tentative_dies_on_a_miss_confirmed_coasts() {
    let p = TrackerParams {
        confirm_hits: 2,
        coast_misses: 3,
        ..TrackerParams::default()
    };
    let mut t = Tracker::new(p);
    let s = VehicleState::default();
    t.update(0.0, &[ranged(0, 10.0, 5.0)], &s);
    t.update(0.1, &[], &s);
    assert_eq!(t.tracks().count(), 0);

    t.update(1.0, &[ranged(0, 10.0, 5.0)], &s);
    t.update(1.1, &[ranged(0, 10.0, 5.0)], &s);
    for k in 0..3 {
        t.update(1.2 + 0.1 * k as f64, &[], &s);
        assert_eq!(t.confirmed().count(), 1, "coast {k}");
    }
    let st = t.update(1.6, &[], &s);
    assert_eq!((t.tracks().count(), st.deleted), (0, 1));
}

#[test]
fn separate_obstacles_and_classes_get_separate_tracks() {
    let mut t = Tracker::new(TrackerParams::default());
    let s = VehicleState::default();
    let dets = [
        ranged(0, 40.0, 8.0),
        ranged(2, 200.0, 15.0),
        ranged(2, 40.0, 8.0),
    ];
    for k in 0..3 {
        t.update(k as f64 * 0.1, &dets, &s);
    }
    assert_eq!(t.confirmed().count(), 3);
    let mut ids: Vec<u32> = t.tracks().map(|t| t.id).collect();
    ids.sort_unstable();
    assert_eq!(ids, vec![1, 2, 3]);
}

#[test]
fn far_jump_is_gated_out() {
    let mut t = Tracker::new(TrackerParams::default());
    let s = VehicleState::default();
    t.update(0.0, &[ranged(0, 40.0, 8.0)], &s);
    let st = t.update(0.1, &[ranged(0, 120.0, 8.0)], &s);
    assert_eq!((st.associated, st.created, st.deleted), (0, 1, 1));
}

#[test]
fn ttc_uses_vehicle_velocity() {
    let mut t = Tracker::new(TrackerParams::default());
    let s = moving(2.0);
    let mut truth = 0.0;
    for k in 0..10 {
        let r = 12.0 - 0.2 * k as f32;
        truth = r / 2.0;
        t.update(k as f64 * 0.1, &[ranged(0, 0.0, r)], &s);
    }
    let ttc = t.confirmed().next().unwrap().ttc_s.unwrap();
    assert!(
        (ttc - truth).abs() / truth < 0.05,
        "ttc {ttc} truth {truth}"
    );
}

#[test]
fn receding_obstacle_has_no_ttc() {
    let mut t = Tracker::new(TrackerParams::default());
    let s = moving(-2.0);
    for k in 0..5 {
        t.update(k as f64 * 0.1, &[ranged(0, 0.0, 5.0 + 0.2 * k as f32)], &s);
    }
    assert_eq!(t.confirmed().next().unwrap().ttc_s, None);
}

#[test]
fn yaw_turn_moves_tracks_in_the_level_frame() {
    let mut t = Tracker::new(TrackerParams::default());
    let yawed = |deg: f32| VehicleState {
        attitude: Some(Aged::new(
            Attitude {
                yaw_rad: deg.to_radians(),
                ..Attitude::LEVEL
            },
            0.0,
        )),
        ..VehicleState::default()
    };
    t.update(0.0, &[ranged(0, 40.0, 8.0)], &yawed(0.0));
    // Vehicle turned 30° right; the obstacle now appears at 10° and must still match.
    let st = t.update(0.1, &[ranged(0, 10.0, 8.0)], &yawed(30.0));
    assert_eq!(st.associated, 1);
    let tr = t.tracks().next().unwrap();
    assert!((tr.bearing_deg - 10.0).abs() < 0.5, "{tr:?}");
}

#[test]
fn capacity_is_bounded() {
    let mut t = Tracker::new(TrackerParams::default());
    let dets: Vec<_> = (0..40).map(|i| ranged(0, i as f32 * 9.0, 10.0)).collect();
    let st = t.update(0.0, &dets, &VehicleState::default());
    assert_eq!(t.tracks().count(), MAX_TRACKS);
    // Tentative tracks make way for newer detections; none are lost silently.
    assert_eq!(st.created + st.dropped, 40);
}
