//! Camera model: round trips, known points and the sign of every angle.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use halo::stitch::{az_el_from_direction, direction_from_az_el, CameraModel};
use halo_config::{Extrinsics, Intrinsics, Lens};

const NO_DIST: Lens = Lens::Pinhole {
    k1: 0.0,
    k2: 0.0,
    p1: 0.0,
    p2: 0.0,
    k3: 0.0,
};

fn cam(yaw: f64, pitch: f64, roll: f64, lens: Lens) -> CameraModel {
    let intr = Intrinsics {
        fx: 268.5,
        fy: 270.0,
        cx: 321.0,
        cy: 239.0,
        lens,
    };
    let ext = Extrinsics {
        yaw_deg: yaw,
        pitch_deg: pitch,
        roll_deg: roll,
        position_m: [0.0; 3],
    };
    CameraModel::from_parts(640, 480, &intr, &ext).unwrap()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

fn az_el_at(m: &CameraModel, px: [f64; 2]) -> (f64, f64) {
    az_el_from_direction(m.unproject_dir(px).unwrap())
}

#[test]
fn yaw_90_sees_bearing_90_at_principal_point() {
    let m = cam(90.0, 0.0, 0.0, NO_DIST);
    let (az, el) = az_el_at(&m, [321.0, 239.0]);
    assert!(close(az, 90.0, 1e-9) && close(el, 0.0, 1e-9), "{az} {el}");
    // Image right is clockwise (larger bearing); image up is positive elevation.
    assert!(az_el_at(&m, [500.0, 239.0]).0 > 90.0);
    assert!(az_el_at(&m, [321.0, 100.0]).1 > 0.0);
    let p = m.project_dir(direction_from_az_el(90.0, 0.0)).unwrap();
    assert!(close(p[0], 321.0, 1e-9) && close(p[1], 239.0, 1e-9));
}

#[test]
fn pitch_positive_looks_up() {
    let m = cam(30.0, 10.0, 0.0, NO_DIST);
    let (az, el) = az_el_at(&m, [321.0, 239.0]);
    assert!(close(az, 30.0, 1e-9) && close(el, 10.0, 1e-9), "{az} {el}");
    // The horizon straight ahead appears below the image centre.
    let p = m.project_dir(direction_from_az_el(30.0, 0.0)).unwrap();
    assert!(p[1] > 239.0 + 40.0, "{p:?}");
}

#[test]
fn roll_positive_is_clockwise_seen_from_behind() {
    // Rolled clockwise by 90°, the camera's right (image +x) points down...
    let m = cam(0.0, 0.0, 90.0, NO_DIST);
    let d = m.unproject_dir([521.0, 239.0]).unwrap();
    assert!(d[2] > 0.5, "image right should look down (FRD +z): {d:?}");
    // ...and the camera's up (image −y) points to the vehicle's right.
    let d = m.unproject_dir([321.0, 39.0]).unwrap();
    assert!(d[1] > 0.5, "image up should look right: {d:?}");
    // Small clockwise roll: a horizon point to the right moves up in the image.
    let m = cam(0.0, 0.0, 10.0, NO_DIST);
    let p = m.project_dir(direction_from_az_el(30.0, 0.0)).unwrap();
    assert!(p[1] < 239.0 - 10.0, "{p:?}");
}

#[test]
fn combined_rotation_keeps_optical_axis() {
    let m = cam(200.0, -15.0, 25.0, NO_DIST);
    let (az, el) = az_el_at(&m, [321.0, 239.0]);
    assert!(
        close(az, 200.0, 1e-9) && close(el, -15.0, 1e-9),
        "{az} {el}"
    );
    let r = m.camera_to_body();
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r.0[k][i] * r.0[k][j]).sum();
            assert!(close(dot, if i == j { 1.0 } else { 0.0 }, 1e-12));
        }
    }
}

fn round_trip(m: &CameraModel, step: usize, tol: f64) {
    let mut n = 0;
    for v in (0..480).step_by(step) {
        for u in (0..640).step_by(step) {
            let px = [u as f64 + 0.25, v as f64 + 0.75];
            let Some(d) = m.unproject_dir(px) else {
                continue;
            };
            let back = m.project_dir(d).unwrap();
            assert!(
                close(back[0], px[0], tol) && close(back[1], px[1], tol),
                "{px:?} -> {back:?}"
            );
            n += 1;
        }
    }
    assert!(
        n > 640 * 480 / (step * step) / 2,
        "too few invertible pixels: {n}"
    );
}

#[test]
fn pinhole_with_distortion_round_trips() {
    let lens = Lens::Pinhole {
        k1: -0.12,
        k2: 0.03,
        p1: 0.0008,
        p2: -0.0005,
        k3: -0.002,
    };
    round_trip(&cam(45.0, -5.0, 3.0, lens), 16, 1e-6);
    round_trip(&cam(0.0, 0.0, 0.0, NO_DIST), 32, 1e-9);
}

#[test]
fn distortion_moves_points_as_opencv_defines() {
    // Barrel (k1 < 0): a ray maps closer to the centre than without distortion.
    let lens = Lens::Pinhole {
        k1: -0.2,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
    };
    let d = direction_from_az_el(30.0, 0.0);
    let ideal = cam(0.0, 0.0, 0.0, NO_DIST).project_dir(d).unwrap();
    let barrel = cam(0.0, 0.0, 0.0, lens).project_dir(d).unwrap();
    let x = 30f64.to_radians().tan();
    let want = 321.0 + 268.5 * x * (1.0 - 0.2 * x * x);
    assert!(close(ideal[0], 321.0 + 268.5 * x, 1e-9));
    assert!(close(barrel[0], want, 1e-9), "{barrel:?} vs {want}");
}

#[test]
fn fisheye_round_trips_and_images_beyond_90_degrees() {
    let lens = Lens::Fisheye {
        k1: 0.02,
        k2: -0.004,
        k3: 0.0005,
        k4: -0.0001,
    };
    let intr = Intrinsics {
        fx: 180.0,
        fy: 180.0,
        cx: 320.0,
        cy: 320.0,
        lens,
    };
    let ext = Extrinsics {
        yaw_deg: 180.0,
        pitch_deg: 0.0,
        roll_deg: 0.0,
        position_m: [0.0; 3],
    };
    let m = CameraModel::from_parts(640, 640, &intr, &ext).unwrap();
    let mut n = 0;
    for v in (0..640).step_by(20) {
        for u in (0..640).step_by(20) {
            let px = [u as f64, v as f64];
            // The far corners lie outside the lens's valid field.
            let Some(d) = m.unproject_dir(px) else {
                continue;
            };
            let back = m.project_dir(d).unwrap();
            assert!(close(back[0], px[0], 1e-6) && close(back[1], px[1], 1e-6));
            n += 1;
        }
    }
    assert!(n > 32 * 32 * 3 / 4, "{n}");
    // A direction 95° off the optical axis (a 190° lens) is still imaged.
    let (az, el) = (180.0 + 95.0, 0.0);
    let p = m.project_dir(direction_from_az_el(az, el)).unwrap();
    assert!(m.in_image(p) && p[0] > 600.0, "{p:?}");
    let (a2, e2) = az_el_at(&m, p);
    assert!(close(a2, az, 1e-6) && close(e2, el, 1e-6));
    // Equidistant: θd = θ(1 + k1θ² + …), radius = fx·θd.
    let t = 95f64.to_radians();
    let td =
        t * (1.0 + 0.02 * t.powi(2) - 0.004 * t.powi(4) + 0.0005 * t.powi(6) - 0.0001 * t.powi(8));
    assert!(close(p[0], 320.0 + 180.0 * td, 1e-6));
}

#[test]
fn pinhole_rejects_points_behind() {
    let m = cam(0.0, 0.0, 0.0, NO_DIST);
    assert!(m.project_dir(direction_from_az_el(180.0, 0.0)).is_none());
    assert!(m.project_dir(direction_from_az_el(91.0, 0.0)).is_none());
    assert!(!m.in_image(m.project_dir(direction_from_az_el(80.0, 0.0)).unwrap()));
}

#[test]
fn project_point_uses_camera_position() {
    let intr = Intrinsics {
        fx: 300.0,
        fy: 300.0,
        cx: 320.0,
        cy: 240.0,
        lens: NO_DIST,
    };
    let ext = Extrinsics {
        yaw_deg: 0.0,
        pitch_deg: 0.0,
        roll_deg: 0.0,
        position_m: [0.1, 0.2, 0.0],
    };
    let m = CameraModel::from_parts(640, 480, &intr, &ext).unwrap();
    let p = m.project_point([2.1, 0.2, 0.0]).unwrap();
    assert!(close(p[0], 320.0, 1e-9) && close(p[1], 240.0, 1e-9));
    // 1 m ahead of the camera and 0.5 m to its right: u = cx + fx·0.5.
    let p = m.project_point([1.1, 0.7, 0.0]).unwrap();
    assert!(close(p[0], 470.0, 1e-9));
}

#[test]
fn rejects_bad_intrinsics() {
    let ext = Extrinsics {
        yaw_deg: 0.0,
        pitch_deg: 0.0,
        roll_deg: 0.0,
        position_m: [0.0; 3],
    };
    let bad = Intrinsics {
        fx: -1.0,
        fy: 1.0,
        cx: 0.0,
        cy: 0.0,
        lens: NO_DIST,
    };
    assert!(CameraModel::from_parts(64, 64, &bad, &ext).is_err());
    let ok = Intrinsics {
        fx: 1.0,
        fy: 1.0,
        cx: 0.0,
        cy: 0.0,
        lens: NO_DIST,
    };
    assert!(CameraModel::from_parts(1, 64, &ok, &ext).is_err());
    let nan = Extrinsics {
        yaw_deg: f64::NAN,
        ..ext
    };
    assert!(CameraModel::from_parts(64, 64, &ok, &nan).is_err());
}

#[test]
fn az_el_helpers_round_trip() {
    for &(az, el) in &[(0.0, 0.0), (359.5, -30.0), (90.0, 45.0), (181.0, -89.0)] {
        let (a, e) = az_el_from_direction(direction_from_az_el(az, el));
        assert!(close(a, az, 1e-9) && close(e, el, 1e-9));
    }
    // FRD: bearing 90 is +y (right), positive elevation is −z (up).
    assert!(close(direction_from_az_el(90.0, 0.0)[1], 1.0, 1e-12));
    assert!(direction_from_az_el(0.0, 30.0)[2] < 0.0);
}
