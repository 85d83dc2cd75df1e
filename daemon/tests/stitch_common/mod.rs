//! Shared helpers of the stitch integration tests: rigs, synthetic 360°
//! sources, rendering and image metrics.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, dead_code)]

use halo::stitch::render::{render_camera, render_panorama, SourceImage, SourceProjection};
use halo::stitch::{
    CameraModel, InputFormat, InputImage, PanoramaMapping, StitchOptions, Stitcher,
};
use halo_config::{Extrinsics, Intrinsics, Lens, Panorama};

pub const NO_DIST: Lens = Lens::Pinhole {
    k1: 0.0,
    k2: 0.0,
    p1: 0.0,
    p2: 0.0,
    k3: 0.0,
};

pub fn camera(w: u32, h: u32, f: f64, lens: Lens, yaw: f64, pitch: f64, roll: f64) -> CameraModel {
    let intr = Intrinsics {
        fx: f,
        fy: f,
        cx: f64::from(w - 1) / 2.0,
        cy: f64::from(h - 1) / 2.0,
        lens,
    };
    let ext = Extrinsics {
        yaw_deg: yaw,
        pitch_deg: pitch,
        roll_deg: roll,
        position_m: [0.0; 3],
    };
    CameraModel::from_parts(w, h, &intr, &ext).unwrap()
}

/// `n` cameras evenly spaced in yaw.
pub fn ring(n: usize, w: u32, h: u32, f: f64, lens: Lens, pitch: f64) -> Vec<CameraModel> {
    (0..n)
        .map(|i| camera(w, h, f, lens, 360.0 * i as f64 / n as f64, pitch, 0.0))
        .collect()
}

pub fn mapping(w: u32, h: u32, top: f64, bottom: f64) -> PanoramaMapping {
    PanoramaMapping::new(&Panorama {
        width: w,
        height: h,
        top_deg: top,
        bottom_deg: bottom,
    })
    .unwrap()
}

/// A smooth but textured full-sphere equirectangular image (no detail finer
/// than the cameras resolve), so resampling error stays far below the signal.
pub fn synthetic_sphere(w: u32, h: u32) -> Vec<u8> {
    let mut img = vec![0u8; (w * h * 3) as usize];
    for y in 0..h {
        for x in 0..w {
            let az = (f64::from(x) + 0.5) / f64::from(w) * std::f64::consts::TAU;
            let el = (0.5 - (f64::from(y) + 0.5) / f64::from(h)) * std::f64::consts::PI;
            let i = ((y * w + x) * 3) as usize;
            let r = 128.0
                + 80.0 * (3.0 * az).sin() * (2.0 * el).cos()
                + 30.0 * (11.0 * az + 5.0 * el).sin();
            let g = 128.0 + 70.0 * (5.0 * az + 1.0).cos() + 40.0 * (7.0 * el).sin();
            let b = 110.0 + 90.0 * (2.0 * az - 3.0 * el).sin() * (9.0 * az).cos();
            img[i] = r.clamp(0.0, 255.0) as u8;
            img[i + 1] = g.clamp(0.0, 255.0) as u8;
            img[i + 2] = b.clamp(0.0, 255.0) as u8;
        }
    }
    img
}

pub fn sphere_source(w: u32, h: u32, data: &[u8]) -> SourceImage<'_> {
    SourceImage {
        width: w,
        height: h,
        data,
        projection: SourceProjection::Equirectangular {
            top_deg: 90.0,
            bottom_deg: -90.0,
        },
    }
}

pub fn render_all(models: &[CameraModel], src: &SourceImage<'_>) -> Vec<Vec<u8>> {
    models
        .iter()
        .map(|m| {
            let mut out = vec![0u8; (m.width() * m.height() * 3) as usize];
            render_camera(m, src, &mut out).unwrap();
            out
        })
        .collect()
}

pub fn truth(map: &PanoramaMapping, src: &SourceImage<'_>) -> Vec<u8> {
    let mut out = vec![0u8; (map.width() * map.height() * 3) as usize];
    render_panorama(map, src, &mut out).unwrap();
    out
}

pub fn rgb_inputs<'a>(
    models: &[CameraModel],
    frames: &'a [Vec<u8>],
) -> Vec<Option<InputImage<'a>>> {
    models
        .iter()
        .zip(frames)
        .map(|(m, f)| {
            Some(InputImage::packed(
                InputFormat::Rgb24,
                m.width(),
                m.height(),
                f,
            ))
        })
        .collect()
}

pub struct Output {
    pub rgb: Vec<u8>,
    pub mask: Vec<u8>,
}

pub fn stitch_once(st: &mut Stitcher, inputs: &[Option<InputImage<'_>>]) -> Output {
    let (w, h) = (
        st.mapping().width() as usize,
        st.mapping().height() as usize,
    );
    let mut out = Output {
        rgb: vec![0; w * h * 3],
        mask: vec![0; w * h],
    };
    st.stitch(inputs, &mut out.rgb, &mut out.mask).unwrap();
    out
}

pub fn stitcher(models: Vec<CameraModel>, map: PanoramaMapping, threads: usize) -> Stitcher {
    let opts = StitchOptions {
        threads,
        ..StitchOptions::default()
    };
    Stitcher::from_models(models, map, opts).unwrap()
}

/// PSNR (dB) over the pixels where `select(i)` holds; also returns the count.
pub fn psnr_where(a: &[u8], b: &[u8], select: impl Fn(usize) -> bool) -> (f64, usize) {
    let (mut se, mut n) = (0.0f64, 0usize);
    for i in 0..a.len() / 3 {
        if !select(i) {
            continue;
        }
        for c in 0..3 {
            let d = f64::from(a[i * 3 + c]) - f64::from(b[i * 3 + c]);
            se += d * d;
        }
        n += 1;
    }
    let mse = se / (3 * n.max(1)) as f64;
    (10.0 * (255.0f64 * 255.0 / mse.max(1e-12)).log10(), n)
}

/// Converts RGB to BT.601 limited-range YCbCr (test-side reference).
pub fn rgb_to_yuv(p: &[u8]) -> [f64; 3] {
    let (r, g, b) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    let y = 16.0 + 0.257 * r + 0.504 * g + 0.098 * b;
    let u = 128.0 - 0.148 * r - 0.291 * g + 0.439 * b;
    let v = 128.0 + 0.439 * r - 0.368 * g - 0.071 * b;
    [y, u, v]
}

fn q(v: f64) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

pub fn to_yuyv(rgb: &[u8], w: usize, h: usize) -> Vec<u8> {
    let mut out = vec![0u8; w * h * 2];
    for y in 0..h {
        for x in (0..w).step_by(2) {
            let a = rgb_to_yuv(&rgb[(y * w + x) * 3..]);
            let b = rgb_to_yuv(&rgb[(y * w + x + 1) * 3..]);
            let o = (y * w + x) * 2;
            out[o] = q(a[0]);
            out[o + 1] = q((a[1] + b[1]) / 2.0);
            out[o + 2] = q(b[0]);
            out[o + 3] = q((a[2] + b[2]) / 2.0);
        }
    }
    out
}

pub fn to_nv12(rgb: &[u8], w: usize, h: usize) -> Vec<u8> {
    let mut out = vec![0u8; w * h * 3 / 2];
    for y in 0..h {
        for x in 0..w {
            out[y * w + x] = q(rgb_to_yuv(&rgb[(y * w + x) * 3..])[0]);
        }
    }
    for y in (0..h).step_by(2) {
        for x in (0..w).step_by(2) {
            let mut uv = [0.0; 2];
            for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                let p = rgb_to_yuv(&rgb[((y + dy) * w + x + dx) * 3..]);
                uv[0] += p[1] / 4.0;
                uv[1] += p[2] / 4.0;
            }
            let o = w * h + (y / 2) * w + x;
            out[o] = q(uv[0]);
            out[o + 1] = q(uv[1]);
        }
    }
    out
}

/// Azimuth (degrees) of the brightness centroid of the panorama columns
/// within ±`half` columns of `near_col`, using pixel centres.
pub fn centroid_azimuth(map: &PanoramaMapping, rgb: &[u8], near_col: i64, half: i64) -> f64 {
    let (w, h) = (i64::from(map.width()), map.height() as usize);
    let (mut sx, mut s) = (0.0, 0.0);
    for row in 0..h {
        for dc in -half..=half {
            let c = (near_col + dc).rem_euclid(w) as usize;
            let v = f64::from(rgb[(row * w as usize + c) * 3 + 1]);
            sx += v * (near_col + dc) as f64;
            s += v;
        }
    }
    map.azimuth_at(sx / s + 0.5)
}
