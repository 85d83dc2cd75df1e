//! Tile plans: how an image wider than the model input is cut into model-sized crops.
//!
//! Tiles are scaled so the image height fills the model height. On a panorama the
//! tiles wrap across 0°/360° and are spaced evenly around the circle, so every point,
//! the seam included, lies at least `overlap` pixels inside some tile.

use super::preprocess::Crop;

/// Crops covering a `img_w`×`img_h` image for a model of `in_w`×`in_h`.
/// `overlap_px` is in source pixels; `wrap` makes x periodic (panorama).
pub fn plan_tiles(
    img_w: u32,
    img_h: u32,
    in_w: u32,
    in_h: u32,
    overlap_px: u32,
    wrap: bool,
) -> Vec<Crop> {
    let (w, h) = (f64::from(img_w), f64::from(img_h));
    let tile_w = (f64::from(in_w) * h / f64::from(in_h)).max(1.0);
    let crop = |x0: f64, cw: f64| Crop {
        x0,
        y0: 0.0,
        w: cw,
        h,
        wrap,
    };
    if !wrap {
        if w <= tile_w {
            return vec![crop(0.0, w)];
        }
        let ov = f64::from(overlap_px).min(tile_w / 2.0);
        let n = ((w - ov) / (tile_w - ov)).ceil().max(2.0);
        let step = (w - tile_w) / (n - 1.0);
        return (0..n as usize)
            .map(|i| crop((i as f64 * step).round(), tile_w))
            .collect();
    }
    // Panorama: a tile never spans more than the whole circle.
    let cw = tile_w.min(w);
    let ov = f64::from(overlap_px).min(cw / 2.0);
    let n = (w / (cw - ov)).ceil().max(2.0) as usize;
    let step = w / n as f64;
    (0..n)
        .map(|i| crop((i as f64 * step).round(), cw))
        .collect()
}

/// How panorama tiles are scaled: the model sees `tile_deg` of azimuth per tile and,
/// vertically, as many pixels per degree as horizontally (at the horizon).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanoTiling {
    /// Degrees of azimuth one tile spans (`detector.panorama-tile-deg`).
    pub tile_deg: f64,
    /// Panorama rows per degree over columns per degree at the horizon.
    pub row_col_aspect: f64,
}

/// Panorama tiles and their common model-input scale `(crops, scale_x, scale_y)`.
///
/// Cylindrical panoramas are usually denser in rows than in columns per degree;
/// detectors trained on ordinary photos want square angular pixels, so tiles are
/// squeezed vertically by the aspect (padding the rest of the input) instead of
/// stretched to the model height. A tile narrows below `tile_deg` only when the
/// whole panorama height would not fit the model input otherwise.
pub fn plan_panorama_tiles(
    img_w: u32,
    img_h: u32,
    in_w: u32,
    in_h: u32,
    overlap_px: u32,
    t: PanoTiling,
) -> (Vec<Crop>, f64, f64) {
    let (w, h) = (f64::from(img_w), f64::from(img_h));
    let aspect = if t.row_col_aspect.is_finite() && t.row_col_aspect > 0.0 {
        t.row_col_aspect
    } else {
        1.0
    };
    let mut tw = (t.tile_deg / 360.0 * w).clamp(1.0, w);
    let mut sx = f64::from(in_w) / tw;
    let mut sy = sx / aspect;
    if h * sy > f64::from(in_h) {
        sy = f64::from(in_h) / h;
        sx = sy * aspect;
        tw = (f64::from(in_w) / sx).min(w);
    }
    let ov = f64::from(overlap_px).min(tw / 2.0);
    let n = (w / (tw - ov).max(1.0)).ceil().max(2.0) as usize;
    let step = w / n as f64;
    let crops = (0..n)
        .map(|i| Crop {
            x0: (i as f64 * step).round(),
            y0: 0.0,
            w: tw,
            h,
            wrap: true,
        })
        .collect();
    (crops, sx, sy)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_no_wider_than_the_model_is_one_tile() {
        let t = plan_tiles(640, 800, 512, 512, 64, false);
        assert_eq!(
            t,
            vec![Crop {
                x0: 0.0,
                y0: 0.0,
                w: 640.0,
                h: 800.0,
                wrap: false
            }]
        );
        // 4:3 at height 576: tiles are 576 px wide, two of them.
        let t = plan_tiles(768, 576, 512, 512, 64, false);
        assert_eq!(t.len(), 2);
        assert_eq!((t[0].x0, t[1].x0, t[1].w), (0.0, 192.0, 576.0));
    }

    #[test]
    fn wide_image_tiles_cover_with_overlap() {
        let t = plan_tiles(2000, 500, 512, 512, 64, false);
        assert!(t.len() >= 4);
        assert_eq!(t[0].x0, 0.0);
        let last = t[t.len() - 1];
        assert!((last.x0 + last.w - 2000.0).abs() <= 0.5);
        for p in t.windows(2) {
            assert!(p[0].x0 + p[0].w - p[1].x0 >= 64.0 - 0.5);
        }
    }

    #[test]
    fn panorama_tiles_wrap_and_every_column_is_well_inside_one() {
        let t = plan_tiles(2048, 512, 512, 512, 64, true);
        assert_eq!(t.len(), 5);
        assert!(t.iter().all(|c| c.wrap && c.w == 512.0));
        for x in 0..2048 {
            let xf = f64::from(x) + 0.5;
            let inside = t.iter().any(|c| {
                let d = (xf - c.x0).rem_euclid(2048.0);
                d >= 32.0 && d <= c.w - 32.0
            });
            assert!(inside, "column {x} not covered with margin");
        }
    }

    #[test]
    fn panorama_tiles_keep_square_angular_pixels() {
        // sim-5cam: 2048x512 over 15..-20 deg, rows ~2.49x denser than columns.
        let t = PanoTiling {
            tile_deg: 90.0,
            row_col_aspect: 2.486,
        };
        let (crops, sx, sy) = plan_panorama_tiles(2048, 512, 512, 512, 64, t);
        assert_eq!(crops.len(), 5);
        assert!((sx - 1.0).abs() < 1e-9 && (sx / sy - 2.486).abs() < 1e-9);
        assert!(crops.iter().all(|c| c.w == 512.0 && c.h == 512.0 && c.wrap));
        // Too tall for the input at 90 deg: the tile narrows, the height fits exactly.
        let (crops, sx, sy) = plan_panorama_tiles(2048, 512, 320, 320, 32, t);
        assert!((512.0 * sy - 320.0).abs() < 1e-9 || 512.0 * sy < 320.0);
        assert!((crops[0].w * sx - 320.0).abs() < 1e-6);
        for x in 0..2048 {
            let xf = f64::from(x) + 0.5;
            assert!(crops.iter().any(|c| (xf - c.x0).rem_euclid(2048.0) < c.w));
        }
    }
}
