//! sim-rig as a library: an obstacle at bearing B shows up in the cameras
//! covering B, at the column the camera model predicts, with the angular
//! size 2·atan(h/2r).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod sim_support;

use halo::sim::{parse_obstacles, Obstacle, Patch, Photo, Placement, Rig, RigOptions};
use halo::stitch::camera_model::{direction_from_az_el, CameraModel};
use halo::stitch::render::SourceProjection;
use sim_support::*;
use std::path::Path;

fn obstacle(bearing: f64, el: f64, range: f64, height: f64, v: f64) -> Obstacle {
    let text = format!(
        "[[obstacle]]\nclass = \"person\"\nimage = \"p.png\"\nbearing-deg = {bearing}\n\
         elevation-deg = {el}\nrange-m = {range}\nheight-m = {height}\nvelocity-mps = {v}\n"
    );
    let spec = parse_obstacles(Path::new("/x/o.toml"), &text)
        .unwrap()
        .remove(0);
    assert_eq!(spec.image, Path::new("/x/p.png"));
    let patch = Patch::cut(40, 120, &patch_rgb(40, 120), None).unwrap();
    Obstacle { spec, patch }
}

fn rig(obstacles: Vec<Obstacle>) -> Rig {
    let af = sim_5cam();
    let (w, h) = (1024, 512);
    let photo = Photo::from_rgba(
        w,
        h,
        &photo_rgba(w, h),
        SourceProjection::Equirectangular {
            top_deg: 90.0,
            bottom_deg: -90.0,
        },
        [0, 0, 0],
    );
    let opts = RigOptions {
        fps: 30.0,
        noise_sigma: 0.0,
        seed: 0,
    };
    Rig::new(&af.cameras, &photo.source(), obstacles, opts).unwrap()
}

/// Bounding box [x0, y0, x1, y1] (inclusive) of pixels that differ.
fn diff_box(a: &[u8], b: &[u8], w: usize) -> Option<[usize; 4]> {
    let mut bx: Option<[usize; 4]> = None;
    for (i, (p, q)) in a.chunks_exact(3).zip(b.chunks_exact(3)).enumerate() {
        if p != q {
            let (x, y) = (i % w, i / w);
            let r = bx.get_or_insert([x, y, x, y]);
            *r = [r[0].min(x), r[1].min(y), r[2].max(x), r[3].max(y)];
        }
    }
    bx
}

fn angle_deg(m: &CameraModel, a: [f64; 2], b: [f64; 2]) -> f64 {
    let (da, db) = (m.unproject_dir(a).unwrap(), m.unproject_dir(b).unwrap());
    let d = da[0] * db[0] + da[1] * db[1] + da[2] * db[2];
    d.clamp(-1.0, 1.0).acos().to_degrees()
}

/// Checks every camera for one obstacle; returns how many cameras show it.
fn check(bearing: f64, range: f64, height: f64) -> usize {
    let o = obstacle(bearing, 0.0, range, height, 0.0);
    let pl = Placement::at(&o.spec, &o.patch, 0.0);
    let r = rig(vec![o]);
    let mut frames = vec![Vec::new(); r.models().len()];
    let truth = r.render(0, &mut frames).unwrap();
    let want_h = 2.0 * (height / 2.0 / range).atan().to_degrees();
    assert!((truth.obstacles[0].height_deg - want_h).abs() < 1e-9);
    let mut seen = 0;
    for (i, m) in r.models().iter().enumerate() {
        let w = m.width() as usize;
        let bx = diff_box(&frames[i], r.background(i).unwrap(), w);
        let centre = m.project_point(pl.centre).filter(|p| m.in_image(*p));
        // A camera that sees only an edge of the billboard is not checked
        // for its centre; one that sees nothing must be untouched.
        let Some(c) = centre else {
            if let Some(b) = bx {
                assert!(
                    b[0] == 0 || b[2] == w - 1,
                    "camera {i} drew the obstacle away from its image edge: {b:?}"
                );
            }
            continue;
        };
        let b = bx.unwrap_or_else(|| panic!("camera {i} sees bearing {bearing} but drew nothing"));
        seen += 1;
        // Column of the drawn centre vs the model's prediction.
        let (x0, x1) = (b[0] as f64, b[2] as f64);
        if b[0] > 0 && b[2] < w - 1 {
            let mid = (x0 + x1) / 2.0;
            assert!(
                (mid - c[0]).abs() <= 1.0,
                "camera {i}: obstacle centre column {mid}, model says {:.2}",
                c[0]
            );
        }
        // Angular height measured on the image: from the top edge of the
        // first painted row to the bottom edge of the last, at the centre column.
        let col = c[0].round();
        let rows: Vec<usize> = (0..m.height() as usize)
            .filter(|&y| {
                let k = (y * w + col as usize) * 3;
                frames[i][k..k + 3] != r.background(i).unwrap()[k..k + 3]
            })
            .collect();
        let (top, bot) = (*rows.first().unwrap() as f64, *rows.last().unwrap() as f64);
        let got = angle_deg(m, [col, top - 0.5], [col, bot + 0.5]);
        assert!(
            (got - want_h).abs() <= 0.1 * want_h,
            "camera {i}: angular height {got:.3}°, expected {want_h:.3}°"
        );
    }
    seen
}

#[test]
fn obstacle_on_a_camera_axis_appears_at_the_predicted_column() {
    // 0° is the front camera's axis; 144° the rear-right one's.
    assert!(check(0.0, 8.0, 1.75) >= 1);
    assert!(check(144.0, 15.0, 1.5) >= 1);
}

#[test]
fn obstacle_in_an_overlap_appears_in_both_cameras() {
    // 36° lies between front (0°) and front-right (72°), both ±50° wide.
    assert_eq!(check(36.0, 8.0, 1.75), 2);
    // Across the 0/360 wrap: front-left (288°) and front (0°).
    assert_eq!(check(330.0, 10.0, 2.0), 2);
}

#[test]
fn close_and_far_obstacles_keep_their_angular_height() {
    check(72.0, 3.0, 1.75);
    check(216.0, 30.0, 3.0);
}

#[test]
fn approaching_obstacle_grows_and_truth_follows() {
    let r = rig(vec![obstacle(0.0, -1.0, 12.0, 1.75, -2.0)]);
    let mut frames = vec![Vec::new(); 5];
    let t0 = r.render(0, &mut frames).unwrap();
    let h0 = diff_box(&frames[0], r.background(0).unwrap(), 640).unwrap();
    let t1 = r.render(60, &mut frames).unwrap();
    let h1 = diff_box(&frames[0], r.background(0).unwrap(), 640).unwrap();
    assert!((t0.obstacles[0].range_m - 12.0).abs() < 1e-9);
    assert!((t1.obstacles[0].range_m - 8.0).abs() < 1e-9, "{t1:?}");
    assert!((t1.t_s - 2.0).abs() < 1e-12);
    let (a, b) = ((h0[3] - h0[1]) as f64, (h1[3] - h1[1]) as f64);
    assert!((b / a - 1.5).abs() < 0.1, "rows {a} → {b}");
    // Stops at min-range-m (default 0.5 m), speed then reported as 0.
    let t2 = r.render(300, &mut frames).unwrap();
    assert_eq!(t2.obstacles[0].range_m, 0.5);
    assert_eq!(t2.obstacles[0].velocity_mps, 0.0);
}

#[test]
fn billboard_faces_the_origin() {
    let o = obstacle(123.0, 10.0, 9.0, 2.0, 0.0);
    let pl = Placement::at(&o.spec, &o.patch, 0.0);
    let d = direction_from_az_el(123.0, 10.0);
    for (c, dk) in pl.centre.iter().zip(d) {
        assert!((c - 9.0 * dk).abs() < 1e-12);
    }
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    assert!(dot(pl.right, d).abs() < 1e-12 && dot(pl.up, d).abs() < 1e-12);
    assert!(pl.up[2] < 0.0, "up is body −z");
    let (w, h) = pl.angular_size_deg();
    assert!((h - 2.0 * (1.0f64 / 9.0).atan().to_degrees()).abs() < 1e-12);
    assert!((w - 2.0 * (1.0f64 / 3.0 / 9.0).atan().to_degrees()).abs() < 1e-12);
}

#[test]
fn obstacles_file_lists_every_error() {
    let text = "[[obstacle]]\nclass = \"\"\nimage = \"a.png\"\nbearing-deg = 1.0\n\
                range-m = -1.0\nheight-m = 0.0\ncrop = [5, 5, 2, 9]\n";
    let e = parse_obstacles(Path::new("o.toml"), text)
        .unwrap_err()
        .to_string();
    for want in [
        "o.toml: obstacle[0].class",
        "obstacle[0].range-m = -1",
        "obstacle[0].height-m = 0",
        "obstacle[0].crop = [5, 5, 2, 9]",
    ] {
        assert!(e.contains(want), "{want:?} missing from:\n{e}");
    }
    let unknown = parse_obstacles(Path::new("o.toml"), "[[obstacle]]\nbearing = 3\n");
    assert!(unknown.is_err());
}

#[test]
fn cropped_equirect_photo_gets_sky_rows_at_the_same_scale() {
    // Stellarium's Grossmugl layout: 11.25° down to the nadir in 512 rows.
    let (w, h) = (64, 512);
    let rgba: Vec<u8> = (0..w * h).flat_map(|_| [10u8, 20, 30, 0]).collect();
    let p = Photo::from_rgba(
        w,
        h,
        &rgba,
        SourceProjection::Equirectangular {
            top_deg: 11.25,
            bottom_deg: -90.0,
        },
        [100, 150, 200],
    );
    let SourceProjection::Equirectangular {
        top_deg,
        bottom_deg,
    } = p.projection
    else {
        panic!()
    };
    let per_deg = f64::from(h) / 101.25;
    assert!((f64::from(p.height) / (top_deg - bottom_deg) - per_deg).abs() < 1e-9);
    assert!(top_deg <= 90.0 && top_deg > 89.0, "{top_deg}");
    // Fully transparent pixels become the sky colour.
    assert!(p.rgb.chunks_exact(3).all(|c| c == [100, 150, 200]));
}
