#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use super::*;
use halo_config::{Camera, CameraSource, Extrinsics, Intrinsics, Lens, PixelFormat};

const W: u32 = 320;
const H: u32 = 240;
const F: f64 = 250.0;

fn nadir() -> Camera {
    Camera {
        name: "down".into(),
        source: CameraSource::V4l2("/dev/video4".into()),
        width: W,
        height: H,
        fps: 5.0,
        pixel_format: PixelFormat::Rgb24,
        intrinsics: Intrinsics {
            fx: F,
            fy: F,
            cx: (f64::from(W) - 1.0) / 2.0,
            cy: (f64::from(H) - 1.0) / 2.0,
            lens: Lens::Pinhole {
                k1: 0.0,
                k2: 0.0,
                p1: 0.0,
                p2: 0.0,
                k3: 0.0,
            },
        },
        extrinsics: Extrinsics {
            yaw_deg: 0.0,
            pitch_deg: -90.0,
            roll_deg: 0.0,
            position_m: [0.0, 0.0, 0.0],
        },
    }
}

/// A `size`×`size` texel aerial of one colour, gsd 0.1 m.
fn flat(size: u32, rgb: [u8; 3]) -> Aerial {
    let px = rgb.repeat(size as usize * size as usize);
    Aerial::new(size, size, px, 0.1, (48.0, 16.0)).unwrap()
}

/// A dark aerial with a 3×3-texel white marker centred on ground point `ne`
/// (odd size: the origin and every 0.1 m step is a texel centre).
fn marked(ne: [f64; 2]) -> Aerial {
    let mut a = flat(401, [20, 20, 20]);
    let [u, v] = a.pixel_of(ne[0], ne[1]);
    let (u, v) = (u.round() as i64, v.round() as i64);
    for y in v - 1..=v + 1 {
        for x in u - 1..=u + 1 {
            let k = (y as usize * 401 + x as usize) * 3;
            a.rgb[k..k + 3].copy_from_slice(&[255, 255, 255]);
        }
    }
    a
}

/// Brightness-weighted centroid of the bright pixels.
fn bright_centroid(img: &[u8]) -> [f64; 2] {
    let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
    for (i, px) in img.chunks_exact(3).enumerate() {
        let v = f64::from(px[0]) - 20.0;
        if v > 40.0 {
            sx += v * (i % W as usize) as f64;
            sy += v * (i / W as usize) as f64;
            sw += v;
        }
    }
    assert!(sw > 0.0, "no marker in the image");
    [sx / sw, sy / sw]
}

fn pose(n: f64, e: f64, alt: f64, yaw: f64) -> Pose {
    Pose {
        north_m: n,
        east_m: e,
        alt_m: alt,
        yaw_deg: yaw,
        ..Pose::default()
    }
}

#[test]
fn the_point_below_is_seen_at_the_principal_point() {
    let cam = SurveyCamera::new(&nadir()).unwrap();
    let p = pose(3.0, -2.0, 10.0, 37.0);
    let g = cam.ground_at(&p, [159.5, 119.5]).unwrap();
    assert!(
        (g[0] - 3.0).abs() < 1e-9 && (g[1] + 2.0).abs() < 1e-9,
        "{g:?}"
    );
    let mut img = Vec::new();
    cam.render(&marked([3.0, -2.0]), &p, &mut img);
    let c = bright_centroid(&img);
    assert!(
        (c[0] - 159.5).abs() < 0.5 && (c[1] - 119.5).abs() < 0.5,
        "{c:?}"
    );
}

#[test]
fn a_ground_point_lands_where_the_pinhole_predicts_for_yaw_0_and_90() {
    let cam = SurveyCamera::new(&nadir()).unwrap();
    let (h, dn, de) = (10.0, 2.0, 3.0);
    let (cx, cy) = (159.5, 119.5);
    // Image top is forward, image right is the vehicle's right.
    for (yaw, want) in [
        (0.0, [cx + F * de / h, cy - F * dn / h]),
        (90.0, [cx - F * dn / h, cy - F * de / h]),
    ] {
        let p = pose(0.0, 0.0, h, yaw);
        let mut img = Vec::new();
        cam.render(&marked([dn, de]), &p, &mut img);
        let c = bright_centroid(&img);
        assert!(
            (c[0] - want[0]).abs() < 0.5 && (c[1] - want[1]).abs() < 0.5,
            "yaw {yaw}: {c:?} vs {want:?}"
        );
    }
}

#[test]
fn the_footprint_is_two_h_tan_half_fov_wide() {
    let cam = SurveyCamera::new(&nadir()).unwrap();
    let h = 10.0;
    let want = 2.0 * h * (f64::from(W) / 2.0 / F);
    let p = pose(0.0, 0.0, h, 0.0);
    let left = cam.ground_at(&p, [-0.5, 119.5]).unwrap();
    let right = cam.ground_at(&p, [f64::from(W) - 0.5, 119.5]).unwrap();
    let m_per_px = h / F;
    assert!(
        ((right[1] - left[1]) - want).abs() < m_per_px,
        "{left:?} {right:?}"
    );
    // Rendered: an 8 m wide aerial fills 8 / want of the row, ±1 px.
    let mut img = Vec::new();
    cam.render(&flat(80, [200, 40, 40]), &p, &mut img);
    let row = &img[120 * W as usize * 3..121 * W as usize * 3];
    let textured = row.chunks_exact(3).filter(|px| px[0] == 200).count() as f64;
    let expect = 8.0 / want * f64::from(W);
    assert!((textured - expect).abs() <= 1.0, "{textured} vs {expect}");
    // Outside the photo: flat grey.
    assert_eq!(&img[0..3], &OUTSIDE_RGB);
}

#[test]
fn low_texture_rects_render_flat() {
    let cam = SurveyCamera::new(&nadir()).unwrap();
    let mut a = marked([0.0, 0.0]);
    for (k, px) in a.rgb.chunks_exact_mut(3).enumerate() {
        px[0] = (k * 37 % 251) as u8; // texture everywhere
    }
    let rect = LowTexture {
        north_m: [-5.0, 5.0],
        east_m: [-12.0, 0.0],
        rgb: [90, 100, 80],
    };
    a.paint(&rect);
    let p = pose(0.0, -6.0, 6.0, 0.0);
    assert!(cam.low_texture_share(&p, &[rect]) > 0.99);
    let mut img = Vec::new();
    cam.render(&a, &p, &mut img);
    assert!(img.chunks_exact(3).all(|px| px == [90, 100, 80]));
    // Straddling the edge: the rect half is flat, the other half is not.
    let p = pose(0.0, 0.0, 6.0, 0.0);
    let share = cam.low_texture_share(&p, &[rect]);
    assert!((share - 0.5).abs() < 0.01, "{share}");
    cam.render(&a, &p, &mut img);
    let flat_px = img
        .chunks_exact(3)
        .filter(|px| *px == [90, 100, 80])
        .count();
    let half = (W * H / 2) as usize;
    assert!(flat_px.abs_diff(half) < W as usize * 2, "{flat_px}");
}

#[test]
fn rendering_again_reuses_the_buffer() {
    let cam = SurveyCamera::new(&nadir()).unwrap();
    let a = flat(100, [1, 2, 3]);
    let mut img = Vec::new();
    cam.render(&a, &pose(0.0, 0.0, 5.0, 0.0), &mut img);
    let (ptr, cap) = (img.as_ptr(), img.capacity());
    cam.render(&a, &pose(1.0, 1.0, 6.0, 45.0), &mut img);
    assert_eq!((img.as_ptr(), img.capacity()), (ptr, cap));
}

#[test]
fn the_horizon_and_above_is_grey() {
    let mut c = nadir();
    c.extrinsics.pitch_deg = 0.0; // looking at the horizon: upper half sky
    let cam = SurveyCamera::new(&c).unwrap();
    let mut img = Vec::new();
    cam.render(
        &flat(1000, [200, 40, 40]),
        &pose(0.0, 0.0, 10.0, 0.0),
        &mut img,
    );
    assert_eq!(&img[0..3], &OUTSIDE_RGB);
    let last = img.len() - 3;
    assert_eq!(&img[last..], &[200, 40, 40]);
}
