//! Calibration core: pairwise homography / affine estimation and rejection.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use halo::stitch::calib::pair::apply;
use halo::stitch::calib::*;

/// Deterministic pseudo-random numbers in [0, 1).
fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

fn matches(h: &[[f64; 3]; 3], n: usize, outliers: usize, noise: f64, seed: u64) -> Vec<Match> {
    let mut s = seed;
    (0..n)
        .map(|i| {
            let src = [80.0 + 480.0 * lcg(&mut s), 40.0 + 400.0 * lcg(&mut s)];
            let mut dst = apply(h, src).unwrap();
            dst[0] += noise * (lcg(&mut s) - 0.5);
            dst[1] += noise * (lcg(&mut s) - 0.5);
            if i < outliers {
                dst = [640.0 * lcg(&mut s), 480.0 * lcg(&mut s)];
            }
            Match { src, dst }
        })
        .collect()
}

const MILD: [[f64; 3]; 3] = [
    [0.98, 0.03, -410.0],
    [-0.02, 1.01, 6.0],
    [0.0004, -0.0002, 1.0],
];

#[test]
fn recovers_a_homography_despite_outliers() {
    let m = matches(&MILD, 200, 60, 0.5, 7);
    let model = estimate_pair(&m, [320.0, 240.0], &RansacParams::default()).unwrap();
    assert_eq!(model.kind, ModelKind::Homography);
    assert!(
        model.inliers.len() >= 135 && model.inliers.iter().all(|&i| i >= 55),
        "{}",
        model.inliers.len()
    );
    assert!(model.rms_px < 0.5, "{}", model.rms_px);
    for p in [[100.0, 60.0], [500.0, 400.0], [320.0, 240.0]] {
        let (a, b) = (apply(&model.h, p).unwrap(), apply(&MILD, p).unwrap());
        assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 0.5);
    }
}

#[test]
fn validity_test_follows_the_issue() {
    assert!(check_validity(&MILD).is_ok());
    let mirrored = [[-1.0, 0.0, 640.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    assert!(matches!(
        check_validity(&mirrored),
        Err(Invalid::Mirrored(_))
    ));
    let persp = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0016, 0.0016, 1.0]];
    // P = √(2)·0.0016 ≈ 0.00226 > 0.002.
    assert!(
        matches!(check_validity(&persp), Err(Invalid::StrongPerspective(p)) if (p - 0.002263).abs() < 1e-5)
    );
    // Scaling H does not change the verdict (the test normalises h33 = 1).
    let scaled = MILD.map(|r| r.map(|v| v * -3.0));
    assert!(check_validity(&scaled).is_ok());
}

#[test]
fn weighted_error_grows_with_distance_from_the_overlap_centre() {
    let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let m = [
        Match {
            src: [10.0, 0.0],
            dst: [11.0, 0.0],
        },
        Match {
            src: [0.0, 0.0],
            dst: [1.0, 0.0],
        },
    ];
    let e = weighted_errors(&id, &m, [0.0, 0.0]);
    // r_max = 10: the far match counts double, the central one once.
    assert!(
        (e[0] - 2.0).abs() < 1e-12 && (e[1] - 1.0).abs() < 1e-12,
        "{e:?}"
    );
}

#[test]
fn mirrored_pair_is_rejected_and_reported() {
    let mirrored = [[-1.0, 0.0, 700.0], [0.0, 1.0, 3.0], [0.0, 0.0, 1.0]];
    let m = matches(&mirrored, 100, 0, 0.3, 11);
    let err = estimate_pair(&m, [320.0, 240.0], &RansacParams::default()).unwrap_err();
    assert!(matches!(err.homography, Invalid::Mirrored(_)), "{err}");
    assert!(matches!(err.affine, Invalid::Mirrored(_)), "{err}");
    assert!(err.to_string().contains("mirrored"));
}

#[test]
fn strong_perspective_pair_is_rejected() {
    let strong = [[1.0, 0.1, -300.0], [0.05, 1.2, 0.0], [0.004, 0.003, 1.0]];
    let m = matches(&strong, 150, 0, 0.3, 13);
    let err = estimate_pair(&m, [320.0, 240.0], &RansacParams::default()).unwrap_err();
    assert!(
        matches!(err.homography, Invalid::StrongPerspective(_)),
        "{err}"
    );
    assert!(matches!(err.affine, Invalid::TooFewInliers { .. }), "{err}");
}

#[test]
fn too_few_matches_are_rejected() {
    let m = matches(&MILD, 7, 0, 0.0, 3);
    let err = estimate_pair(&m, [320.0, 240.0], &RansacParams::default()).unwrap_err();
    assert!(
        matches!(err.homography, Invalid::TooFewMatches(7, 12)),
        "{err}"
    );
}

#[test]
fn random_matches_are_rejected() {
    let mut s = 99;
    let m: Vec<Match> = (0..100)
        .map(|_| Match {
            src: [640.0 * lcg(&mut s), 480.0 * lcg(&mut s)],
            dst: [640.0 * lcg(&mut s), 480.0 * lcg(&mut s)],
        })
        .collect();
    assert!(estimate_pair(&m, [320.0, 240.0], &RansacParams::default()).is_err());
}

#[test]
fn affine_fit_is_exact_on_affine_data() {
    let aff = [[0.9, 0.1, 5.0], [-0.05, 1.1, -7.0], [0.0, 0.0, 1.0]];
    let m = matches(&aff, 20, 0, 0.0, 5);
    let idx: Vec<usize> = (0..20).collect();
    let h = fit_affine(&m, &idx).unwrap();
    for r in 0..2 {
        for c in 0..3 {
            assert!((h[r][c] - aff[r][c]).abs() < 1e-9);
        }
    }
    let hh = fit_homography(&m, &idx).unwrap();
    assert!(hh[2][0].abs() < 1e-9 && hh[2][1].abs() < 1e-9);
}
