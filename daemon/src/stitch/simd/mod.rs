//! SIMD kernels for RGB24, YUYV and NV12 cameras, the bulk of a stitch:
//! SSE4.1 on x86-64 (picked at run time), NEON on aarch64 (always there).
//! Each produces exactly the scalar kernels' bytes and overlap sums; the
//! scalar kernels stay the reference and the fallback (GREY, overlaps of
//! two cameras with different formats, other CPUs).

mod lanes;
#[cfg(target_arch = "aarch64")]
mod neon;
#[cfg(target_arch = "aarch64")]
mod neon_fetch;
#[cfg(target_arch = "x86_64")]
mod x86;
#[cfg(target_arch = "x86_64")]
mod x86_fetch;

use super::format::{InputFormat, InputImage};
use super::kernel::PairAcc;
use super::lut::Tap;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Sse41,
    #[cfg(target_arch = "aarch64")]
    Neon,
}

/// The instruction set the kernels may use. Only [`Isa::detect`] yields a
/// SIMD kind, so holding one proves the CPU has it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Isa(Kind);

impl Isa {
    pub(crate) const SCALAR: Self = Self(Kind::Scalar);

    /// The best set this CPU runs.
    pub(crate) fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("sse4.1") {
            return Self(Kind::Sse41);
        }
        #[cfg(target_arch = "aarch64")]
        return Self(Kind::Neon);
        #[allow(unreachable_code)]
        Self::SCALAR
    }

    /// Name for logs and benchmarks.
    pub(crate) fn name(self) -> &'static str {
        match self.0 {
            Kind::Scalar => "scalar",
            #[cfg(target_arch = "x86_64")]
            Kind::Sse41 => "sse4.1",
            #[cfg(target_arch = "aarch64")]
            Kind::Neon => "neon",
        }
    }
}

/// One camera alone over a run. False when not handled here (the caller
/// then runs the scalar kernel).
#[inline]
pub(crate) fn single(isa: Isa, img: &InputImage<'_>, taps: &[Tap], g: u32, out: &mut [u8]) -> bool {
    use InputFormat::{Nv12, Rgb24, Yuyv};
    match (isa.0, img.format) {
        // SAFETY: `Kind::Sse41` is only built after run-time detection.
        #[cfg(target_arch = "x86_64")]
        (Kind::Sse41, Rgb24) => unsafe { x86::single::<lanes::Rgb>(img, taps, g, out) },
        #[cfg(target_arch = "x86_64")]
        (Kind::Sse41, Yuyv) => unsafe { x86::single::<lanes::Yuyv>(img, taps, g, out) },
        #[cfg(target_arch = "x86_64")]
        (Kind::Sse41, Nv12) => unsafe { x86::single::<lanes::Nv12>(img, taps, g, out) },
        #[cfg(target_arch = "aarch64")]
        (Kind::Neon, Rgb24) => neon::single::<lanes::Rgb>(img, taps, g, out),
        #[cfg(target_arch = "aarch64")]
        (Kind::Neon, Yuyv) => neon::single::<lanes::Yuyv>(img, taps, g, out),
        #[cfg(target_arch = "aarch64")]
        (Kind::Neon, Nv12) => neon::single::<lanes::Nv12>(img, taps, g, out),
        _ => return false,
    }
    true
}

/// Both cameras of an overlap live (taps interleaved a, b): the blend and
/// the overlap sums. False when not handled here.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) fn dual(
    isa: Isa,
    a: &InputImage<'_>,
    b: &InputImage<'_>,
    taps: &[Tap],
    gains: [u32; 2],
    out: &mut [u8],
    acc: &mut PairAcc,
) -> bool {
    use InputFormat::{Nv12, Rgb24, Yuyv};
    if a.format != b.format {
        return false;
    }
    match (isa.0, a.format) {
        // SAFETY: as in `single`.
        #[cfg(target_arch = "x86_64")]
        (Kind::Sse41, Rgb24) => unsafe { x86::dual::<lanes::Rgb>(a, b, taps, gains, out, acc) },
        #[cfg(target_arch = "x86_64")]
        (Kind::Sse41, Yuyv) => unsafe { x86::dual::<lanes::Yuyv>(a, b, taps, gains, out, acc) },
        #[cfg(target_arch = "x86_64")]
        (Kind::Sse41, Nv12) => unsafe { x86::dual::<lanes::Nv12>(a, b, taps, gains, out, acc) },
        #[cfg(target_arch = "aarch64")]
        (Kind::Neon, Rgb24) => neon::dual::<lanes::Rgb>(a, b, taps, gains, out, acc),
        #[cfg(target_arch = "aarch64")]
        (Kind::Neon, Yuyv) => neon::dual::<lanes::Yuyv>(a, b, taps, gains, out, acc),
        #[cfg(target_arch = "aarch64")]
        (Kind::Neon, Nv12) => neon::dual::<lanes::Nv12>(a, b, taps, gains, out, acc),
        _ => return false,
    }
    true
}

#[cfg(test)]
mod tests;
