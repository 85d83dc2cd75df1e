use super::*;
use crate::avoid::{Aged, Attitude};

const P: OffboardParams = OffboardParams {
    max_speed_mps: 2.0,
    max_vertical_speed_mps: 1.0,
    max_yaw_rate_dps: 45.0,
    guide_angle_deg: 60.0,
    cruise_velocity_mps: Some([2.0, 0.0, 0.0]),
    frame: SetpointFrame::BodyNed,
    stop_distance_m: 0.95,
    inflation_m: 0.65,
    slow_distance_m: 6.95,
    lookahead_s: 2.0,
    ttc_slow_s: 4.0,
    ttc_stop_s: 1.0,
    max_state_age_s: 0.5,
};

fn clear() -> SectorMap {
    SectorMap([2001; NUM_BINS])
}

fn with(bins: impl IntoIterator<Item = usize>, cm: u16) -> SectorMap {
    let mut m = clear();
    bins.into_iter().for_each(|b| m.0[b % NUM_BINS] = cm);
    m
}

fn close(a: [f32; 3], b: [f32; 3]) -> bool {
    a.iter().zip(b.iter()).all(|(x, y)| (x - y).abs() < 1e-3)
}

#[test]
fn free_path_passes_cruise_through() {
    let c = Planner::new(P)
        .plan(&clear(), [], &VehicleState::default())
        .unwrap();
    assert_eq!(c.mode, SetpointMode::Clear);
    assert!(close(c.velocity_mps, [2.0, 0.0, 0.0]), "{c:?}");
}

#[test]
fn far_obstacle_ahead_does_not_block() {
    let c = Planner::new(P)
        .plan(&with(70..=74, 800), [], &VehicleState::default())
        .unwrap();
    assert_eq!((c.mode, c.heading_deg), (SetpointMode::Clear, 0.0));
}

#[test]
fn near_obstacle_ahead_turns_away_and_slows() {
    // Bins 70..=74 (350°..10°) at 3 m; clearance max(0.95, 2 m/s · 2 s) = 4 m.
    // 15° still touches bin 2; 20° (bins 3..=5) is the nearest free bearing.
    let c = Planner::new(P)
        .plan(&with(70..=74, 300), [], &VehicleState::default())
        .unwrap();
    assert_eq!((c.mode, c.heading_deg), (SetpointMode::Avoid, 20.0));
    let v = 2.0 * (3.0 - 0.95) / 6.0;
    let (s, co) = 20f32.to_radians().sin_cos();
    assert!(close(c.velocity_mps, [v * co, v * s, 0.0]), "{c:?}");
}

#[test]
fn boxed_in_or_blind_hovers() {
    let mut pl = Planner::new(P);
    let boxed = pl
        .plan(&with(0..NUM_BINS, 300), [], &VehicleState::default())
        .unwrap();
    assert_eq!(
        (boxed.mode, boxed.velocity_mps),
        (SetpointMode::Hover, [0.0; 3])
    );
    // Unknown is never free.
    let blind = pl
        .plan(&SectorMap::UNKNOWN, [], &VehicleState::default())
        .unwrap();
    assert_eq!(blind.mode, SetpointMode::Hover);
    // Free only beyond the guide angle: hover rather than turn further.
    let wide = pl.plan(
        &with((0..=13).chain(59..72), 300),
        [],
        &VehicleState::default(),
    );
    assert_eq!(wide.unwrap().mode, SetpointMode::Hover);
}

#[test]
fn closing_track_slows_down_and_is_steered_round() {
    let track = Track {
        id: 1,
        class_id: 0,
        hits: 5,
        misses: 0,
        confirmed: true,
        position_m: [4.0, 0.0],
        relative_velocity_mps: [-2.0, 0.0],
        bearing_deg: 0.0,
        range_m: 4.0,
        range_sigma_m: 0.1,
        half_width_deg: 5.0,
        ttc_s: Some(2.0),
    };
    let c = Planner::new(P)
        .plan(&clear(), [&track], &VehicleState::default())
        .unwrap();
    assert_eq!(c.mode, SetpointMode::Avoid);
    // TTC 2 s between stop (1 s) and slow (4 s): a third of the speed.
    let v = c.velocity_mps;
    assert!((v[0].hypot(v[1]) - 2.0 / 3.0).abs() < 1e-4, "{c:?}");
    // Blocked: half width 5° + atan(0.65 / 4 m) ≈ 14.2°, plus the bin and its
    // neighbour that `free` looks at (7.5°): 21.7°, so the first free step is 25°.
    let off = super::diff_deg(c.heading_deg, 0.0).abs();
    assert!((off - 25.0).abs() < 1e-3, "{c:?}");
    assert!((v[1].atan2(v[0]).to_degrees().abs() - off).abs() < 1e-3);
}

#[test]
fn clamps_to_airframe_limits() {
    let p = OffboardParams {
        cruise_velocity_mps: Some([5.0, 0.0, 3.0]),
        ..P
    };
    let c = Planner::new(p)
        .plan(&clear(), [], &VehicleState::default())
        .unwrap();
    assert!(close(c.velocity_mps, [2.0, 0.0, 1.0]), "{c:?}");
}

#[test]
fn rejects_non_finite_and_hovers_without_input() {
    let p = OffboardParams {
        cruise_velocity_mps: Some([f32::NAN, 0.0, 0.0]),
        ..P
    };
    let e = Planner::new(p).plan(&clear(), [], &VehicleState::default());
    assert_eq!(e, Err(PlanError::NonFinite("desired velocity")));
    let p = OffboardParams {
        cruise_velocity_mps: None,
        ..P
    };
    let c = Planner::new(p)
        .plan(&clear(), [], &VehicleState::default())
        .unwrap();
    assert_eq!(c.mode, SetpointMode::Hover);
}

#[test]
fn autopilot_setpoint_in_local_ned() {
    let p = OffboardParams {
        frame: SetpointFrame::LocalNed,
        ..P
    };
    let east = VehicleState {
        attitude: Some(Aged::new(
            Attitude {
                yaw_rad: 90f32.to_radians(),
                ..Attitude::LEVEL
            },
            0.0,
        )),
        setpoint_velocity_ned_mps: Some(Aged::new([1.0, 0.0, 0.0], 0.0)),
        ..VehicleState::default()
    };
    // Heading east, the northward setpoint points left (270°); the map blocks the left.
    // Clearance max(0.95, 1 m/s · 2 s) = 2 m; 1.5 m blocks 250°..290°, so 300° is nearest
    // (right before left on a tie).
    let map = with(50..=58, 150);
    let c = Planner::new(p).plan(&map, [], &east).unwrap();
    assert_eq!(c.frame, SetpointFrame::LocalNed);
    assert_eq!(c.mode, SetpointMode::Avoid);
    assert_eq!(c.heading_deg, 300.0);
    // 300° relative to an east heading is north-north-east.
    assert!(c.velocity_mps[0] > 0.0 && c.velocity_mps[1] > 0.0, "{c:?}");
    assert!(c.velocity_mps[0] > c.velocity_mps[1], "{c:?}");
    // Without attitude a local-NED setpoint cannot be expressed: hover.
    let blind = VehicleState {
        attitude: None,
        ..east
    };
    assert_eq!(
        Planner::new(p).plan(&map, [], &blind).unwrap().mode,
        SetpointMode::Hover
    );
}

#[test]
fn autopilot_setpoint_without_heading_hovers_instead_of_cruising() {
    let st = VehicleState {
        setpoint_velocity_ned_mps: Some(Aged::new([1.0, 0.0, 0.0], 0.0)),
        ..VehicleState::default()
    };
    let c = Planner::new(P).plan(&clear(), [], &st).unwrap();
    assert_eq!((c.mode, c.velocity_mps), (SetpointMode::Hover, [0.0; 3]));
    // A stale setpoint is no setpoint: cruise applies.
    let old = VehicleState {
        setpoint_velocity_ned_mps: Some(Aged::new([1.0, 0.0, 0.0], 2.0)),
        ..VehicleState::default()
    };
    assert_eq!(
        Planner::new(P).plan(&clear(), [], &old).unwrap().mode,
        SetpointMode::Clear
    );
}
