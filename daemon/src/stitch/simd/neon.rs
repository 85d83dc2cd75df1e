//! NEON backend (aarch64 always has NEON): the pixel-vector operations on
//! `uint32x4_t` and the kernel entry points (`lanes.rs` has the loops,
//! `neon_fetch.rs` the samplers).

use super::lanes::{self, Fetch, Lanes};
use crate::stitch::format::InputImage;
use crate::stitch::kernel::PairAcc;
use crate::stitch::lut::Tap;
use std::arch::aarch64::*;

/// Saturating u32 → u8 of two pixels: [r g b 0 r g b 0].
#[inline(always)]
unsafe fn narrow2(p: uint32x4_t, q: uint32x4_t) -> uint8x8_t {
    // SAFETY: NEON is in the aarch64 baseline.
    unsafe { vqmovn_u16(vcombine_u16(vqmovn_u32(p), vqmovn_u32(q))) }
}

// SAFETY (every method): NEON is in the aarch64 baseline; loads and stores
// touch local arrays only.
impl Lanes for uint32x4_t {
    #[inline(always)]
    unsafe fn zero() -> Self {
        unsafe { vdupq_n_u32(0) }
    }

    #[inline(always)]
    unsafe fn add(self, o: Self) -> Self {
        unsafe { vaddq_u32(self, o) }
    }

    #[inline(always)]
    unsafe fn gain(self, g: u32) -> Self {
        unsafe { vshrq_n_u32::<8>(vaddq_u32(vmulq_n_u32(self, g), vdupq_n_u32(128))) }
    }

    #[inline(always)]
    unsafe fn blend(a: Self, wa: u32, b: Self, wb: u32) -> Self {
        unsafe {
            let s = vmlaq_n_u32(vmulq_n_u32(a, wa), b, wb);
            vshrq_n_u32::<16>(vaddq_u32(s, vdupq_n_u32(1 << 15)))
        }
    }

    #[inline(always)]
    unsafe fn store4(p: [Self; 4], out: &mut [u8]) {
        let idx = [0u8, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, 255, 255, 255, 255];
        let mut bytes = [0u8; 16];
        unsafe {
            let w = vcombine_u8(narrow2(p[0], p[1]), narrow2(p[2], p[3]));
            vst1q_u8(bytes.as_mut_ptr(), vqtbl1q_u8(w, vld1q_u8(idx.as_ptr())));
        }
        out[..12].copy_from_slice(&bytes[..12]);
    }

    #[inline(always)]
    unsafe fn store1(self, out: &mut [u8]) {
        let v = unsafe { vget_lane_u64::<0>(vreinterpret_u64_u8(narrow2(self, self))) };
        out[..3].copy_from_slice(&v.to_le_bytes()[..3]);
    }

    #[inline(always)]
    unsafe fn channel_sum(self) -> u64 {
        // Lane 3 is zero.
        u64::from(unsafe { vaddvq_u32(self) })
    }
}

pub(super) fn single<F: Fetch<uint32x4_t>>(
    img: &InputImage<'_>,
    taps: &[Tap],
    g: u32,
    out: &mut [u8],
) {
    // SAFETY: NEON is in the aarch64 baseline.
    unsafe { lanes::single::<uint32x4_t, F>(img, taps, g, out) }
}

pub(super) fn dual<F: Fetch<uint32x4_t>>(
    a: &InputImage<'_>,
    b: &InputImage<'_>,
    taps: &[Tap],
    gains: [u32; 2],
    out: &mut [u8],
    acc: &mut PairAcc,
) {
    // SAFETY: NEON is in the aarch64 baseline.
    unsafe { lanes::dual::<uint32x4_t, F>(a, b, taps, gains, out, acc) }
}
