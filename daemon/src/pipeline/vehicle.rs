//! The link's vehicle snapshot in the avoidance stage's terms.

use crate::avoid::{Aged, Attitude, VehicleState};
use halo_hal::link::VehicleSnapshot;

/// Readings older than this are not used at all (avoidance applies its own,
/// tighter limits on top).
const MAX_AGE_NS: u64 = 2_000_000_000;

pub fn state(s: &VehicleSnapshot, now_ns: u64) -> VehicleState {
    let age = |rx: Option<u64>| rx.map(|a| a as f32 * 1e-9);
    let attitude = s.attitude.fresh(now_ns, MAX_AGE_NS).and_then(|a| {
        Some(Aged::new(
            Attitude {
                roll_rad: a.roll,
                pitch_rad: a.pitch,
                yaw_rad: a.yaw,
            },
            age(s.attitude.age_ns(now_ns))?,
        ))
    });
    let velocity_ned_mps = s.local_position.fresh(now_ns, MAX_AGE_NS).and_then(|p| {
        Some(Aged::new(
            [p.vx, p.vy, p.vz],
            age(s.local_position.age_ns(now_ns))?,
        ))
    });
    let height_above_ground_m = s
        .altitude_above_ground(now_ns, MAX_AGE_NS)
        .map(|(h, _)| Aged::new(h, 0.0));
    VehicleState {
        attitude,
        velocity_ned_mps,
        height_above_ground_m,
        setpoint_velocity_ned_mps: None,
    }
}
