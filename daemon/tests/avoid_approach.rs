//! Scenario: flying at 2 m/s toward a person → TTC and the offboard setpoint.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod avoid_support;

use avoid_support::*;
use halo::avoid::{Avoider, FrameSetInput, SetpointMode};
use halo_config::SetpointFrame;

const DT: f64 = 0.1;
const SPEED: f32 = 2.0;

struct Step {
    truth_ttc: f32,
    ttc: Option<f32>,
    speed: f32,
    heading: f32,
    mode: SetpointMode,
}

/// Approach a person dead ahead from 12 m down to 3 m at 2 m/s.
fn approach(vehicle_velocity_known: bool) -> Vec<Step> {
    let mut a = sim_airframe();
    a.avoidance.offboard = true;
    a.avoidance.cruise_velocity_mps = Some([f64::from(SPEED), 0.0, 0.0]);
    a.avoidance.setpoint_frame = SetpointFrame::BodyNed;
    let mut av = Avoider::from_airframe(&a).unwrap();
    let mut noise = Noise::new(7);
    let mut steps = Vec::new();
    for f in 0..46u64 {
        let range = 12.0 - SPEED * (f as f32 * DT as f32);
        let mut st = state(1.5, [SPEED, 0.0, 0.0]);
        if !vehicle_velocity_known {
            st.velocity_ned_mps = None;
        }
        let t = f as f64 * DT;
        let d = detect(&person(0.0, range), 1.5, 0.1, &mut noise);
        av.process(&FrameSetInput {
            frame: f,
            t_s: t,
            now_s: t + 0.02,
            detections: &[d],
            cameras_ok: &[true; 5],
            vehicle: st,
        });
        let ttc = av.tracker().confirmed().next().and_then(|t| t.ttc_s);
        let cmd = av.plan(t + 0.03, &st).unwrap().unwrap();
        let v = cmd.velocity_mps;
        steps.push(Step {
            truth_ttc: range / SPEED,
            ttc,
            speed: v[0].hypot(v[1]),
            heading: cmd.heading_deg,
            mode: cmd.mode,
        });
    }
    steps
}

#[test]
fn ttc_within_15_percent_of_truth() {
    let steps = approach(true);
    // Confirmed from the third frame set on; every TTC after that is checked.
    for (i, s) in steps.iter().enumerate().skip(2) {
        let ttc = s.ttc.unwrap_or_else(|| panic!("frame {i}: no TTC"));
        let err = (ttc - s.truth_ttc).abs() / s.truth_ttc;
        assert!(err < 0.15, "frame {i}: ttc {ttc} truth {}", s.truth_ttc);
    }
}

#[test]
fn ttc_converges_without_vehicle_velocity() {
    // The filter has to learn the closing speed from the ranges alone.
    let steps = approach(false);
    for (i, s) in steps.iter().enumerate().skip(20) {
        let ttc = s.ttc.unwrap_or_else(|| panic!("frame {i}: no TTC"));
        let err = (ttc - s.truth_ttc).abs() / s.truth_ttc;
        assert!(err < 0.15, "frame {i}: ttc {ttc} truth {}", s.truth_ttc);
    }
}

#[test]
fn setpoint_turns_away_and_slows() {
    let steps = approach(true);
    let first = &steps[0];
    assert_eq!(first.mode, SetpointMode::Clear);
    assert!((first.speed - SPEED).abs() < 1e-3 && first.heading == 0.0);
    let last = steps.last().unwrap();
    assert_eq!(last.mode, SetpointMode::Avoid);
    assert!(
        angle_between(last.heading, 0.0) >= 10.0,
        "heading {}",
        last.heading
    );
    assert!(last.speed < 0.5 * SPEED, "speed {}", last.speed);
    // Speed never rises as the person gets nearer.
    for w in steps.windows(2) {
        assert!(
            w[1].speed <= w[0].speed + 1e-3,
            "{} then {}",
            w[0].speed,
            w[1].speed
        );
    }
}
