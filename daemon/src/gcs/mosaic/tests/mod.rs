#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use super::canvas::bilinear;
use super::ground::{apply, corners, image_to_ground, H3};
use super::*;
use crate::geo::{offset, LocalFrame};
use crate::stitch::calib::{fit_homography, Match};
use std::time::Instant;

mod fallback;

const DATA: &str = "/usr/share/doc/opencv-doc/examples/data";
const ORIGIN: (f64, f64) = (46.0, 5.0);
const KW: u32 = 320;
const KH: u32 = 240;

/// A real aerial image (installed by `scripts/setup`); fails, never skips.
fn load(name: &str) -> (u32, u32, Vec<u8>) {
    let path = format!("{DATA}/{name}");
    let img = image::open(&path).unwrap_or_else(|e| {
        panic!("{path}: {e} — the real aerial test data is missing; run scripts/setup (opencv-doc examples)")
    });
    let rgb = img.to_rgb8();
    (rgb.width(), rgb.height(), rgb.into_raw())
}

/// `aero1.jpg` laid on flat ground, north up, its centre at `ORIGIN`.
struct Ground {
    w: usize,
    h: usize,
    rgb: Vec<u8>,
    gsd: f64,
    frame: LocalFrame,
}

impl Ground {
    fn aero1() -> Self {
        Self::aero1_at(0.25)
    }

    fn aero1_at(gsd: f64) -> Self {
        let (w, h, rgb) = load("aero1.jpg");
        Self {
            w: w as usize,
            h: h as usize,
            rgb,
            gsd,
            frame: LocalFrame::new(ORIGIN.0, ORIGIN.1),
        }
    }

    /// Fills the texture between east `e0` and `e1` metres with one grey.
    fn flatten_east(&mut self, e0: f64, e1: f64) {
        let c = (self.w as f64 - 1.0) / 2.0;
        for y in 0..self.h {
            for x in 0..self.w {
                let e = (x as f64 - c) * self.gsd;
                if e >= e0 && e <= e1 {
                    self.rgb[(y * self.w + x) * 3..][..3].copy_from_slice(&[128, 128, 128]);
                }
            }
        }
    }

    /// What a camera at the true pose sees (same flat-ground model as the
    /// mosaic, inverse mapping, bilinear).
    fn render(&self, pose: &KeyframePose, cam: &KeyframeCamera) -> Vec<u8> {
        let ne = self.frame.to_ne(pose.lat_deg, pose.lon_deg);
        let g = image_to_ground(pose, cam, KW, KH, ne).unwrap();
        let (cx, cy) = ((self.w as f64 - 1.0) / 2.0, (self.h as f64 - 1.0) / 2.0);
        let mut out = Vec::with_capacity((KW * KH * 3) as usize);
        for v in 0..KH {
            for u in 0..KW {
                let [n, e] = apply(&g, [f64::from(u), f64::from(v)]).unwrap();
                let (tx, ty) = (cx + e / self.gsd, cy - n / self.gsd);
                let px = bilinear::<3>(&self.rgb, self.w, self.h, tx, ty)
                    .unwrap_or_else(|| panic!("view leaves the texture at ({tx:.0}, {ty:.0})"));
                out.extend(px.map(|c| c.round() as u8));
            }
        }
        out
    }
}

fn camera() -> KeyframeCamera {
    KeyframeCamera {
        fx: 300.0,
        fy: 300.0,
        cx: 160.0,
        cy: 120.0,
        pitch_deg: -90.0,
        ..KeyframeCamera::default()
    }
}

fn pose_at(north: f64, east: f64, alt: f64, roll: f64, pitch: f64, yaw: f64) -> KeyframePose {
    let (lat_deg, lon_deg) = offset(ORIGIN.0, ORIGIN.1, north, east);
    KeyframePose {
        lat_deg,
        lon_deg,
        alt_m: alt,
        roll_deg: roll,
        pitch_deg: pitch,
        yaw_deg: yaw,
    }
}

fn keyframe(seq: u64, rgb: Vec<u8>, pose: KeyframePose) -> Keyframe {
    Keyframe {
        vehicle: "v1".into(),
        seq,
        t_s: seq as f64,
        width: KW,
        height: KH,
        rgb,
        pose,
        camera: camera(),
    }
}

/// A row of six keyframes eastwards at 40 m (footprint 43 m × 32 m, 60 %
/// overlap), slightly tilted; the reported poses carry a 3 m GPS error and
/// a 2° yaw error, different per keyframe. Returns (true, reported) poses.
fn survey() -> Vec<(KeyframePose, KeyframePose)> {
    (0..6)
        .map(|k| {
            let kf = k as f64;
            let (n, e) = (1.5 * (kf * 1.3).sin(), -42.5 + 17.0 * kf);
            let (roll, pitch, yaw) = (
                1.5 * (kf * 0.9).cos(),
                1.0 * (kf * 1.7).sin(),
                3.0 * (kf * 0.7).sin(),
            );
            let truth = pose_at(n, e, 40.0, roll, pitch, yaw);
            let a = (67.0 * kf + 20.0).to_radians();
            let yaw_err = if k % 2 == 0 { 2.0 } else { -2.0 };
            let rep = pose_at(
                n + 3.0 * a.cos(),
                e + 3.0 * a.sin(),
                40.0,
                roll,
                pitch,
                yaw + yaw_err,
            );
            (truth, rep)
        })
        .collect()
}

/// Keyframe corners and centre in canvas px where `pose` puts them.
fn placed_by(m: &Mosaic, pose: &KeyframePose) -> [[f64; 2]; 5] {
    let kf = keyframe(0, Vec::new(), *pose);
    let h = m.pose_homography(&kf).unwrap();
    let c = corners(KW, KH);
    [
        c[0],
        c[1],
        c[2],
        c[3],
        [f64::from(KW) / 2.0, f64::from(KH) / 2.0],
    ]
    .map(|p| apply(&h, p).unwrap())
}

/// Corners and centre in canvas px of a registration.
fn placed(m: &Mosaic, r: &Registration) -> [[f64; 2]; 5] {
    let c = r.corners_deg;
    [c[0], c[1], c[2], c[3], r.centre_deg].map(|p| {
        let (x, y) = m.pixel_of_lat_lon(p[0], p[1]);
        [x, y]
    })
}

fn max_dist(a: &[[f64; 2]; 5], b: &[[f64; 2]; 5]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max)
}

fn survey_mosaic(ground: &Ground) -> (Mosaic, Vec<(KeyframePose, KeyframePose)>, Vec<f64>) {
    let mut m = Mosaic::new(MosaicParams::default());
    let poses = survey();
    let mut ms = Vec::new();
    for (k, (truth, rep)) in poses.iter().enumerate() {
        let kf = keyframe(k as u64, ground.render(truth, &camera()), *rep);
        let t = Instant::now();
        m.add(&kf);
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    (m, poses, ms)
}

#[test]
fn survey_registers_by_homography_and_beats_the_noisy_pose() {
    let ground = Ground::aero1();
    let (m, poses, ms) = survey_mosaic(&ground);
    let regs = m.registrations();
    // The mosaic is anchored on the first keyframe's (noisy) pose: compare
    // everything after mapping the truth through that anchor.
    let t0 = placed_by(&m, &poses[0].0);
    let p0 = placed(&m, &regs[0]);
    let pairs: Vec<Match> = t0
        .iter()
        .zip(&p0)
        .map(|(s, d)| Match { src: *s, dst: *d })
        .collect();
    let anchor: H3 = fit_homography(&pairs, &[0, 1, 2, 3, 4]).unwrap();
    assert_eq!(regs[0].method, Method::Pose);
    assert!(regs[0]
        .rejected
        .as_deref()
        .unwrap()
        .contains("first keyframe"));
    let (mut worst_img, mut sum_pose, mut first_err) = (0.0f64, 0.0, 0.0);
    for (k, (r, (truth, rep))) in regs.iter().zip(&poses).enumerate().skip(1) {
        let want = placed_by(&m, truth).map(|p| apply(&anchor, p).unwrap());
        let err = max_dist(&placed(&m, r), &want);
        let pose_err = max_dist(&placed_by(&m, rep), &want);
        eprintln!(
            "survey kf {k}: {:?} matches {} inliers {} rms {:.2} px | error {err:.2} px, pose-only {pose_err:.1} px | {:.0} ms | {:?}",
            r.method, r.matches, r.inliers, r.residual_px, ms[k], r.rejected
        );
        assert!(
            matches!(r.method, Method::Homography | Method::Affine),
            "kf {k}: {r:?}"
        );
        assert!(r.inliers >= 40, "kf {k}: {r:?}");
        worst_img = worst_img.max(err);
        if k == 1 {
            first_err = err;
        }
        sum_pose += pose_err;
    }
    let mean_pose = sum_pose / (regs.len() - 1) as f64;
    eprintln!(
        "survey: gsd {:.3} m/px, canvas {:?}; worst image-registration error {worst_img:.2} px, mean pose-only error {mean_pose:.1} px; add() {:.0}..{:.0} ms",
        m.gsd_m(),
        m.size(),
        ms.iter().copied().fold(f64::INFINITY, f64::min),
        ms.iter().copied().fold(0.0, f64::max)
    );
    // Along the row each homography's extrapolation over the part outside
    // the overlap adds a little (measured worst corner/centre error 0.8,
    // 1.3, 1.9, 2.3, 2.5 px at 0.133 m/px), far under the noisy pose's
    // (29..46 px).
    assert!(
        first_err <= 1.5,
        "first registration error {first_err:.2} px"
    );
    assert!(worst_img <= 3.0, "registration error {worst_img:.2} px");
    assert!(mean_pose >= 10.0, "pose-only error only {mean_pose:.1} px");
    assert!(mean_pose > 5.0 * worst_img);
}

#[test]
fn world_file_and_png_match_the_canvas() {
    let ground = Ground::aero1();
    let (m, _, _) = survey_mosaic(&ground);
    let wf = m.world_file();
    let v: Vec<f64> = wf.lines().map(|l| l.parse().unwrap()).collect();
    assert_eq!(v.len(), 6);
    let (dlat, dlon) = m.frame().unwrap().deg_per_m();
    let g = m.gsd_m();
    assert!((v[0] - g * dlon).abs() < 1e-15 && v[1] == 0.0 && v[2] == 0.0);
    assert!((v[3] + g * dlat).abs() < 1e-15);
    let (lat, lon) = m.lat_lon_of_pixel(0.0, 0.0);
    assert!((v[4] - lon).abs() < 1e-12 && (v[5] - lat).abs() < 1e-12);
    // The world file's affine agrees with lat_lon_of_pixel across the canvas.
    let (w, h) = m.size();
    let (x, y) = (f64::from(w) - 1.0, f64::from(h) - 1.0);
    let (lat1, lon1) = m.lat_lon_of_pixel(x, y);
    assert!((v[4] + x * v[0] - lon1).abs() < 1e-9 && (v[5] + y * v[3] - lat1).abs() < 1e-9);
    let dir = tempfile::tempdir().unwrap();
    m.write(dir.path()).unwrap();
    let png = image::open(dir.path().join("mosaic.png")).unwrap();
    assert_eq!((png.width(), png.height()), (w, h));
    assert!(png.color().has_alpha());
    assert_eq!(
        std::fs::read_to_string(dir.path().join("mosaic.pgw")).unwrap(),
        wf
    );
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
}

#[test]
fn same_keyframes_give_identical_png_bytes() {
    let ground = Ground::aero1();
    let a = survey_mosaic(&ground).0.png_bytes().unwrap();
    let b = survey_mosaic(&ground).0.png_bytes().unwrap();
    assert!(a == b, "mosaic bytes differ between runs");
}

/// Time of one 320×240 keyframe added to a ~1200×900 px mosaic.
#[test]
fn a_keyframe_registers_on_a_large_mosaic() {
    let ground = Ground::aero1_at(0.5);
    let mut m = Mosaic::new(MosaicParams::default());
    for (k, (n, e)) in [(80.0, -115.0), (-80.0, 115.0), (-70.0, 80.0)]
        .iter()
        .enumerate()
    {
        let pose = pose_at(*n, *e, 80.0, 0.0, 0.0, 0.0);
        let kf = keyframe(k as u64, ground.render(&pose, &camera()), pose);
        let t = Instant::now();
        let r = m.add(&kf);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        eprintln!(
            "large mosaic kf {k}: {:?} {} inliers, canvas {:?}, {ms:.0} ms",
            r.method,
            r.inliers,
            m.size()
        );
        // The time is printed, not asserted: this machine is shared and
        // the aarch64 tests run under qemu (README "Swarm" has figures).
        if k == 2 {
            assert_eq!(r.method, Method::Homography, "{r:?}");
        }
    }
}
