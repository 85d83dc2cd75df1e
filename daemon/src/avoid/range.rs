//! Range per detection: from the class's nominal height, and from the ground
//! plane when the box bottom lies below the horizon; the smaller one wins.

use super::geometry::level_angles;
use super::{Attitude, Detection, VehicleState};
use halo_config::Airframe;

/// Height assumed for a class id outside `detector.classes`. The typed config
/// folds `detector.default-height-m` into `class_height_m` and does not keep it,
/// so this mirrors that key's documented default.
pub const DEFAULT_HEIGHT_M: f32 = 1.0;

/// How a range was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RangeMethod {
    /// Nominal class height over the box's angular height.
    ClassHeight,
    /// Box bottom on the ground plane, from height above ground and attitude.
    GroundPlane,
}

/// A detection with its level-frame direction and horizontal range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangedDetection {
    pub detection: Detection,
    /// Level-frame bearing of the box centre, [0, 360).
    pub bearing_deg: f32,
    /// Level-frame elevation of the box centre.
    pub elevation_deg: f32,
    /// Horizontal distance from the vehicle.
    pub range_m: f32,
    /// One-sigma uncertainty of `range_m`.
    pub sigma_m: f32,
    /// The part of `sigma_m` that changes from frame to frame (box-edge
    /// jitter). The rest (the object's real height against the class's
    /// nominal one, height-above-ground and attitude offsets) stays put from
    /// frame to frame, so the tracker filters on this part only.
    pub noise_sigma_m: f32,
    pub method: RangeMethod,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RangeParams {
    /// Nominal height per class id.
    pub class_height_m: Vec<f32>,
    pub default_height_m: f32,
    /// Relative spread of real heights around the nominal one (one sigma).
    pub height_rel_sigma: f32,
    /// One-sigma error of a box edge, degrees.
    pub edge_sigma_deg: f32,
    /// One-sigma attitude error, degrees.
    pub attitude_sigma_deg: f32,
    /// One-sigma height-above-ground error: absolute part, metres ...
    pub hag_sigma_m: f32,
    /// ... and relative part.
    pub hag_rel_sigma: f32,
    /// Box bottoms less than this far below the horizon give no ground range
    /// (the range blows up there and attitude error dominates).
    pub min_depression_deg: f32,
    /// Attitude / height samples older than this are not used.
    pub max_state_age_s: f32,
}

impl RangeParams {
    pub fn from_airframe(a: &Airframe) -> Self {
        Self {
            class_height_m: a
                .detector
                .class_height_m
                .iter()
                .map(|&h| h as f32)
                .collect(),
            default_height_m: a.detector.default_height_m as f32,
            ..Self::default()
        }
    }

    fn height_of(&self, class_id: u16) -> f32 {
        self.class_height_m
            .get(usize::from(class_id))
            .copied()
            .unwrap_or(self.default_height_m)
    }

    /// Range one detection; `None` when the box is degenerate or not finite.
    pub fn range(&self, det: &Detection, state: &VehicleState) -> Option<RangedDetection> {
        if !det.is_finite() || det.height_deg <= 0.0 {
            return None;
        }
        let att = state.attitude.and_then(|a| a.fresh(self.max_state_age_s));
        let att = att.filter(Attitude::is_finite);
        let (bearing_deg, elevation_deg) =
            level_angles(det.bearing_deg, det.elevation_deg, att.as_ref());
        let (_, bottom) = level_angles(det.bearing_deg, det.bottom_elevation_deg, att.as_ref());
        let (_, top) = level_angles(det.bearing_deg, det.top_elevation_deg(), att.as_ref());

        let by_class = self.by_class_height(det.class_id, top, bottom);
        let by_ground = match (att, state.height_above_ground_m) {
            (Some(_), Some(h)) => h
                .fresh(self.max_state_age_s)
                .and_then(|h| self.by_ground(h, bottom)),
            _ => None,
        };
        let ((range_m, sigma_m, noise_sigma_m), method) = match (by_class, by_ground) {
            (Some(c), Some(g)) if g.0 < c.0 => (g, RangeMethod::GroundPlane),
            (Some(c), _) => (c, RangeMethod::ClassHeight),
            (None, Some(g)) => (g, RangeMethod::GroundPlane),
            (None, None) => return None,
        };
        Some(RangedDetection {
            detection: *det,
            bearing_deg,
            elevation_deg,
            range_m,
            sigma_m,
            noise_sigma_m,
            method,
        })
    }

    /// Horizontal distance at which an object of the class's height spans
    /// the box from `bottom` to `top` (level elevations, degrees).
    /// Returns (range, sigma, per-frame sigma).
    fn by_class_height(&self, class_id: u16, top: f32, bottom: f32) -> Option<(f32, f32, f32)> {
        let span = top.to_radians().tan() - bottom.to_radians().tan();
        if span.is_nan() || span <= 1e-4 {
            return None;
        }
        let d = self.height_of(class_id) / span;
        // Both edges err independently.
        let span_sigma = core::f32::consts::SQRT_2 * self.edge_sigma_deg.to_radians();
        let rel = self.height_rel_sigma.hypot(span_sigma / span);
        Some((d, d * rel, d * span_sigma / span))
    }

    /// Returns (range, sigma, per-frame sigma).
    fn by_ground(&self, hag_m: f32, bottom: f32) -> Option<(f32, f32, f32)> {
        let dep = -bottom;
        if !(hag_m > 0.0 && hag_m.is_finite()) || dep < self.min_depression_deg || dep >= 90.0 {
            return None;
        }
        let t = dep.to_radians();
        let d = hag_m / t.tan();
        let sh = self.hag_sigma_m + self.hag_rel_sigma * hag_m;
        let st = self
            .attitude_sigma_deg
            .hypot(self.edge_sigma_deg)
            .to_radians();
        let sin2 = t.sin() * t.sin();
        let sigma = (sh / t.tan()).hypot(hag_m * st / sin2);
        let noise = hag_m * self.edge_sigma_deg.to_radians() / sin2;
        Some((d, sigma, noise))
    }
}

impl Default for RangeParams {
    fn default() -> Self {
        Self {
            class_height_m: Vec::new(),
            default_height_m: DEFAULT_HEIGHT_M,
            height_rel_sigma: 0.2,
            edge_sigma_deg: 0.3,
            attitude_sigma_deg: 1.0,
            hag_sigma_m: 0.1,
            hag_rel_sigma: 0.05,
            min_depression_deg: 1.0,
            max_state_age_s: 0.5,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::avoid::Aged;

    /// A box of an object `h` metres tall standing on the ground `d` metres
    /// away, seen from `cam_h` metres up, level.
    fn det(class_id: u16, d: f32, h: f32, cam_h: f32) -> Detection {
        let bottom = (-cam_h / d).atan().to_degrees();
        let top = ((h - cam_h) / d).atan().to_degrees();
        Detection {
            class_id,
            score: 0.9,
            bearing_deg: 30.0,
            elevation_deg: (top + bottom) / 2.0,
            width_deg: 4.0,
            height_deg: top - bottom,
            bottom_elevation_deg: bottom,
        }
    }

    fn params() -> RangeParams {
        RangeParams {
            class_height_m: vec![1.7, 1.5],
            ..RangeParams::default()
        }
    }

    #[test]
    fn class_height_range_is_exact_for_exact_boxes() {
        let r = params()
            .range(&det(0, 8.0, 1.7, 1.0), &VehicleState::default())
            .unwrap();
        assert!((r.range_m - 8.0).abs() < 0.01, "{r:?}");
        assert_eq!(r.method, RangeMethod::ClassHeight);
        assert!(r.sigma_m > 1.0 && r.sigma_m < 3.0, "{}", r.sigma_m);
    }

    #[test]
    fn unknown_class_uses_default_height() {
        let r = params()
            .range(&det(77, 5.0, 1.0, 0.5), &VehicleState::default())
            .unwrap();
        assert!((r.range_m - 5.0).abs() < 0.01, "{r:?}");
    }

    #[test]
    fn ground_plane_wins_when_smaller() {
        // A 1 m object of a 1.7 m class: its class range is too far, the ground's is right.
        let state = VehicleState {
            attitude: Some(Aged::new(Attitude::LEVEL, 0.0)),
            height_above_ground_m: Some(Aged::new(2.0, 0.0)),
            ..VehicleState::default()
        };
        let r = params()
            .range(&det(0, 6.0, 1.7 * 0.6, 2.0), &state)
            .unwrap();
        assert_eq!(r.method, RangeMethod::GroundPlane);
        assert!((r.range_m - 6.0).abs() < 0.01, "{r:?}");
    }

    #[test]
    fn stale_height_is_ignored() {
        let state = VehicleState {
            attitude: Some(Aged::new(Attitude::LEVEL, 0.0)),
            height_above_ground_m: Some(Aged::new(2.0, 5.0)),
            ..VehicleState::default()
        };
        let r = params().range(&det(0, 6.0, 1.0, 2.0), &state).unwrap();
        assert_eq!(r.method, RangeMethod::ClassHeight);
    }

    #[test]
    fn pitch_is_compensated_in_ground_range() {
        // Nose 5° down: the camera sees the bottom 5° higher than level.
        let mut d = det(0, 10.0, 1.7, 2.0);
        d.bearing_deg = 0.0;
        d.bottom_elevation_deg += 5.0;
        d.elevation_deg += 5.0;
        let state = VehicleState {
            attitude: Some(Aged::new(
                Attitude {
                    roll_rad: 0.0,
                    pitch_rad: (-5f32).to_radians(),
                    yaw_rad: 0.0,
                },
                0.0,
            )),
            height_above_ground_m: Some(Aged::new(2.0, 0.0)),
            ..VehicleState::default()
        };
        let r = params().range(&d, &state).unwrap();
        assert!((r.range_m - 10.0).abs() < 0.2, "{r:?}");
    }

    #[test]
    fn degenerate_boxes_are_rejected() {
        let mut d = det(0, 8.0, 1.7, 1.0);
        d.height_deg = 0.0;
        assert!(params().range(&d, &VehicleState::default()).is_none());
        d.height_deg = f32::NAN;
        assert!(params().range(&d, &VehicleState::default()).is_none());
    }
}
