//! The mosaic raster: RGBA pixels on a north-up grid of fixed GSD, grown
//! (re-allocated, content shifted) as footprints extend it.
//!
//! Grid: global pixel (i, j) has its centre at east = i·gsd, north = −j·gsd
//! in the mosaic's local frame; the canvas holds global pixels
//! x0..x0+w, y0..y0+h. Integer offsets keep growth exact.

use super::ground::{apply, invert, H3};
use crate::stitch::calib::GrayImage;

#[derive(Debug, Clone, PartialEq)]
pub struct Canvas {
    pub gsd_m: f64,
    pub x0: i64,
    pub y0: i64,
    pub width: usize,
    pub height: usize,
    /// RGBA; alpha 255 where painted, 0 elsewhere.
    pub rgba: Vec<u8>,
}

/// A pixel rectangle of the canvas: columns x..x+w, rows y..y+h.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    pub x: usize,
    pub y: usize,
    pub w: usize,
    pub h: usize,
}

impl Canvas {
    pub fn new(gsd_m: f64) -> Self {
        Self {
            gsd_m,
            x0: 0,
            y0: 0,
            width: 0,
            height: 0,
            rgba: Vec::new(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.width == 0 || self.height == 0
    }

    /// Ground `[north, east]` metres → canvas pixel, as a 3×3 matrix.
    pub fn ground_to_px(&self) -> H3 {
        let g = self.gsd_m;
        [
            [0.0, 1.0 / g, -(self.x0 as f64)],
            [-1.0 / g, 0.0, -(self.y0 as f64)],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Canvas pixel → ground `[north, east]` metres.
    pub fn px_to_ground(&self, x: f64, y: f64) -> [f64; 2] {
        let g = self.gsd_m;
        [-(self.y0 as f64 + y) * g, (self.x0 as f64 + x) * g]
    }

    /// Grows the canvas to hold the pixel box `[x_min, x_max] × [y_min, y_max]`
    /// (current canvas pixels). Returns the shift `(dx, dy)` that old pixel
    /// coordinates gained, or why not when a side would exceed `max_px`.
    pub fn grow_to(&mut self, bx: [f64; 4], max_px: u32) -> Result<(i64, i64), String> {
        let (lo_x, hi_x) = (bx[0].floor() as i64, bx[1].ceil() as i64);
        let (lo_y, hi_y) = (bx[2].floor() as i64, bx[3].ceil() as i64);
        let (w, h) = (self.width as i64, self.height as i64);
        let (nx0, ny0, nx1, ny1) = if self.is_empty() {
            (lo_x, lo_y, hi_x + 1, hi_y + 1)
        } else {
            (
                lo_x.min(0),
                lo_y.min(0),
                (hi_x + 1).max(w),
                (hi_y + 1).max(h),
            )
        };
        let (nw, nh) = (nx1 - nx0, ny1 - ny0);
        if nw > i64::from(max_px) || nh > i64::from(max_px) {
            return Err(format!(
                "not painted: the canvas would grow to {nw}x{nh} px (cap {max_px} per side)"
            ));
        }
        if self.is_empty() {
            self.x0 += nx0;
            self.y0 += ny0;
            self.width = nw as usize;
            self.height = nh as usize;
            self.rgba = vec![0; self.width * self.height * 4];
            return Ok((-nx0, -ny0));
        }
        if (nx0, ny0, nw, nh) == (0, 0, w, h) {
            return Ok((0, 0));
        }
        // Here nx0, ny0 <= 0: the old content moves right and down.
        let (dx, dy) = ((-nx0) as usize, (-ny0) as usize);
        let (nw, nh) = (nw as usize, nh as usize);
        let mut out = vec![0u8; nw * nh * 4];
        let row = self.width * 4;
        for r in 0..self.height {
            let d = ((r + dy) * nw + dx) * 4;
            out[d..d + row].copy_from_slice(&self.rgba[r * row..(r + 1) * row]);
        }
        self.rgba = out;
        self.x0 += nx0;
        self.y0 += ny0;
        self.width = nw;
        self.height = nh;
        Ok((-nx0, -ny0))
    }

    /// Bounding box of `h`'s image of the keyframe corners, clipped to the
    /// canvas and grown by `margin` pixels.
    pub fn clip(&self, bx: [f64; 4], margin: f64) -> Option<Rect> {
        let x0 = (bx[0] - margin).floor().max(0.0);
        let y0 = (bx[2] - margin).floor().max(0.0);
        let x1 = (bx[1] + margin).ceil().min(self.width as f64 - 1.0);
        let y1 = (bx[3] + margin).ceil().min(self.height as f64 - 1.0);
        (x1 >= x0 && y1 >= y0).then(|| Rect {
            x: x0 as usize,
            y: y0 as usize,
            w: (x1 - x0) as usize + 1,
            h: (y1 - y0) as usize + 1,
        })
    }

    /// Inverse-warps an RGB24 keyframe through `h` (keyframe px → canvas px),
    /// bilinear, overwriting what was there. Returns the pixels written.
    pub fn paint(&mut self, rgb: &[u8], kw: usize, kh: usize, h: &H3, bx: [f64; 4]) -> usize {
        let (Some(hinv), Some(r)) = (invert(h), self.clip(bx, 1.0)) else {
            return 0;
        };
        let mut n = 0;
        for y in r.y..r.y + r.h {
            for x in r.x..r.x + r.w {
                let Some([u, v]) = apply(&hinv, [x as f64, y as f64]) else {
                    continue;
                };
                let Some(px) = bilinear::<3>(rgb, kw, kh, u, v) else {
                    continue;
                };
                let i = (y * self.width + x) * 4;
                for (o, v) in self.rgba[i..i + 3].iter_mut().zip(px) {
                    *o = v.round().clamp(0.0, 255.0) as u8;
                }
                self.rgba[i + 3] = 255;
                n += 1;
            }
        }
        n
    }

    pub fn painted(&self, x: usize, y: usize) -> bool {
        x < self.width && y < self.height && self.rgba[(y * self.width + x) * 4 + 3] != 0
    }

    /// Luma of a rectangle and its painted mask; unpainted pixels take the
    /// painted mean so the border of the painted area is no strong edge.
    pub fn gray(&self, r: Rect) -> (GrayImage, Vec<bool>) {
        let mut data = Vec::with_capacity(r.w * r.h);
        let mut mask = Vec::with_capacity(r.w * r.h);
        let (mut sum, mut n) = (0.0f64, 0usize);
        for y in r.y..r.y + r.h {
            for x in r.x..r.x + r.w {
                let p = &self.rgba[(y * self.width + x) * 4..][..4];
                let l = luma(p[0], p[1], p[2]);
                let on = p[3] != 0;
                if on {
                    sum += f64::from(l);
                    n += 1;
                }
                data.push(l);
                mask.push(on);
            }
        }
        let mean = if n > 0 { (sum / n as f64) as f32 } else { 0.0 };
        for (d, &m) in data.iter_mut().zip(&mask) {
            if !m {
                *d = mean;
            }
        }
        let img = GrayImage {
            width: r.w,
            height: r.h,
            data,
        };
        (img, mask)
    }
}

/// BT.601 luma, as `GrayImage::from_rgb`.
fn luma(r: u8, g: u8, b: u8) -> f32 {
    0.299 * f32::from(r) + 0.587 * f32::from(g) + 0.114 * f32::from(b)
}

/// Bilinear sample of an interleaved `C`-channel image at (u, v) (pixel
/// centres at integers); `None` outside `[0, w−1] × [0, h−1]`.
pub fn bilinear<const C: usize>(
    img: &[u8],
    w: usize,
    h: usize,
    u: f64,
    v: f64,
) -> Option<[f32; C]> {
    if w == 0 || h == 0 || img.len() < w * h * C {
        return None;
    }
    if !(u >= 0.0 && v >= 0.0 && u <= (w - 1) as f64 && v <= (h - 1) as f64) {
        return None;
    }
    let (x, y) = (u.floor() as usize, v.floor() as usize);
    let (x1, y1) = ((x + 1).min(w - 1), (y + 1).min(h - 1));
    let (fx, fy) = ((u - x as f64) as f32, (v - y as f64) as f32);
    let at = |xx: usize, yy: usize, c: usize| f32::from(img[(yy * w + xx) * C + c]);
    let mut out = [0.0f32; C];
    for (c, o) in out.iter_mut().enumerate() {
        let top = at(x, y, c) * (1.0 - fx) + at(x1, y, c) * fx;
        let bot = at(x, y1, c) * (1.0 - fx) + at(x1, y1, c) * fx;
        *o = top * (1.0 - fy) + bot * fy;
    }
    Some(out)
}

/// Bounding box `[x_min, x_max, y_min, y_max]` of points.
pub fn bbox(pts: &[[f64; 2]]) -> [f64; 4] {
    pts.iter().fold(
        [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ],
        |b, p| {
            [
                b[0].min(p[0]),
                b[1].max(p[0]),
                b[2].min(p[1]),
                b[3].max(p[1]),
            ]
        },
    )
}
