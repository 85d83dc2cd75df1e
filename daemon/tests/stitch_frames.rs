//! Stitcher per-frame behaviour: pixel formats, threads, gains, buffer
//! checks, remap-table export.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod stitch_common;

use halo::stitch::render::{SourceImage, SourceProjection};
use halo::stitch::{InputFormat, InputImage, StitchError, StitchOptions, Stitcher};
use stitch_common::*;

#[test]
fn yuyv_nv12_and_grey_are_sampled_directly() {
    let models = ring(5, 320, 240, 134.25, NO_DIST, -5.0);
    let opts = StitchOptions {
        threads: 2,
        gain_compensation: false,
        ..StitchOptions::default()
    };
    let mut st = Stitcher::from_models(models, mapping(720, 180, 15.0, -20.0), opts).unwrap();
    let sphere = synthetic_sphere(720, 360);
    let frames = render_all(st.models(), &sphere_source(720, 360, &sphere));
    for fmt in [InputFormat::Yuyv, InputFormat::Nv12, InputFormat::Grey] {
        let raw: Vec<Vec<u8>> = frames
            .iter()
            .map(|f| match fmt {
                InputFormat::Yuyv => to_yuyv(f, 320, 240),
                InputFormat::Nv12 => to_nv12(f, 320, 240),
                _ => f
                    .chunks(3)
                    .map(|p| rgb_to_yuv(p)[0].round() as u8)
                    .collect(),
            })
            .collect();
        // Reference: convert each frame to RGB first (nearest chroma), then stitch RGB.
        let converted: Vec<Vec<u8>> = raw
            .iter()
            .map(|r| decode_reference(fmt, r, 320, 240))
            .collect();
        let direct: Vec<_> = raw
            .iter()
            .map(|r| Some(InputImage::packed(fmt, 320, 240, r)))
            .collect();
        let a = stitch_once(&mut st, &direct);
        let inputs = rgb_inputs(st.models(), &converted);
        let b = stitch_once(&mut st, &inputs);
        assert_eq!(a.mask, b.mask);
        let mean: f64 = a
            .rgb
            .iter()
            .zip(&b.rgb)
            .map(|(x, y)| f64::from(x.abs_diff(*y)))
            .sum::<f64>()
            / a.rgb.len() as f64;
        let worst = a
            .rgb
            .iter()
            .zip(&b.rgb)
            .map(|(x, y)| x.abs_diff(*y))
            .max()
            .unwrap();
        assert!(
            mean < 0.8 && worst <= 12,
            "{fmt:?}: mean {mean:.3} worst {worst}"
        );
    }
}

fn decode_reference(fmt: InputFormat, raw: &[u8], w: usize, h: usize) -> Vec<u8> {
    let mut out = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let rgb = match fmt {
                InputFormat::Yuyv => {
                    let p = (y * w + (x & !1)) * 2;
                    halo::stitch::yuv_to_rgb(
                        raw[(y * w + x) * 2].into(),
                        raw[p + 1].into(),
                        raw[p + 3].into(),
                    )
                }
                InputFormat::Nv12 => {
                    let c = w * h + (y / 2) * w + (x & !1);
                    halo::stitch::yuv_to_rgb(
                        raw[y * w + x].into(),
                        raw[c].into(),
                        raw[c + 1].into(),
                    )
                }
                _ => [raw[y * w + x]; 3],
            };
            out[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&rgb);
        }
    }
    out
}

#[test]
fn threads_do_not_change_the_output() {
    let sphere = synthetic_sphere(720, 360);
    let src = sphere_source(720, 360, &sphere);
    let mut outs = Vec::new();
    for threads in [1, 2, 4] {
        let mut st = stitcher(
            ring(5, 320, 240, 134.25, NO_DIST, -5.0),
            mapping(720, 180, 15.0, -20.0),
            threads,
        );
        assert_eq!(st.threads(), threads);
        let frames = render_all(st.models(), &src);
        let inputs = rgb_inputs(st.models(), &frames);
        let first = stitch_once(&mut st, &inputs);
        let second = stitch_once(&mut st, &inputs);
        outs.push((first.rgb, second.rgb, second.mask));
    }
    assert!(outs.windows(2).all(|w| w[0] == w[1]));
}

/// The SIMD kernels (SSE4.1 / NEON) against the scalar ones on a whole rig:
/// the same bytes, masks and gain estimates, frame after frame, with a
/// darker camera (gains move away from 1) and a camera lost for a frame.
#[test]
fn simd_kernels_give_the_scalar_bytes() {
    let sphere = synthetic_sphere(720, 360);
    let src = sphere_source(720, 360, &sphere);
    let mut rigs = [true, false].map(|simd| {
        let opts = StitchOptions {
            gain_smoothing: 0.3,
            simd,
            ..StitchOptions::default()
        };
        let models = ring(5, 320, 240, 134.25, NO_DIST, -5.0);
        Stitcher::from_models(models, mapping(720, 180, 15.0, -20.0), opts).unwrap()
    });
    assert_eq!(rigs[1].kernels(), "scalar");
    // Where the CPU has them, the SIMD kernels must be the ones under test.
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("sse4.1") {
        assert_eq!(rigs[0].kernels(), "sse4.1");
    }
    #[cfg(target_arch = "aarch64")]
    assert_eq!(rigs[0].kernels(), "neon");
    let mut frames = render_all(rigs[0].models(), &src);
    for v in frames[1].iter_mut() {
        *v = (f64::from(*v) * 0.7).round() as u8;
    }
    for frame in 0..8 {
        let mut inputs = rgb_inputs(rigs[0].models(), &frames);
        if frame == 3 {
            inputs[2] = None;
        }
        let [a, b] = &mut rigs;
        let (x, y) = (stitch_once(a, &inputs), stitch_once(b, &inputs));
        assert!(x.rgb == y.rgb, "frame {frame}: panoramas differ");
        assert_eq!(x.mask, y.mask, "frame {frame}");
        assert_eq!(a.gains(), b.gains(), "frame {frame}");
    }
    assert!(rigs[0].gains()[1] > 1.2, "gains {:?}", rigs[0].gains());
}

#[test]
fn gain_compensation_evens_out_a_darker_camera() {
    let models = ring(5, 320, 240, 134.25, NO_DIST, -5.0);
    let opts = StitchOptions {
        threads: 2,
        gain_smoothing: 0.3,
        ..StitchOptions::default()
    };
    let mut st = Stitcher::from_models(models, mapping(720, 180, 15.0, -20.0), opts).unwrap();
    let sphere = synthetic_sphere(720, 360);
    let src = sphere_source(720, 360, &sphere);
    let mut frames = render_all(st.models(), &src);
    for v in frames[1].iter_mut() {
        *v = (f64::from(*v) * 0.75).round() as u8;
    }
    let inputs = rgb_inputs(st.models(), &frames);
    let want = truth(st.mapping(), &src);
    let cov = st.coverage();
    let first = stitch_once(&mut st, &inputs);
    for _ in 0..30 {
        stitch_once(&mut st, &inputs);
    }
    let last = stitch_once(&mut st, &inputs);
    let g = st.gains().to_vec();
    let rel = g[1] / ((g[0] + g[2]) / 2.0);
    assert!((rel * 0.75 - 1.0).abs() < 0.06, "gains {g:?}");
    let cam1 = |i: usize| cov[i] & 0b10 != 0;
    let (before, _) = psnr_where(&first.rgb, &want, cam1);
    let (after, _) = psnr_where(&last.rgb, &want, cam1);
    assert!(
        after > before + 3.0,
        "camera 1 region PSNR {before:.2} → {after:.2}"
    );
}

#[test]
fn bad_buffers_are_errors_and_bad_inputs_are_rejected() {
    let mut st = stitcher(
        ring(2, 64, 48, 20.0, NO_DIST, 0.0),
        mapping(64, 16, 15.0, -20.0),
        1,
    );
    let frame = vec![0u8; 64 * 48 * 3];
    let ok = Some(InputImage::packed(InputFormat::Rgb24, 64, 48, &frame));
    let (mut rgb, mut mask) = (vec![0u8; 64 * 16 * 3], vec![0u8; 64 * 16]);
    let e = st.stitch(&[ok], &mut rgb, &mut mask).unwrap_err();
    assert!(matches!(
        e,
        StitchError::InputCount {
            expected: 2,
            got: 1
        }
    ));
    let e = st.stitch(&[ok, ok], &mut rgb[1..], &mut mask).unwrap_err();
    assert!(matches!(e, StitchError::OutputSize { .. }));
    let e = st.stitch(&[ok, ok], &mut rgb, &mut mask[1..]).unwrap_err();
    assert!(matches!(e, StitchError::MaskSize { .. }));
    let short = Some(InputImage::packed(
        InputFormat::Rgb24,
        64,
        48,
        &frame[..100],
    ));
    let s = st.stitch(&[ok, short], &mut rgb, &mut mask).unwrap();
    assert_eq!((s.live_cameras, s.rejected_inputs), (0b01, 0b10));
    assert!(Stitcher::from_models(
        vec![],
        mapping(64, 16, 15.0, -20.0),
        StitchOptions::default()
    )
    .is_err());
}

#[test]
fn cylindrical_sources_render_consistently() {
    // Rendering from a cylindrical source with the panorama's own geometry
    // reproduces it exactly at pixel centres.
    let map = mapping(360, 90, 15.0, -20.0);
    let sphere = synthetic_sphere(360, 180);
    let pano = truth(&map, &sphere_source(360, 180, &sphere));
    let cyl = SourceImage {
        width: 360,
        height: 90,
        data: &pano,
        projection: SourceProjection::Cylindrical {
            top_deg: 15.0,
            bottom_deg: -20.0,
        },
    };
    let again = truth(&map, &cyl);
    assert_eq!(pano, again);
}

#[test]
fn remap_tables_match_the_camera_models() {
    let st = stitcher(
        ring(3, 160, 120, 60.0, NO_DIST, 0.0),
        mapping(360, 60, 15.0, -20.0),
        1,
    );
    let tabs = st.remap_tables();
    let cov = st.coverage();
    for (px, &c) in cov.iter().enumerate() {
        let s: f32 = tabs.iter().map(|t| t.weight[px]).sum();
        let want = if c == 0 { 0.0 } else { 1.0 };
        assert!((s - want).abs() < 1e-6, "pixel {px}: weights sum to {s}");
    }
    for (k, t) in tabs.iter().enumerate() {
        for px in (0..cov.len()).step_by(7) {
            if cov[px] & (1 << k) == 0 {
                assert_eq!(t.map_x[px], -1.0);
                continue;
            }
            let (col, row) = ((px % 360) as u32, (px / 360) as u32);
            let p = st.models()[k]
                .project_dir(st.mapping().direction_at(col, row))
                .unwrap();
            // Fixed point keeps 1/64 px.
            assert!(
                (f64::from(t.map_x[px]) - p[0]).abs() <= 0.5 / 64.0 + 1e-4,
                "{px}: {} vs {}",
                t.map_x[px],
                p[0]
            );
            assert!((f64::from(t.map_y[px]) - p[1]).abs() <= 0.5 / 64.0 + 1e-4);
        }
    }
}

#[test]
fn stitcher_can_move_to_a_stage_thread() {
    fn is_send<T: Send>() {}
    is_send::<Stitcher>();
}

#[test]
fn padded_strides_and_mixed_formats_match_packed_rgb() {
    let models = ring(5, 320, 240, 134.25, NO_DIST, -5.0);
    let opts = StitchOptions {
        threads: 2,
        gain_compensation: false,
        ..StitchOptions::default()
    };
    let mut st = Stitcher::from_models(models, mapping(720, 180, 15.0, -20.0), opts).unwrap();
    let sphere = synthetic_sphere(720, 360);
    let frames = render_all(st.models(), &sphere_source(720, 360, &sphere));
    // Camera 0 RGB with 64 bytes of row padding, 1 YUYV, 2 NV12, 3 GREY, 4 RGB.
    let stride = 320 * 3 + 64;
    let mut padded = vec![0xAAu8; stride * 240];
    for (y, row) in frames[0].chunks(320 * 3).enumerate() {
        padded[y * stride..y * stride + 320 * 3].copy_from_slice(row);
    }
    let yuyv = to_yuyv(&frames[1], 320, 240);
    let nv12 = to_nv12(&frames[2], 320, 240);
    let grey: Vec<u8> = frames[3]
        .chunks(3)
        .map(|p| rgb_to_yuv(p)[0].round() as u8)
        .collect();
    let mixed = [
        Some(InputImage {
            format: InputFormat::Rgb24,
            width: 320,
            height: 240,
            stride,
            data: &padded,
        }),
        Some(InputImage::packed(InputFormat::Yuyv, 320, 240, &yuyv)),
        Some(InputImage::packed(InputFormat::Nv12, 320, 240, &nv12)),
        Some(InputImage::packed(InputFormat::Grey, 320, 240, &grey)),
        Some(InputImage::packed(InputFormat::Rgb24, 320, 240, &frames[4])),
    ];
    let reference = [
        frames[0].clone(),
        decode_reference(InputFormat::Yuyv, &yuyv, 320, 240),
        decode_reference(InputFormat::Nv12, &nv12, 320, 240),
        decode_reference(InputFormat::Grey, &grey, 320, 240),
        frames[4].clone(),
    ];
    let a = stitch_once(&mut st, &mixed);
    let ref_inputs = rgb_inputs(st.models(), &reference);
    let b = stitch_once(&mut st, &ref_inputs);
    assert_eq!(a.mask, b.mask);
    let mean = a
        .rgb
        .iter()
        .zip(&b.rgb)
        .map(|(x, y)| f64::from(x.abs_diff(*y)))
        .sum::<f64>()
        / a.rgb.len() as f64;
    assert!(mean < 0.8, "mean |diff| {mean:.3}");
    // Camera 0's exclusive region (padded RGB) is bit-exact.
    let cov = st.coverage();
    for (i, &c) in cov.iter().enumerate() {
        if c == 1 {
            assert_eq!(&a.rgb[i * 3..i * 3 + 3], &b.rgb[i * 3..i * 3 + 3]);
        }
    }
}
