//! Scenario: static obstacles around a hovering vehicle → sector map.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod avoid_support;

use avoid_support::*;
use halo::avoid::{
    Aged, Attitude, Avoider, DetectionReport, FrameSetInput, RangeMethod, ReplayLine, Status,
};

const HZ: f64 = 10.0;

/// Run `frames` frame sets of the same scene; returns the avoider after the last.
fn run(scene: &[Obstacle], frames: u64, seed: u64) -> Avoider {
    let a = sim_airframe();
    let mut av = Avoider::from_airframe(&a).unwrap();
    let mut noise = Noise::new(seed);
    let st = state(1.5, [0.0; 3]);
    for f in 0..frames {
        let dets: Vec<_> = scene
            .iter()
            .map(|o| detect(o, 1.5, 0.2, &mut noise))
            .collect();
        let t = f as f64 / HZ;
        av.process(&FrameSetInput {
            frame: f,
            t_s: t,
            now_s: t + 0.05,
            detections: &dets,
            cameras_ok: &[true; 5],
            vehicle: st,
        });
    }
    av
}

fn assert_obstacle(map: &[u16; 72], centre: usize, truth_cm: f32, far_deg: f32, bearing: f32) {
    for b in centre - 1..=centre + 1 {
        let d = f32::from(map[b]);
        assert!(
            (d - truth_cm).abs() <= 0.25 * truth_cm,
            "bin {b}: {d} cm vs {truth_cm}: {map:?}"
        );
    }
    for (b, &d) in map.iter().enumerate() {
        if angle_between(b as f32 * 5.0, bearing) > far_deg {
            assert_eq!(d, 2001, "bin {b} far from the obstacle: {map:?}");
        }
    }
}

#[test]
fn person_at_40_deg_8_m() {
    let av = run(&[person(40.0, 8.0)], 10, 1);
    assert_eq!(av.tracker().confirmed().count(), 1);
    assert_obstacle(&av.output().sectors.0, 8, 800.0, 20.0, 40.0);
}

#[test]
fn car_at_200_deg_15_m() {
    let av = run(&[car(200.0, 15.0)], 10, 2);
    assert_obstacle(&av.output().sectors.0, 40, 1500.0, 20.0, 200.0);
}

#[test]
fn person_and_car_together_and_cups_ignored() {
    let cup = Obstacle {
        class_id: CUP,
        bearing_deg: 300.0,
        range_m: 2.0,
        height_m: 0.1,
        width_m: 0.1,
    };
    let av = run(&[person(40.0, 8.0), car(200.0, 15.0), cup], 10, 3);
    let map = &av.output().sectors.0;
    for b in 7..=9 {
        assert!((600..=1000).contains(&map[b]), "{map:?}");
    }
    for b in 39..=41 {
        assert!((1125..=1875).contains(&map[b]), "{map:?}");
    }
    // Not an obstacle class: ranged and reported, never painted.
    assert!(map[58..=62].iter().all(|&d| d == 2001), "{map:?}");
    assert_eq!(av.output().ranged.len(), 3);
    assert_eq!(av.tracker().confirmed().count(), 2);
}

#[test]
fn obstacle_straddling_zero_matches_hand_computation() {
    // Person at 358°, 5 m, 0.5 m wide, no jitter: half-width atan(0.25/5) = 2.86°,
    // inflation atan((0.35 + 0.3)/5) = 7.41°, so bins with centre offsets in
    // (−12.77°, 12.77°]: 350°, 355°, 0°, 5°, 10° → bins 70, 71, 0, 1, 2.
    let a = sim_airframe();
    let mut av = Avoider::from_airframe(&a).unwrap();
    let o = person(358.0, 5.0);
    for f in 0..3 {
        let d = detect(&o, 1.5, 0.0, &mut Noise::new(0));
        av.process(&FrameSetInput {
            frame: f,
            t_s: f as f64 * 0.1,
            now_s: f as f64 * 0.1,
            detections: &[d],
            cameras_ok: &[true; 5],
            vehicle: state(1.5, [0.0; 3]),
        });
    }
    let map = av.output().sectors.0;
    let painted: Vec<(usize, u16)> = map
        .iter()
        .copied()
        .enumerate()
        .filter(|&(_, d)| d != 2001)
        .collect();
    assert_eq!(
        painted,
        vec![(0, 500), (1, 500), (2, 500), (70, 500), (71, 500)]
    );
}

#[test]
fn replay_line_for_a_frame_set() {
    let a = sim_airframe();
    let av = run(&[person(40.0, 8.0)], 5, 4);
    let out = av.output();
    let dets: Vec<_> = out
        .ranged
        .iter()
        .map(|r| DetectionReport::new(r, &a.detector.classes))
        .collect();
    let line = ReplayLine::new(
        out.frame,
        out.t_s,
        &dets,
        &out.sectors,
        Status::Active,
        &[true; 5],
    );
    let mut buf = Vec::new();
    line.write_to(&mut buf).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&buf).unwrap();
    assert_eq!(v["frame"], 4);
    assert_eq!(v["detections"][0]["class"], "person");
    let r = v["detections"][0]["range_m"].as_f64().unwrap();
    assert!((r - 8.0).abs() < 1.0, "{r}");
    assert_eq!(v["obstacle_distance_cm"].as_array().unwrap().len(), 72);
    assert_eq!(v["status"], "ACTIVE");
}

#[test]
fn tilted_vehicle_keeps_sectors_level() {
    // Nose up 8°, right wing down 5°: uncompensated, the person's feet would sit
    // ~6° lower and the ground plane would put it at ~5 m instead of 8 m.
    let att = Attitude {
        roll_rad: 5f32.to_radians(),
        pitch_rad: 8f32.to_radians(),
        yaw_rad: 0.0,
    };
    let a = sim_airframe();
    let mut av = Avoider::from_airframe(&a).unwrap();
    let mut st = state(1.5, [0.0; 3]);
    st.attitude = Some(Aged::new(att, 0.01));
    let d = detect_tilted(&person(40.0, 8.0), 1.5, &att);
    assert!(
        angle_between(d.bearing_deg, 40.0) > 1.0,
        "tilt moves the body bearing: {d:?}"
    );
    for f in 0..5 {
        let t = f as f64 * 0.1;
        av.process(&FrameSetInput {
            frame: f,
            t_s: t,
            now_s: t,
            detections: &[d],
            cameras_ok: &[true; 5],
            vehicle: st,
        });
    }
    let r = av.output().ranged[0];
    assert_eq!(r.method, RangeMethod::GroundPlane);
    // The box is axis-aligned in body angles, so under roll its bottom edge is
    // not exactly below the feet: a few percent.
    assert!(
        (r.range_m - 8.0).abs() < 0.3 && angle_between(r.bearing_deg, 40.0) < 0.1,
        "{r:?}"
    );
    assert_obstacle(&av.output().sectors.0, 8, 800.0, 20.0, 40.0);
}
