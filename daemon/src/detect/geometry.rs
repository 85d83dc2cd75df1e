//! CONTRACT panorama mapping between pixel coordinates and body-frame angles.
//!
//! Coordinates are continuous pixel edges: x = c is the left edge of column c, so
//! azimuth = x·360/W exactly and row r maps to elevation through the cylinder's tan law.

/// Pixel ↔ angle mapping of one cylindrical panorama.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanoramaGeometry {
    pub width: u32,
    pub height: u32,
    tan_top: f64,
    tan_bottom: f64,
}

impl PanoramaGeometry {
    pub fn new(width: u32, height: u32, top_deg: f64, bottom_deg: f64) -> Self {
        Self {
            width,
            height,
            tan_top: top_deg.to_radians().tan(),
            tan_bottom: bottom_deg.to_radians().tan(),
        }
    }

    pub fn from_config(p: &halo_config::Panorama) -> Self {
        Self::new(p.width, p.height, p.top_deg, p.bottom_deg)
    }

    /// Azimuth (deg, [0, 360)) of panorama x (any real, wraps).
    pub fn azimuth_deg(&self, x: f64) -> f64 {
        (x * 360.0 / f64::from(self.width)).rem_euclid(360.0)
    }

    /// Elevation (deg) of panorama row coordinate y (0 = top edge, H = bottom edge).
    pub fn elevation_deg(&self, y: f64) -> f64 {
        let t = self.tan_top - y / f64::from(self.height) * (self.tan_top - self.tan_bottom);
        t.atan().to_degrees()
    }

    /// Row coordinate of elevation `el_deg` (inverse of [`Self::elevation_deg`]).
    pub fn row_of_elevation(&self, el_deg: f64) -> f64 {
        (self.tan_top - el_deg.to_radians().tan()) / (self.tan_top - self.tan_bottom)
            * f64::from(self.height)
    }

    /// Rows per degree of elevation over columns per degree of azimuth, taken at
    /// the horizon (or the band's edge nearest it), where obstacles are.
    pub fn row_col_aspect(&self) -> f64 {
        let (top, bottom) = (self.tan_top.atan(), self.tan_bottom.atan());
        let el = 0.0_f64.clamp(bottom.min(top), bottom.max(top));
        // d(row)/d(el) = H / (tan top − tan bottom) · sec²(el), per radian.
        let rows =
            f64::from(self.height) / (self.tan_top - self.tan_bottom).abs() / el.cos().powi(2);
        let cols = f64::from(self.width) / std::f64::consts::TAU;
        rows / cols
    }

    /// Panorama x coordinate of azimuth `az_deg`.
    pub fn x_of_azimuth(&self, az_deg: f64) -> f64 {
        az_deg.rem_euclid(360.0) / 360.0 * f64::from(self.width)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contract_mapping_edges_and_inverse() {
        let g = PanoramaGeometry::new(2048, 512, 15.0, -20.0);
        assert!((g.elevation_deg(0.0) - 15.0).abs() < 1e-9);
        assert!((g.elevation_deg(512.0) + 20.0).abs() < 1e-9);
        assert!((g.azimuth_deg(0.0)).abs() < 1e-12);
        assert!((g.azimuth_deg(2048.0)).abs() < 1e-12);
        assert!((g.azimuth_deg(-512.0) - 270.0).abs() < 1e-9);
        assert!((g.azimuth_deg(1.0) - 360.0 / 2048.0).abs() < 1e-12);
        for el in [-19.0, -5.0, 0.0, 7.5, 14.0] {
            assert!((g.elevation_deg(g.row_of_elevation(el)) - el).abs() < 1e-9);
        }
        // Horizon row from the CONTRACT formula.
        let r0 = 15f64.to_radians().tan() / (15f64.to_radians().tan() + 20f64.to_radians().tan())
            * 512.0;
        assert!((g.row_of_elevation(0.0) - r0).abs() < 1e-9);
    }
}
