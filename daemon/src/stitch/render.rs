//! The inverse of stitching: what each camera would see of a 360° photo.
//! Used by the rig simulator and by the stitcher's own tests. Pure and
//! unoptimised (f64 per pixel); it runs offline, not per flight frame.

use super::camera_model::{az_el_from_direction, CameraModel};
use super::mapping::PanoramaMapping;

/// How a 360° source photo maps directions to its pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SourceProjection {
    /// Cylindrical as in CONTRACT, width covering 360°, rows by tan(elevation).
    Cylindrical { top_deg: f64, bottom_deg: f64 },
    /// Equirectangular: width covers 360°, height covers elevations top..bottom
    /// linearly (full sphere: 90 to −90).
    Equirectangular { top_deg: f64, bottom_deg: f64 },
}

/// An RGB24 360° photo; column 0 starts at azimuth 0 like the panorama.
#[derive(Debug, Clone, Copy)]
pub struct SourceImage<'a> {
    pub width: u32,
    pub height: u32,
    pub data: &'a [u8],
    pub projection: SourceProjection,
}

#[derive(Debug, thiserror::Error, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum RenderError {
    #[error("source image buffer is {got} bytes, {width}x{height} RGB24 needs {expected}")]
    SourceSize {
        width: u32,
        height: u32,
        expected: usize,
        got: usize,
    },
    #[error("output buffer is {got} bytes, needs {expected}")]
    OutputSize { expected: usize, got: usize },
    #[error("source projection elevations must satisfy -90 <= bottom < top <= 90")]
    BadProjection,
}

impl SourceImage<'_> {
    fn check(&self) -> Result<(), RenderError> {
        let expected = self.width as usize * self.height as usize * 3;
        if self.width == 0 || self.height == 0 || self.data.len() != expected {
            return Err(RenderError::SourceSize {
                width: self.width,
                height: self.height,
                expected,
                got: self.data.len(),
            });
        }
        let (top, bottom, cyl) = match self.projection {
            SourceProjection::Cylindrical {
                top_deg,
                bottom_deg,
            } => (top_deg, bottom_deg, true),
            SourceProjection::Equirectangular {
                top_deg,
                bottom_deg,
            } => (top_deg, bottom_deg, false),
        };
        let lim = if cyl { 89.9 } else { 90.0 };
        if !(bottom >= -lim && bottom < top && top <= lim) {
            return Err(RenderError::BadProjection);
        }
        Ok(())
    }

    /// Continuous source pixel position (x, y, pixel centres at +0.5) of a
    /// direction, `None` when the elevation is outside the photo.
    fn position(&self, az: f64, el: f64) -> Option<[f64; 2]> {
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let x = az / 360.0 * w;
        let y = match self.projection {
            SourceProjection::Cylindrical {
                top_deg,
                bottom_deg,
            } => {
                let (tt, tb) = (top_deg.to_radians().tan(), bottom_deg.to_radians().tan());
                (tt - el.to_radians().tan()) / (tt - tb) * h
            }
            SourceProjection::Equirectangular {
                top_deg,
                bottom_deg,
            } => (top_deg - el) / (top_deg - bottom_deg) * h,
        };
        (0.0..=h).contains(&y).then_some([x, y])
    }

    /// Bilinear sample at a continuous position; wraps horizontally, clamps vertically.
    fn sample(&self, p: [f64; 2]) -> [u8; 3] {
        let (w, h) = (self.width as i64, self.height as i64);
        let (u, v) = (p[0] - 0.5, (p[1] - 0.5).clamp(0.0, (h - 1) as f64));
        let (x0, y0) = (u.floor(), v.floor());
        let (fx, fy) = (u - x0, v - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let px = |x: i64, y: i64| {
            let (x, y) = (x.rem_euclid(w) as usize, y.clamp(0, h - 1) as usize);
            let i = (y * self.width as usize + x) * 3;
            [self.data[i], self.data[i + 1], self.data[i + 2]]
        };
        let (a, b, c, d) = (
            px(x0, y0),
            px(x0 + 1, y0),
            px(x0, y0 + 1),
            px(x0 + 1, y0 + 1),
        );
        bilinear_rgb([a, b, c, d], fx, fy)
    }
}

/// Bilinear mix of the four RGB neighbours `[top-left, top-right,
/// bottom-left, bottom-right]` at fractional offsets `fx`, `fy`.
pub fn bilinear_rgb(q: [[u8; 3]; 4], fx: f64, fy: f64) -> [u8; 3] {
    let mut out = [0u8; 3];
    for k in 0..3 {
        let top = f64::from(q[0][k]) * (1.0 - fx) + f64::from(q[1][k]) * fx;
        let bot = f64::from(q[2][k]) * (1.0 - fx) + f64::from(q[3][k]) * fx;
        out[k] = (top * (1.0 - fy) + bot * fy).round().clamp(0.0, 255.0) as u8;
    }
    out
}

fn check_out(out: &[u8], w: usize, h: usize) -> Result<(), RenderError> {
    if out.len() == w * h * 3 {
        Ok(())
    } else {
        Err(RenderError::OutputSize {
            expected: w * h * 3,
            got: out.len(),
        })
    }
}

/// Renders camera `model`'s RGB24 image of `src` into `out` (width·height·3).
/// Pixels whose direction the photo does not cover are black. Returns how
/// many pixels were covered.
pub fn render_camera(
    model: &CameraModel,
    src: &SourceImage<'_>,
    out: &mut [u8],
) -> Result<usize, RenderError> {
    src.check()?;
    let (w, h) = (model.width() as usize, model.height() as usize);
    check_out(out, w, h)?;
    let mut covered = 0;
    for (i, px) in out.chunks_exact_mut(3).enumerate() {
        let p = [(i % w) as f64, (i / w) as f64];
        let rgb = model
            .unproject_dir(p)
            .map(az_el_from_direction)
            .and_then(|(az, el)| src.position(az, el))
            .map(|pos| src.sample(pos));
        if rgb.is_some() {
            covered += 1;
        }
        px.copy_from_slice(&rgb.unwrap_or([0; 3]));
    }
    Ok(covered)
}

/// Renders the ideal cylindrical panorama of `src` (ground truth for the
/// stitcher) into `out` (W·H·3 of `map`). Returns how many pixels were covered.
pub fn render_panorama(
    map: &PanoramaMapping,
    src: &SourceImage<'_>,
    out: &mut [u8],
) -> Result<usize, RenderError> {
    src.check()?;
    let (w, h) = (map.width() as usize, map.height() as usize);
    check_out(out, w, h)?;
    let mut covered = 0;
    for (i, px) in out.chunks_exact_mut(3).enumerate() {
        let (az, el) = map.pixel_center((i % w) as u32, (i / w) as u32);
        let rgb = src.position(az, el).map(|pos| src.sample(pos));
        if rgb.is_some() {
            covered += 1;
        }
        px.copy_from_slice(&rgb.unwrap_or([0; 3]));
    }
    Ok(covered)
}
