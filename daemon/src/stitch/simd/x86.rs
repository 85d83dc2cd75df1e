//! SSE4.1 backend: the pixel-vector operations on `__m128i` and the kernel
//! entry points, compiled with SSE4.1 enabled (`lanes.rs` has the loops,
//! `x86_fetch.rs` the samplers).

use super::lanes::{self, Fetch, Lanes};
use crate::stitch::format::InputImage;
use crate::stitch::kernel::PairAcc;
use crate::stitch::lut::Tap;
use std::arch::x86_64::*;

// SAFETY (every method): `Lanes` callers guarantee SSE4.1.
impl Lanes for __m128i {
    #[inline(always)]
    unsafe fn zero() -> Self {
        unsafe { _mm_setzero_si128() }
    }

    #[inline(always)]
    unsafe fn add(self, o: Self) -> Self {
        unsafe { _mm_add_epi32(self, o) }
    }

    #[inline(always)]
    unsafe fn gain(self, g: u32) -> Self {
        unsafe {
            let v = _mm_mullo_epi32(self, _mm_set1_epi32(g as i32));
            _mm_srli_epi32::<8>(_mm_add_epi32(v, _mm_set1_epi32(128)))
        }
    }

    #[inline(always)]
    unsafe fn blend(a: Self, wa: u32, b: Self, wb: u32) -> Self {
        unsafe {
            let s = _mm_add_epi32(
                _mm_mullo_epi32(a, _mm_set1_epi32(wa as i32)),
                _mm_mullo_epi32(b, _mm_set1_epi32(wb as i32)),
            );
            _mm_srli_epi32::<16>(_mm_add_epi32(s, _mm_set1_epi32(1 << 15)))
        }
    }

    #[inline(always)]
    unsafe fn store4(p: [Self; 4], out: &mut [u8]) {
        unsafe {
            let w = _mm_packus_epi16(_mm_packus_epi32(p[0], p[1]), _mm_packus_epi32(p[2], p[3]));
            let compact = _mm_setr_epi8(0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, -1, -1, -1, -1);
            // __m128i and [u8; 16] are both 16 plain bytes.
            let bytes: [u8; 16] = std::mem::transmute(_mm_shuffle_epi8(w, compact));
            out[..12].copy_from_slice(&bytes[..12]);
        }
    }

    #[inline(always)]
    unsafe fn store1(self, out: &mut [u8]) {
        unsafe {
            let w = _mm_packus_epi16(_mm_packus_epi32(self, self), self);
            let v = _mm_cvtsi128_si32(w).to_le_bytes();
            out[..3].copy_from_slice(&v[..3]);
        }
    }

    #[inline(always)]
    unsafe fn channel_sum(self) -> u64 {
        // Lane 3 is zero.
        unsafe {
            let h = _mm_add_epi32(self, _mm_shuffle_epi32::<0b01_00_11_10>(self));
            let h = _mm_add_epi32(h, _mm_shuffle_epi32::<0b10_11_00_01>(h));
            u64::from(_mm_cvtsi128_si32(h) as u32)
        }
    }
}

/// # Safety
/// The CPU must support SSE4.1.
#[target_feature(enable = "sse4.1")]
pub(super) unsafe fn single<F: Fetch<__m128i>>(
    img: &InputImage<'_>,
    taps: &[Tap],
    g: u32,
    out: &mut [u8],
) {
    // SAFETY: this function's own contract.
    unsafe { lanes::single::<__m128i, F>(img, taps, g, out) }
}

/// # Safety
/// The CPU must support SSE4.1.
#[target_feature(enable = "sse4.1")]
pub(super) unsafe fn dual<F: Fetch<__m128i>>(
    a: &InputImage<'_>,
    b: &InputImage<'_>,
    taps: &[Tap],
    gains: [u32; 2],
    out: &mut [u8],
    acc: &mut PairAcc,
) {
    // SAFETY: this function's own contract.
    unsafe { lanes::dual::<__m128i, F>(a, b, taps, gains, out, acc) }
}
