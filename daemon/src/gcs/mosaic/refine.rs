//! Sub-pixel refinement of a match between the pose-warped keyframe and the
//! mosaic, both on the mosaic's grid: the detector gives integer positions,
//! and that ±0.5 px quantisation, extrapolated by each homography over the
//! part of the keyframe outside the overlap, accumulates along a survey.
//! The keyframe feature stays the template centre (exact); the mosaic
//! position moves to the SSD minimum with a parabola through its neighbours,
//! then a few Lucas–Kanade translation steps remove the parabola's pull
//! toward integers.

use crate::stitch::calib::GrayImage;

/// Template half-size and search reach, pixels.
const R: i64 = 9;
const REACH: i64 = 2;

/// The refined mosaic position of the template around `k` (in `kimg`),
/// searched around `m` (in `mimg`); `None` when a patch leaves the valid
/// pixels or the minimum lies on the search border.
pub fn refine(
    kimg: &GrayImage,
    kmask: &[bool],
    k: [i64; 2],
    mimg: &GrayImage,
    mmask: &[bool],
    m: [i64; 2],
) -> Option<[f64; 2]> {
    let ok = |img: &GrayImage, mask: &[bool], c: [i64; 2], r: i64| {
        let (w, h) = (img.width as i64, img.height as i64);
        c[0] - r >= 0
            && c[1] - r >= 0
            && c[0] + r < w
            && c[1] + r < h
            && [[-r, -r], [r, -r], [-r, r], [r, r], [0, 0]]
                .iter()
                .all(|d| mask[((c[1] + d[1]) * w + c[0] + d[0]) as usize])
    };
    if !ok(kimg, kmask, k, R + 1) || !ok(mimg, mmask, m, R + REACH + 1) {
        return None;
    }
    let (kw, mw) = (kimg.width as i64, mimg.width as i64);
    let ssd = |dx: i64, dy: i64| -> f64 {
        let mut s = 0.0f64;
        for b in -R..=R {
            let kr = ((k[1] + b) * kw) as usize;
            let mr = ((m[1] + dy + b) * mw) as usize;
            for a in -R..=R {
                let d =
                    kimg.data[kr + (k[0] + a) as usize] - mimg.data[mr + (m[0] + dx + a) as usize];
                s += f64::from(d * d);
            }
        }
        s
    };
    let n = (2 * REACH + 1) as usize;
    let mut grid = vec![0.0f64; n * n];
    let mut best = (0usize, f64::INFINITY);
    for (i, g) in grid.iter_mut().enumerate() {
        let (dx, dy) = ((i % n) as i64 - REACH, (i / n) as i64 - REACH);
        *g = ssd(dx, dy);
        if *g < best.1 {
            best = (i, *g);
        }
    }
    let (bx, by) = (best.0 % n, best.0 / n);
    if bx == 0 || by == 0 || bx == n - 1 || by == n - 1 {
        return None;
    }
    let at = |x: usize, y: usize| grid[y * n + x];
    let vertex = |l: f64, c: f64, r: f64| {
        let den = l - 2.0 * c + r;
        if den > 1e-9 {
            (0.5 * (l - r) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let ox = vertex(at(bx - 1, by), at(bx, by), at(bx + 1, by));
    let oy = vertex(at(bx, by - 1), at(bx, by), at(bx, by + 1));
    let start = [
        (m[0] + bx as i64 - REACH) as f64 + ox,
        (m[1] + by as i64 - REACH) as f64 + oy,
    ];
    Some(lucas_kanade(kimg, k, mimg, start).unwrap_or(start))
}

/// Inverse-compositional Lucas–Kanade for a pure translation of the
/// template around `k` in `mimg`, from `start`; `None` if it wanders off.
fn lucas_kanade(
    kimg: &GrayImage,
    k: [i64; 2],
    mimg: &GrayImage,
    start: [f64; 2],
) -> Option<[f64; 2]> {
    let kw = kimg.width as i64;
    let t = |x: i64, y: i64| f64::from(kimg.data[(y * kw + x) as usize]);
    let side = (2 * R + 1) as usize;
    let (mut gx, mut gy, mut tv) = (
        Vec::with_capacity(side * side),
        Vec::with_capacity(side * side),
        Vec::with_capacity(side * side),
    );
    let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
    for dy in -R..=R {
        for dx in -R..=R {
            let (x, y) = (k[0] + dx, k[1] + dy);
            let (u, v) = (
                (t(x + 1, y) - t(x - 1, y)) / 2.0,
                (t(x, y + 1) - t(x, y - 1)) / 2.0,
            );
            a += u * u;
            b += u * v;
            c += v * v;
            gx.push(u);
            gy.push(v);
            tv.push(t(x, y));
        }
    }
    let det = a * c - b * b;
    if det <= 1e-6 {
        return None;
    }
    let mut p = start;
    for _ in 0..6 {
        let (mut ex, mut ey) = (0.0, 0.0);
        let mut i = 0;
        for dy in -R..=R {
            for dx in -R..=R {
                let e = sample(mimg, p[0] + dx as f64, p[1] + dy as f64)? - tv[i];
                ex += gx[i] * e;
                ey += gy[i] * e;
                i += 1;
            }
        }
        let (sx, sy) = ((c * ex - b * ey) / det, (a * ey - b * ex) / det);
        p = [p[0] - sx, p[1] - sy];
        if (p[0] - start[0]).abs() > 1.0 || (p[1] - start[1]).abs() > 1.0 {
            return None;
        }
        if sx.hypot(sy) < 0.005 {
            break;
        }
    }
    Some(p)
}

/// Bilinear sample of a grey image; `None` outside.
fn sample(img: &GrayImage, x: f64, y: f64) -> Option<f64> {
    let (w, h) = (img.width, img.height);
    if !(x >= 0.0 && y >= 0.0 && x < (w - 1) as f64 && y < (h - 1) as f64) {
        return None;
    }
    let (x0, y0) = (x as usize, y as usize);
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |xx: usize, yy: usize| f64::from(img.data[yy * w + xx]);
    let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
    let bot = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
    Some(top * (1.0 - fy) + bot * fy)
}
