//! NEON samplers: one source sample → [r g b 0] u32 lanes, exactly the
//! scalar samplers of `format.rs`. Both source rows are loaded as 8 bytes
//! each; table lookups pick each channel's left and right bytes, widening
//! multiply-adds do the horizontal then the vertical pass.

use super::lanes::{
    loads4_fit, nv12_offsets, rgb_offset, rows_fit, scalar, yuyv_offset, Fetch, Nv12, Rgb, Yuyv,
};
use crate::stitch::format::{self, InputImage, FRAC_BITS, FRAC_ONE};
use crate::stitch::lut::Tap;
use std::arch::aarch64::*;

const SHIFT: i32 = 2 * FRAC_BITS as i32;
const ONE: u32 = FRAC_ONE;
/// Table index that reads as zero.
const Z: u8 = 255;

/// The two 8-byte row loads at `off` and `off + stride` (top in bytes 0..8,
/// bottom in 8..16); None where they would run past the frame.
#[inline(always)]
fn rows(img: &InputImage<'_>, off: usize) -> Option<uint8x16_t> {
    if !rows_fit(img, off) {
        return None;
    }
    // SAFETY: NEON is in the aarch64 baseline; both loads are inside `img.data`.
    unsafe {
        let p = img.data.as_ptr().add(off);
        Some(vcombine_u8(vld1_u8(p), vld1_u8(p.add(img.stride))))
    }
}

/// Bilinear of three channels, rounded once: `left`/`right` pick each
/// channel's bytes (lanes 0..3 top row, 4..7 bottom row).
#[inline(always)]
fn bilinear(rows: uint8x16_t, [left, right]: &[[u8; 8]; 2], t: Tap) -> uint32x4_t {
    let (fx, fy) = (u32::from(t.fx()), u32::from(t.fy()));
    // SAFETY: NEON is in the aarch64 baseline; the index loads read 8-byte arrays.
    unsafe {
        let a = vqtbl1_u8(rows, vld1_u8(left.as_ptr()));
        let b = vqtbl1_u8(rows, vld1_u8(right.as_ptr()));
        let h = vmlal_u8(
            vmull_u8(a, vdup_n_u8((ONE - fx) as u8)),
            b,
            vdup_n_u8(fx as u8),
        );
        let v = vmlal_n_u16(
            vmull_n_u16(vget_low_u16(h), (ONE - fy) as u16),
            vget_high_u16(h),
            fy as u16,
        );
        vshrq_n_u32::<SHIFT>(vaddq_u32(v, vdupq_n_u32(1 << (SHIFT - 1))))
    }
}

#[inline(always)]
fn lanes([r, g, b]: [u8; 3]) -> uint32x4_t {
    let v = [u32::from(r), u32::from(g), u32::from(b), 0];
    // SAFETY: NEON is in the aarch64 baseline; reads a local [u32; 4].
    unsafe { vld1q_u32(v.as_ptr()) }
}

/// r0 g0 b0 | r1 g1 b1 of both rows.
static RGB_PICK: [[u8; 8]; 2] = [[0, 1, 2, Z, 8, 9, 10, Z], [3, 4, 5, Z, 11, 12, 13, Z]];

impl Fetch<uint32x4_t> for Rgb {
    #[inline(always)]
    unsafe fn sample(img: &InputImage<'_>, t: Tap) -> uint32x4_t {
        match rows(img, rgb_offset(img, t)) {
            Some(v) => bilinear(v, &RGB_PICK, t),
            None => lanes(scalar::<format::Rgb24>(img, t)),
        }
    }
}

/// Y U V of the pixel and of its right neighbour, for an even / odd x; the
/// load starts at the pixel pair of x: Y0 U0 Y1 V0 Y2 U1 Y3 V1.
static YUYV_PICK: [[[u8; 8]; 2]; 2] = [
    [[0, 1, 3, Z, 8, 9, 11, Z], [2, 1, 3, Z, 10, 9, 11, Z]],
    [[2, 1, 3, Z, 10, 9, 11, Z], [4, 5, 7, Z, 12, 13, 15, Z]],
];

impl Fetch<uint32x4_t> for Yuyv {
    #[inline(always)]
    unsafe fn sample(img: &InputImage<'_>, t: Tap) -> uint32x4_t {
        match rows(img, yuyv_offset(img, t)) {
            Some(v) => to_rgb(bilinear(v, &YUYV_PICK[usize::from(t.x()) & 1], t)),
            None => lanes(scalar::<format::Yuyv>(img, t)),
        }
    }
}

/// Y U V of the pixel and of its right neighbour, for an even / odd x, from
/// 4-byte loads at the Y of both rows and at the UV pair of x in both
/// chroma rows (bytes 0..4, 4..8, 8..12, 12..16).
static NV12_PICK: [[[u8; 8]; 2]; 2] = [
    [[0, 8, 9, Z, 4, 12, 13, Z], [1, 8, 9, Z, 5, 12, 13, Z]],
    [[0, 8, 9, Z, 4, 12, 13, Z], [1, 10, 11, Z, 5, 14, 15, Z]],
];

impl Fetch<uint32x4_t> for Nv12 {
    #[inline(always)]
    unsafe fn sample(img: &InputImage<'_>, t: Tap) -> uint32x4_t {
        let offs = nv12_offsets(img, t);
        if !loads4_fit(&offs, img.data.len()) {
            return lanes(scalar::<format::Nv12>(img, t));
        }
        let p = img.data.as_ptr();
        // SAFETY: NEON is in the aarch64 baseline; all four 4-byte loads
        // are inside `img.data` (checked just above).
        let rows = unsafe {
            let words = offs.map(|o| p.add(o).cast::<u32>().read_unaligned());
            vreinterpretq_u8_u32(vld1q_u32(words.as_ptr()))
        };
        to_rgb(bilinear(rows, &NV12_PICK[usize::from(t.x()) & 1], t))
    }
}

/// `format::yuv_to_rgb` on [y u v 0] lanes, clamped to 0..=255, lane 3 zero.
#[inline(always)]
fn to_rgb(v: uint32x4_t) -> uint32x4_t {
    let k = [[298i32, 298, 298, 0], [0, -100, 516, 0], [409, -208, 0, 0]];
    // SAFETY: NEON is in the aarch64 baseline; the loads read local [i32; 4].
    unsafe {
        let v = vreinterpretq_s32_u32(v);
        let y = vsubq_s32(vdupq_laneq_s32::<0>(v), vdupq_n_s32(16));
        let u = vsubq_s32(vdupq_laneq_s32::<1>(v), vdupq_n_s32(128));
        let w = vsubq_s32(vdupq_laneq_s32::<2>(v), vdupq_n_s32(128));
        let s = vmulq_s32(y, vld1q_s32(k[0].as_ptr()));
        let s = vmlaq_s32(s, u, vld1q_s32(k[1].as_ptr()));
        let s = vmlaq_s32(s, w, vld1q_s32(k[2].as_ptr()));
        let s = vshrq_n_s32::<8>(vaddq_s32(s, vdupq_n_s32(128)));
        vreinterpretq_u32_s32(vminq_s32(vmaxq_s32(s, vdupq_n_s32(0)), vdupq_n_s32(255)))
    }
}
