//! WGS84 positions and a local tangent plane (north, east in metres) around
//! an origin: what the swarm's targets, poses and the GCS mosaic share.
//!
//! The plane uses the ellipsoid's radii of curvature at the origin. Over the
//! few kilometres a survey covers the error of that approximation is below a
//! centimetre per 100 m, far under GPS error, and it needs no projection crate.

/// WGS84 semi-major axis, metres.
const A: f64 = 6_378_137.0;
/// WGS84 first eccentricity squared.
const E2: f64 = 6.694_379_990_14e-3;

/// A WGS84 position (degrees; altitude in metres, whatever datum the caller uses).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct GeoPoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

/// North-east metres around an origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    lat0: f64,
    lon0: f64,
    /// Metres per radian of latitude / longitude at the origin.
    m_per_rad_lat: f64,
    m_per_rad_lon: f64,
}

impl LocalFrame {
    pub fn new(lat_deg: f64, lon_deg: f64) -> Self {
        let phi = lat_deg.to_radians();
        let s = 1.0 - E2 * phi.sin().powi(2);
        // Meridian and prime-vertical radii of curvature.
        let m = A * (1.0 - E2) / s.powf(1.5);
        let n = A / s.sqrt();
        Self {
            lat0: lat_deg,
            lon0: lon_deg,
            m_per_rad_lat: m,
            m_per_rad_lon: n * phi.cos(),
        }
    }

    pub fn origin(&self) -> (f64, f64) {
        (self.lat0, self.lon0)
    }

    /// `[north, east]` metres of a position.
    pub fn to_ne(&self, lat_deg: f64, lon_deg: f64) -> [f64; 2] {
        [
            (lat_deg - self.lat0).to_radians() * self.m_per_rad_lat,
            wrap180(lon_deg - self.lon0).to_radians() * self.m_per_rad_lon,
        ]
    }

    /// `(lat, lon)` degrees of `[north, east]` metres.
    pub fn to_lat_lon(&self, ne: [f64; 2]) -> (f64, f64) {
        let lat = self.lat0 + (ne[0] / self.m_per_rad_lat).to_degrees();
        let lon = wrap180(self.lon0 + (ne[1] / self.m_per_rad_lon.max(1e-6)).to_degrees());
        (lat, lon)
    }

    /// Degrees of latitude and longitude per metre north and east at the origin.
    pub fn deg_per_m(&self) -> (f64, f64) {
        (
            (1.0 / self.m_per_rad_lat).to_degrees(),
            (1.0 / self.m_per_rad_lon.max(1e-6)).to_degrees(),
        )
    }
}

fn wrap180(d: f64) -> f64 {
    (d + 180.0).rem_euclid(360.0) - 180.0
}

/// The point `north_m`, `east_m` from `(lat, lon)`.
pub fn offset(lat_deg: f64, lon_deg: f64, north_m: f64, east_m: f64) -> (f64, f64) {
    LocalFrame::new(lat_deg, lon_deg).to_lat_lon([north_m, east_m])
}

/// Ground distance in metres between two positions (local plane at the first;
/// for the short distances of fusion and error checks).
pub fn distance_m(a: (f64, f64), b: (f64, f64)) -> f64 {
    let ne = LocalFrame::new(a.0, a.1).to_ne(b.0, b.1);
    ne[0].hypot(ne[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_degree_of_latitude_is_about_111_km() {
        let f = LocalFrame::new(45.0, 5.0);
        let ne = f.to_ne(46.0, 5.0);
        // Meridian arc 45°..46° is 111.15 km; the origin's radius gives 111.13.
        assert!((ne[0] - 111_132.0).abs() < 100.0, "{ne:?}");
        assert!(ne[1].abs() < 1e-9);
    }

    #[test]
    fn round_trip_is_exact_to_a_millimetre() {
        let f = LocalFrame::new(46.1, 4.9);
        for ne in [[0.0, 0.0], [120.0, -35.5], [-800.0, 1500.0]] {
            let (lat, lon) = f.to_lat_lon(ne);
            let back = f.to_ne(lat, lon);
            assert!((back[0] - ne[0]).abs() < 1e-3 && (back[1] - ne[1]).abs() < 1e-3);
        }
    }

    #[test]
    fn distance_is_symmetric_and_matches_offsets() {
        let (lat, lon) = offset(46.0, 5.0, 30.0, 40.0);
        assert!((distance_m((46.0, 5.0), (lat, lon)) - 50.0).abs() < 0.01);
        assert!((distance_m((lat, lon), (46.0, 5.0)) - 50.0).abs() < 0.01);
    }
}
