//! Fallbacks and refusals: low texture, corrupted candidates, the real
//! aerial pair, the horizon and the canvas cap.

use super::*;

#[test]
fn low_texture_keyframe_falls_back_to_its_reported_pose() {
    let mut ground = Ground::aero1();
    ground.flatten_east(-30.0, 80.0);
    let mut m = Mosaic::new(MosaicParams::default());
    let first = pose_at(0.0, -20.0, 40.0, 0.0, 0.0, 0.0);
    m.add(&keyframe(0, ground.render(&first, &camera()), first));
    let truth = pose_at(0.0, 10.0, 40.0, 0.0, 0.0, 0.0);
    let rep = pose_at(2.0, 12.0, 40.0, 0.0, 0.0, 1.5);
    let r = m.add(&keyframe(1, ground.render(&truth, &camera()), rep));
    eprintln!("low texture: {r:?}");
    assert_eq!(r.method, Method::Pose);
    let why = r.rejected.as_deref().unwrap();
    assert!(
        why.contains("homography") && why.contains("affine"),
        "{why}"
    );
    // Placed exactly where the reported pose puts it, and painted there.
    let err = max_dist(&placed(&m, &r), &placed_by(&m, &rep));
    assert!(err < 1e-6, "{err}");
    let [x, y] = placed(&m, &r)[4];
    let (w, _) = m.size();
    let i = ((y.round() as usize) * w as usize + x.round() as usize) * 4;
    assert_eq!(m.rgba()[i + 3], 255);
    assert!((i32::from(m.rgba()[i]) - 128).abs() <= 2);
}

/// The first two survey keyframes, with a given candidate for the second.
fn second_with(candidate: impl Fn(&H3) -> H3) -> Registration {
    let ground = Ground::aero1();
    let poses = survey();
    let mut m = Mosaic::new(MosaicParams::default());
    m.add(&keyframe(
        0,
        ground.render(&poses[0].0, &camera()),
        poses[0].1,
    ));
    let kf = keyframe(1, ground.render(&poses[1].0, &camera()), poses[1].1);
    let h = candidate(&m.pose_homography(&kf).unwrap());
    m.add_with_candidate(&kf, Some(h))
}

#[test]
fn corrupted_homography_is_refused_by_the_dp_test_and_affine_takes_over() {
    let r = second_with(|h| {
        let mut h = *h;
        h[2][0] = 0.01;
        h
    });
    eprintln!("perspective candidate: {r:?}");
    assert_eq!(r.method, Method::Affine);
    let why = r.rejected.as_deref().unwrap();
    assert!(
        why.contains("strong perspective (P = 0.01000 > 0.002)"),
        "{why}"
    );
    assert!(r.inliers >= 20);

    // Mirrored: image x flipped about the centre.
    let r = second_with(|h| {
        let flip = [[-1.0, 0.0, f64::from(KW)], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        super::ground::mul(h, &flip)
    });
    eprintln!("mirrored candidate: {r:?}");
    assert_eq!(r.method, Method::Affine);
    assert!(
        r.rejected.as_deref().unwrap().contains("mirrored (D = "),
        "{r:?}"
    );
}

#[test]
fn choose_model_falls_back_to_the_pose_when_nothing_else_holds() {
    // Pure decision path: no matches at all, a mirrored candidate.
    let h_pose = [[1.0, 0.0, 50.0], [0.0, 1.0, 20.0], [0.0, 0.0, 1.0]];
    let guard = PoseGuard {
        h_pose,
        width: KW,
        height: KH,
        max_shift_px: 100.0,
    };
    let mirrored = [[-1.0, 0.0, 400.0], [0.0, 1.0, 20.0], [0.0, 0.0, 1.0]];
    let c = choose_model(
        &[],
        [160.0, 120.0],
        &RansacParams::default(),
        &guard,
        Some(mirrored),
    );
    assert_eq!(c.method, Method::Pose);
    assert_eq!(c.h, h_pose);
    let why = c.rejected.unwrap();
    assert!(
        why.contains("homography: mirrored (D = -1.0000 <= 0)")
            && why.contains("affine fallback: only 0 matches"),
        "{why}"
    );
    // A valid candidate far from the pose is refused by the guard.
    let far = [[1.0, 0.0, 500.0], [0.0, 1.0, 20.0], [0.0, 0.0, 1.0]];
    let c = choose_model(
        &[],
        [160.0, 120.0],
        &RansacParams::default(),
        &guard,
        Some(far),
    );
    assert_eq!(c.method, Method::Pose);
    assert!(c.rejected.unwrap().contains("from the pose prediction"));
}

fn downscaled(name: &str) -> Vec<u8> {
    let (w, h, rgb) = load(name);
    let img = image::RgbImage::from_raw(w, h, rgb).unwrap();
    image::imageops::resize(&img, KW, KH, image::imageops::FilterType::Triangle).into_raw()
}

/// The real opencv-doc pair: aero3 is a strongly oblique view (horizon
/// visible) turned far from aero1. The matcher does not register it (at
/// 320..640 px, upright or dominant descriptors, and pre-warped by 12
/// rotations x 0.5..2 scales it found at most 23 mutual ratio-test matches,
/// at most 4 agreeing on a model), so what must hold is that real imagery
/// it cannot register is refused with the reason, not placed by a wrong
/// model: the pose places it.
#[test]
fn real_oblique_pair_is_refused_not_misregistered() {
    let mut m = Mosaic::new(MosaicParams::default());
    let pose = pose_at(0.0, 0.0, 100.0, 0.0, 0.0, 0.0);
    let r0 = m.add(&keyframe(0, downscaled("aero1.jpg"), pose));
    assert_eq!(r0.method, Method::Pose);
    let t = Instant::now();
    let r = m.add(&keyframe(1, downscaled("aero3.jpg"), pose));
    eprintln!(
        "aero3 on aero1: {r:?} in {:.0} ms",
        t.elapsed().as_secs_f64() * 1e3
    );
    assert_eq!(r.method, Method::Pose, "{r:?}");
    let why = r.rejected.clone().unwrap_or_default();
    assert!(
        why.contains("homography") && why.contains("affine"),
        "{r:?}"
    );
}

#[test]
fn above_horizon_and_canvas_cap_are_refused_with_reasons() {
    let mut m = Mosaic::new(MosaicParams {
        max_size_px: 500,
        ..MosaicParams::default()
    });
    let level = KeyframeCamera {
        pitch_deg: 0.0,
        ..camera()
    };
    let mut kf = keyframe(
        0,
        vec![100; (KW * KH * 3) as usize],
        pose_at(0.0, 0.0, 40.0, 0.0, 0.0, 0.0),
    );
    kf.camera = level;
    let r = m.add(&kf);
    assert_eq!(r.method, Method::Pose);
    assert!(r.rejected.unwrap().contains("horizon"));
    assert_eq!(m.size(), (0, 0));
    kf.camera = camera();
    assert!(m.add(&kf).rejected.unwrap().contains("first keyframe"));
    // 200 m east at ~0.13 m/px is far past a 500 px canvas.
    kf.pose = pose_at(0.0, 200.0, 40.0, 0.0, 0.0, 0.0);
    let r = m.add(&kf);
    assert!(
        r.rejected.unwrap().contains("not painted"),
        "{:?}",
        m.registrations()
    );
    assert!(m.size().0 <= 500);
}
