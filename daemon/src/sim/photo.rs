//! The 360° source photo: alpha flattened over a sky colour, and the sky
//! above a cropped photo filled in, so tilted cameras see no black band.

use crate::stitch::render::{SourceImage, SourceProjection};

/// An owned RGB24 360° photo.
#[derive(Debug, Clone, PartialEq)]
pub struct Photo {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    pub projection: SourceProjection,
}

/// Highest elevation a cylindrical photo is extended to (tan grows without bound).
const CYL_SKY_TOP_DEG: f64 = 75.0;

impl Photo {
    /// From RGBA8 pixels: transparent parts (Stellarium's sky) become `sky`;
    /// rows of `sky` are added above the photo up to the zenith (equirect) or
    /// 75° (cylindrical), keeping the photo's own row scale.
    pub fn from_rgba(
        width: u32,
        height: u32,
        rgba: &[u8],
        projection: SourceProjection,
        sky: [u8; 3],
    ) -> Self {
        let (top, bottom) = match projection {
            SourceProjection::Cylindrical {
                top_deg,
                bottom_deg,
            }
            | SourceProjection::Equirectangular {
                top_deg,
                bottom_deg,
            } => (top_deg, bottom_deg),
        };
        let h = f64::from(height);
        // Rows per unit of the vertical coordinate, then whole rows to add.
        let (extra, new_top) = match projection {
            SourceProjection::Equirectangular { .. } if top < 90.0 => {
                let per_deg = h / (top - bottom);
                let n = ((90.0 - top) * per_deg).floor();
                (n as u32, top + n / per_deg)
            }
            SourceProjection::Cylindrical { .. } if top < CYL_SKY_TOP_DEG => {
                let (tt, tb) = (top.to_radians().tan(), bottom.to_radians().tan());
                let per = h / (tt - tb);
                let n = ((CYL_SKY_TOP_DEG.to_radians().tan() - tt) * per).floor();
                (n as u32, (tt + n / per).atan().to_degrees())
            }
            _ => (0, top),
        };
        let mut rgb = Vec::with_capacity(width as usize * (height + extra) as usize * 3);
        for _ in 0..width as usize * extra as usize {
            rgb.extend_from_slice(&sky);
        }
        for px in rgba.chunks_exact(4) {
            let a = f64::from(px[3]) / 255.0;
            for c in 0..3 {
                let v = f64::from(px[c]) * a + f64::from(sky[c]) * (1.0 - a);
                rgb.push(v.round().clamp(0.0, 255.0) as u8);
            }
        }
        let projection = match projection {
            SourceProjection::Cylindrical { .. } => SourceProjection::Cylindrical {
                top_deg: new_top,
                bottom_deg: bottom,
            },
            SourceProjection::Equirectangular { .. } => SourceProjection::Equirectangular {
                top_deg: new_top,
                bottom_deg: bottom,
            },
        };
        Self {
            width,
            height: height + extra,
            rgb,
            projection,
        }
    }

    pub fn source(&self) -> SourceImage<'_> {
        SourceImage {
            width: self.width,
            height: self.height,
            data: &self.rgb,
            projection: self.projection,
        }
    }
}
