//! What a downward survey camera sees of a geo-referenced aerial photo laid
//! on flat ground: each pixel's ray goes camera → body → NED (the vehicle's
//! attitude) and meets the ground plane `alt_m` below the body origin; the
//! photo is sampled there. Pure: the caller decodes the photo.

use crate::geo::LocalFrame;
use crate::stitch::camera_model::{CameraModel, CameraModelError, Mat3, Vec3};
use crate::stitch::render::bilinear_rgb;
use serde::Deserialize;

/// Seen where a ray leaves the photo or never reaches the ground.
pub const OUTSIDE_RGB: [u8; 3] = [128, 128, 128];

/// Rays closer to the horizon than this never reach the ground in practice.
const MIN_DOWN: f64 = 1e-6;

/// A vehicle's pose in the aerial's local frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    pub north_m: f64,
    pub east_m: f64,
    /// Body origin above the ground plane.
    pub alt_m: f64,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
}

impl Pose {
    /// Body → NED: R = Rz(yaw)·Ry(pitch)·Rx(roll).
    pub fn body_to_ned(&self) -> Mat3 {
        Mat3::rot_z(self.yaw_deg.to_radians())
            .mul(&Mat3::rot_y(self.pitch_deg.to_radians()))
            .mul(&Mat3::rot_x(self.roll_deg.to_radians()))
    }
}

/// A stretch of ground painted one flat colour (no features to register).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct LowTexture {
    /// `[min, max]` metres north of the aerial's centre.
    pub north_m: [f64; 2],
    /// `[min, max]` metres east of the aerial's centre.
    pub east_m: [f64; 2],
    #[serde(default = "default_flat_rgb")]
    pub rgb: [u8; 3],
}

fn default_flat_rgb() -> [u8; 3] {
    [112, 118, 104]
}

impl LowTexture {
    pub fn contains(&self, north_m: f64, east_m: f64) -> bool {
        (self.north_m[0]..=self.north_m[1]).contains(&north_m)
            && (self.east_m[0]..=self.east_m[1]).contains(&east_m)
    }
}

#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SurveyError {
    #[error("aerial image is {got} bytes, {width}x{height} RGB24 needs {expected}")]
    AerialSize {
        width: u32,
        height: u32,
        expected: usize,
        got: usize,
    },
    #[error("gsd must be finite and positive, got {0}")]
    BadGsd(f64),
    #[error("survey camera: {0}")]
    Camera(#[from] CameraModelError),
}

/// A north-up aerial photo: pixel centres at integer coordinates, the image
/// centre at the origin, `gsd_m` metres per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Aerial {
    pub rgb: Vec<u8>,
    pub width: u32,
    pub height: u32,
    pub gsd_m: f64,
    pub origin_lat_deg: f64,
    pub origin_lon_deg: f64,
}

impl Aerial {
    pub fn new(
        width: u32,
        height: u32,
        rgb: Vec<u8>,
        gsd_m: f64,
        origin: (f64, f64),
    ) -> Result<Self, SurveyError> {
        let expected = width as usize * height as usize * 3;
        if rgb.len() != expected || width == 0 || height == 0 {
            return Err(SurveyError::AerialSize {
                width,
                height,
                expected,
                got: rgb.len(),
            });
        }
        if !(gsd_m.is_finite() && gsd_m > 0.0) {
            return Err(SurveyError::BadGsd(gsd_m));
        }
        Ok(Self {
            rgb,
            width,
            height,
            gsd_m,
            origin_lat_deg: origin.0,
            origin_lon_deg: origin.1,
        })
    }

    /// The local frame whose origin is the photo's centre.
    pub fn frame(&self) -> LocalFrame {
        LocalFrame::new(self.origin_lat_deg, self.origin_lon_deg)
    }

    /// Ground extent `[north, east]` metres, centre to edge.
    pub fn half_extent_m(&self) -> [f64; 2] {
        [
            f64::from(self.height) * self.gsd_m / 2.0,
            f64::from(self.width) * self.gsd_m / 2.0,
        ]
    }

    /// Continuous pixel coordinate of a ground point.
    pub fn pixel_of(&self, north_m: f64, east_m: f64) -> [f64; 2] {
        [
            (f64::from(self.width) - 1.0) / 2.0 + east_m / self.gsd_m,
            (f64::from(self.height) - 1.0) / 2.0 - north_m / self.gsd_m,
        ]
    }

    /// Fills `rect` with its flat colour.
    pub fn paint(&mut self, rect: &LowTexture) {
        let w = self.width as usize;
        for y in 0..self.height {
            for x in 0..self.width {
                let n = ((f64::from(self.height) - 1.0) / 2.0 - f64::from(y)) * self.gsd_m;
                let e = (f64::from(x) - (f64::from(self.width) - 1.0) / 2.0) * self.gsd_m;
                if rect.contains(n, e) {
                    let k = (y as usize * w + x as usize) * 3;
                    self.rgb[k..k + 3].copy_from_slice(&rect.rgb);
                }
            }
        }
    }

    /// Bilinear sample of the ground at a point; `None` off the photo.
    pub fn sample(&self, north_m: f64, east_m: f64) -> Option<[u8; 3]> {
        let [u, v] = self.pixel_of(north_m, east_m);
        let (w, h) = (i64::from(self.width), i64::from(self.height));
        if !(u >= -0.5 && v >= -0.5 && u < w as f64 - 0.5 && v < h as f64 - 0.5) {
            return None;
        }
        let (x0, y0) = (u.floor(), v.floor());
        let (fx, fy) = (u - x0, v - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let px = |x: i64, y: i64| {
            let i = (y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize * 3;
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        };
        Some(bilinear_rgb(
            [
                px(x0, y0),
                px(x0 + 1, y0),
                px(x0, y0 + 1),
                px(x0 + 1, y0 + 1),
            ],
            fx,
            fy,
        ))
    }
}

/// A survey camera with its body-frame pixel rays computed once.
#[derive(Debug, Clone)]
pub struct SurveyCamera {
    model: CameraModel,
    /// Row-major; `None` outside the lens model's field.
    rays: Vec<Option<Vec3>>,
}

impl SurveyCamera {
    pub fn new(cam: &halo_config::Camera) -> Result<Self, SurveyError> {
        let model = CameraModel::new(cam)?;
        let (w, h) = (model.width(), model.height());
        let mut rays = Vec::with_capacity(w as usize * h as usize);
        for y in 0..h {
            for x in 0..w {
                rays.push(model.unproject_dir([f64::from(x), f64::from(y)]));
            }
        }
        Ok(Self { model, rays })
    }

    pub fn model(&self) -> &CameraModel {
        &self.model
    }

    /// The camera's position `[north, east, height above ground]` at `pose`.
    fn eye(&self, r: &Mat3, pose: &Pose) -> Vec3 {
        let p = r.mul_vec(self.model.position());
        [pose.north_m + p[0], pose.east_m + p[1], pose.alt_m - p[2]]
    }

    /// The ground point `[north, east]` a body-frame ray from `eye` meets, if any.
    fn ground_hit(r: &Mat3, eye: Vec3, ray: Vec3) -> Option<[f64; 2]> {
        let d = r.mul_vec(ray);
        if d[2] < MIN_DOWN || eye[2] <= 0.0 {
            return None;
        }
        let t = eye[2] / d[2];
        Some([eye[0] + t * d[0], eye[1] + t * d[1]])
    }

    /// Ground point seen at pixel `px` from `pose`.
    pub fn ground_at(&self, pose: &Pose, px: [f64; 2]) -> Option<[f64; 2]> {
        let ray = self.model.unproject_dir(px)?;
        let r = pose.body_to_ned();
        Self::ground_hit(&r, self.eye(&r, pose), ray)
    }

    /// Renders the camera's RGB24 image of `aerial` from `pose` into `out`
    /// (resized once; no allocation when it already has the size).
    pub fn render(&self, aerial: &Aerial, pose: &Pose, out: &mut Vec<u8>) {
        out.resize(self.rays.len() * 3, 0);
        let r = pose.body_to_ned();
        let eye = self.eye(&r, pose);
        for (ray, px) in self.rays.iter().zip(out.chunks_exact_mut(3)) {
            let rgb = ray
                .and_then(|d| Self::ground_hit(&r, eye, d))
                .and_then(|[n, e]| aerial.sample(n, e))
                .unwrap_or(OUTSIDE_RGB);
            px.copy_from_slice(&rgb);
        }
    }

    /// Share of the image (sampled on a coarse grid) whose ground lies in
    /// one of `rects`.
    pub fn low_texture_share(&self, pose: &Pose, rects: &[LowTexture]) -> f64 {
        const N: u32 = 8;
        let (w, h) = (
            f64::from(self.model.width()),
            f64::from(self.model.height()),
        );
        let mut inside = 0u32;
        for j in 0..N {
            for i in 0..N {
                let px = [
                    (f64::from(i) + 0.5) / f64::from(N) * w,
                    (f64::from(j) + 0.5) / f64::from(N) * h,
                ];
                let hit = self.ground_at(pose, px);
                if hit.is_some_and(|[n, e]| rects.iter().any(|r| r.contains(n, e))) {
                    inside += 1;
                }
            }
        }
        f64::from(inside) / f64::from(N * N)
    }
}

#[cfg(test)]
#[path = "survey_tests.rs"]
mod tests;
