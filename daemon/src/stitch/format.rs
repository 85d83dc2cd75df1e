//! Camera frames as the stitcher reads them, and bilinear samplers that read
//! RGB24 / YUYV / NV12 / GREY directly (no separate conversion pass).

use halo_config::PixelFormat;

/// Pixel layouts the stitcher samples directly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum InputFormat {
    Rgb24,
    /// Packed 4:2:2, Y0 U Y1 V.
    Yuyv,
    /// Y plane, then an interleaved UV plane at half resolution.
    Nv12,
    Grey,
}

impl InputFormat {
    /// The stitcher cannot sample compressed frames (MJPEG is decoded upstream).
    pub fn from_pixel_format(p: PixelFormat) -> Option<Self> {
        match p {
            PixelFormat::Rgb24 => Some(Self::Rgb24),
            PixelFormat::Yuyv => Some(Self::Yuyv),
            PixelFormat::Nv12 => Some(Self::Nv12),
            PixelFormat::Grey => Some(Self::Grey),
            PixelFormat::Mjpeg => None,
        }
    }

    /// Minimum bytes per row for a given width.
    pub fn min_stride(self, width: u32) -> usize {
        let w = width as usize;
        match self {
            Self::Rgb24 => w * 3,
            Self::Yuyv => w.div_ceil(2) * 4,
            Self::Nv12 | Self::Grey => w,
        }
    }

    /// Bytes needed for a frame with this stride.
    pub fn frame_len(self, stride: usize, height: u32) -> usize {
        let h = height as usize;
        match self {
            Self::Nv12 => stride * h + stride * h.div_ceil(2),
            _ => stride * h,
        }
    }
}

/// One camera frame, borrowed for the duration of a stitch call.
#[derive(Debug, Clone, Copy)]
pub struct InputImage<'a> {
    pub format: InputFormat,
    pub width: u32,
    pub height: u32,
    /// Bytes per row (of the Y plane for NV12; the UV plane uses the same stride).
    pub stride: usize,
    pub data: &'a [u8],
}

impl<'a> InputImage<'a> {
    /// A tightly packed frame (stride = minimum for the format).
    pub fn packed(format: InputFormat, width: u32, height: u32, data: &'a [u8]) -> Self {
        Self {
            format,
            width,
            height,
            stride: format.min_stride(width),
            data,
        }
    }

    /// True when the buffer is large enough for its declared geometry.
    pub fn is_consistent(&self) -> bool {
        let even_ok = match self.format {
            InputFormat::Nv12 => self.width.is_multiple_of(2) && self.height.is_multiple_of(2),
            InputFormat::Yuyv => self.width.is_multiple_of(2),
            _ => true,
        };
        even_ok
            && self.stride >= self.format.min_stride(self.width)
            && self.data.len() >= self.format.frame_len(self.stride, self.height)
    }
}

/// Fractions of a source pixel are stored in 1/64 steps (0..=64): 6 bits
/// keep the horizontal weights inside the signed bytes the x86 SIMD kernel
/// multiplies by (OpenCV's remap uses 1/32).
pub(crate) const FRAC_BITS: u32 = 6;
pub(crate) const FRAC_ONE: u32 = 1 << FRAC_BITS;

/// Bilinear blend of four 8-bit values with `FRAC_BITS` fractions, rounded
/// once. Every sampler (scalar and SIMD) computes exactly this.
#[inline(always)]
fn lerp2(p00: u32, p01: u32, p10: u32, p11: u32, fx: u32, fy: u32) -> u32 {
    let top = p00 * (FRAC_ONE - fx) + p01 * fx;
    let bot = p10 * (FRAC_ONE - fx) + p11 * fx;
    (top * (FRAC_ONE - fy) + bot * fy + (1 << (2 * FRAC_BITS - 1))) >> (2 * FRAC_BITS)
}

/// BT.601 limited-range YCbCr → RGB (the V4L2 default for YUYV/NV12 webcams).
#[inline(always)]
pub fn yuv_to_rgb(y: u32, u: u32, v: u32) -> [u8; 3] {
    let c = 298 * (y as i32 - 16);
    let d = u as i32 - 128;
    let e = v as i32 - 128;
    let cl = |x: i32| ((x + 128) >> 8).clamp(0, 255) as u8;
    [cl(c + 409 * e), cl(c - 100 * d - 208 * e), cl(c + 516 * d)]
}

/// Reads an RGB value at a fixed-point source position (x, y integer top-left
/// pixel, fractions in 1/64). The caller guarantees x + 1 < width, y + 1 < height
/// and a consistent image; out-of-range reads return black instead of panicking.
pub(crate) trait Sampler {
    fn sample(img: &InputImage<'_>, x: usize, y: usize, fx: u32, fy: u32) -> [u8; 3];
}

#[derive(Debug)]
pub(crate) struct Rgb24;
#[derive(Debug)]
pub(crate) struct Yuyv;
#[derive(Debug)]
pub(crate) struct Nv12;
#[derive(Debug)]
pub(crate) struct Grey;

/// Three 8-bit channels in 21-bit lanes of a u64, so one multiply weights
/// all three and both passes fit before the single rounding
/// (a lane holds at most 255 · 64 · 64 + 2048 < 2²¹).
#[inline(always)]
fn spread3(p: &[u8]) -> u64 {
    match p {
        [r, g, b, ..] => u64::from(*r) | u64::from(*g) << 21 | u64::from(*b) << 42,
        _ => 0,
    }
}

const LANE: u64 = 1 | 1 << 21 | 1 << 42;
const LANES_8BIT: u64 = 0xFF * LANE;
const LANES_HALF: u64 = (1 << (2 * FRAC_BITS - 1)) * LANE;

impl Sampler for Rgb24 {
    #[inline(always)]
    fn sample(img: &InputImage<'_>, x: usize, y: usize, fx: u32, fy: u32) -> [u8; 3] {
        let i = y * img.stride + x * 3;
        let (Some(a), Some(b)) = (
            img.data.get(i..i + 6),
            img.data.get(i + img.stride..i + img.stride + 6),
        ) else {
            return [0; 3];
        };
        let (fx, fy, one) = (u64::from(fx), u64::from(fy), u64::from(FRAC_ONE));
        let top = spread3(a) * (one - fx) + spread3(&a[3..]) * fx;
        let bot = spread3(b) * (one - fx) + spread3(&b[3..]) * fx;
        let v = ((top * (one - fy) + bot * fy + LANES_HALF) >> (2 * FRAC_BITS)) & LANES_8BIT;
        [v as u8, (v >> 21) as u8, (v >> 42) as u8]
    }
}

impl Sampler for Grey {
    #[inline(always)]
    fn sample(img: &InputImage<'_>, x: usize, y: usize, fx: u32, fy: u32) -> [u8; 3] {
        let i = y * img.stride + x;
        let (Some(a), Some(b)) = (
            img.data.get(i..i + 2),
            img.data.get(i + img.stride..i + img.stride + 2),
        ) else {
            return [0; 3];
        };
        let v = lerp2(a[0].into(), a[1].into(), b[0].into(), b[1].into(), fx, fy) as u8;
        [v, v, v]
    }
}

/// Y, U, V of one pixel of a YUYV row (chroma shared by the pixel pair).
#[inline(always)]
fn yuyv_at(row: &[u8], x: usize) -> [u32; 3] {
    let pair = (x & !1) * 2;
    match row.get(pair..pair + 4) {
        Some(p) => [u32::from(p[(x & 1) * 2]), u32::from(p[1]), u32::from(p[3])],
        None => [16, 128, 128],
    }
}

impl Sampler for Yuyv {
    #[inline(always)]
    fn sample(img: &InputImage<'_>, x: usize, y: usize, fx: u32, fy: u32) -> [u8; 3] {
        let s = img.stride;
        let (Some(r0), Some(r1)) = (
            img.data.get(y * s..(y + 1) * s),
            img.data.get((y + 1) * s..(y + 2) * s),
        ) else {
            return [0; 3];
        };
        let (a, b, c, d) = (
            yuyv_at(r0, x),
            yuyv_at(r0, x + 1),
            yuyv_at(r1, x),
            yuyv_at(r1, x + 1),
        );
        let ch = |k: usize| lerp2(a[k], b[k], c[k], d[k], fx, fy);
        yuv_to_rgb(ch(0), ch(1), ch(2))
    }
}

impl Sampler for Nv12 {
    #[inline(always)]
    fn sample(img: &InputImage<'_>, x: usize, y: usize, fx: u32, fy: u32) -> [u8; 3] {
        let s = img.stride;
        let uv_base = s * img.height as usize;
        let luma = |yy: usize, xx: usize| img.data.get(yy * s + xx).map_or(16, |&v| u32::from(v));
        let chroma = |yy: usize, xx: usize| {
            let i = uv_base + (yy / 2) * s + (xx & !1);
            match img.data.get(i..i + 2) {
                Some(p) => [u32::from(p[0]), u32::from(p[1])],
                None => [128, 128],
            }
        };
        let yv = lerp2(
            luma(y, x),
            luma(y, x + 1),
            luma(y + 1, x),
            luma(y + 1, x + 1),
            fx,
            fy,
        );
        let (a, b, c, d) = (
            chroma(y, x),
            chroma(y, x + 1),
            chroma(y + 1, x),
            chroma(y + 1, x + 1),
        );
        let uv = |k: usize| lerp2(a[k], b[k], c[k], d[k], fx, fy);
        yuv_to_rgb(yv, uv(0), uv(1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lerp_endpoints_and_midpoint() {
        assert_eq!(lerp2(10, 20, 30, 40, 0, 0), 10);
        assert_eq!(lerp2(10, 20, 30, 40, FRAC_ONE, 0), 20);
        assert_eq!(lerp2(10, 20, 30, 40, 0, FRAC_ONE), 30);
        assert_eq!(lerp2(10, 20, 30, 40, FRAC_ONE, FRAC_ONE), 40);
        let half = FRAC_ONE / 2;
        assert_eq!(lerp2(0, 255, 0, 255, half, half), 128);
    }

    #[test]
    fn packed_rgb_bilinear_is_exact() {
        let data: Vec<u8> = (0..4 * 2 * 3).map(|i| (i * 37 % 251) as u8).collect();
        let img = InputImage::packed(InputFormat::Rgb24, 4, 2, &data);
        for fx in 0..=FRAC_ONE {
            for fy in [0, 1, 5, 31, 32, 33, 63, 64] {
                let got = Rgb24::sample(&img, 1, 0, fx, fy);
                for c in 0..3 {
                    let p = |x: usize, y: usize| u32::from(data[(y * 4 + x) * 3 + c]);
                    let want = lerp2(p(1, 0), p(2, 0), p(1, 1), p(2, 1), fx, fy);
                    assert_eq!(u32::from(got[c]), want, "{fx} {fy} {c}");
                }
            }
        }
        assert_eq!(Rgb24::sample(&img, 1, 0, 0, 0), [data[3], data[4], data[5]]);
        assert_eq!(
            Rgb24::sample(&img, 2, 0, FRAC_ONE, FRAC_ONE),
            [data[21], data[22], data[23]]
        );
    }

    #[test]
    fn yuv_reference_colours() {
        assert_eq!(yuv_to_rgb(16, 128, 128), [0, 0, 0]);
        assert_eq!(yuv_to_rgb(235, 128, 128), [255, 255, 255]);
        let red = yuv_to_rgb(81, 90, 240);
        assert!(red[0] > 250 && red[1] < 5 && red[2] < 5, "{red:?}");
    }

    #[test]
    fn consistency_checks_sizes() {
        let buf = vec![0u8; 4 * 2 * 3];
        assert!(InputImage::packed(InputFormat::Rgb24, 4, 2, &buf).is_consistent());
        assert!(!InputImage::packed(InputFormat::Rgb24, 4, 3, &buf).is_consistent());
        let nv = vec![0u8; 4 * 2 + 4];
        assert!(InputImage::packed(InputFormat::Nv12, 4, 2, &nv).is_consistent());
        assert!(!InputImage::packed(InputFormat::Nv12, 3, 2, &nv).is_consistent());
    }
}
