//! Cylindrical panorama pixel ↔ (azimuth, elevation), exactly per CONTRACT.
//!
//! Continuous coordinates: x ∈ [0, W) with column c spanning [c, c + 1) and
//! azimuth = x · 360 / W; y ∈ [0, H] with row r spanning [r, r + 1) and
//! y = (tan(top) − tan(el)) / (tan(top) − tan(bottom)) · H. Pixel centres are
//! at c + 0.5 and r + 0.5.

use super::camera_model::{direction_from_az_el, Vec3};
use halo_config::Panorama;

#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum MappingError {
    #[error("panorama size {width}x{height} must be non-zero and at most 32768 wide")]
    BadSize { width: u32, height: u32 },
    #[error("panorama elevations must satisfy -90 < bottom ({bottom}) < top ({top}) < 90")]
    BadElevations { top: f64, bottom: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanoramaMapping {
    width: u32,
    height: u32,
    top_deg: f64,
    bottom_deg: f64,
    tan_top: f64,
    tan_bottom: f64,
}

impl PanoramaMapping {
    pub fn new(p: &Panorama) -> Result<Self, MappingError> {
        if p.width == 0 || p.height == 0 || p.width > 32768 {
            return Err(MappingError::BadSize {
                width: p.width,
                height: p.height,
            });
        }
        let ok = p.bottom_deg > -90.0 && p.bottom_deg < p.top_deg && p.top_deg < 90.0;
        if !ok {
            return Err(MappingError::BadElevations {
                top: p.top_deg,
                bottom: p.bottom_deg,
            });
        }
        Ok(Self {
            width: p.width,
            height: p.height,
            top_deg: p.top_deg,
            bottom_deg: p.bottom_deg,
            tan_top: p.top_deg.to_radians().tan(),
            tan_bottom: p.bottom_deg.to_radians().tan(),
        })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn top_deg(&self) -> f64 {
        self.top_deg
    }

    pub fn bottom_deg(&self) -> f64 {
        self.bottom_deg
    }

    /// Azimuth (degrees, [0, 360)) at continuous column coordinate `x`.
    pub fn azimuth_at(&self, x: f64) -> f64 {
        let az = (x * 360.0 / f64::from(self.width)).rem_euclid(360.0);
        if az >= 360.0 {
            0.0
        } else {
            az
        }
    }

    /// Continuous column coordinate in [0, W) of an azimuth (any value, wrapped).
    pub fn x_of_azimuth(&self, az_deg: f64) -> f64 {
        let w = f64::from(self.width);
        let x = (az_deg.rem_euclid(360.0) / 360.0 * w).rem_euclid(w);
        if x >= w {
            0.0
        } else {
            x
        }
    }

    /// Elevation (degrees) at continuous row coordinate `y`.
    pub fn elevation_at(&self, y: f64) -> f64 {
        let t = self.tan_top - y / f64::from(self.height) * (self.tan_top - self.tan_bottom);
        t.atan().to_degrees()
    }

    /// Continuous row coordinate of an elevation; outside [0, H] when the
    /// elevation is outside [bottom, top].
    pub fn y_of_elevation(&self, el_deg: f64) -> f64 {
        let t = el_deg.to_radians().tan();
        (self.tan_top - t) / (self.tan_top - self.tan_bottom) * f64::from(self.height)
    }

    /// (azimuth, elevation) of the centre of pixel (col, row).
    pub fn pixel_center(&self, col: u32, row: u32) -> (f64, f64) {
        (
            self.azimuth_at(f64::from(col) + 0.5),
            self.elevation_at(f64::from(row) + 0.5),
        )
    }

    /// Pixel (col, row) containing (azimuth, elevation); `None` when the
    /// elevation is outside the panorama.
    pub fn pixel_of(&self, az_deg: f64, el_deg: f64) -> Option<(u32, u32)> {
        let y = self.y_of_elevation(el_deg);
        if !(y >= 0.0 && y < f64::from(self.height)) {
            return None;
        }
        let col = (self.x_of_azimuth(az_deg) as u32).min(self.width - 1);
        Some((col, (y as u32).min(self.height - 1)))
    }

    /// Unit body-frame direction through the centre of pixel (col, row).
    pub fn direction_at(&self, col: u32, row: u32) -> Vec3 {
        let (az, el) = self.pixel_center(col, row);
        direction_from_az_el(az, el)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map() -> PanoramaMapping {
        PanoramaMapping::new(&Panorama {
            width: 2048,
            height: 512,
            top_deg: 15.0,
            bottom_deg: -20.0,
        })
        .unwrap()
    }

    #[test]
    fn columns_follow_contract() {
        let m = map();
        assert_eq!(m.azimuth_at(0.0), 0.0);
        assert!((m.azimuth_at(512.0) - 90.0).abs() < 1e-12);
        assert_eq!(m.pixel_of(0.0, 0.0).unwrap().0, 0);
        // Column c spans [c·360/W, (c+1)·360/W): its right edge is the next column.
        let step = 360.0 / 2048.0;
        assert_eq!(m.pixel_of(step * 5.0, 0.0).unwrap().0, 5);
        assert_eq!(m.pixel_of(step * 5.999, 0.0).unwrap().0, 5);
        assert_eq!(m.pixel_of(-0.01, 0.0).unwrap().0, 2047);
        assert_eq!(m.pixel_of(360.0, 0.0).unwrap().0, 0);
        assert!((m.x_of_azimuth(m.azimuth_at(1234.25)) - 1234.25).abs() < 1e-9);
    }

    #[test]
    fn rows_follow_contract() {
        let m = map();
        assert!((m.elevation_at(0.0) - 15.0).abs() < 1e-12);
        assert!((m.elevation_at(512.0) + 20.0).abs() < 1e-12);
        let t15 = 15f64.to_radians().tan();
        let t20 = (-20f64).to_radians().tan();
        let want = (t15 - 0.0) / (t15 - t20) * 512.0;
        assert!((m.y_of_elevation(0.0) - want).abs() < 1e-9);
        for y in [0.0, 10.5, 200.25, 511.0] {
            assert!((m.y_of_elevation(m.elevation_at(y)) - y).abs() < 1e-9);
        }
        assert!(m.pixel_of(0.0, 15.01).is_none());
        assert!(m.pixel_of(0.0, -20.01).is_none());
        assert_eq!(m.pixel_of(0.0, 14.999).unwrap().1, 0);
        assert_eq!(m.pixel_of(0.0, -19.999).unwrap().1, 511);
    }

    #[test]
    fn direction_points_at_pixel_centre() {
        let m = map();
        let d = m.direction_at(512, 100);
        let (az, el) = m.pixel_center(512, 100);
        assert!((az - (512.5 * 360.0 / 2048.0)).abs() < 1e-12);
        let (a2, e2) = crate::stitch::camera_model::az_el_from_direction(d);
        assert!((a2 - az).abs() < 1e-9 && (e2 - el).abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_panoramas() {
        let bad = Panorama {
            width: 0,
            height: 4,
            top_deg: 1.0,
            bottom_deg: 0.0,
        };
        assert!(PanoramaMapping::new(&bad).is_err());
        let bad = Panorama {
            width: 4,
            height: 4,
            top_deg: 0.0,
            bottom_deg: 1.0,
        };
        assert!(PanoramaMapping::new(&bad).is_err());
    }
}
