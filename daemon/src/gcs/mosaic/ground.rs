//! Pose-predicted projection of keyframe pixels onto flat ground `alt_m`
//! below the camera, and the small 3×3 helpers the mosaic needs.

use super::{KeyframeCamera, KeyframePose};
use crate::stitch::camera_model::{camera_to_body_rotation, Mat3};
use halo_config::Extrinsics;

/// Row-major 3×3 matrix (homographies, h33 = 1 where normalised).
pub type H3 = [[f64; 3]; 3];

/// Smallest downward component of a unit corner ray (about 1° below the
/// horizon): flatter rays put the footprint's edge near infinity.
const MIN_DOWN: f64 = 0.02;

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GroundError {
    #[error("camera intrinsics not finite and positive (fx = {fx}, fy = {fy})")]
    BadCamera { fx: f64, fy: f64 },
    #[error("height above ground {0} m is not finite and positive")]
    BadAltitude(f64),
    #[error("image corner ray at or above the horizon (down component {0:.3}): not placeable from the pose")]
    AboveHorizon(f64),
}

/// Keyframe pixel → ground `[north, east]` metres in a local frame where the
/// camera sits at `cam_ne`. Pixels follow OpenCV (integer = pixel centre).
pub fn image_to_ground(
    pose: &KeyframePose,
    cam: &KeyframeCamera,
    width: u32,
    height: u32,
    cam_ne: [f64; 2],
) -> Result<H3, GroundError> {
    let ok = |v: f64| v.is_finite() && v > 0.0;
    if !(ok(cam.fx) && ok(cam.fy) && cam.cx.is_finite() && cam.cy.is_finite()) {
        return Err(GroundError::BadCamera {
            fx: cam.fx,
            fy: cam.fy,
        });
    }
    if !ok(pose.alt_m) {
        return Err(GroundError::BadAltitude(pose.alt_m));
    }
    let k_inv = Mat3([
        [1.0 / cam.fx, 0.0, -cam.cx / cam.fx],
        [0.0, 1.0 / cam.fy, -cam.cy / cam.fy],
        [0.0, 0.0, 1.0],
    ]);
    let mount = camera_to_body_rotation(&Extrinsics {
        yaw_deg: cam.yaw_deg,
        pitch_deg: cam.pitch_deg,
        roll_deg: cam.roll_deg,
        position_m: [0.0; 3],
    });
    // ZYX Euler: body → NED.
    let att = Mat3::rot_z(pose.yaw_deg.to_radians())
        .mul(&Mat3::rot_y(pose.pitch_deg.to_radians()))
        .mul(&Mat3::rot_x(pose.roll_deg.to_radians()));
    let m = att.mul(&mount).mul(&k_inv).0;
    // The down component is linear in (u, v): positive at the corners means
    // positive over the whole image.
    let (w, h) = (f64::from(width), f64::from(height));
    for [u, v] in [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]] {
        let d = Mat3(m).mul_vec([u, v, 1.0]);
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let down = if n > 0.0 { d[2] / n } else { 0.0 };
        if down.is_nan() || down < MIN_DOWN {
            return Err(GroundError::AboveHorizon(down));
        }
    }
    // Ground point = camera + (alt / d_down) · d, as a homography.
    let a = pose.alt_m;
    let g = [
        [0, 1, 2].map(|c| a * m[0][c] + cam_ne[0] * m[2][c]),
        [0, 1, 2].map(|c| a * m[1][c] + cam_ne[1] * m[2][c]),
        m[2],
    ];
    Ok(normalise(&g))
}

/// Image corners (0,0), (w,0), (w,h), (0,h) in OpenCV pixel coordinates.
pub fn corners(width: u32, height: u32) -> [[f64; 2]; 4] {
    let (w, h) = (f64::from(width), f64::from(height));
    [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]
}

/// `h` applied to a point; `None` at or behind the plane at infinity.
pub fn apply(h: &H3, p: [f64; 2]) -> Option<[f64; 2]> {
    let w = h[2][0] * p[0] + h[2][1] * p[1] + h[2][2];
    if w <= 1e-12 {
        return None;
    }
    Some([
        (h[0][0] * p[0] + h[0][1] * p[1] + h[0][2]) / w,
        (h[1][0] * p[0] + h[1][1] * p[1] + h[1][2]) / w,
    ])
}

pub fn mul(a: &H3, b: &H3) -> H3 {
    Mat3(*a).mul(&Mat3(*b)).0
}

/// Scales so h33 = 1 (left as is when h33 is ~0).
pub fn normalise(h: &H3) -> H3 {
    let s = h[2][2];
    if s.abs() < 1e-15 {
        *h
    } else {
        h.map(|r| r.map(|v| v / s))
    }
}

/// Inverse by the adjugate; `None` when singular.
pub fn invert(m: &H3) -> Option<H3> {
    let c =
        |r0: usize, c0: usize, r1: usize, c1: usize| m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0];
    let adj = [
        [c(1, 1, 2, 2), -c(0, 1, 2, 2), c(0, 1, 1, 2)],
        [-c(1, 0, 2, 2), c(0, 0, 2, 2), -c(0, 0, 1, 2)],
        [c(1, 0, 2, 1), -c(0, 0, 2, 1), c(0, 0, 1, 1)],
    ];
    let det = m[0][0] * adj[0][0] + m[0][1] * adj[1][0] + m[0][2] * adj[2][0];
    (det.abs() > 1e-300 && det.is_finite()).then(|| normalise(&adj.map(|r| r.map(|v| v / det))))
}

/// Area of a quadrilateral (shoelace).
pub fn quad_area(q: &[[f64; 2]; 4]) -> f64 {
    let mut s = 0.0;
    for i in 0..4 {
        let (a, b) = (q[i], q[(i + 1) % 4]);
        s += a[0] * b[1] - a[1] * b[0];
    }
    (s / 2.0).abs()
}
