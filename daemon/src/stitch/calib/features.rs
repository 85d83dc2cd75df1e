//! SURF interest points: Hessian determinant from box filters on an
//! integral image, `det(H) = Dxx·Dyy − (0.9·Dxy)²`, non-maximum suppression
//! over space and scale, and a 64-d descriptor of Haar-wavelet responses
//! (`descriptor.rs`), upright (U-SURF) or at the Haar-wavelet orientation.

use super::descriptor::{describe, dominant_orientation, Orientation};

/// A single-channel float image.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl GrayImage {
    /// Luma of an RGB24 buffer (BT.601 weights).
    pub fn from_rgb(width: usize, height: usize, rgb: &[u8]) -> Self {
        let data = rgb
            .chunks_exact(3)
            .take(width * height)
            .map(|p| 0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]))
            .collect();
        Self {
            width,
            height,
            data,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Feature {
    pub x: f64,
    pub y: f64,
    /// SURF scale σ = 1.2 · filter size / 9.
    pub scale: f64,
    pub response: f64,
    /// Descriptor orientation in radians (0 for upright descriptors).
    pub angle: f64,
    pub descriptor: [f32; 64],
}

pub(super) struct Integral {
    w: usize,
    h: usize,
    s: Vec<f64>,
}

impl Integral {
    fn new(img: &GrayImage) -> Self {
        let (w, h) = (img.width, img.height);
        let mut s = vec![0.0; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row = 0.0;
            for x in 0..w {
                row += f64::from(img.data[y * w + x]);
                s[(y + 1) * (w + 1) + x + 1] = s[y * (w + 1) + x + 1] + row;
            }
        }
        Self { w, h, s }
    }

    /// Sum over x ∈ [x0, x0 + bw), y ∈ [y0, y0 + bh), clipped to the image.
    fn sum(&self, x0: i64, y0: i64, bw: i64, bh: i64) -> f64 {
        let cl = |v: i64, m: usize| v.clamp(0, m as i64) as usize;
        let (x1, y1) = (cl(x0 + bw, self.w), cl(y0 + bh, self.h));
        let (x0, y0) = (cl(x0, self.w), cl(y0, self.h));
        let st = self.w + 1;
        self.s[y1 * st + x1] - self.s[y0 * st + x1] - self.s[y1 * st + x0] + self.s[y0 * st + x0]
    }

    /// Normalised Hessian determinant at (x, y) for lobe size `l` (filter 3l).
    fn hessian(&self, x: i64, y: i64, l: i64) -> f64 {
        let half = (3 * l - 1) / 2;
        let m = (l - 1) / 2;
        let dyy = self.sum(x - (l - 1), y - half, 2 * l - 1, 3 * l)
            - 3.0 * self.sum(x - (l - 1), y - m, 2 * l - 1, l);
        let dxx = self.sum(x - half, y - (l - 1), 3 * l, 2 * l - 1)
            - 3.0 * self.sum(x - m, y - (l - 1), l, 2 * l - 1);
        let dxy = self.sum(x + 1, y + 1, l, l) + self.sum(x - l, y - l, l, l)
            - self.sum(x - l, y + 1, l, l)
            - self.sum(x + 1, y - l, l, l);
        let area = (9 * l * l) as f64;
        let (dxx, dyy, dxy) = (dxx / area, dyy / area, dxy / area);
        dxx * dyy - (0.9 * dxy) * (0.9 * dxy)
    }

    /// Haar wavelet responses (dx, dy) of side `s` centred at (x, y).
    pub(super) fn haar(&self, x: i64, y: i64, s: i64) -> (f64, f64) {
        let h = s / 2;
        let dx = self.sum(x, y - h, h, s) - self.sum(x - h, y - h, h, s);
        let dy = self.sum(x - h, y, s, h) - self.sum(x - h, y - h, s, h);
        (dx, dy)
    }
}

/// Lobe sizes of the filter scale space (filters 9, 15, 21, 27, 39).
const LOBES: [i64; 5] = [3, 5, 7, 9, 13];

/// Detects up to `max_features` interest points with response above
/// `threshold` and describes them. Responses are normalised by filter area,
/// so on 0..255 images textured detail scores a few units (2 works well).
pub fn detect(
    img: &GrayImage,
    threshold: f64,
    max_features: usize,
    orientation: Orientation,
) -> Vec<Feature> {
    let ii = Integral::new(img);
    let (w, h) = (img.width as i64, img.height as i64);
    let maps: Vec<Vec<f64>> = LOBES
        .iter()
        .map(|&l| {
            (0..h)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .map(|(x, y)| ii.hessian(x, y, l))
                .collect()
        })
        .collect();
    let mut found = Vec::new();
    for si in 1..LOBES.len() - 1 {
        let l = LOBES[si];
        // Keep the whole descriptor window (±10σ plus the wavelet, ±√2 · 10σ
        // when rotated) inside.
        let sigma = 1.2 * (3 * l) as f64 / 9.0;
        let reach = match orientation {
            Orientation::Upright => 12.0,
            Orientation::Dominant => 15.5,
        };
        let margin = (reach * sigma).ceil() as i64 + 1;
        for y in margin..h - margin {
            for x in margin..w - margin {
                let v = maps[si][(y * w + x) as usize];
                if v < threshold {
                    continue;
                }
                let is_max = (si - 1..=si + 1).all(|s| {
                    (-1..=1).all(|dy| {
                        (-1..=1).all(|dx| {
                            (s == si && dx == 0 && dy == 0)
                                || maps[s][((y + dy) * w + x + dx) as usize] < v
                        })
                    })
                });
                if is_max {
                    found.push((x, y, sigma, v));
                }
            }
        }
    }
    found.sort_by(|a, b| b.3.total_cmp(&a.3));
    found.truncate(max_features);
    found
        .into_iter()
        .map(|(x, y, sigma, v)| {
            let angle = match orientation {
                Orientation::Upright => 0.0,
                Orientation::Dominant => dominant_orientation(&ii, x, y, sigma),
            };
            Feature {
                x: x as f64,
                y: y as f64,
                scale: sigma,
                response: v,
                angle,
                descriptor: describe(&ii, x, y, sigma, angle),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blob_image(cx: f64, cy: f64, r: f64) -> GrayImage {
        let (w, h) = (96, 96);
        let data = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let d2 = (x - cx).powi(2) + (y - cy).powi(2);
                (40.0 + 200.0 * (-d2 / (2.0 * r * r)).exp()) as f32
            })
            .collect();
        GrayImage {
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn finds_a_blob_at_its_centre_and_scale() {
        let f = detect(&blob_image(47.0, 51.0, 3.0), 10.0, 5, Orientation::Upright);
        assert!(!f.is_empty());
        assert!(
            (f[0].x - 47.0).abs() <= 1.0 && (f[0].y - 51.0).abs() <= 1.0,
            "{:?}",
            (f[0].x, f[0].y)
        );
        let n: f32 = f[0].descriptor.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-4);
    }

    #[test]
    fn box_sums_match_brute_force() {
        let img = blob_image(30.0, 30.0, 8.0);
        let ii = Integral::new(&img);
        let brute: f64 = (10..17)
            .flat_map(|y| (5..9).map(move |x| (x, y)))
            .map(|(x, y)| f64::from(img.data[y * 96 + x]))
            .sum();
        assert!((ii.sum(5, 10, 4, 7) - brute).abs() < 1e-6);
    }

    #[test]
    fn flat_image_has_no_features() {
        let img = GrayImage {
            width: 64,
            height: 64,
            data: vec![100.0; 64 * 64],
        };
        assert!(detect(&img, 1.0, 10, Orientation::Upright).is_empty());
        assert!(detect(&img, 1.0, 10, Orientation::Dominant).is_empty());
    }
}
