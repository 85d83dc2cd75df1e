//! Offboard avoidance: steer the desired velocity to the nearest free
//! direction within the guide angle (VFH-style, on the sector map), slow down
//! with distance and time-to-collision, hover when boxed in.
//!
//! Unknown bins (UINT16_MAX) count as blocked: the planner never flies into
//! what the cameras cannot see. The link applies its own safety gate on top.

use super::geometry::{bin_centre_deg, bin_of, diff_deg, level_to_ned, ned_to_level};
use super::sectors::UNKNOWN_CM;
use super::{SectorMap, Track, VehicleState, BIN_DEG, MAX_TRACKS, NUM_BINS};
use halo_config::{Airframe, SetpointFrame};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffboardParams {
    pub max_speed_mps: f32,
    pub max_vertical_speed_mps: f32,
    pub max_yaw_rate_dps: f32,
    pub guide_angle_deg: f32,
    /// Desired velocity (body FRD) when the autopilot gives none.
    pub cruise_velocity_mps: Option<[f32; 3]>,
    pub frame: SetpointFrame,
    /// Closer than this (sector distance) a direction is blocked at any speed.
    pub stop_distance_m: f32,
    /// Vehicle radius plus margin: how far a closing track's bearing is widened.
    pub inflation_m: f32,
    /// Speed falls linearly from full at this distance to zero at `stop_distance_m`.
    pub slow_distance_m: f32,
    /// A direction must be clear for this many seconds of travel.
    pub lookahead_s: f32,
    /// Speed falls linearly from full at `ttc_slow_s` to zero at `ttc_stop_s`.
    pub ttc_slow_s: f32,
    pub ttc_stop_s: f32,
    /// Vehicle state older than this is not used.
    pub max_state_age_s: f32,
}

impl OffboardParams {
    pub fn from_airframe(a: &Airframe) -> Self {
        let av = &a.avoidance;
        let stop = (av.min_distance_m + a.vehicle.radius_m + av.sector_inflation_m) as f32;
        let max_speed = av.max_speed_mps as f32;
        Self {
            max_speed_mps: max_speed,
            max_vertical_speed_mps: av.max_vertical_speed_mps as f32,
            max_yaw_rate_dps: av.max_yaw_rate_dps as f32,
            guide_angle_deg: av.guide_angle_deg as f32,
            cruise_velocity_mps: av.cruise_velocity_mps.map(|v| v.map(|c| c as f32)),
            frame: av.setpoint_frame,
            stop_distance_m: stop,
            inflation_m: (a.vehicle.radius_m + av.sector_inflation_m) as f32,
            slow_distance_m: stop + av.brake_time_s as f32 * max_speed,
            lookahead_s: av.lookahead_s as f32,
            ttc_slow_s: av.ttc_slow_s as f32,
            ttc_stop_s: av.ttc_stop_s as f32,
            max_state_age_s: 0.5,
        }
    }
}

/// What the planner decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetpointMode {
    /// Desired direction is free and nothing is near: passed through (clamped).
    Clear,
    /// Steered away from and/or slowed for obstacles.
    Avoid,
    /// Boxed in, no desired velocity, or no heading to express it in: hold.
    Hover,
}

/// A velocity setpoint for the link to send (after its own safety gate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityCommand {
    /// Frame of `velocity_mps`: local NED, or body NED (yaw-aligned, level).
    pub frame: SetpointFrame,
    pub velocity_mps: [f32; 3],
    pub yaw_rate_dps: f32,
    pub mode: SetpointMode,
    /// Chosen horizontal direction, level-frame bearing.
    pub heading_deg: f32,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PlanError {
    #[error("non-finite {0}")]
    NonFinite(&'static str),
}

#[derive(Debug, Clone)]
pub struct Planner {
    params: OffboardParams,
    /// Side last steered to (−1 left, +1 right), to break ties without flip-flopping.
    last_side: f32,
}

impl Planner {
    pub fn new(params: OffboardParams) -> Self {
        Self {
            params,
            last_side: 1.0,
        }
    }

    pub fn params(&self) -> &OffboardParams {
        &self.params
    }

    /// One setpoint from the current map, confirmed tracks and vehicle state.
    pub fn plan<'a>(
        &mut self,
        map: &SectorMap,
        tracks: impl IntoIterator<Item = &'a Track>,
        state: &VehicleState,
    ) -> Result<VelocityCommand, PlanError> {
        let p = self.params;
        let age = p.max_state_age_s;
        let yaw = state
            .attitude
            .and_then(|a| a.fresh(age))
            .map(|a| a.yaw_rad)
            .filter(|y| y.is_finite());
        let desired = match (
            state.setpoint_velocity_ned_mps.and_then(|v| v.fresh(age)),
            yaw,
        ) {
            (Some(v), Some(y)) => Some(ned_to_level(v, y)),
            // The autopilot wants something we cannot orient: do not guess.
            (Some(_), None) => return Ok(self.hover(0.0)),
            (None, _) => p.cruise_velocity_mps,
        };
        let Some(desired) = desired else {
            return Ok(self.hover(0.0));
        };
        if !desired.iter().all(|c| c.is_finite()) {
            return Err(PlanError::NonFinite("desired velocity"));
        }
        if p.frame == SetpointFrame::LocalNed && yaw.is_none() {
            return Ok(self.hover(0.0));
        }
        let speed = desired[0].hypot(desired[1]).min(p.max_speed_mps);
        let vz = desired[2].clamp(-p.max_vertical_speed_mps, p.max_vertical_speed_mps);
        let want = desired[1].atan2(desired[0]).to_degrees();
        if speed < 1e-3 {
            return self.finish([0.0, 0.0, vz], SetpointMode::Clear, want, yaw);
        }
        let clearance = p.stop_distance_m.max(speed * p.lookahead_s);
        // Something that will reach us within ttc_slow_s blocks its bearings
        // however far it still is: steer round it, not only brake for it.
        let mut tracks_near: heapless::Vec<&Track, MAX_TRACKS> = heapless::Vec::new();
        let mut closing: heapless::Vec<(f32, f32), MAX_TRACKS> = heapless::Vec::new();
        for t in tracks.into_iter().filter(|t| t.confirmed) {
            if t.ttc_s.is_some_and(|ttc| ttc < p.ttc_slow_s) && t.range_m > 1e-3 {
                let half = t.half_width_deg + (p.inflation_m / t.range_m).atan().to_degrees();
                let _ = closing.push((t.bearing_deg, half));
            }
            let _ = tracks_near.push(t);
        }
        let Some(heading) = self.choose(map, want, clearance, &closing) else {
            return Ok(self.hover(want));
        };
        let near = nearest_m(map, heading);
        let span = (p.slow_distance_m - p.stop_distance_m).max(1e-3);
        let by_distance = ((near - p.stop_distance_m) / span).clamp(0.0, 1.0);
        let ttc = tracks_near
            .iter()
            .filter(|t| diff_deg(t.bearing_deg, heading).abs() < 90.0)
            .filter_map(|t| t.ttc_s)
            .fold(f32::INFINITY, f32::min);
        let tspan = (p.ttc_slow_s - p.ttc_stop_s).max(1e-3);
        let by_ttc = ((ttc - p.ttc_stop_s) / tspan).clamp(0.0, 1.0);
        let scale = by_distance.min(by_ttc);
        let v = speed * scale;
        let turned = diff_deg(heading, want).abs() > 1e-3;
        let mode = if turned || scale < 1.0 {
            SetpointMode::Avoid
        } else {
            SetpointMode::Clear
        };
        let (s, c) = heading.to_radians().sin_cos();
        self.finish([v * c, v * s, vz], mode, heading, yaw)
    }

    /// Nearest free bearing to `want` within the guide angle, in 5° steps;
    /// `closing` lists (bearing, half-width) of tracks about to arrive.
    fn choose(
        &mut self,
        map: &SectorMap,
        want: f32,
        clearance: f32,
        closing: &[(f32, f32)],
    ) -> Option<f32> {
        let steps = (self.params.guide_angle_deg / BIN_DEG).floor() as i32;
        let open = |b: f32| free(map, b, clearance) && !closing_blocks(closing, b);
        if open(want) {
            return Some(want);
        }
        for k in 1..=steps {
            let off = k as f32 * BIN_DEG;
            let first = self.last_side;
            for side in [first, -first] {
                let b = want + side * off;
                if open(b) {
                    self.last_side = side;
                    return Some(b);
                }
            }
        }
        None
    }

    fn hover(&self, heading: f32) -> VelocityCommand {
        VelocityCommand {
            frame: self.params.frame,
            velocity_mps: [0.0; 3],
            yaw_rate_dps: 0.0,
            mode: SetpointMode::Hover,
            heading_deg: heading.rem_euclid(360.0),
        }
    }

    fn finish(
        &self,
        level: [f32; 3],
        mode: SetpointMode,
        heading: f32,
        yaw: Option<f32>,
    ) -> Result<VelocityCommand, PlanError> {
        let p = &self.params;
        let v = match (p.frame, yaw) {
            (SetpointFrame::LocalNed, Some(y)) => level_to_ned(level, y),
            _ => level,
        };
        let cmd = VelocityCommand {
            frame: p.frame,
            velocity_mps: v,
            yaw_rate_dps: 0.0f32.clamp(-p.max_yaw_rate_dps, p.max_yaw_rate_dps),
            mode,
            heading_deg: heading.rem_euclid(360.0),
        };
        if cmd.velocity_mps.iter().all(|c| c.is_finite()) {
            Ok(cmd)
        } else {
            Err(PlanError::NonFinite("velocity command"))
        }
    }
}

/// Sector distance in metres; unknown bins count as touching.
fn bin_m(map: &SectorMap, bin: usize) -> f32 {
    match map.0[bin % NUM_BINS] {
        UNKNOWN_CM => 0.0,
        cm => f32::from(cm) / 100.0,
    }
}

/// A bearing is free when its bin and both neighbours are clear beyond `clearance`.
fn free(map: &SectorMap, bearing: f32, clearance: f32) -> bool {
    let b = bin_of(bearing);
    [NUM_BINS - 1, 0, 1]
        .iter()
        .all(|&o| bin_m(map, b + o) > clearance)
}

/// Whether a closing track overlaps the bins `free` looks at (bin ± 1).
fn closing_blocks(closing: &[(f32, f32)], bearing: f32) -> bool {
    let reach = 1.5 * BIN_DEG;
    closing
        .iter()
        .any(|&(b, half)| diff_deg(b, bearing).abs() < half + reach)
}

/// Nearest known obstacle within ±90° of `heading` (infinite if none).
fn nearest_m(map: &SectorMap, heading: f32) -> f32 {
    (0..NUM_BINS)
        .filter(|&i| diff_deg(bin_centre_deg(i), heading).abs() <= 90.0)
        .filter(|&i| map.0[i] != UNKNOWN_CM)
        .map(|i| bin_m(map, i))
        .fold(f32::INFINITY, f32::min)
}

#[cfg(test)]
mod tests;
