//! The per-frame inner loop: one row band of the panorama from the LUT.
//! Allocation-free; every buffer is provided by the caller.

use super::format::{Grey, InputFormat, InputImage, Nv12, Rgb24, Sampler, Yuyv};
use super::lut::{Lut, Run, Tap, NONE};
use super::simd::{self, Isa};

/// Overlap statistics of one camera pair: raw channel sums of both cameras.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct PairAcc {
    pub sum_a: u64,
    pub sum_b: u64,
    pub n: u64,
}

/// Everything a band needs that is shared by all bands of a frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FrameCtx<'f, 'a> {
    pub lut: &'f Lut,
    pub inputs: &'f [Option<InputImage<'a>>],
    /// Per camera: usable this frame.
    pub live: &'f [bool],
    /// Per camera gain in 1/256.
    pub gains: &'f [u32],
    pub isa: Isa,
}

#[inline(always)]
fn apply_gain(s: [u8; 3], g: u32) -> [u8; 3] {
    let f = |v: u8| ((u32::from(v) * g + 128) >> 8).min(255) as u8;
    [f(s[0]), f(s[1]), f(s[2])]
}

/// One camera alone, monomorphised per pixel format (the bulk of the panorama).
fn single<S: Sampler>(img: &InputImage<'_>, taps: &[Tap], g: u32, out: &mut [u8]) {
    for (px, t) in out.chunks_exact_mut(3).zip(taps) {
        let s = S::sample(
            img,
            usize::from(t.x()),
            usize::from(t.y()),
            u32::from(t.fx()),
            u32::from(t.fy()),
        );
        // Unity gain (compensation off or settled at 1) skips the multiplies.
        px.copy_from_slice(&if g == 256 { s } else { apply_gain(s, g) });
    }
}

fn single_dyn(img: &InputImage<'_>, taps: &[Tap], g: u32, out: &mut [u8]) {
    match img.format {
        InputFormat::Rgb24 => single::<Rgb24>(img, taps, g, out),
        InputFormat::Yuyv => single::<Yuyv>(img, taps, g, out),
        InputFormat::Nv12 => single::<Nv12>(img, taps, g, out),
        InputFormat::Grey => single::<Grey>(img, taps, g, out),
    }
}

/// Both cameras of an overlap live: blend, and collect gain statistics.
/// Monomorphised for the usual case of one pixel format across the rig.
fn dual_same(
    a: &InputImage<'_>,
    b: &InputImage<'_>,
    taps: &[Tap],
    ga: u32,
    gb: u32,
    out: &mut [u8],
    acc: &mut PairAcc,
) {
    match a.format {
        InputFormat::Rgb24 => dual::<Rgb24, Rgb24>(a, b, taps, ga, gb, out, acc),
        InputFormat::Yuyv => dual::<Yuyv, Yuyv>(a, b, taps, ga, gb, out, acc),
        InputFormat::Nv12 => dual::<Nv12, Nv12>(a, b, taps, ga, gb, out, acc),
        InputFormat::Grey => dual::<Grey, Grey>(a, b, taps, ga, gb, out, acc),
    }
}

/// Sampling through the per-pixel format switch, for rigs mixing formats.
#[derive(Debug)]
struct AnyFormat;

impl Sampler for AnyFormat {
    #[inline(always)]
    fn sample(img: &InputImage<'_>, x: usize, y: usize, fx: u32, fy: u32) -> [u8; 3] {
        match img.format {
            InputFormat::Rgb24 => Rgb24::sample(img, x, y, fx, fy),
            InputFormat::Yuyv => Yuyv::sample(img, x, y, fx, fy),
            InputFormat::Nv12 => Nv12::sample(img, x, y, fx, fy),
            InputFormat::Grey => Grey::sample(img, x, y, fx, fy),
        }
    }
}

#[inline(always)]
fn sample_tap<S: Sampler>(img: &InputImage<'_>, t: &Tap) -> [u8; 3] {
    S::sample(
        img,
        usize::from(t.x()),
        usize::from(t.y()),
        u32::from(t.fx()),
        u32::from(t.fy()),
    )
}

/// The blend loop: arc/feather weights × gains, plus overlap sums.
fn dual<A: Sampler, B: Sampler>(
    a: &InputImage<'_>,
    b: &InputImage<'_>,
    taps: &[Tap],
    ga: u32,
    gb: u32,
    out: &mut [u8],
    acc: &mut PairAcc,
) {
    let (mut sum_a, mut sum_b) = (0u64, 0u64);
    for (px, t) in out.chunks_exact_mut(3).zip(taps.chunks_exact(2)) {
        let sa = sample_tap::<A>(a, &t[0]);
        let sb = sample_tap::<B>(b, &t[1]);
        let wa = ga * u32::from(t[0].w());
        let wb = gb * u32::from(t[1].w());
        for c in 0..3 {
            let v = (u32::from(sa[c]) * wa + u32::from(sb[c]) * wb + 32768) >> 16;
            px[c] = v.min(255) as u8;
        }
        sum_a += u64::from(sa[0]) + u64::from(sa[1]) + u64::from(sa[2]);
        sum_b += u64::from(sb[0]) + u64::from(sb[1]) + u64::from(sb[2]);
    }
    acc.sum_a += sum_a;
    acc.sum_b += sum_b;
    acc.n += (taps.len() / 2) as u64;
}

/// Only one camera of an overlap live: it takes full weight.
fn dual_one(img: &InputImage<'_>, taps: &[Tap], second: bool, g: u32, out: &mut [u8]) {
    let k = usize::from(second);
    for (px, t) in out.chunks_exact_mut(3).zip(taps.chunks_exact(2)) {
        px.copy_from_slice(&apply_gain(sample_tap::<AnyFormat>(img, &t[k]), g));
    }
}

fn live_input<'f, 'a>(ctx: &FrameCtx<'f, 'a>, cam: u8) -> Option<&'f InputImage<'a>> {
    if cam == NONE || !ctx.live.get(usize::from(cam)).copied().unwrap_or(false) {
        return None;
    }
    ctx.inputs.get(usize::from(cam)).and_then(Option::as_ref)
}

/// Stitches rows [r0, r1). `rgb` and `mask` hold exactly those rows; `acc`
/// has one entry per LUT pair. Returns the number of valid pixels.
pub(crate) fn stitch_band(
    ctx: &FrameCtx<'_, '_>,
    r0: usize,
    r1: usize,
    rgb: &mut [u8],
    mask: &mut [u8],
    acc: &mut [PairAcc],
) -> u64 {
    let lut = ctx.lut;
    let w = lut.width;
    let mut valid = 0u64;
    for row in r0..r1 {
        let base = (row - r0) * w;
        let (Some(runs_lo), Some(runs_hi)) = (lut.row_runs.get(row), lut.row_runs.get(row + 1))
        else {
            continue;
        };
        let runs = lut
            .runs
            .get(*runs_lo as usize..*runs_hi as usize)
            .unwrap_or(&[]);
        for run in runs {
            valid += stitch_run(
                ctx,
                run,
                &mut rgb[(base + usize::from(run.col)) * 3..],
                &mut mask[base + usize::from(run.col)..],
                acc,
            );
        }
    }
    valid
}

fn stitch_run(
    ctx: &FrameCtx<'_, '_>,
    run: &Run,
    rgb: &mut [u8],
    mask: &mut [u8],
    acc: &mut [PairAcc],
) -> u64 {
    let len = usize::from(run.len);
    let (rgb, mask) = (&mut rgb[..len * 3], &mut mask[..len]);
    let taps_per = if run.b == NONE { 1 } else { 2 };
    let t0 = run.tap as usize;
    let taps = ctx.lut.taps.get(t0..t0 + len * taps_per).unwrap_or(&[]);
    let gain = |c: u8| ctx.gains.get(usize::from(c)).copied().unwrap_or(256);
    let ok = match (live_input(ctx, run.a), live_input(ctx, run.b)) {
        _ if taps.len() != len * taps_per => false,
        (Some(a), None) if run.b == NONE => {
            if !simd::single(ctx.isa, a, taps, gain(run.a), rgb) {
                single_dyn(a, taps, gain(run.a), rgb);
            }
            true
        }
        (Some(a), Some(b)) => {
            let mut scratch = PairAcc::default();
            let slot = acc.get_mut(usize::from(run.pair)).unwrap_or(&mut scratch);
            let gains = [gain(run.a), gain(run.b)];
            if !simd::dual(ctx.isa, a, b, taps, gains, rgb, slot) {
                if a.format == b.format {
                    dual_same(a, b, taps, gains[0], gains[1], rgb, slot);
                } else {
                    dual::<AnyFormat, AnyFormat>(a, b, taps, gains[0], gains[1], rgb, slot);
                }
            }
            true
        }
        (Some(a), None) => {
            dual_one(a, taps, false, gain(run.a), rgb);
            true
        }
        (None, Some(b)) => {
            dual_one(b, taps, true, gain(run.b), rgb);
            true
        }
        (None, None) => false,
    };
    if ok {
        mask.fill(255);
        len as u64
    } else {
        rgb.fill(0);
        mask.fill(0);
        0
    }
}
