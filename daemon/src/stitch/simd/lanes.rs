//! What every SIMD backend shares: the pixel-vector operations a backend
//! provides (`Lanes`, one pixel as [r g b 0] 32-bit lanes), the samplers
//! (`Fetch`), the run loops built on them, and where a sample's source
//! bytes are in a frame.

use crate::stitch::format::{InputImage, Sampler};
use crate::stitch::kernel::PairAcc;
use crate::stitch::lut::Tap;

/// One pixel in a vector register as [r g b 0] 32-bit lanes.
///
/// # Safety
/// Every method may use the backend's instruction set: callers guarantee
/// the CPU has it.
pub(super) trait Lanes: Copy {
    unsafe fn zero() -> Self;
    unsafe fn add(self, o: Self) -> Self;
    /// (v · g + 128) >> 8 per lane; storing saturates to 255.
    unsafe fn gain(self, g: u32) -> Self;
    /// (a · wa + b · wb + 2¹⁵) >> 16 per lane.
    unsafe fn blend(a: Self, wa: u32, b: Self, wb: u32) -> Self;
    /// Four pixels → 12 bytes, saturated to 0..=255.
    unsafe fn store4(p: [Self; 4], out: &mut [u8]);
    /// One pixel → 3 bytes, saturated to 0..=255.
    unsafe fn store1(self, out: &mut [u8]);
    /// r + g + b.
    unsafe fn channel_sum(self) -> u64;
}

/// One source format's bilinear sample, exactly its scalar sampler's bytes.
pub(super) trait Fetch<V: Lanes> {
    /// # Safety
    /// As for [`Lanes`].
    unsafe fn sample(img: &InputImage<'_>, t: Tap) -> V;
}

/// The source formats with vector samplers (each backend implements
/// [`Fetch`] for them).
#[derive(Debug)]
pub(super) struct Rgb;
#[derive(Debug)]
pub(super) struct Yuyv;
#[derive(Debug)]
pub(super) struct Nv12;

/// One camera alone over a run.
///
/// # Safety
/// As for [`Lanes`].
#[inline(always)]
pub(super) unsafe fn single<V: Lanes, F: Fetch<V>>(
    img: &InputImage<'_>,
    taps: &[Tap],
    g: u32,
    out: &mut [u8],
) {
    // No closures here: a closure does not inherit the caller's target
    // features, so the intrinsics inside it would stay calls.
    // SAFETY: this function's own contract.
    unsafe {
        let (mut quads, mut outs) = (taps.chunks_exact(4), out.chunks_exact_mut(12));
        for (t, o) in (&mut quads).zip(&mut outs) {
            let p = [
                gained(F::sample(img, t[0]), g),
                gained(F::sample(img, t[1]), g),
                gained(F::sample(img, t[2]), g),
                gained(F::sample(img, t[3]), g),
            ];
            V::store4(p, o);
        }
        let rest = outs.into_remainder().chunks_exact_mut(3);
        for (t, o) in quads.remainder().iter().zip(rest) {
            gained(F::sample(img, *t), g).store1(o);
        }
    }
}

/// Unity gain (compensation off or settled at 1) skips the multiply.
#[inline(always)]
unsafe fn gained<V: Lanes>(v: V, g: u32) -> V {
    // SAFETY: the caller's contract.
    if g == 256 {
        v
    } else {
        unsafe { v.gain(g) }
    }
}

/// One overlap pixel: both samples, their blend; adds the samples to `sums`.
#[inline(always)]
unsafe fn blend_px<V: Lanes, F: Fetch<V>>(
    a: &InputImage<'_>,
    b: &InputImage<'_>,
    t: &[Tap],
    [ga, gb]: [u32; 2],
    sums: &mut [V; 2],
) -> V {
    // SAFETY: the caller's contract.
    unsafe {
        let (sa, sb) = (F::sample(a, t[0]), F::sample(b, t[1]));
        *sums = [sums[0].add(sa), sums[1].add(sb)];
        V::blend(sa, ga * u32::from(t[0].w()), sb, gb * u32::from(t[1].w()))
    }
}

/// Both cameras of an overlap (taps interleaved a, b): blend and overlap sums.
///
/// # Safety
/// As for [`Lanes`].
#[inline(always)]
pub(super) unsafe fn dual<V: Lanes, F: Fetch<V>>(
    a: &InputImage<'_>,
    b: &InputImage<'_>,
    taps: &[Tap],
    g: [u32; 2],
    out: &mut [u8],
    acc: &mut PairAcc,
) {
    // SAFETY: this function's own contract.
    unsafe {
        let mut sums = [V::zero(); 2];
        let (mut octs, mut outs) = (taps.chunks_exact(8), out.chunks_exact_mut(12));
        for (t, o) in (&mut octs).zip(&mut outs) {
            let p = [
                blend_px::<V, F>(a, b, &t[0..2], g, &mut sums),
                blend_px::<V, F>(a, b, &t[2..4], g, &mut sums),
                blend_px::<V, F>(a, b, &t[4..6], g, &mut sums),
                blend_px::<V, F>(a, b, &t[6..8], g, &mut sums),
            ];
            V::store4(p, o);
        }
        let rest = outs.into_remainder().chunks_exact_mut(3);
        for (t, o) in octs.remainder().chunks_exact(2).zip(rest) {
            blend_px::<V, F>(a, b, t, g, &mut sums).store1(o);
        }
        // A lane holds at most 255 · 65535 per run: no overflow.
        acc.sum_a += sums[0].channel_sum();
        acc.sum_b += sums[1].channel_sum();
        acc.n += (taps.len() / 2) as u64;
    }
}

/// The scalar sampler at a tap: the frame's last pixels, where the vector
/// loads would run past its end.
#[inline(always)]
pub(super) fn scalar<S: Sampler>(img: &InputImage<'_>, t: Tap) -> [u8; 3] {
    let (x, y) = (usize::from(t.x()), usize::from(t.y()));
    S::sample(img, x, y, t.fx().into(), t.fy().into())
}

/// True when 8-byte loads at `off` and `off + stride` (a sample's two
/// source rows) stay inside the frame; false for its last pixels.
#[inline(always)]
pub(super) fn rows_fit(img: &InputImage<'_>, off: usize) -> bool {
    off + img.stride + 8 <= img.data.len()
}

/// True when 4-byte loads at all `offs` stay inside `len` bytes. Checked on
/// the offsets themselves, so memory safety never rests on the LUT.
#[inline(always)]
pub(super) fn loads4_fit(offs: &[usize; 4], len: usize) -> bool {
    offs.iter().all(|&o| o + 4 <= len)
}

/// Byte offset of an RGB24 tap's top-left source pixel.
#[inline(always)]
pub(super) fn rgb_offset(img: &InputImage<'_>, t: Tap) -> usize {
    usize::from(t.y()) * img.stride + usize::from(t.x()) * 3
}

/// Byte offset of the YUYV pixel pair holding a tap's top-left pixel.
#[inline(always)]
pub(super) fn yuyv_offset(img: &InputImage<'_>, t: Tap) -> usize {
    usize::from(t.y()) * img.stride + (usize::from(t.x()) & !1) * 2
}

/// NV12 byte offsets: the Y of the tap's two rows, then the UV pair of its
/// x in the chroma rows of y and y + 1 (y / 2 and (y + 1) / 2).
#[inline(always)]
pub(super) fn nv12_offsets(img: &InputImage<'_>, t: Tap) -> [usize; 4] {
    let (x, y, s) = (usize::from(t.x()), usize::from(t.y()), img.stride);
    let uv = s * img.height as usize + (x & !1);
    [
        y * s + x,
        (y + 1) * s + x,
        uv + y / 2 * s,
        uv + y.div_ceil(2) * s,
    ]
}
