//! End-to-end on a real 360° photo: render the sim-5cam ring from it, stitch
//! back, compare with the photo's own cylindrical projection.
//!
//! The photo is Stellarium's Mars landscape (Debian package `stellarium-data`,
//! GPL-2+), an equirectangular full-sphere panorama; set
//! `HALO_PANORAMA_PHOTO` to use another equirectangular PNG.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod stitch_common;

use halo::stitch::calib::{calibrate, CalibrateParams, Orientation, PairOutcome};
use halo::stitch::{CameraModel, InputFormat, InputImage, PanoramaMapping, Stitcher};
use stitch_common::*;

const DEFAULT_PHOTO: &str = "/usr/share/stellarium/landscapes/mars/mars.png";

/// Decodes a PNG to RGB24, compositing any alpha over a flat sky colour.
fn load_rgb(path: &str) -> (u32, u32, Vec<u8>) {
    let file = std::fs::File::open(path).unwrap_or_else(|e| {
        panic!(
            "{path}: {e} (install the Debian package stellarium-data or set HALO_PANORAMA_PHOTO)"
        )
    });
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let (w, h) = (info.width, info.height);
    let sky = [196.0, 160.0, 130.0];
    let px = |i: usize| -> [u8; 3] {
        let (rgb, a) = match info.color_type {
            png::ColorType::Rgba => ([buf[i * 4], buf[i * 4 + 1], buf[i * 4 + 2]], buf[i * 4 + 3]),
            png::ColorType::Rgb => ([buf[i * 3], buf[i * 3 + 1], buf[i * 3 + 2]], 255),
            png::ColorType::GrayscaleAlpha => ([buf[i * 2]; 3], buf[i * 2 + 1]),
            png::ColorType::Grayscale => ([buf[i]; 3], 255),
            other => panic!("unsupported PNG colour type {other:?}"),
        };
        let a = f64::from(a) / 255.0;
        let mix = |c: usize| (f64::from(rgb[c]) * a + sky[c] * (1.0 - a)).round() as u8;
        [mix(0), mix(1), mix(2)]
    };
    let out: Vec<u8> = (0..(w * h) as usize).flat_map(px).collect();
    (w, h, out)
}

#[test]
fn real_photo_round_trip_through_the_sim_5cam_ring() {
    let path = std::env::var("HALO_PANORAMA_PHOTO").unwrap_or_else(|_| DEFAULT_PHOTO.to_string());
    // Full resolution (2048×1024, 5.7 px/°): as fine as the panorama itself.
    let (w, h, photo) = load_rgb(&path);
    let src = sphere_source(w, h, &photo);
    let af = halo_config::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/airframes/sim-5cam.toml"),
    )
    .unwrap();
    let mut st = Stitcher::new(&af.cameras, &af.panorama, 2).unwrap();
    let frames = render_all(st.models(), &src);
    let inputs = rgb_inputs(st.models(), &frames);
    let out = stitch_once(&mut st, &inputs);
    let want = truth(st.mapping(), &src);
    let cov = st.coverage();
    let (all, n) = psnr_where(&out.rgb, &want, |i| out.mask[i] == 255);
    let (seam, ns) = psnr_where(&out.rgb, &want, |i| {
        out.mask[i] == 255 && cov[i].count_ones() == 2
    });
    let (single, _) = psnr_where(&out.rgb, &want, |i| {
        out.mask[i] == 255 && cov[i].count_ones() == 1
    });
    // Seam band: 8 columns either side of each overlap centre line, where the
    // arc weights change fastest; a visible seam shows up here first.
    let centre = seam_centres(&cov, st.mapping().width() as usize);
    let (band, nb) = psnr_where(&out.rgb, &want, |i| centre[i]);
    eprintln!("photo {path}: PSNR valid {all:.2} dB ({n} px), overlaps {seam:.2} dB ({ns} px), single {single:.2} dB, seam band {band:.2} dB ({nb} px)");
    assert_eq!(n, out.mask.len(), "the ring covers the whole panorama");
    assert!(all >= 30.0, "PSNR {all:.2} dB");
    assert!(
        seam >= 30.0 && band >= 30.0,
        "overlap {seam:.2} dB, seam band {band:.2} dB"
    );
    // No visible seam: the seam band is no worse than the panorama as a whole.
    assert!(band >= all - 1.5, "seam band {band:.2} vs overall {all:.2}");
}

/// Marks pixels within 8 columns of the middle of each overlap run of a row.
fn seam_centres(cov: &[u32], w: usize) -> Vec<bool> {
    let mut out = vec![false; cov.len()];
    for (r, row) in cov.chunks(w).enumerate() {
        let mut c = 0;
        while c < w {
            if row[c].count_ones() != 2 {
                c += 1;
                continue;
            }
            let start = c;
            while c < w && row[c] == row[start] {
                c += 1;
            }
            let mid = (start + c) / 2;
            for x in mid.saturating_sub(8)..(mid + 8).min(w) {
                out[r * w + x] = true;
            }
        }
    }
    out
}

fn sim_models() -> (Vec<CameraModel>, PanoramaMapping) {
    let af = halo_config::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/airframes/sim-5cam.toml"),
    )
    .unwrap();
    let models = af
        .cameras
        .iter()
        .map(|c| CameraModel::new(c).unwrap())
        .collect();
    (models, PanoramaMapping::new(&af.panorama).unwrap())
}

fn perturbed(m: &CameraModel, d: [f64; 3]) -> CameraModel {
    let e = m.extrinsics();
    let ext = halo_config::Extrinsics {
        yaw_deg: e.yaw_deg + d[0],
        pitch_deg: e.pitch_deg + d[1],
        roll_deg: e.roll_deg + d[2],
        ..*e
    };
    CameraModel::from_parts(m.width(), m.height(), m.intrinsics(), &ext).unwrap()
}

#[test]
fn calibrate_recovers_injected_errors_from_real_photo_frames() {
    let path = std::env::var("HALO_PANORAMA_PHOTO").unwrap_or_else(|_| DEFAULT_PHOTO.to_string());
    let (w, h, photo) = load_rgb(&path);
    let src = sphere_source(w, h, &photo);
    let (truth, map) = sim_models();
    let mut frames = render_all(&truth, &src);
    let injected = [
        [0.0; 3],
        [2.5, -1.5, 1.8],
        [0.0; 3],
        [-3.0, 2.0, -2.0],
        [0.0; 3],
    ];
    let config: Vec<CameraModel> = truth
        .iter()
        .zip(&injected)
        .map(|(m, d)| perturbed(m, *d))
        .collect();
    let inputs: Vec<InputImage<'_>> = frames
        .iter()
        .map(|f| InputImage::packed(InputFormat::Rgb24, 640, 480, f))
        .collect();
    let report = calibrate(&config, &map, &inputs, &CalibrateParams::default()).unwrap();
    for p in &report.pairs {
        eprintln!("pair {}-{}: {:?}", p.a, p.b, p.outcome);
    }
    let sol = report.solution.clone().expect("pairs accepted");
    for (r0, r1) in sol.before.iter().zip(&sol.after) {
        eprintln!(
            "pair {}-{}: {:.2} px / {:.3}° -> {:.2} px / {:.3}°",
            r0.a, r0.b, r0.rms_px, r0.rms_deg, r1.rms_px, r1.rms_deg
        );
    }
    let mut worst = 0.0f64;
    for (k, (e, t)) in sol.extrinsics.iter().zip(&truth).enumerate() {
        let t = t.extrinsics();
        let err = [
            e.yaw_deg - t.yaw_deg,
            e.pitch_deg - t.pitch_deg,
            e.roll_deg - t.roll_deg,
        ];
        eprintln!(
            "camera {k}: correction {:?}, remaining error {err:?}",
            sol.corrections_deg[k]
        );
        worst = err.iter().fold(worst, |a, v| a.max(v.abs()));
    }
    assert_eq!(report.pairs.len(), 5);
    assert!(report
        .pairs
        .iter()
        .all(|p| matches!(p.outcome, PairOutcome::Accepted { .. })));
    assert!(worst < 0.2, "worst remaining error {worst:.3}°");

    // Full SURF (descriptors at the Haar-wavelet orientation) recovers the
    // same errors; the figures beside upright ones go in the stitch README.
    let oriented = CalibrateParams {
        orientation: Orientation::Dominant,
        ..CalibrateParams::default()
    };
    let report_o = calibrate(&config, &map, &inputs, &oriented).unwrap();
    let inliers = |r: &halo::stitch::calib::CalibrationReport| -> Vec<(usize, usize)> {
        r.pairs
            .iter()
            .map(|p| match p.outcome {
                PairOutcome::Accepted {
                    matches, inliers, ..
                } => (matches, inliers),
                PairOutcome::Rejected { matches, .. } => (matches, 0),
            })
            .collect()
    };
    eprintln!(
        "(matches, inliers) per pair: upright {:?}",
        inliers(&report)
    );
    eprintln!(
        "(matches, inliers) per pair: oriented {:?}",
        inliers(&report_o)
    );
    assert!(report_o
        .pairs
        .iter()
        .all(|p| matches!(p.outcome, PairOutcome::Accepted { .. })));
    let sol_o = report_o.solution.expect("pairs accepted");
    let worst_o = sol_o
        .extrinsics
        .iter()
        .zip(&truth)
        .flat_map(|(e, t)| {
            let t = t.extrinsics();
            [
                e.yaw_deg - t.yaw_deg,
                e.pitch_deg - t.pitch_deg,
                e.roll_deg - t.roll_deg,
            ]
        })
        .fold(0.0f64, |a, v| a.max(v.abs()));
    eprintln!("worst remaining error: upright {worst:.3}°, oriented {worst_o:.3}°");
    assert!(
        worst_o < 0.2,
        "oriented: worst remaining error {worst_o:.3}°"
    );

    // A camera that sees nothing (flat frame): its pairs are rejected and
    // reported, never used, and the others are still corrected.
    frames[2].fill(128);
    let inputs: Vec<InputImage<'_>> = frames
        .iter()
        .map(|f| InputImage::packed(InputFormat::Rgb24, 640, 480, f))
        .collect();
    let report = calibrate(&config, &map, &inputs, &CalibrateParams::default()).unwrap();
    let rejected: Vec<_> = report
        .pairs
        .iter()
        .filter(|p| matches!(p.outcome, PairOutcome::Rejected { .. }))
        .map(|p| (p.a, p.b))
        .collect();
    assert_eq!(rejected, vec![(1, 2), (2, 3)], "{:?}", report.pairs);
    let sol = report.solution.unwrap();
    assert!(sol.after.iter().all(|r| r.a != 2 && r.b != 2));
    let e = &sol.extrinsics[2];
    let t = truth[2].extrinsics();
    assert!(
        (e.yaw_deg - t.yaw_deg).abs() < 1e-6 && (e.roll_deg - t.roll_deg).abs() < 1e-6,
        "unconstrained camera kept"
    );
}
