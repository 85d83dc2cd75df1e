//! Camera projection for `halo_config::Camera`: body-frame direction ↔ pixel.
//!
//! Frames (CONTRACT): body FRD (x forward, y right, z down); camera OpenCV
//! (x right, y down, z optical axis). The camera pose is yaw, then pitch
//! (positive up), then roll (positive clockwise seen from behind), i.e. the
//! aerospace sequence R = Rz(yaw)·Ry(pitch)·Rx(roll) applied to a camera whose
//! axes at zero angles are body (y, z, x). Pixel coordinates follow OpenCV:
//! integer values are pixel centres.

use super::lens;
use halo_config::{Camera, Extrinsics, Intrinsics, Lens};

pub type Vec3 = [f64; 3];

/// Row-major 3×3 matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mat3(pub [[f64; 3]; 3]);

impl Mat3 {
    pub fn mul_vec(&self, v: Vec3) -> Vec3 {
        let m = &self.0;
        [
            m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
            m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
            m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
        ]
    }

    pub fn mul(&self, o: &Mat3) -> Mat3 {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, cell) in row.iter_mut().enumerate() {
                *cell = (0..3).map(|k| self.0[i][k] * o.0[k][j]).sum();
            }
        }
        Mat3(r)
    }

    pub fn transpose(&self) -> Mat3 {
        let m = &self.0;
        Mat3([
            [m[0][0], m[1][0], m[2][0]],
            [m[0][1], m[1][1], m[2][1]],
            [m[0][2], m[1][2], m[2][2]],
        ])
    }

    /// Rotation about body x (roll): positive turns y toward z (right side down).
    pub fn rot_x(a: f64) -> Mat3 {
        let (s, c) = a.sin_cos();
        Mat3([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    }

    /// Rotation about body y (pitch): positive turns x toward −z (nose up).
    pub fn rot_y(a: f64) -> Mat3 {
        let (s, c) = a.sin_cos();
        Mat3([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    }

    /// Rotation about body z (yaw): positive turns x toward y (clockwise from above).
    pub fn rot_z(a: f64) -> Mat3 {
        let (s, c) = a.sin_cos();
        Mat3([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    }
}

/// Body-frame rotation of a camera's axes: columns are the camera's x, y, z
/// axes expressed in the body frame.
pub fn camera_to_body_rotation(ext: &Extrinsics) -> Mat3 {
    // Camera axes at zero angles: x → body y, y → body z, z → body x.
    let base = Mat3([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    let r = Mat3::rot_z(ext.yaw_deg.to_radians())
        .mul(&Mat3::rot_y(ext.pitch_deg.to_radians()))
        .mul(&Mat3::rot_x(ext.roll_deg.to_radians()));
    r.mul(&base)
}

/// Unit body-frame direction of (azimuth, elevation) in degrees.
pub fn direction_from_az_el(az_deg: f64, el_deg: f64) -> Vec3 {
    let (sa, ca) = az_deg.to_radians().sin_cos();
    let (se, ce) = el_deg.to_radians().sin_cos();
    [ce * ca, ce * sa, -se]
}

/// (azimuth in [0, 360), elevation) in degrees of a body-frame direction.
pub fn az_el_from_direction(d: Vec3) -> (f64, f64) {
    let az = d[1].atan2(d[0]).to_degrees().rem_euclid(360.0);
    let h = d[0].hypot(d[1]);
    let el = (-d[2]).atan2(h).to_degrees();
    // rem_euclid can return 360.0 for tiny negative inputs.
    (if az >= 360.0 { 0.0 } else { az }, el)
}

#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum CameraModelError {
    #[error("image size {width}x{height} too small (at least 2x2)")]
    ImageTooSmall { width: u32, height: u32 },
    #[error("focal lengths must be finite and positive (fx = {fx}, fy = {fy})")]
    BadFocalLength { fx: f64, fy: f64 },
    #[error("non-finite intrinsic or extrinsic value")]
    NotFinite,
}

/// A calibrated camera: intrinsics, lens model and pose.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    width: u32,
    height: u32,
    intr: Intrinsics,
    ext: Extrinsics,
    cam_to_body: Mat3,
    body_to_cam: Mat3,
    position: Vec3,
    /// Pinhole: largest ideal tan-radius; fisheye: largest θ (radians).
    max_field: f64,
}

impl CameraModel {
    pub fn new(cam: &Camera) -> Result<Self, CameraModelError> {
        Self::from_parts(cam.width, cam.height, &cam.intrinsics, &cam.extrinsics)
    }

    pub fn from_parts(
        width: u32,
        height: u32,
        intr: &Intrinsics,
        ext: &Extrinsics,
    ) -> Result<Self, CameraModelError> {
        if width < 2 || height < 2 {
            return Err(CameraModelError::ImageTooSmall { width, height });
        }
        if !(intr.fx.is_finite() && intr.fy.is_finite() && intr.fx > 0.0 && intr.fy > 0.0) {
            return Err(CameraModelError::BadFocalLength {
                fx: intr.fx,
                fy: intr.fy,
            });
        }
        let lens_vals: [f64; 5] = match intr.lens {
            Lens::Pinhole { k1, k2, p1, p2, k3 } => [k1, k2, p1, p2, k3],
            Lens::Fisheye { k1, k2, k3, k4 } => [k1, k2, k3, k4, 0.0],
        };
        let all = [intr.cx, intr.cy, ext.yaw_deg, ext.pitch_deg, ext.roll_deg];
        let finite = lens_vals.iter().chain(&all).chain(&ext.position_m);
        if !finite.into_iter().all(|v| v.is_finite()) {
            return Err(CameraModelError::NotFinite);
        }
        let cam_to_body = camera_to_body_rotation(ext);
        let max_field = match intr.lens {
            Lens::Pinhole { .. } => lens::pinhole_max_radius(&intr.lens),
            Lens::Fisheye { .. } => lens::fisheye_max_theta(&intr.lens),
        };
        Ok(Self {
            width,
            height,
            intr: *intr,
            ext: *ext,
            cam_to_body,
            body_to_cam: cam_to_body.transpose(),
            position: ext.position_m,
            max_field,
        })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intr
    }

    pub fn extrinsics(&self) -> &Extrinsics {
        &self.ext
    }

    /// Columns: the camera's x, y, z axes in the body frame.
    pub fn camera_to_body(&self) -> &Mat3 {
        &self.cam_to_body
    }

    pub fn position(&self) -> Vec3 {
        self.position
    }

    /// Pixel of a point given in the camera frame; `None` behind the camera or
    /// outside the field where the lens model is valid. The pixel may lie
    /// outside the image: check with [`Self::in_image`].
    pub fn project_camera(&self, p: Vec3) -> Option<[f64; 2]> {
        let i = &self.intr;
        let [xd, yd] = match i.lens {
            Lens::Pinhole { .. } => {
                if p[2] <= 1e-12 {
                    return None;
                }
                let (x, y) = (p[0] / p[2], p[1] / p[2]);
                if x.hypot(y) > self.max_field {
                    return None;
                }
                lens::distort_pinhole(&i.lens, x, y)
            }
            Lens::Fisheye { .. } => {
                let rho = p[0].hypot(p[1]);
                let theta = rho.atan2(p[2]);
                if theta > self.max_field {
                    return None;
                }
                if rho < 1e-15 {
                    if p[2] <= 0.0 {
                        return None;
                    }
                    [0.0, 0.0]
                } else {
                    let s = lens::fisheye_theta_d(&i.lens, theta) / rho;
                    [p[0] * s, p[1] * s]
                }
            }
        };
        Some([i.fx * xd + i.cx, i.fy * yd + i.cy])
    }

    /// Unit direction in the camera frame seen at a pixel; `None` where the
    /// lens model cannot be inverted (outside its valid field).
    pub fn unproject_camera(&self, px: [f64; 2]) -> Option<Vec3> {
        let i = &self.intr;
        let xd = (px[0] - i.cx) / i.fx;
        let yd = (px[1] - i.cy) / i.fy;
        match i.lens {
            Lens::Pinhole { .. } => {
                let [x, y] = lens::undistort_pinhole(&i.lens, xd, yd)?;
                if x.hypot(y) > self.max_field {
                    return None;
                }
                let n = (x * x + y * y + 1.0).sqrt();
                Some([x / n, y / n, 1.0 / n])
            }
            Lens::Fisheye { .. } => {
                let td = xd.hypot(yd);
                if td < 1e-15 {
                    return Some([0.0, 0.0, 1.0]);
                }
                let theta = lens::fisheye_theta(&i.lens, td, self.max_field)?;
                let s = theta.sin() / td;
                Some([xd * s, yd * s, theta.cos()])
            }
        }
    }

    /// Pixel of a body-frame direction (a point at infinity).
    pub fn project_dir(&self, d_body: Vec3) -> Option<[f64; 2]> {
        self.project_camera(self.body_to_cam.mul_vec(d_body))
    }

    /// Unit body-frame direction seen at a pixel.
    pub fn unproject_dir(&self, px: [f64; 2]) -> Option<Vec3> {
        self.unproject_camera(px)
            .map(|c| self.cam_to_body.mul_vec(c))
    }

    /// Pixel of a body-frame point at finite range (uses `position-m`).
    pub fn project_point(&self, p_body: Vec3) -> Option<[f64; 2]> {
        let rel = [
            p_body[0] - self.position[0],
            p_body[1] - self.position[1],
            p_body[2] - self.position[2],
        ];
        self.project_dir(rel)
    }

    /// True when a pixel coordinate lies inside the image, pixel centres
    /// spanning [0, width − 1] × [0, height − 1] (where bilinear sampling is defined).
    pub fn in_image(&self, px: [f64; 2]) -> bool {
        px[0] >= 0.0
            && px[1] >= 0.0
            && px[0] <= f64::from(self.width - 1)
            && px[1] <= f64::from(self.height - 1)
    }
}
