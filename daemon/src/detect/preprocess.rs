//! Image → model input: crop (optionally wrapping around a panorama), letterbox or
//! stretch with bilinear sampling, channel order, layout and scaling from config.
//!
//! Sampling tables are built once per crop geometry ([`TileSampler::new`]) so the
//! per-frame fill touches only preallocated memory.

use halo_config::{ChannelOrder, Layout, Resize};

/// Packed 8-bit RGB image, row-major, no row padding.
#[derive(Debug, Clone, Copy)]
pub struct RgbImage<'a> {
    pub width: u32,
    pub height: u32,
    pub data: &'a [u8],
}

impl RgbImage<'_> {
    pub fn is_consistent(&self) -> bool {
        self.data.len() == self.width as usize * self.height as usize * 3
    }
}

/// A source rectangle; with `wrap`, columns beyond the image wrap around (panorama).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crop {
    pub x0: f64,
    pub y0: f64,
    pub w: f64,
    pub h: f64,
    pub wrap: bool,
}

/// Mapping from crop coordinates to model-input pixels: `model = (src - crop0)·scale + pad`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    pub crop: Crop,
    pub scale_x: f64,
    pub scale_y: f64,
    pub pad_x: f64,
    pub pad_y: f64,
}

impl Placement {
    pub fn new(crop: Crop, in_w: u32, in_h: u32, resize: Resize) -> Self {
        let (iw, ih) = (f64::from(in_w), f64::from(in_h));
        match resize {
            Resize::Stretch => Self {
                crop,
                scale_x: iw / crop.w,
                scale_y: ih / crop.h,
                pad_x: 0.0,
                pad_y: 0.0,
            },
            Resize::Letterbox => {
                let s = (iw / crop.w).min(ih / crop.h);
                // Content size in whole pixels, centred; padding split like the usual letterbox.
                let (cw, ch) = ((crop.w * s).round(), (crop.h * s).round());
                Self {
                    crop,
                    scale_x: cw / crop.w,
                    scale_y: ch / crop.h,
                    pad_x: ((iw - cw) / 2.0).floor(),
                    pad_y: ((ih - ch) / 2.0).floor(),
                }
            }
        }
    }

    /// Fixed scales (model px per source px), content centred in the input.
    pub fn scaled(crop: Crop, in_w: u32, in_h: u32, scale_x: f64, scale_y: f64) -> Self {
        let (cw, ch) = (
            (crop.w * scale_x).round().min(f64::from(in_w)),
            (crop.h * scale_y).round().min(f64::from(in_h)),
        );
        Self {
            crop,
            scale_x: cw / crop.w,
            scale_y: ch / crop.h,
            pad_x: ((f64::from(in_w) - cw) / 2.0).floor(),
            pad_y: ((f64::from(in_h) - ch) / 2.0).floor(),
        }
    }

    /// Model-input x → source x (may exceed the image width when wrapping).
    pub fn to_src_x(&self, mx: f64) -> f64 {
        self.crop.x0 + (mx - self.pad_x) / self.scale_x
    }

    pub fn to_src_y(&self, my: f64) -> f64 {
        self.crop.y0 + (my - self.pad_y) / self.scale_y
    }
}

/// One bilinear tap pair along an axis; `inside == false` means padding.
#[derive(Debug, Clone, Copy, Default)]
struct Tap {
    i0: u32,
    i1: u32,
    w1: f32,
    inside: bool,
}

/// One axis of a crop placement: output size, padding, scale and source span.
struct Axis {
    n_out: u32,
    pad: f64,
    scale: f64,
    start: f64,
    len: f64,
    src_n: u32,
    wrap: bool,
}

fn axis_taps(out: &mut Vec<Tap>, a: Axis) {
    let Axis {
        n_out,
        pad,
        scale,
        start,
        len,
        src_n,
        wrap,
    } = a;
    out.clear();
    let n = i64::from(src_n);
    for o in 0..n_out {
        let m = f64::from(o) + 0.5;
        let content = m >= pad && m < pad + len * scale;
        if !content || n == 0 {
            out.push(Tap::default());
            continue;
        }
        // Half-pixel centres: source coordinate of the output pixel centre.
        let s = start + (m - pad) / scale - 0.5;
        let f = s.floor();
        let w1 = (s - f) as f32;
        let idx = |i: i64| -> u32 {
            let i = if wrap {
                i.rem_euclid(n)
            } else {
                i.clamp(0, n - 1)
            };
            u32::try_from(i).unwrap_or(0)
        };
        let base = f as i64;
        out.push(Tap {
            i0: idx(base),
            i1: idx(base + 1),
            w1,
            inside: true,
        });
    }
}

/// Precomputed sampling for one crop into one model-input slot.
#[derive(Debug, Clone)]
pub struct TileSampler {
    pub placement: Placement,
    xs: Vec<Tap>,
    ys: Vec<Tap>,
}

/// Model-input format fixed by config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputFormat {
    pub width: u32,
    pub height: u32,
    pub layout: Layout,
    pub channel_order: ChannelOrder,
    pub scale: f32,
    pub resize: Resize,
}

impl InputFormat {
    pub fn from_config(d: &halo_config::Detector) -> Self {
        Self {
            width: d.input_width,
            height: d.input_height,
            layout: d.layout,
            channel_order: d.channel_order,
            scale: d.input_scale as f32,
            resize: d.resize,
        }
    }

    /// f32 values per batch element.
    pub fn len(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Letterbox padding grey, as the usual YOLO letterbox uses.
pub const PAD_VALUE: f32 = 114.0;

impl TileSampler {
    pub fn new(crop: Crop, src_w: u32, src_h: u32, fmt: &InputFormat) -> Self {
        Self::with_placement(
            Placement::new(crop, fmt.width, fmt.height, fmt.resize),
            src_w,
            src_h,
            fmt,
        )
    }

    pub fn with_placement(placement: Placement, src_w: u32, src_h: u32, fmt: &InputFormat) -> Self {
        let crop = placement.crop;
        let mut xs = Vec::with_capacity(fmt.width as usize);
        let mut ys = Vec::with_capacity(fmt.height as usize);
        let p = &placement;
        let x = Axis {
            n_out: fmt.width,
            pad: p.pad_x,
            scale: p.scale_x,
            start: crop.x0,
            len: crop.w,
            src_n: src_w,
            wrap: crop.wrap,
        };
        let y = Axis {
            n_out: fmt.height,
            pad: p.pad_y,
            scale: p.scale_y,
            start: crop.y0,
            len: crop.h,
            src_n: src_h,
            wrap: false,
        };
        axis_taps(&mut xs, x);
        axis_taps(&mut ys, y);
        Self { placement, xs, ys }
    }

    /// Fill one batch element `dst` (`fmt.len()` values) from `img`. No allocation.
    pub fn fill(&self, img: &RgbImage<'_>, fmt: &InputFormat, dst: &mut [f32]) {
        let (w, h) = (fmt.width as usize, fmt.height as usize);
        let plane = w * h;
        let stride = img.width as usize * 3;
        let pad = PAD_VALUE * fmt.scale;
        // Output channel k takes source channel order[k].
        let order = match fmt.channel_order {
            ChannelOrder::Rgb => [0usize, 1, 2],
            ChannelOrder::Bgr => [2usize, 1, 0],
        };
        for (oy, ty) in self.ys.iter().enumerate() {
            let r0 = ty.i0 as usize * stride;
            let r1 = ty.i1 as usize * stride;
            for (ox, tx) in self.xs.iter().enumerate() {
                let mut px = [pad; 3];
                if ty.inside && tx.inside {
                    let (c0, c1) = (tx.i0 as usize * 3, tx.i1 as usize * 3);
                    for (k, &ch) in order.iter().enumerate() {
                        let a = f32::from(img.data[r0 + c0 + ch]);
                        let b = f32::from(img.data[r0 + c1 + ch]);
                        let c = f32::from(img.data[r1 + c0 + ch]);
                        let d = f32::from(img.data[r1 + c1 + ch]);
                        let top = a + (b - a) * tx.w1;
                        let bot = c + (d - c) * tx.w1;
                        px[k] = (top + (bot - top) * ty.w1) * fmt.scale;
                    }
                }
                match fmt.layout {
                    Layout::Nhwc => {
                        let o = (oy * w + ox) * 3;
                        dst[o..o + 3].copy_from_slice(&px);
                    }
                    Layout::Nchw => {
                        let o = oy * w + ox;
                        dst[o] = px[0];
                        dst[plane + o] = px[1];
                        dst[2 * plane + o] = px[2];
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fmt(w: u32, h: u32, layout: Layout, order: ChannelOrder, resize: Resize) -> InputFormat {
        InputFormat {
            width: w,
            height: h,
            layout,
            channel_order: order,
            scale: 1.0,
            resize,
        }
    }

    #[test]
    fn letterbox_pads_114_and_centres() {
        // 4x2 red image into 8x8: scale 2, content 8x4, pad_y 2.
        let data: Vec<u8> = [255u8, 0, 0].repeat(8);
        let img = RgbImage {
            width: 4,
            height: 2,
            data: &data,
        };
        let f = fmt(8, 8, Layout::Nchw, ChannelOrder::Rgb, Resize::Letterbox);
        let crop = Crop {
            x0: 0.0,
            y0: 0.0,
            w: 4.0,
            h: 2.0,
            wrap: false,
        };
        let s = TileSampler::new(crop, 4, 2, &f);
        assert_eq!((s.placement.pad_x, s.placement.pad_y), (0.0, 2.0));
        let mut buf = vec![0.0; f.len()];
        s.fill(&img, &f, &mut buf);
        assert_eq!(buf[0], 114.0); // row 0 padding
        assert_eq!(buf[2 * 8], 255.0); // row 2 red
        assert_eq!(buf[64 + 2 * 8], 0.0); // green plane
        assert_eq!(buf[7 * 8], 114.0);
        assert!((s.placement.to_src_y(6.0) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn bgr_nhwc_and_wrap() {
        // 4x1 image, pixel i = (i*10, i*10+1, i*10+2); crop starting at x=3 wraps to 0.
        let data: Vec<u8> = (0..4u8)
            .flat_map(|i| [i * 10, i * 10 + 1, i * 10 + 2])
            .collect();
        let img = RgbImage {
            width: 4,
            height: 1,
            data: &data,
        };
        let f = fmt(2, 1, Layout::Nhwc, ChannelOrder::Bgr, Resize::Stretch);
        let crop = Crop {
            x0: 3.0,
            y0: 0.0,
            w: 2.0,
            h: 1.0,
            wrap: true,
        };
        let s = TileSampler::new(crop, 4, 1, &f);
        let mut buf = vec![0.0; f.len()];
        s.fill(&img, &f, &mut buf);
        assert_eq!(buf, vec![32.0, 31.0, 30.0, 2.0, 1.0, 0.0]);
    }
}
