//! Stitcher on synthetic rigs: coverage, reconstruction quality, lost
//! cameras, lens types, pixel formats, threading and blending.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod stitch_common;

use halo::stitch::{arc_weight, InputFormat, InputImage, StitchOptions, Stitcher};
use halo_config::Lens;
use stitch_common::*;

fn airframe() -> halo_config::Airframe {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/airframes/sim-5cam.toml");
    halo_config::load(&path).unwrap()
}

#[test]
fn sim_5cam_ring_covers_the_panorama_and_reconstructs_it() {
    let af = airframe();
    let pano = halo_config::Panorama {
        width: 1024,
        height: 256,
        ..af.panorama
    };
    let mut st = Stitcher::new(&af.cameras, &pano, 2).unwrap();
    let sphere = synthetic_sphere(720, 360);
    let src = sphere_source(720, 360, &sphere);
    let frames = render_all(st.models(), &src);
    let inputs = rgb_inputs(st.models(), &frames);
    let out = stitch_once(&mut st, &inputs);
    assert!(
        out.mask.iter().all(|&m| m == 255),
        "the 5-camera ring must cover the whole panorama"
    );
    let want = truth(st.mapping(), &src);
    let (psnr, n) = psnr_where(&out.rgb, &want, |_| true);
    assert_eq!(n, 1024 * 256);
    assert!(psnr >= 35.0, "PSNR {psnr:.2} dB");
    let cov = st.coverage();
    let (seam, ns) = psnr_where(&out.rgb, &want, |i| cov[i].count_ones() == 2);
    assert!(ns > 1024 * 256 / 10, "overlaps should be sizeable: {ns}");
    assert!(seam >= 35.0, "seam-band PSNR {seam:.2} dB");
}

#[test]
fn lost_camera_leaves_its_exclusive_region_invalid_at_once() {
    let models = ring(5, 320, 240, 134.25, NO_DIST, -5.0);
    let mut st = stitcher(models, mapping(720, 180, 15.0, -20.0), 2);
    let sphere = synthetic_sphere(720, 360);
    let src = sphere_source(720, 360, &sphere);
    let frames = render_all(st.models(), &src);
    let mut inputs = rgb_inputs(st.models(), &frames);
    let all = stitch_once(&mut st, &inputs);
    inputs[2] = None;
    let lost = stitch_once(&mut st, &inputs);
    let cov = st.coverage();
    let want = truth(st.mapping(), &src);
    let (mut exclusive, mut shared) = (0, 0);
    for (i, &c) in cov.iter().enumerate() {
        if c == 1 << 2 {
            exclusive += 1;
            assert_eq!(
                lost.mask[i], 0,
                "pixel {i} only camera 2 sees must be invalid"
            );
            assert_eq!(&lost.rgb[i * 3..i * 3 + 3], &[0, 0, 0]);
        } else {
            assert_eq!(
                lost.mask[i], all.mask[i],
                "pixel {i} outside camera 2's exclusive region"
            );
            if c & (1 << 2) != 0 {
                shared += 1;
            }
        }
    }
    assert!(exclusive > 10_000 && shared > 1000, "{exclusive} {shared}");
    // The neighbours take full weight in camera 2's overlaps: still correct.
    let (psnr, _) = psnr_where(&lost.rgb, &want, |i| {
        cov[i] & (1 << 2) != 0 && cov[i] != 1 << 2
    });
    assert!(psnr >= 33.0, "overlap fallback PSNR {psnr:.2}");
    // Back on the next frame.
    inputs[2] = Some(InputImage::packed(InputFormat::Rgb24, 320, 240, &frames[2]));
    let again = stitch_once(&mut st, &inputs);
    assert_eq!(again.mask, all.mask);
}

#[test]
fn two_fisheye_cameras_cover_360() {
    let lens = Lens::Fisheye {
        k1: 0.01,
        k2: -0.002,
        k3: 0.0,
        k4: 0.0,
    };
    // 400 px across ±100° per camera: two back-to-back lenses overlap by 20°.
    let models = vec![
        camera(400, 400, 113.0, lens, 0.0, 0.0, 0.0),
        camera(400, 400, 113.0, lens, 180.0, 0.0, 0.0),
    ];
    let mut st = stitcher(models, mapping(720, 180, 15.0, -20.0), 1);
    let sphere = synthetic_sphere(720, 360);
    let src = sphere_source(720, 360, &sphere);
    let frames = render_all(st.models(), &src);
    let inputs = rgb_inputs(st.models(), &frames);
    let out = stitch_once(&mut st, &inputs);
    assert!(out.mask.iter().all(|&m| m == 255));
    let (psnr, _) = psnr_where(&out.rgb, &truth(st.mapping(), &src), |_| true);
    assert!(psnr >= 33.0, "PSNR {psnr:.2}");
}

#[test]
fn six_camera_ring_with_90_degree_lenses() {
    // 90° horizontal field: f = (w/2) / tan(45°).
    let models = ring(6, 320, 240, 160.0, NO_DIST, 0.0);
    let mut st = stitcher(models, mapping(720, 180, 15.0, -20.0), 3);
    let sphere = synthetic_sphere(720, 360);
    let src = sphere_source(720, 360, &sphere);
    let frames = render_all(st.models(), &src);
    let inputs = rgb_inputs(st.models(), &frames);
    let out = stitch_once(&mut st, &inputs);
    assert!(out.mask.iter().all(|&m| m == 255));
    let (psnr, _) = psnr_where(&out.rgb, &truth(st.mapping(), &src), |_| true);
    assert!(psnr >= 35.0, "PSNR {psnr:.2}");
}

#[test]
fn distorted_and_rolled_lenses_reconstruct() {
    let lens = Lens::Pinhole {
        k1: -0.15,
        k2: 0.02,
        p1: 0.001,
        p2: -0.001,
        k3: 0.0,
    };
    let models: Vec<_> = (0..5)
        .map(|i| {
            camera(
                320,
                240,
                120.0,
                lens,
                72.0 * i as f64 + 3.0,
                -4.0 + i as f64,
                4.0 - 2.0 * i as f64,
            )
        })
        .collect();
    let mut st = stitcher(models, mapping(720, 180, 15.0, -20.0), 2);
    let sphere = synthetic_sphere(720, 360);
    let src = sphere_source(720, 360, &sphere);
    let frames = render_all(st.models(), &src);
    let inputs = rgb_inputs(st.models(), &frames);
    let out = stitch_once(&mut st, &inputs);
    let valid = out.mask.iter().filter(|&&m| m == 255).count();
    assert!(valid > 720 * 180 * 99 / 100, "{valid}");
    let (psnr, _) = psnr_where(&out.rgb, &truth(st.mapping(), &src), |i| out.mask[i] == 255);
    assert!(psnr >= 33.0, "PSNR {psnr:.2}");
}

/// A black sphere with a small bright blob, symmetric in azimuth.
fn blob_sphere(w: u32, h: u32, az0: f64, el0: f64) -> Vec<u8> {
    let mut img = vec![0u8; (w * h * 3) as usize];
    for y in 0..h {
        for x in 0..w {
            let az = (f64::from(x) + 0.5) / f64::from(w) * 360.0;
            let el = 90.0 - (f64::from(y) + 0.5) / f64::from(h) * 180.0;
            let da = (az - az0 + 540.0).rem_euclid(360.0) - 180.0;
            let v = 250.0 * (-(da * da + (el - el0).powi(2)) / (2.0 * 0.8 * 0.8)).exp();
            img[((y * w + x) * 3 + 1) as usize] = v as u8;
        }
    }
    img
}

#[test]
fn point_at_known_azimuth_lands_within_a_tenth_of_a_degree() {
    let af = airframe();
    let pano = halo_config::Panorama {
        width: 2048,
        height: 128,
        top_deg: 5.0,
        bottom_deg: -10.0,
    };
    let mut st = Stitcher::new(&af.cameras, &pano, 2).unwrap();
    st.stitch(
        &[None; 5],
        &mut vec![0; 2048 * 128 * 3],
        &mut vec![0; 2048 * 128],
    )
    .unwrap();
    // On a camera axis, inside an overlap (seam at 36°), and off-axis.
    for az0 in [72.0, 36.0, 37.3, 301.7] {
        let img = blob_sphere(2880, 1440, az0, -2.0);
        let src = sphere_source(2880, 1440, &img);
        let frames = render_all(st.models(), &src);
        let inputs = rgb_inputs(st.models(), &frames);
        let out = stitch_once(&mut st, &inputs);
        let col = st.mapping().x_of_azimuth(az0) as i64;
        let az = centroid_azimuth(st.mapping(), &out.rgb, col, 40);
        let err = (az - az0 + 540.0).rem_euclid(360.0) - 180.0;
        assert!(
            err.abs() < 0.1,
            "blob at {az0}° found at {az:.3}° (error {err:.3}°)"
        );
    }
}

#[test]
fn arc_fusion_blends_across_the_overlap() {
    // Two cameras, one all white, one all black, gains off: the row profile
    // through their overlap must follow 255·q1 of the arc function.
    let models = vec![
        camera(320, 240, 134.25, NO_DIST, 0.0, 0.0, 0.0),
        camera(320, 240, 134.25, NO_DIST, 72.0, 0.0, 0.0),
    ];
    let opts = StitchOptions {
        threads: 1,
        gain_compensation: false,
        ..StitchOptions::default()
    };
    let mut st = Stitcher::from_models(models, mapping(720, 90, 15.0, -20.0), opts).unwrap();
    let white = vec![255u8; 320 * 240 * 3];
    let black = vec![0u8; 320 * 240 * 3];
    let inputs = [
        Some(InputImage::packed(InputFormat::Rgb24, 320, 240, &white)),
        Some(InputImage::packed(InputFormat::Rgb24, 320, 240, &black)),
    ];
    let out = stitch_once(&mut st, &inputs);
    let cov = st.coverage();
    let row = 45 * 720;
    let cols: Vec<usize> = (0..360).filter(|&c| cov[row + c] == 0b11).collect();
    let (d1, d2) = (cols[0] as f64, (*cols.last().unwrap() + 1) as f64);
    assert_eq!(
        cols.len(),
        cols.last().unwrap() - cols[0] + 1,
        "overlap is one interval"
    );
    let mut prev = 256;
    for &c in &cols {
        let v = i32::from(out.rgb[(row + c) * 3]);
        let want = 255.0 * arc_weight(c as f64 + 0.5, d1, d2);
        assert!(
            (f64::from(v) - want).abs() <= 1.5,
            "col {c}: {v} vs {want:.1}"
        );
        assert!(v <= prev);
        prev = v;
    }
    // Flat ends: the overlap starts all white and ends all black.
    assert!(out.rgb[(row + cols[0]) * 3] >= 240);
    assert!(out.rgb[(row + *cols.last().unwrap()) * 3] <= 15);
}
