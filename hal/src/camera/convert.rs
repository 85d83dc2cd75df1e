//! Raw camera layouts → packed RGB24, for JPEG encoding of recorded frames.
//! BT.601 limited-range coefficients, the usual UVC webcam encoding.

use super::PixelFormat;

fn yuv_to_rgb(y: u8, u: u8, v: u8) -> [u8; 3] {
    let c = (i32::from(y) - 16).max(0) * 298;
    let d = i32::from(u) - 128;
    let e = i32::from(v) - 128;
    let clamp = |x: i32| ((x + 128) >> 8).clamp(0, 255) as u8;
    [
        clamp(c + 409 * e),
        clamp(c - 100 * d - 208 * e),
        clamp(c + 516 * d),
    ]
}

/// Why a frame could not be converted.
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    #[error("{format:?} frame of {got} bytes is shorter than {need} ({width}x{height}, stride {stride})")]
    Short {
        format: PixelFormat,
        got: usize,
        need: usize,
        width: u32,
        height: u32,
        stride: u32,
    },
    #[error("{0:?} frames are compressed; decode them instead")]
    Compressed(PixelFormat),
}

/// Writes `src` (layout `format`, `stride` bytes per row) as packed RGB24
/// (or, for GREY, packed luma) into `out`, reusing its capacity.
/// Returns whether the output is one channel (GREY) or three.
pub fn to_packed(
    format: PixelFormat,
    width: u32,
    height: u32,
    stride: u32,
    src: &[u8],
    out: &mut Vec<u8>,
) -> Result<bool, ConvertError> {
    let (w, h, s) = (width as usize, height as usize, stride as usize);
    let need = super::frame_len(format, stride, height);
    let need = if format == PixelFormat::Mjpeg {
        0
    } else {
        need
    };
    if src.len() < need || s < super::min_stride(format, width) as usize && need > 0 {
        return Err(ConvertError::Short {
            format,
            got: src.len(),
            need,
            width,
            height,
            stride,
        });
    }
    out.clear();
    match format {
        PixelFormat::Mjpeg => return Err(ConvertError::Compressed(format)),
        PixelFormat::Grey => {
            for row in src.chunks(s).take(h) {
                out.extend_from_slice(&row[..w]);
            }
            return Ok(true);
        }
        PixelFormat::Rgb24 => {
            for row in src.chunks(s).take(h) {
                out.extend_from_slice(&row[..w * 3]);
            }
        }
        PixelFormat::Yuyv => {
            for row in src.chunks(s).take(h) {
                for px in row[..w * 2].chunks_exact(4) {
                    out.extend_from_slice(&yuv_to_rgb(px[0], px[1], px[3]));
                    out.extend_from_slice(&yuv_to_rgb(px[2], px[1], px[3]));
                }
                if w % 2 == 1 {
                    let px = &row[(w - 1) * 2..];
                    out.extend_from_slice(&yuv_to_rgb(
                        px[0],
                        px[1],
                        px.get(3).copied().unwrap_or(128),
                    ));
                }
            }
        }
        PixelFormat::Nv12 => {
            let (luma, chroma) = src.split_at(s * h);
            for r in 0..h {
                let yrow = &luma[r * s..r * s + w];
                let crow = &chroma[(r / 2) * s..];
                for (c, &y) in yrow.iter().enumerate() {
                    let uv = (c / 2) * 2;
                    out.extend_from_slice(&yuv_to_rgb(y, crow[uv], crow[uv + 1]));
                }
            }
        }
    }
    Ok(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_and_rgb_are_unpadded() {
        let src = [1u8, 2, 9, 3, 4, 9];
        let mut out = Vec::new();
        assert!(to_packed(PixelFormat::Grey, 2, 2, 3, &src, &mut out).unwrap());
        assert_eq!(out, [1, 2, 3, 4]);
        let src = [1u8, 2, 3, 7];
        assert!(!to_packed(PixelFormat::Rgb24, 1, 1, 4, &src, &mut out).unwrap());
        assert_eq!(out, [1, 2, 3]);
    }

    #[test]
    fn yuv_white_black_and_red() {
        let mut out = Vec::new();
        // Two pixels: white (Y=235) and black (Y=16), neutral chroma.
        to_packed(PixelFormat::Yuyv, 2, 1, 4, &[235, 128, 16, 128], &mut out).unwrap();
        assert!(out[..3].iter().all(|&c| c >= 250), "{out:?}");
        assert!(out[3..].iter().all(|&c| c <= 5), "{out:?}");
        // NV12 2x2 of pure red (Y=81, U=90, V=240).
        let nv12 = [81u8, 81, 81, 81, 90, 240];
        to_packed(PixelFormat::Nv12, 2, 2, 2, &nv12, &mut out).unwrap();
        assert_eq!(out.len(), 12);
        assert!(out[0] > 240 && out[1] < 15 && out[2] < 15, "{out:?}");
    }

    #[test]
    fn short_frames_are_errors() {
        let mut out = Vec::new();
        assert!(to_packed(PixelFormat::Nv12, 2, 2, 2, &[0; 5], &mut out).is_err());
        assert!(to_packed(PixelFormat::Mjpeg, 2, 2, 2, &[0; 5], &mut out).is_err());
    }
}
