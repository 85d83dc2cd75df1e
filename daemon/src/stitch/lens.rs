//! Lens distortion in normalised camera coordinates (OpenCV conventions):
//! radial-tangential for pinhole lenses, equidistant for fisheye lenses.
//! Forward maps are closed form; inverses use Newton iteration.

use halo_config::Lens;

/// Newton iterations are cheap; this bound only guards non-convergence.
const MAX_ITERS: usize = 30;
const TOL: f64 = 1e-12;

/// Pinhole: ideal normalised point (x, y) = (X/Z, Y/Z) → distorted point.
pub(crate) fn distort_pinhole(lens: &Lens, x: f64, y: f64) -> [f64; 2] {
    let Lens::Pinhole { k1, k2, p1, p2, k3 } = *lens else {
        return [x, y];
    };
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    [
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    ]
}

/// Jacobian of [`distort_pinhole`] as [[dxd/dx, dxd/dy], [dyd/dx, dyd/dy]].
fn pinhole_jacobian(lens: &Lens, x: f64, y: f64) -> [[f64; 2]; 2] {
    let Lens::Pinhole { k1, k2, p1, p2, k3 } = *lens else {
        return [[1.0, 0.0], [0.0, 1.0]];
    };
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    let d_radial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
    [
        [
            radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x,
            2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y,
        ],
        [
            2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y,
            radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x,
        ],
    ]
}

/// Pinhole inverse: distorted normalised point → ideal point, by 2-D Newton
/// iteration started at the distorted point.
pub(crate) fn undistort_pinhole(lens: &Lens, xd: f64, yd: f64) -> Option<[f64; 2]> {
    let (mut x, mut y) = (xd, yd);
    for _ in 0..MAX_ITERS {
        let [fx, fy] = distort_pinhole(lens, x, y);
        let (ex, ey) = (fx - xd, fy - yd);
        if ex.abs() < TOL && ey.abs() < TOL {
            return Some([x, y]);
        }
        let j = pinhole_jacobian(lens, x, y);
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if det.abs() < 1e-15 || !det.is_finite() {
            return None;
        }
        x -= (j[1][1] * ex - j[0][1] * ey) / det;
        y -= (j[0][0] * ey - j[1][0] * ex) / det;
    }
    let [fx, fy] = distort_pinhole(lens, x, y);
    ((fx - xd).hypot(fy - yd) < 1e-9).then_some([x, y])
}

/// Largest ideal radius r = tan(angle) for which the radial polynomial still
/// grows with r; past it the lens model folds back and is meaningless.
pub(crate) fn pinhole_max_radius(lens: &Lens) -> f64 {
    let Lens::Pinhole { k1, k2, k3, .. } = *lens else {
        return f64::INFINITY;
    };
    // tan(87°) ≈ 19: nothing useful is imaged beyond that by a pinhole lens.
    const CAP: f64 = 19.0;
    let steps = 19_000;
    for i in 1..=steps {
        let r = CAP * i as f64 / steps as f64;
        let r2 = r * r;
        let slope = 1.0 + r2 * (3.0 * k1 + r2 * (5.0 * k2 + 7.0 * k3 * r2));
        if slope <= 0.05 {
            return r * 0.98;
        }
    }
    CAP
}

/// Equidistant: θ (angle from the optical axis) → distorted radius θd.
pub(crate) fn fisheye_theta_d(lens: &Lens, theta: f64) -> f64 {
    let Lens::Fisheye { k1, k2, k3, k4 } = *lens else {
        return theta;
    };
    let t2 = theta * theta;
    theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
}

fn fisheye_slope(lens: &Lens, theta: f64) -> f64 {
    let Lens::Fisheye { k1, k2, k3, k4 } = *lens else {
        return 1.0;
    };
    let t2 = theta * theta;
    1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + 9.0 * k4 * t2)))
}

/// Largest θ for which θd(θ) is still increasing, capped just below π.
pub(crate) fn fisheye_max_theta(lens: &Lens) -> f64 {
    let cap = std::f64::consts::PI * 0.999;
    let steps = 10_000;
    for i in 1..=steps {
        let t = cap * i as f64 / steps as f64;
        if fisheye_slope(lens, t) <= 0.05 {
            return t * 0.98;
        }
    }
    cap
}

/// Equidistant inverse: θd → θ by Newton iteration.
pub(crate) fn fisheye_theta(lens: &Lens, theta_d: f64, max_theta: f64) -> Option<f64> {
    let mut t = theta_d.min(max_theta);
    for _ in 0..MAX_ITERS {
        let e = fisheye_theta_d(lens, t) - theta_d;
        if e.abs() < TOL {
            break;
        }
        let s = fisheye_slope(lens, t);
        if s <= 0.0 || !s.is_finite() {
            return None;
        }
        t -= e / s;
        t = t.clamp(0.0, max_theta * 1.05);
    }
    let ok = (fisheye_theta_d(lens, t) - theta_d).abs() < 1e-9 && t <= max_theta;
    ok.then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    const PIN: Lens = Lens::Pinhole {
        k1: -0.28,
        k2: 0.07,
        p1: 0.001,
        p2: -0.0015,
        k3: 0.0,
    };
    const FISH: Lens = Lens::Fisheye {
        k1: 0.05,
        k2: -0.01,
        k3: 0.002,
        k4: -0.0005,
    };

    #[test]
    fn pinhole_round_trip() {
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.8, 0.5), (0.9, 0.7)] {
            let [xd, yd] = distort_pinhole(&PIN, x, y);
            let [ux, uy] = undistort_pinhole(&PIN, xd, yd).unwrap();
            assert!((ux - x).abs() < 1e-9 && (uy - y).abs() < 1e-9, "{x},{y}");
        }
    }

    #[test]
    fn pinhole_jacobian_matches_finite_difference() {
        let (x, y, h) = (0.4, -0.3, 1e-6);
        let j = pinhole_jacobian(&PIN, x, y);
        let a = distort_pinhole(&PIN, x + h, y);
        let b = distort_pinhole(&PIN, x - h, y);
        let c = distort_pinhole(&PIN, x, y + h);
        let d = distort_pinhole(&PIN, x, y - h);
        assert!((j[0][0] - (a[0] - b[0]) / (2.0 * h)).abs() < 1e-6);
        assert!((j[1][0] - (a[1] - b[1]) / (2.0 * h)).abs() < 1e-6);
        assert!((j[0][1] - (c[0] - d[0]) / (2.0 * h)).abs() < 1e-6);
        assert!((j[1][1] - (c[1] - d[1]) / (2.0 * h)).abs() < 1e-6);
    }

    #[test]
    fn barrel_lens_has_finite_valid_radius() {
        let folding = Lens::Pinhole {
            k1: -0.3,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        // slope 1 − 0.9 r² reaches the 0.05 floor at r ≈ 1.027.
        let r = pinhole_max_radius(&folding);
        assert!(r > 0.98 && r < 1.03, "{r}");
        let none = Lens::Pinhole {
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        };
        assert_eq!(pinhole_max_radius(&none), 19.0);
    }

    #[test]
    fn fisheye_round_trip() {
        let max = fisheye_max_theta(&FISH);
        for &t in &[0.0, 0.2, 0.9, 1.5, 1.9] {
            let td = fisheye_theta_d(&FISH, t);
            let back = fisheye_theta(&FISH, td, max).unwrap();
            assert!((back - t).abs() < 1e-9, "{t} -> {back}");
        }
    }
}
