//! SURF descriptors: the dominant Haar-wavelet orientation of a feature and
//! its 64-d descriptor, upright (U-SURF) or rotated to that orientation.

use super::features::Integral;
use std::f64::consts::{PI, TAU};

/// How descriptors are oriented.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Orientation {
    /// U-SURF: image axes. The calibration default: ring neighbours share
    /// their roll to a few degrees, and upright descriptors are the more
    /// distinctive there (measured in `daemon/src/stitch/README.md`).
    #[default]
    Upright,
    /// Full SURF: rotated to the dominant Haar-wavelet orientation, for
    /// rigs whose neighbours differ in roll.
    Dominant,
}

/// Dominant orientation (radians; image axes, x right, y down) at (x, y) and
/// scale σ: Haar responses of side 4σ at the samples within 6σ (step σ),
/// Gaussian-weighted (2σ), summed over a sliding π/3 window of response
/// angles; the longest window sum gives the angle.
pub(super) fn dominant_orientation(ii: &Integral, x: i64, y: i64, sigma: f64) -> f64 {
    let s = ((4.0 * sigma).round() as i64).max(2) & !1;
    let mut resp = Vec::with_capacity(113);
    for j in -6i64..=6 {
        for i in -6i64..=6 {
            let r2 = i * i + j * j;
            if r2 > 36 {
                continue;
            }
            let px = x + (i as f64 * sigma).round() as i64;
            let py = y + (j as f64 * sigma).round() as i64;
            // exp(−r²σ² / (2 · (2σ)²)) with r in steps of σ.
            let wgt = (-(r2 as f64) / 8.0).exp();
            let (dx, dy) = ii.haar(px, py, s);
            resp.push((dy.atan2(dx), wgt * dx, wgt * dy));
        }
    }
    let mut best = (0.0f64, 0.0f64);
    for k in 0..72 {
        let a0 = f64::from(k) * TAU / 72.0 - PI;
        let (mut sx, mut sy) = (0.0, 0.0);
        for &(a, dx, dy) in &resp {
            if (a - a0).rem_euclid(TAU) < PI / 3.0 {
                sx += dx;
                sy += dy;
            }
        }
        let len2 = sx * sx + sy * sy;
        if len2 > best.0 {
            best = (len2, sy.atan2(sx));
        }
    }
    best.1
}

/// 64-d SURF descriptor at angle `angle` (0 = upright): 4 × 4 subregions of
/// 5 × 5 samples spaced σ, each contributing Σdx, Σdy, Σ|dx|, Σ|dy| of
/// Gaussian-weighted Haar responses, taken along the rotated axes.
pub(super) fn describe(ii: &Integral, x: i64, y: i64, sigma: f64, angle: f64) -> [f32; 64] {
    let mut d = [0.0f64; 64];
    let s = ((2.0 * sigma).round() as i64).max(2) & !1;
    let g = 3.3 * sigma;
    let (sn, cs) = angle.sin_cos();
    for i in 0..20 {
        for j in 0..20 {
            let (ox, oy) = ((i as f64 - 9.5) * sigma, (j as f64 - 9.5) * sigma);
            let (px, py) = (
                (x as f64 + cs * ox - sn * oy).round() as i64,
                (y as f64 + sn * ox + cs * oy).round() as i64,
            );
            let wgt = (-(ox * ox + oy * oy) / (2.0 * g * g)).exp();
            let (hx, hy) = ii.haar(px, py, s);
            let (dx, dy) = (cs * hx + sn * hy, -sn * hx + cs * hy);
            let k = ((j / 5) * 4 + i / 5) * 4;
            d[k] += wgt * dx;
            d[k + 1] += wgt * dy;
            d[k + 2] += wgt * dx.abs();
            d[k + 3] += wgt * dy.abs();
        }
    }
    let n = d.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
    d.map(|v| (v / n) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stitch::calib::features::{detect, Feature, GrayImage};

    /// Elongated blobs (so each has an orientation) on a gentle gradient.
    fn texture(w: usize, h: usize) -> GrayImage {
        let blobs: Vec<[f64; 5]> = (0..40)
            .map(|k| {
                let k = f64::from(k);
                let cx = 20.0 + (k * 37.7) % (w as f64 - 40.0);
                let cy = 20.0 + (k * 53.3) % (h as f64 - 40.0);
                [cx, cy, 2.0 + k % 3.0, 5.0 + k % 4.0, k * 0.7]
            })
            .collect();
        let data = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let v: f64 = blobs
                    .iter()
                    .map(|&[cx, cy, a, b, t]| {
                        let (s, c) = f64::sin_cos(t);
                        let (u, v) = (c * (x - cx) + s * (y - cy), -s * (x - cx) + c * (y - cy));
                        120.0 * (-(u * u) / (2.0 * a * a) - (v * v) / (2.0 * b * b)).exp()
                    })
                    .sum();
                (40.0 + 0.2 * x + v).min(255.0) as f32
            })
            .collect();
        GrayImage {
            width: w,
            height: h,
            data,
        }
    }

    /// B(xb, yb) = A(w − 1 − yb, xb): A turned a quarter, so A's (x, y) is
    /// at (y, w − 1 − x) in B and directions turn by −90°.
    fn quarter_turn(a: &GrayImage) -> GrayImage {
        let (w, h) = (a.width, a.height);
        let data = (0..w * h)
            .map(|i| {
                let (xb, yb) = (i % h, i / h);
                a.data[xb * w + (w - 1 - yb)]
            })
            .collect();
        GrayImage {
            width: h,
            height: w,
            data,
        }
    }

    fn dist(a: &[f32; 64], b: &[f32; 64]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f32>()
            .sqrt()
    }

    /// For each of A's features, the feature of B at its turned position.
    fn pairs<'a>(
        fa: &'a [Feature],
        fb: &'a [Feature],
        w: usize,
    ) -> Vec<(&'a Feature, &'a Feature)> {
        fa.iter()
            .filter_map(|f| {
                let (x, y) = (f.y, (w - 1) as f64 - f.x);
                let g = fb
                    .iter()
                    .find(|g| (g.x - x).abs() <= 1.0 && (g.y - y).abs() <= 1.0)?;
                ((g.scale - f.scale).abs() < 1e-9).then_some((f, g))
            })
            .collect()
    }

    #[test]
    fn oriented_descriptors_survive_a_rotation_upright_ones_do_not() {
        let a = texture(200, 160);
        let b = quarter_turn(&a);
        let median = |mut v: Vec<f32>| {
            v.sort_by(f32::total_cmp);
            v[v.len() / 2]
        };
        let mut med = [0.0f32; 2];
        for (k, o) in [Orientation::Dominant, Orientation::Upright]
            .into_iter()
            .enumerate()
        {
            let (fa, fb) = (detect(&a, 2.0, 60, o), detect(&b, 2.0, 60, o));
            let p = pairs(&fa, &fb, a.width);
            assert!(
                p.len() >= 10,
                "{o:?}: {} of {} features found again",
                p.len(),
                fa.len()
            );
            med[k] = median(
                p.iter()
                    .map(|(f, g)| dist(&f.descriptor, &g.descriptor))
                    .collect(),
            );
            if o == Orientation::Dominant {
                let turn: Vec<f32> = p
                    .iter()
                    .map(|(f, g)| {
                        ((g.angle - f.angle + PI / 2.0 + PI).rem_euclid(TAU) - PI).abs() as f32
                    })
                    .collect();
                let t = median(turn).to_degrees();
                assert!(t < 5.0, "orientation follows the turn to a median {t:.1}°");
            }
        }
        eprintln!(
            "median descriptor distance: oriented {:.3}, upright {:.3}",
            med[0], med[1]
        );
        assert!(med[0] < 0.2 && med[1] > 3.0 * med[0], "{med:?}");
    }

    #[test]
    fn upright_is_angle_zero() {
        let a = texture(120, 120);
        let f = detect(&a, 2.0, 20, Orientation::Upright);
        assert!(!f.is_empty());
        assert!(f.iter().all(|f| f.angle == 0.0));
    }
}
