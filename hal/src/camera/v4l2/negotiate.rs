//! Choosing a capture mode from what a device offers. Pure: the backend
//! enumerates the device into [`Mode`]s and applies the choice.

use crate::camera::PixelFormat;

/// V4L2 fourcc of a pixel format.
pub fn fourcc(f: PixelFormat) -> [u8; 4] {
    match f {
        PixelFormat::Yuyv => *b"YUYV",
        PixelFormat::Mjpeg => *b"MJPG",
        PixelFormat::Nv12 => *b"NV12",
        PixelFormat::Grey => *b"GREY",
        PixelFormat::Rgb24 => *b"RGB3",
    }
}

/// Pixel format of a V4L2 fourcc we can handle.
pub fn from_fourcc(code: [u8; 4]) -> Option<PixelFormat> {
    Some(match &code {
        b"YUYV" => PixelFormat::Yuyv,
        b"MJPG" | b"JPEG" => PixelFormat::Mjpeg,
        b"NV12" => PixelFormat::Nv12,
        b"GREY" => PixelFormat::Grey,
        b"RGB3" => PixelFormat::Rgb24,
        _ => return None,
    })
}

/// Frame sizes a device offers for one format.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sizes {
    Discrete {
        width: u32,
        height: u32,
    },
    Stepwise {
        min: (u32, u32),
        max: (u32, u32),
        step: (u32, u32),
    },
}

impl Sizes {
    pub fn contains(&self, w: u32, h: u32) -> bool {
        match *self {
            Self::Discrete { width, height } => (width, height) == (w, h),
            Self::Stepwise { min, max, step } => {
                let on = |v: u32, lo: u32, hi: u32, st: u32| {
                    v >= lo && v <= hi && (v - lo).is_multiple_of(st.max(1))
                };
                on(w, min.0, max.0, step.0) && on(h, min.1, max.1, step.1)
            }
        }
    }
}

/// One offered (format, size) with the frame rates offered at it.
#[derive(Debug, Clone, PartialEq)]
pub struct Mode {
    pub format: PixelFormat,
    pub sizes: Sizes,
    /// Frame rates at the wanted size; empty when the driver does not say
    /// (then any rate is tried).
    pub fps: Vec<f64>,
}

/// What the airframe asks of a camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Want {
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
}

/// The mode to set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    /// Rate to ask for (`want.fps` when the driver listed none).
    pub fps: f64,
}

/// Why no mode fits.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NegotiateError {
    #[error("no format at {width}x{height} (the stitcher is calibrated at that size)")]
    NoSize { width: u32, height: u32 },
    #[error("{width}x{height} offered only at {best} fps, {want} wanted")]
    TooSlow {
        width: u32,
        height: u32,
        best: f64,
        want: f64,
    },
    #[error("driver set {got}, asked for {asked}")]
    NotApplied { asked: String, got: String },
}

/// Preference among formats at the wanted size: the wanted one, then raw
/// formats (no decode), then MJPEG. GREY is only taken when wanted, since
/// colour cannot be recovered from it.
fn rank(f: PixelFormat, want: PixelFormat) -> Option<u8> {
    if f == want {
        return Some(0);
    }
    match f {
        PixelFormat::Yuyv => Some(1),
        PixelFormat::Nv12 => Some(2),
        PixelFormat::Rgb24 => Some(3),
        PixelFormat::Mjpeg => Some(4),
        PixelFormat::Grey => None,
    }
}

/// Picks the mode: exact size, a rate of at least `want.fps` (the lowest such,
/// to spare USB bandwidth), best-ranked format.
pub fn choose(modes: &[Mode], want: Want) -> Result<Choice, NegotiateError> {
    let at_size: Vec<&Mode> = modes
        .iter()
        .filter(|m| m.sizes.contains(want.width, want.height))
        .filter(|m| rank(m.format, want.format).is_some())
        .collect();
    if at_size.is_empty() {
        return Err(NegotiateError::NoSize {
            width: want.width,
            height: want.height,
        });
    }
    // Tolerate drivers that report 29.97 for 30.
    let enough = |r: f64| r + 0.05 * want.fps.max(1.0) >= want.fps;
    let mut best: Option<(u8, f64, PixelFormat)> = None;
    let mut fastest = 0.0f64;
    for m in &at_size {
        let r = rank(m.format, want.format).unwrap_or(u8::MAX);
        let rate = if m.fps.is_empty() {
            Some(want.fps)
        } else {
            m.fps
                .iter()
                .copied()
                .filter(|&f| enough(f))
                .min_by(f64::total_cmp)
        };
        fastest = m.fps.iter().copied().fold(fastest, f64::max);
        if let Some(rate) = rate {
            if best.is_none_or(|(br, _, _)| r < br) {
                best = Some((r, rate, m.format));
            }
        }
    }
    match best {
        Some((_, fps, format)) => Ok(Choice {
            format,
            width: want.width,
            height: want.height,
            fps,
        }),
        None => Err(NegotiateError::TooSlow {
            width: want.width,
            height: want.height,
            best: fastest,
            want: want.fps,
        }),
    }
}

/// Checks the format the driver reports after setting `asked`; drivers
/// adjust silently instead of failing.
pub fn check_applied(
    asked: Choice,
    got_format: Option<PixelFormat>,
    got_w: u32,
    got_h: u32,
) -> Result<(), NegotiateError> {
    if got_format == Some(asked.format) && (got_w, got_h) == (asked.width, asked.height) {
        return Ok(());
    }
    Err(NegotiateError::NotApplied {
        asked: format!("{} {}x{}", asked.format.name(), asked.width, asked.height),
        got: format!(
            "{} {got_w}x{got_h}",
            got_format.map_or("unknown format", PixelFormat::name)
        ),
    })
}

/// Bytes per row to use: the driver's, unless it reports less than a row.
pub fn stride(format: PixelFormat, width: u32, bytes_per_line: u32) -> u32 {
    bytes_per_line.max(crate::camera::min_stride(format, width))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mode(format: PixelFormat, w: u32, h: u32, fps: &[f64]) -> Mode {
        Mode {
            format,
            sizes: Sizes::Discrete {
                width: w,
                height: h,
            },
            fps: fps.to_vec(),
        }
    }

    fn want(format: PixelFormat, fps: f64) -> Want {
        Want {
            format,
            width: 640,
            height: 480,
            fps,
        }
    }

    #[test]
    fn fourccs_round_trip() {
        for f in [
            PixelFormat::Yuyv,
            PixelFormat::Mjpeg,
            PixelFormat::Nv12,
            PixelFormat::Grey,
            PixelFormat::Rgb24,
        ] {
            assert_eq!(from_fourcc(fourcc(f)), Some(f));
        }
        assert_eq!(from_fourcc(*b"H264"), None);
    }

    #[test]
    fn wanted_format_wins_at_the_exact_size() {
        let modes = [
            mode(PixelFormat::Mjpeg, 640, 480, &[30.0, 60.0]),
            mode(PixelFormat::Yuyv, 640, 480, &[30.0]),
            mode(PixelFormat::Yuyv, 1280, 720, &[10.0]),
        ];
        let c = choose(&modes, want(PixelFormat::Mjpeg, 30.0)).unwrap();
        assert_eq!((c.format, c.fps), (PixelFormat::Mjpeg, 30.0));
        let c = choose(&modes, want(PixelFormat::Yuyv, 30.0)).unwrap();
        assert_eq!(c.format, PixelFormat::Yuyv);
    }

    #[test]
    fn raw_is_preferred_over_mjpeg_and_slow_modes_are_skipped() {
        // USB 2 webcams: YUYV 640x480 only at 10 fps, MJPEG at 30.
        let modes = [
            mode(PixelFormat::Yuyv, 640, 480, &[5.0, 10.0]),
            mode(PixelFormat::Mjpeg, 640, 480, &[15.0, 30.0]),
        ];
        let c = choose(&modes, want(PixelFormat::Nv12, 30.0)).unwrap();
        assert_eq!((c.format, c.fps), (PixelFormat::Mjpeg, 30.0));
        let c = choose(&modes, want(PixelFormat::Nv12, 8.0)).unwrap();
        assert_eq!((c.format, c.fps), (PixelFormat::Yuyv, 10.0));
        // 29.97 counts as 30.
        let modes = [mode(PixelFormat::Nv12, 640, 480, &[29.97])];
        assert!(choose(&modes, want(PixelFormat::Nv12, 30.0)).is_ok());
    }

    #[test]
    fn grey_only_when_asked_and_errors_say_why() {
        let modes = [mode(PixelFormat::Grey, 640, 480, &[60.0])];
        assert!(matches!(
            choose(&modes, want(PixelFormat::Yuyv, 30.0)),
            Err(NegotiateError::NoSize { .. })
        ));
        assert!(choose(&modes, want(PixelFormat::Grey, 30.0)).is_ok());
        let modes = [mode(PixelFormat::Yuyv, 640, 480, &[15.0])];
        assert_eq!(
            choose(&modes, want(PixelFormat::Yuyv, 30.0)),
            Err(NegotiateError::TooSlow {
                width: 640,
                height: 480,
                best: 15.0,
                want: 30.0
            })
        );
    }

    #[test]
    fn stepwise_sizes_and_unlisted_rates() {
        let m = Mode {
            format: PixelFormat::Nv12,
            sizes: Sizes::Stepwise {
                min: (32, 32),
                max: (1920, 1080),
                step: (16, 8),
            },
            fps: vec![],
        };
        assert!(m.sizes.contains(640, 480));
        assert!(!m.sizes.contains(641, 480));
        assert!(!m.sizes.contains(4000, 480));
        let c = choose(&[m], want(PixelFormat::Nv12, 30.0)).unwrap();
        assert_eq!(c.fps, 30.0);
    }

    #[test]
    fn driver_adjustments_are_caught() {
        let asked = Choice {
            format: PixelFormat::Yuyv,
            width: 640,
            height: 480,
            fps: 30.0,
        };
        assert!(check_applied(asked, Some(PixelFormat::Yuyv), 640, 480).is_ok());
        assert!(check_applied(asked, Some(PixelFormat::Yuyv), 320, 240).is_err());
        assert!(check_applied(asked, None, 640, 480).is_err());
        assert_eq!(stride(PixelFormat::Yuyv, 640, 0), 1280);
        assert_eq!(stride(PixelFormat::Yuyv, 640, 1536), 1536);
    }
}
