//! Angles and rotations shared by the avoidance stages (FRD, degrees at the edges).

use super::{Attitude, BIN_DEG, NUM_BINS};

/// Normalise a bearing to [0, 360).
pub fn wrap_360(deg: f32) -> f32 {
    let w = deg.rem_euclid(360.0);
    // rem_euclid can return 360.0 for tiny negative inputs after rounding.
    if w >= 360.0 {
        0.0
    } else {
        w
    }
}

/// Signed difference `a - b` in (-180, 180].
pub fn diff_deg(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(360.0);
    if d > 180.0 {
        d - 360.0
    } else {
        d
    }
}

/// Centre bearing of bin `i`.
pub fn bin_centre_deg(i: usize) -> f32 {
    i as f32 * BIN_DEG
}

/// The bin whose interval [c − 2.5, c + 2.5) holds `bearing_deg`.
pub fn bin_of(bearing_deg: f32) -> usize {
    let b = wrap_360(bearing_deg + BIN_DEG / 2.0);
    ((b / BIN_DEG) as usize).min(NUM_BINS - 1)
}

/// Unit vector in FRD for a bearing/elevation in degrees.
pub fn direction(bearing_deg: f32, elevation_deg: f32) -> [f32; 3] {
    let (sb, cb) = bearing_deg.to_radians().sin_cos();
    let (se, ce) = elevation_deg.to_radians().sin_cos();
    [ce * cb, ce * sb, -se]
}

/// Bearing and elevation in degrees of an FRD vector (bearing in [0, 360)).
pub fn angles(v: [f32; 3]) -> (f32, f32) {
    let h = v[0].hypot(v[1]);
    (
        wrap_360(v[1].atan2(v[0]).to_degrees()),
        (-v[2]).atan2(h).to_degrees(),
    )
}

/// Body FRD vector into the level frame (yaw kept, roll and pitch removed).
pub fn body_to_level(v: [f32; 3], att: &Attitude) -> [f32; 3] {
    // level = Ry(pitch) · Rx(roll) · body
    let (sr, cr) = att.roll_rad.sin_cos();
    let (sp, cp) = att.pitch_rad.sin_cos();
    let y = cr * v[1] - sr * v[2];
    let z = sr * v[1] + cr * v[2];
    [cp * v[0] + sp * z, y, -sp * v[0] + cp * z]
}

/// NED vector into the level frame (rotate by −yaw).
pub fn ned_to_level(v: [f32; 3], yaw_rad: f32) -> [f32; 3] {
    let (s, c) = yaw_rad.sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
}

/// Level-frame vector into NED (rotate by +yaw).
pub fn level_to_ned(v: [f32; 3], yaw_rad: f32) -> [f32; 3] {
    ned_to_level(v, -yaw_rad)
}

/// Body bearing/elevation to level bearing/elevation; identity without attitude.
pub fn level_angles(bearing_deg: f32, elevation_deg: f32, att: Option<&Attitude>) -> (f32, f32) {
    match att {
        Some(a) => angles(body_to_level(direction(bearing_deg, elevation_deg), a)),
        None => (wrap_360(bearing_deg), elevation_deg),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f32, tol: f32) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn wraps_and_diffs() {
        assert_eq!(wrap_360(-5.0), 355.0);
        assert_eq!(wrap_360(720.0), 0.0);
        assert_eq!(diff_deg(5.0, 355.0), 10.0);
        assert_eq!(diff_deg(355.0, 5.0), -10.0);
        assert_eq!(diff_deg(180.0, 0.0), 180.0);
    }

    #[test]
    fn bins_follow_contract_intervals() {
        assert_eq!(bin_of(0.0), 0);
        assert_eq!(bin_of(2.49), 0);
        assert_eq!(bin_of(2.5), 1);
        assert_eq!(bin_of(357.5), 0);
        assert_eq!(bin_of(357.4), 71);
        assert_eq!(bin_of(40.0), 8);
    }

    #[test]
    fn pitch_up_lowers_forward_targets() {
        // Nose up 10°: a point 10° below the body x axis lies on the horizon.
        let att = Attitude {
            roll_rad: 0.0,
            pitch_rad: 10f32.to_radians(),
            yaw_rad: 0.0,
        };
        let (b, e) = level_angles(0.0, -10.0, Some(&att));
        assert!(close(b, 0.0, 1e-3) && close(e, 0.0, 1e-3), "{b} {e}");
    }

    #[test]
    fn roll_right_lowers_right_side() {
        let att = Attitude {
            roll_rad: 20f32.to_radians(),
            pitch_rad: 0.0,
            yaw_rad: 0.0,
        };
        let (b, e) = level_angles(90.0, 0.0, Some(&att));
        assert!(close(b, 90.0, 1e-3) && close(e, -20.0, 1e-3), "{b} {e}");
    }

    #[test]
    fn ned_level_round_trip() {
        let v = ned_to_level([1.0, 0.0, 0.5], 90f32.to_radians());
        // Heading east, a northward velocity points to the vehicle's left.
        assert!(close(v[0], 0.0, 1e-6) && close(v[1], -1.0, 1e-6) && v[2] == 0.5);
        let back = level_to_ned(v, 90f32.to_radians());
        assert!(close(back[0], 1.0, 1e-6) && close(back[1], 0.0, 1e-6));
    }
}
