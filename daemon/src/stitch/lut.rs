//! Precomputed panorama → source lookup table.
//!
//! Stored row by row as runs of columns that share the same camera pair, each
//! run followed by its fixed-point taps (one per pixel, or two interleaved in
//! overlaps). A row band is then a contiguous slice of runs and taps, read
//! strictly in order, while the output is written sequentially.

use super::blend::{arc_weight, edge_weight};
use super::camera_model::CameraModel;
use super::format::{FRAC_BITS, FRAC_ONE};
use super::mapping::PanoramaMapping;

/// Marks "no camera" in a run.
pub(crate) const NONE: u8 = u8::MAX;
/// Blend weights are in 1/256.
pub(crate) const W_ONE: u16 = 256;

/// One source sample: top-left pixel, fractions in 1/64 and blend weight,
/// packed into one u64 (bits 0–15 x, 16–31 y, 32–39 fx, 40–47 fy, 48–63 w)
/// so the SIMD kernels load it whole and shuffle the weights out of it.
#[derive(Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Tap(u64);

impl Tap {
    pub(crate) const fn new(x: u16, y: u16, fx: u8, fy: u8, w: u16) -> Self {
        Self(x as u64 | (y as u64) << 16 | (fx as u64) << 32 | (fy as u64) << 40 | (w as u64) << 48)
    }
    #[inline(always)]
    pub(crate) const fn x(self) -> u16 {
        self.0 as u16
    }
    #[inline(always)]
    pub(crate) const fn y(self) -> u16 {
        (self.0 >> 16) as u16
    }
    #[inline(always)]
    pub(crate) const fn fx(self) -> u8 {
        (self.0 >> 32) as u8
    }
    #[inline(always)]
    pub(crate) const fn fy(self) -> u8 {
        (self.0 >> 40) as u8
    }
    #[inline(always)]
    pub(crate) const fn w(self) -> u16 {
        (self.0 >> 48) as u16
    }
    /// The packed form, which the x86 kernel shuffles the fractions out of.
    #[inline(always)]
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    pub(crate) const fn bits(self) -> u64 {
        self.0
    }
}

impl std::fmt::Debug for Tap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tap")
            .field("x", &self.x())
            .field("y", &self.y())
            .field("fx", &self.fx())
            .field("fy", &self.fy())
            .field("w", &self.w())
            .finish()
    }
}

/// Columns [col, col + len) of one row, seen by camera `a` alone (`b` = NONE),
/// by both `a` and `b` (taps interleaved a, b), or by none (`a` = NONE, no taps).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Run {
    pub col: u16,
    pub len: u16,
    pub a: u8,
    pub b: u8,
    /// Index into `Lut::pairs` for gain statistics, NONE when untracked.
    pub pair: u8,
    pub tap: u32,
}

#[derive(Debug, Clone)]
pub(crate) struct Lut {
    pub width: usize,
    pub height: usize,
    /// Runs of row r are `runs[row_runs[r]..row_runs[r + 1]]`.
    pub row_runs: Vec<u32>,
    pub runs: Vec<Run>,
    pub taps: Vec<Tap>,
    /// Camera pairs that overlap somewhere, (lower index, higher index).
    pub pairs: Vec<[u8; 2]>,
}

/// Per column: chosen cameras, their source positions and the weight of `a`.
#[derive(Debug, Clone, Copy)]
struct Choice {
    a: u8,
    b: u8,
    pa: [f64; 2],
    pb: [f64; 2],
    wa: f64,
}

const EMPTY: Choice = Choice {
    a: NONE,
    b: NONE,
    pa: [0.0; 2],
    pb: [0.0; 2],
    wa: 1.0,
};

fn quantize(p: [f64; 2], m: &CameraModel, w: u16) -> Tap {
    let axis = |v: f64, size: u32| -> (u16, u8) {
        let q = (v * f64::from(FRAC_ONE)).round().max(0.0) as i64;
        let mut i = q >> FRAC_BITS;
        let mut f = q & i64::from(FRAC_ONE - 1);
        if i >= i64::from(size) - 1 {
            // The last pixel is reached as the far end of the previous cell.
            i = i64::from(size) - 2;
            f = i64::from(FRAC_ONE);
        }
        (i as u16, f as u8)
    };
    let (x, fx) = axis(p[0], m.width());
    let (y, fy) = axis(p[1], m.height());
    Tap::new(x, y, fx, fy, w)
}

/// Which of the two cameras of an overlap covers its left side, judged from
/// the coverage just outside the overlap; `None` when it is not clear.
fn left_camera(a: u8, b: u8, left: u32, right: u32) -> Option<u8> {
    let only = |m: u32, k: u8, o: u8| m & (1 << k) != 0 && m & (1 << o) == 0;
    let a_first = only(left, a, b) || only(right, b, a);
    let b_first = only(left, b, a) || only(right, a, b);
    match (a_first, b_first) {
        (true, false) => Some(a),
        (false, true) => Some(b),
        _ => None,
    }
}

fn feather(col: usize, mask: u32, pos: &[Option<[f64; 2]>], models: &[CameraModel]) -> Choice {
    let n = models.len();
    let mut best = [(NONE, 0.0f64, [0.0; 2]); 2];
    for (k, m) in models.iter().enumerate() {
        if mask & (1 << k) == 0 {
            continue;
        }
        let Some(p) = pos[col * n + k] else { continue };
        let w = edge_weight(p, m.width(), m.height());
        if best[0].0 == NONE || w > best[0].1 {
            best[1] = best[0];
            best[0] = (k as u8, w, p);
        } else if best[1].0 == NONE || w > best[1].1 {
            best[1] = (k as u8, w, p);
        }
    }
    let (a, wa, pa) = best[0];
    let (b, wb, pb) = best[1];
    let wa = if b == NONE { 1.0 } else { wa / (wa + wb) };
    Choice { a, b, pa, pb, wa }
}

/// Fills `choice` for one row from the per-camera coverage `pos`.
fn choose_row(
    pos: &[Option<[f64; 2]>],
    masks: &[u32],
    models: &[CameraModel],
    choice: &mut [Choice],
) {
    let w = masks.len();
    let n = models.len();
    // Start at a coverage change so no segment wraps past the scan start.
    let start = (0..w).find(|&c| masks[c] != masks[(c + w - 1) % w]);
    let mut segs_done = 0;
    let mut c = start.unwrap_or(0);
    while segs_done < w {
        let m = masks[c];
        let mut len = 1;
        while len < w && masks[(c + len) % w] == m {
            len += 1;
        }
        let left = masks[(c + w - 1) % w];
        let right = masks[(c + len) % w];
        let bits: Vec<u8> = (0..n as u8).filter(|&k| m & (1 << k) != 0).collect();
        let order = match (bits.as_slice(), start) {
            ([a, b], Some(_)) => {
                left_camera(*a, *b, left, right).map(|l| (l, if l == *a { *b } else { *a }))
            }
            _ => None,
        };
        for i in 0..len {
            let col = (c + i) % w;
            choice[col] = match (bits.as_slice(), order) {
                ([], _) => EMPTY,
                ([a], _) => match pos[col * n + *a as usize] {
                    Some(p) => Choice {
                        a: *a,
                        b: NONE,
                        pa: p,
                        pb: [0.0; 2],
                        wa: 1.0,
                    },
                    None => EMPTY,
                },
                (_, Some((c1, c2))) => {
                    let q1 = arc_weight(i as f64 + 0.5, 0.0, len as f64);
                    match (pos[col * n + c1 as usize], pos[col * n + c2 as usize]) {
                        (Some(p1), Some(p2)) => Choice {
                            a: c1,
                            b: c2,
                            pa: p1,
                            pb: p2,
                            wa: q1,
                        },
                        _ => feather(col, m, pos, models),
                    }
                }
                _ => feather(col, m, pos, models),
            };
        }
        c = (c + len) % w;
        segs_done += len;
    }
}

fn pair_index(pairs: &mut Vec<[u8; 2]>, a: u8, b: u8) -> u8 {
    if let Some(i) = pairs.iter().position(|p| *p == [a, b]) {
        return i as u8;
    }
    if pairs.len() >= usize::from(NONE) {
        return NONE;
    }
    pairs.push([a, b]);
    (pairs.len() - 1) as u8
}

/// Builds the table. Runs once at start-up (allocates freely).
pub(crate) fn build(models: &[CameraModel], map: &PanoramaMapping) -> Lut {
    let (w, h, n) = (map.width() as usize, map.height() as usize, models.len());
    let trig: Vec<(f64, f64)> = (0..w)
        .map(|c| map.azimuth_at(c as f64 + 0.5).to_radians().sin_cos())
        .collect();
    let mut pos = vec![None; w * n];
    let mut masks = vec![0u32; w];
    let mut choice = vec![EMPTY; w];
    let mut lut = Lut {
        width: w,
        height: h,
        row_runs: vec![0],
        runs: Vec::new(),
        taps: Vec::new(),
        pairs: Vec::new(),
    };
    for row in 0..h {
        let (se, ce) = map.elevation_at(row as f64 + 0.5).to_radians().sin_cos();
        for (c, &(sa, ca)) in trig.iter().enumerate() {
            let d = [ce * ca, ce * sa, -se];
            masks[c] = 0;
            for (k, m) in models.iter().enumerate() {
                let p = m.project_dir(d).filter(|p| m.in_image(*p));
                pos[c * n + k] = p;
                if p.is_some() {
                    masks[c] |= 1 << k;
                }
            }
        }
        choose_row(&pos, &masks, models, &mut choice);
        emit_row(&mut lut, &choice, models);
        lut.row_runs.push(lut.runs.len() as u32);
    }
    lut
}

/// Canonical key of a column: cameras in index order, weight of the first.
fn canonical(ch: &Choice) -> (u8, u8, [f64; 2], [f64; 2], f64) {
    if ch.b != NONE && ch.b < ch.a {
        (ch.b, ch.a, ch.pb, ch.pa, 1.0 - ch.wa)
    } else {
        (ch.a, ch.b, ch.pa, ch.pb, ch.wa)
    }
}

fn emit_row(lut: &mut Lut, choice: &[Choice], models: &[CameraModel]) {
    let mut c = 0;
    while c < choice.len() {
        let (a, b, ..) = canonical(&choice[c]);
        let mut end = c + 1;
        while end < choice.len() && {
            let (a2, b2, ..) = canonical(&choice[end]);
            (a2, b2) == (a, b)
        } {
            end += 1;
        }
        let pair = if b != NONE {
            pair_index(&mut lut.pairs, a, b)
        } else {
            NONE
        };
        lut.runs.push(Run {
            col: c as u16,
            len: (end - c) as u16,
            a,
            b,
            pair,
            tap: lut.taps.len() as u32,
        });
        for ch in &choice[c..end] {
            let (a, b, pa, pb, wa) = canonical(ch);
            if a == NONE {
                continue;
            }
            let wq = (wa * f64::from(W_ONE)).round().clamp(0.0, f64::from(W_ONE)) as u16;
            lut.taps.push(quantize(pa, &models[usize::from(a)], wq));
            if b != NONE {
                lut.taps
                    .push(quantize(pb, &models[usize::from(b)], W_ONE - wq));
            }
        }
        c = end;
    }
}
