//! Panorama path: wrap-around across 0°/360°, mask filtering and the CONTRACT angles.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod detect_support;

use detect_support::{airframe, fixtures};
use halo::detect::{Detector, Mask, PanoDetection, PanoramaGeometry, RgbImage, MAX_DETECTIONS};

const PERSON: u16 = 0;

/// person.jpg scaled to the panorama height and, like a real scene on this
/// panorama, squeezed horizontally by its row/column aspect; pasted (wrapping) with
/// its reference box centred on column `centre` of a grey panorama. Returns the
/// panorama and that centre.
fn panorama(geom: &PanoramaGeometry, centre: f64) -> (Vec<u8>, f64) {
    let src = image::open(fixtures().join("person.jpg"))
        .unwrap()
        .into_rgb8();
    let s = f64::from(geom.height) / f64::from(src.height());
    let sx = s / geom.row_col_aspect();
    let sw = (f64::from(src.width()) * sx).round() as u32;
    let src = image::imageops::resize(&src, sw, geom.height, image::imageops::FilterType::Triangle);
    // Hand-labelled person box in person.jpg: x 190..275.
    let shift = (centre - (190.0 + 275.0) / 2.0 * sx).round() as i64;
    let (w, h) = (geom.width as i64, geom.height as usize);
    let mut pano = vec![128u8; w as usize * h * 3];
    for y in 0..h {
        for x in 0..i64::from(sw) {
            let px = src.get_pixel(x as u32, y as u32).0;
            let dx = (x + shift).rem_euclid(w) as usize;
            pano[(y * w as usize + dx) * 3..][..3].copy_from_slice(&px);
        }
    }
    let centre = (190.0 + 275.0) / 2.0 * sx + shift as f64;
    (pano, centre.rem_euclid(w as f64))
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

fn persons(out: &heapless::Vec<PanoDetection, MAX_DETECTIONS>) -> Vec<PanoDetection> {
    out.iter()
        .filter(|d| d.class_id == PERSON)
        .copied()
        .collect()
}

#[test]
fn person_on_the_seam_is_reported_once_at_the_right_bearing() {
    let af = airframe();
    let geom = PanoramaGeometry::from_config(&af.panorama);
    let mut det = Detector::new(&af.detector).unwrap();
    let mut out = heapless::Vec::new();
    // Person centred on 0° (straddling the seam), then at 100° as a control.
    for (centre, name) in [(0.0, "seam"), (569.0, "control")] {
        let (pano, cx) = panorama(&geom, centre);
        let img = RgbImage {
            width: geom.width,
            height: geom.height,
            data: &pano,
        };
        det.detect_panorama(&img, None, &geom, &af.detector.obstacle_classes, &mut out)
            .unwrap();
        let p = persons(&out);
        eprintln!("{name}: {p:?}");
        assert_eq!(p.len(), 1, "{name}: expected one person, got {p:?}");
        let want = geom.azimuth_deg(cx);
        assert!(
            angle_diff(p[0].bearing_deg, want) < 2.0,
            "{name}: bearing {} want {want}",
            p[0].bearing_deg
        );
        assert!(p[0].obstacle);
        assert!((0.0..360.0).contains(&p[0].bearing_deg));
        // Person box is ~40 px wide at 2048 px / 360°.
        assert!(
            p[0].width_deg > 4.0 && p[0].width_deg < 12.0,
            "{}",
            p[0].width_deg
        );
        let b = p[0].bbox;
        assert!((p[0].bottom_elevation_deg - geom.elevation_deg(f64::from(b[3]))).abs() < 1e-9);
        assert!((p[0].top_elevation_deg - geom.elevation_deg(f64::from(b[1]))).abs() < 1e-9);
        assert!(p[0].height_deg > 0.0);
        if name == "seam" {
            assert!(
                b[0] < 0.0 || b[2] > geom.width as f32,
                "seam box should straddle: {b:?}"
            );
        }
    }
    assert!(det.tile_count() >= 5);
}

#[test]
fn detections_in_invalid_mask_regions_are_dropped() {
    let af = airframe();
    let geom = PanoramaGeometry::from_config(&af.panorama);
    let mut det = Detector::new(&af.detector).unwrap();
    let (pano, cx) = panorama(&geom, 569.0);
    let img = RgbImage {
        width: geom.width,
        height: geom.height,
        data: &pano,
    };
    let (w, h) = (geom.width as usize, geom.height as usize);
    let mut mask = vec![255u8; w * h];
    let mut out = heapless::Vec::new();
    det.detect_panorama(
        &img,
        Some(&Mask {
            width: geom.width,
            height: geom.height,
            data: &mask,
        }),
        &geom,
        &[],
        &mut out,
    )
    .unwrap();
    assert_eq!(persons(&out).len(), 1, "all valid: person kept");
    // Mark the person's columns unseen.
    for y in 0..h {
        for x in (cx as usize - 80)..(cx as usize + 80) {
            mask[y * w + x] = 0;
        }
    }
    det.detect_panorama(
        &img,
        Some(&Mask {
            width: geom.width,
            height: geom.height,
            data: &mask,
        }),
        &geom,
        &[],
        &mut out,
    )
    .unwrap();
    assert!(persons(&out).is_empty(), "masked person reported: {out:?}");
}

#[test]
fn wrong_frame_size_is_rejected() {
    let af = airframe();
    let geom = PanoramaGeometry::from_config(&af.panorama);
    let mut det = Detector::new(&af.detector).unwrap();
    let data = vec![0u8; 100 * 50 * 3];
    let img = RgbImage {
        width: 100,
        height: 50,
        data: &data,
    };
    let mut out = heapless::Vec::new();
    let err = det
        .detect_panorama(&img, None, &geom, &[], &mut out)
        .unwrap_err();
    assert_eq!(err.kind(), halo::detect::ErrorKind::BadInput);
}

#[test]
fn object_wider_than_the_overlap_on_the_seam_is_one_merged_box() {
    // The white horse of horses.jpg (x 0..316 at 512 px height) centred on 0°: no tile
    // holds it whole, so it is seen as fragments that must merge into one box. The
    // panorama is made wide enough for square pixels (photo pasted unsqueezed) and
    // tiles narrow (20° asks for less than the height allows: 512-column tiles).
    let mut af = airframe();
    let g = PanoramaGeometry::from_config(&af.panorama);
    af.panorama.width = (f64::from(g.width) * g.row_col_aspect()).round() as u32;
    af.detector.panorama_tile_deg = 20.0;
    let geom = PanoramaGeometry::from_config(&af.panorama);
    assert!((geom.row_col_aspect() - 1.0).abs() < 1e-3);
    let src = image::open(fixtures().join("horses.jpg"))
        .unwrap()
        .into_rgb8();
    assert_eq!(src.height(), geom.height);
    let (w, h) = (geom.width as i64, geom.height as usize);
    let shift = -158i64;
    let mut pano = vec![128u8; w as usize * h * 3];
    for y in 0..h {
        for x in 0..i64::from(src.width()) {
            let px = src.get_pixel(x as u32, y as u32).0;
            let dx = (x + shift).rem_euclid(w) as usize;
            pano[(y * w as usize + dx) * 3..][..3].copy_from_slice(&px);
        }
    }
    let img = RgbImage {
        width: geom.width,
        height: geom.height,
        data: &pano,
    };
    let mut det = Detector::new(&af.detector).unwrap();
    let mut out = heapless::Vec::new();
    det.detect_panorama(&img, None, &geom, &[], &mut out)
        .unwrap();
    let horses: Vec<_> = out.iter().filter(|d| d.class_id == 17).collect();
    eprintln!("{horses:#?}");
    // Only the white horse straddles the seam; truth: x -158..158.
    let w = geom.width as f32;
    let truth_deg = 316.0 * 360.0 / f64::from(geom.width);
    let on_seam: Vec<_> = horses
        .iter()
        .filter(|d| d.bbox[0] < 0.0 || d.bbox[2] > w)
        .collect();
    assert_eq!(on_seam.len(), 1, "{horses:?}");
    let white = on_seam[0];
    assert!(
        angle_diff(white.bearing_deg, 0.0) < 0.07 * truth_deg,
        "{white:?}"
    );
    assert!(
        white.width_deg > 0.86 * truth_deg && white.width_deg < 1.15 * truth_deg,
        "merged box should span the horse: {white:?}"
    );
}
