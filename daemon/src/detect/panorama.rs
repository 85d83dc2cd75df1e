//! Panorama detections: tiles wrap across 0°/360°, boxes in invalid mask regions are
//! dropped, and each box becomes angles by the CONTRACT mapping.

use super::error::RunError;
use super::geometry::PanoramaGeometry;
use super::pipeline::{Detector, Timing};
use super::preprocess::RgbImage;
use super::tiling::PanoTiling;
use std::time::Instant;

/// Most detections one panorama can yield (`detector.max-detections` ≤ this).
pub const MAX_DETECTIONS: usize = 1000;

/// One obstacle candidate on the panorama, in body-frame angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanoDetection {
    /// Index into `detector.classes`.
    pub class_id: u16,
    pub score: f32,
    /// Whether the class is in `detector.obstacle-classes`.
    pub obstacle: bool,
    /// Azimuth of the box centre, [0, 360).
    pub bearing_deg: f64,
    /// Elevation of the box's vertical centre.
    pub elevation_deg: f64,
    pub width_deg: f64,
    /// Top minus bottom elevation.
    pub height_deg: f64,
    pub top_elevation_deg: f64,
    /// Elevation of the box bottom (ground contact, for ranging).
    pub bottom_elevation_deg: f64,
    /// Panorama pixels; x may run past the seam (centre in [0, W)).
    pub bbox: [f32; 4],
}

/// Valid-pixel mask of a panorama: one byte per pixel, nonzero = seen by a camera.
#[derive(Debug, Clone, Copy)]
pub struct Mask<'a> {
    pub width: u32,
    pub height: u32,
    pub data: &'a [u8],
}

/// Fraction of a 5×5 sample grid inside the box that is valid (x wraps).
pub fn valid_fraction(mask: &Mask<'_>, bbox: [f32; 4]) -> f32 {
    const N: u32 = 5;
    let (w, h) = (i64::from(mask.width), i64::from(mask.height));
    let mut valid = 0u32;
    for j in 0..N {
        let y = bbox[1] + (bbox[3] - bbox[1]) * (j as f32 + 0.5) / N as f32;
        let yi = (y.floor() as i64).clamp(0, h - 1);
        for i in 0..N {
            let x = bbox[0] + (bbox[2] - bbox[0]) * (i as f32 + 0.5) / N as f32;
            let xi = (x.floor() as i64).rem_euclid(w);
            let at = usize::try_from(yi * w + xi).unwrap_or(usize::MAX);
            if mask.data.get(at).is_some_and(|v| *v != 0) {
                valid += 1;
            }
        }
    }
    valid as f32 / (N * N) as f32
}

/// Below this valid fraction a box is treated as an artefact of unseen (black) pixels.
pub const MIN_VALID_FRACTION: f32 = 0.5;

impl Detector {
    /// Detect on a stitched panorama. `out` is cleared and filled best first, at most
    /// `max-detections`. After the first call for a size, nothing is allocated here
    /// (onnxruntime's own output allocation aside).
    pub fn detect_panorama(
        &mut self,
        pano: &RgbImage<'_>,
        mask: Option<&Mask<'_>>,
        geometry: &PanoramaGeometry,
        obstacle_classes: &[usize],
        out: &mut heapless::Vec<PanoDetection, MAX_DETECTIONS>,
    ) -> Result<Timing, RunError> {
        if pano.width != geometry.width || pano.height != geometry.height || !pano.is_consistent() {
            return Err(RunError::FrameSize {
                width: pano.width,
                height: pano.height,
                len: pano.data.len(),
                exp_width: geometry.width,
                exp_height: geometry.height,
            });
        }
        if let Some(m) = mask {
            let expected = pano.width as usize * pano.height as usize;
            if m.data.len() != expected || m.width != pano.width || m.height != pano.height {
                return Err(RunError::MaskSize {
                    len: m.data.len(),
                    expected,
                });
            }
        }
        let tiling = PanoTiling {
            tile_deg: self.panorama_tile_deg,
            row_col_aspect: geometry.row_col_aspect(),
        };
        self.run_tiles(pano, Some(tiling))?;
        let t0 = Instant::now();
        out.clear();
        let deg_per_px = 360.0 / f64::from(geometry.width);
        for c in self.candidates() {
            let bbox = [c.x1, c.y1, c.x2, c.y2];
            if mask.is_some_and(|m| valid_fraction(m, bbox) < MIN_VALID_FRACTION) {
                continue;
            }
            let top = geometry.elevation_deg(f64::from(c.y1));
            let bottom = geometry.elevation_deg(f64::from(c.y2));
            let d = PanoDetection {
                class_id: c.class,
                score: c.score,
                obstacle: obstacle_classes.is_empty()
                    || obstacle_classes.contains(&usize::from(c.class)),
                bearing_deg: geometry.azimuth_deg(f64::from(c.x1 + c.x2) / 2.0),
                elevation_deg: geometry.elevation_deg(f64::from(c.y1 + c.y2) / 2.0),
                width_deg: f64::from(c.x2 - c.x1) * deg_per_px,
                height_deg: top - bottom,
                top_elevation_deg: top,
                bottom_elevation_deg: bottom,
                bbox,
            };
            if out.push(d).is_err() {
                break;
            }
        }
        let mut timing = self.last_timing();
        timing.post += t0.elapsed();
        Ok(timing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mask_fraction_wraps_and_counts() {
        // 10x2 mask, valid only in columns 0..2 and 8..10.
        let data: Vec<u8> = (0..20)
            .map(|i| u8::from(i % 10 < 2 || i % 10 >= 8))
            .collect();
        let m = Mask {
            width: 10,
            height: 2,
            data: &data,
        };
        assert_eq!(valid_fraction(&m, [-2.0, 0.0, 2.0, 2.0]), 1.0);
        assert_eq!(valid_fraction(&m, [3.0, 0.0, 7.0, 2.0]), 0.0);
    }
}
