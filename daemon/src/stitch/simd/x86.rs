//! SSE4.1 kernels: one pixel per register as [r g b 0] i32 lanes (from a
//! `Fetch` sampler), gain or blend, then four pixels packed and stored
//! together.

use super::x86_fetch::Fetch;
use crate::stitch::format::InputImage;
use crate::stitch::kernel::PairAcc;
use crate::stitch::lut::Tap;
use std::arch::x86_64::*;

/// (v · g + 128) >> 8 per lane; the pack saturates to 255 later.
#[inline(always)]
unsafe fn gain(v: __m128i, g: __m128i) -> __m128i {
    // SAFETY: called only from the SSE4.1 kernels below.
    unsafe { _mm_srli_epi32::<8>(_mm_add_epi32(_mm_mullo_epi32(v, g), _mm_set1_epi32(128))) }
}

/// (a · wa + b · wb + 2¹⁵) >> 16 per lane.
#[inline(always)]
unsafe fn blend(a: __m128i, wa: u32, b: __m128i, wb: u32) -> __m128i {
    // SAFETY: called only from the SSE4.1 kernels below.
    unsafe {
        let s = _mm_add_epi32(
            _mm_mullo_epi32(a, _mm_set1_epi32(wa as i32)),
            _mm_mullo_epi32(b, _mm_set1_epi32(wb as i32)),
        );
        _mm_srli_epi32::<16>(_mm_add_epi32(s, _mm_set1_epi32(1 << 15)))
    }
}

/// Four [r g b 0] pixels → 12 bytes, saturated to 0..=255.
#[inline(always)]
unsafe fn store4(p: [__m128i; 4], out: &mut [u8]) {
    // SAFETY: called only from the SSE4.1 kernels below.
    unsafe {
        let w = _mm_packus_epi16(_mm_packus_epi32(p[0], p[1]), _mm_packus_epi32(p[2], p[3]));
        let compact = _mm_setr_epi8(0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, -1, -1, -1, -1);
        // __m128i and [u8; 16] are both 16 plain bytes.
        let bytes: [u8; 16] = std::mem::transmute(_mm_shuffle_epi8(w, compact));
        out[..12].copy_from_slice(&bytes[..12]);
    }
}

/// One [r g b 0] pixel → 3 bytes.
#[inline(always)]
unsafe fn store1(p: __m128i, out: &mut [u8]) {
    // SAFETY: called only from the SSE4.1 kernels below.
    unsafe {
        let w = _mm_packus_epi16(_mm_packus_epi32(p, p), p);
        let v = _mm_cvtsi128_si32(w).to_le_bytes();
        out[..3].copy_from_slice(&v[..3]);
    }
}

/// # Safety
/// The CPU must support SSE4.1.
#[target_feature(enable = "sse4.1")]
pub(super) unsafe fn single<F: Fetch>(img: &InputImage<'_>, taps: &[Tap], g: u32, out: &mut [u8]) {
    // SAFETY: this function's own contract (SSE4.1 present).
    unsafe {
        let gv = _mm_set1_epi32(g as i32);
        let with_gain = g != 256;
        let (mut quads, mut outs) = (taps.chunks_exact(4), out.chunks_exact_mut(12));
        for (t, o) in (&mut quads).zip(&mut outs) {
            let mut p = [
                F::sample(img, t[0]),
                F::sample(img, t[1]),
                F::sample(img, t[2]),
                F::sample(img, t[3]),
            ];
            if with_gain {
                p = [
                    gain(p[0], gv),
                    gain(p[1], gv),
                    gain(p[2], gv),
                    gain(p[3], gv),
                ];
            }
            store4(p, o);
        }
        let rest = outs.into_remainder().chunks_exact_mut(3);
        for (t, o) in quads.remainder().iter().zip(rest) {
            let v = F::sample(img, *t);
            store1(if with_gain { gain(v, gv) } else { v }, o);
        }
    }
}

/// One overlap pixel: both samples, their blend; adds the samples to the sums.
#[inline(always)]
unsafe fn blend_px<F: Fetch>(
    a: &InputImage<'_>,
    b: &InputImage<'_>,
    t: &[Tap],
    [ga, gb]: [u32; 2],
    sums: &mut [__m128i; 2],
) -> __m128i {
    // SAFETY: called only from the SSE4.1 kernels below.
    unsafe {
        let (sa, sb) = (F::sample(a, t[0]), F::sample(b, t[1]));
        sums[0] = _mm_add_epi32(sums[0], sa);
        sums[1] = _mm_add_epi32(sums[1], sb);
        blend(sa, ga * u32::from(t[0].w()), sb, gb * u32::from(t[1].w()))
    }
}

/// # Safety
/// The CPU must support SSE4.1.
#[target_feature(enable = "sse4.1")]
pub(super) unsafe fn dual<F: Fetch>(
    a: &InputImage<'_>,
    b: &InputImage<'_>,
    taps: &[Tap],
    g: [u32; 2],
    out: &mut [u8],
    acc: &mut PairAcc,
) {
    // SAFETY: this function's own contract (SSE4.1 present).
    unsafe {
        let mut sums = [_mm_setzero_si128(); 2];
        let (mut octs, mut outs) = (taps.chunks_exact(8), out.chunks_exact_mut(12));
        for (t, o) in (&mut octs).zip(&mut outs) {
            let p = [
                blend_px::<F>(a, b, &t[0..2], g, &mut sums),
                blend_px::<F>(a, b, &t[2..4], g, &mut sums),
                blend_px::<F>(a, b, &t[4..6], g, &mut sums),
                blend_px::<F>(a, b, &t[6..8], g, &mut sums),
            ];
            store4(p, o);
        }
        let rest = outs.into_remainder().chunks_exact_mut(3);
        for (t, o) in octs.remainder().chunks_exact(2).zip(rest) {
            store1(blend_px::<F>(a, b, t, g, &mut sums), o);
        }
        // Lane 3 is zero; a lane holds at most 255 · 65535, three lanes fit u32.
        for (sum, total) in sums.into_iter().zip([&mut acc.sum_a, &mut acc.sum_b]) {
            let h = _mm_add_epi32(sum, _mm_shuffle_epi32::<0b01_00_11_10>(sum));
            let h = _mm_add_epi32(h, _mm_shuffle_epi32::<0b10_11_00_01>(h));
            *total += u64::from(_mm_cvtsi128_si32(h) as u32);
        }
        acc.n += (taps.len() / 2) as u64;
    }
}
