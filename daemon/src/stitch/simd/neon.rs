//! NEON kernels (aarch64 always has NEON): one pixel per register as
//! [r g b 0] u32 lanes (from a `Fetch` sampler), gain or blend, then four
//! pixels narrowed and stored together.

use super::neon_fetch::Fetch;
use crate::stitch::format::InputImage;
use crate::stitch::kernel::PairAcc;
use crate::stitch::lut::Tap;
use std::arch::aarch64::*;

/// (v · g + 128) >> 8 per lane; the narrowing saturates to 255 later.
#[inline(always)]
fn gain(v: uint32x4_t, g: u32) -> uint32x4_t {
    // SAFETY: NEON is in the aarch64 baseline.
    unsafe { vshrq_n_u32::<8>(vaddq_u32(vmulq_n_u32(v, g), vdupq_n_u32(128))) }
}

/// (a · wa + b · wb + 2¹⁵) >> 16 per lane.
#[inline(always)]
fn blend(a: uint32x4_t, wa: u32, b: uint32x4_t, wb: u32) -> uint32x4_t {
    // SAFETY: NEON is in the aarch64 baseline.
    unsafe {
        let s = vmlaq_n_u32(vmulq_n_u32(a, wa), b, wb);
        vshrq_n_u32::<16>(vaddq_u32(s, vdupq_n_u32(1 << 15)))
    }
}

/// Saturating u32 → u8 of two pixels: [r g b 0 r g b 0].
#[inline(always)]
fn narrow2(p: uint32x4_t, q: uint32x4_t) -> uint8x8_t {
    // SAFETY: NEON is in the aarch64 baseline.
    unsafe { vqmovn_u16(vcombine_u16(vqmovn_u32(p), vqmovn_u32(q))) }
}

/// Four pixels → 12 bytes, saturated to 0..=255.
#[inline(always)]
fn store4(p: [uint32x4_t; 4], out: &mut [u8]) {
    let idx = [0u8, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, 255, 255, 255, 255];
    let mut bytes = [0u8; 16];
    // SAFETY: NEON is in the aarch64 baseline; the load and the store touch
    // local 16-byte arrays only.
    unsafe {
        let w = vcombine_u8(narrow2(p[0], p[1]), narrow2(p[2], p[3]));
        let c = vqtbl1q_u8(w, vld1q_u8(idx.as_ptr()));
        vst1q_u8(bytes.as_mut_ptr(), c);
    }
    out[..12].copy_from_slice(&bytes[..12]);
}

/// One pixel → 3 bytes.
#[inline(always)]
fn store1(p: uint32x4_t, out: &mut [u8]) {
    // SAFETY: NEON is in the aarch64 baseline.
    let v = unsafe { vget_lane_u64::<0>(vreinterpret_u64_u8(narrow2(p, p))) }.to_le_bytes();
    out[..3].copy_from_slice(&v[..3]);
}

pub(super) fn single<F: Fetch>(img: &InputImage<'_>, taps: &[Tap], g: u32, out: &mut [u8]) {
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
            for v in &mut p {
                *v = gain(*v, g);
            }
        }
        store4(p, o);
    }
    for (t, o) in quads
        .remainder()
        .iter()
        .zip(outs.into_remainder().chunks_exact_mut(3))
    {
        let v = F::sample(img, *t);
        store1(if with_gain { gain(v, g) } else { v }, o);
    }
}

pub(super) fn dual<F: Fetch>(
    a: &InputImage<'_>,
    b: &InputImage<'_>,
    taps: &[Tap],
    [ga, gb]: [u32; 2],
    out: &mut [u8],
    acc: &mut PairAcc,
) {
    // SAFETY (all blocks below): NEON is in the aarch64 baseline.
    let (mut sum_a, mut sum_b) = unsafe { (vdupq_n_u32(0), vdupq_n_u32(0)) };
    let mut px = |t: &[Tap]| {
        let (sa, sb) = (F::sample(a, t[0]), F::sample(b, t[1]));
        unsafe {
            sum_a = vaddq_u32(sum_a, sa);
            sum_b = vaddq_u32(sum_b, sb);
        }
        blend(sa, ga * u32::from(t[0].w()), sb, gb * u32::from(t[1].w()))
    };
    let (mut octs, mut outs) = (taps.chunks_exact(8), out.chunks_exact_mut(12));
    for (t, o) in (&mut octs).zip(&mut outs) {
        store4([px(&t[0..2]), px(&t[2..4]), px(&t[4..6]), px(&t[6..8])], o);
    }
    for (t, o) in octs
        .remainder()
        .chunks_exact(2)
        .zip(outs.into_remainder().chunks_exact_mut(3))
    {
        store1(px(t), o);
    }
    // Lane 3 is zero; a lane holds at most 255 · 65535, three lanes fit u32.
    let total = |v: uint32x4_t| u64::from(unsafe { vaddvq_u32(v) });
    acc.sum_a += total(sum_a);
    acc.sum_b += total(sum_b);
    acc.n += (taps.len() / 2) as u64;
}
