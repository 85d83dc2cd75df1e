//! Blend weights for overlapping cameras.
//!
//! Two cameras whose overlap in a panorama row is the column interval
//! [d1, d2] are fused with the arc function: with r = (d2 − d1)/2,
//! q1 = (r + √(r² − (d − d1)²)) / 2r on [d1, d1 + r] and
//! q1 = (r − √(r² − (d − d1 − 2r)²)) / 2r on [d1 + r, d2] (the sign of the
//! second branch corrected from the printed formula), q2 = 1 − q1. q1 falls
//! from 1 at d1 through ½ at the centre to 0 at d2, flat at both ends so the
//! transition into the single-camera regions has no kink.

/// Arc-function weight of camera 1 (the one covering the left side) at `d`.
pub fn arc_weight(d: f64, d1: f64, d2: f64) -> f64 {
    let r = (d2 - d1) / 2.0;
    if r <= 0.0 || !r.is_finite() {
        return 0.5;
    }
    let t = (d - d1).clamp(0.0, 2.0 * r);
    if t <= r {
        (r + (r * r - t * t).max(0.0).sqrt()) / (2.0 * r)
    } else {
        let u = t - 2.0 * r;
        (r - (r * r - u * u).max(0.0).sqrt()) / (2.0 * r)
    }
}

/// Feathering weight where the arc function does not apply (three or more
/// cameras, or an overlap with no clear left/right order): the distance of the
/// source pixel from the nearest image border, so weights fade to the edges.
pub fn edge_weight(px: [f64; 2], width: u32, height: u32) -> f64 {
    let dx = px[0].min(f64::from(width - 1) - px[0]);
    let dy = px[1].min(f64::from(height - 1) - px[1]);
    dx.min(dy).max(0.0) + 1e-3
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arc_endpoints_and_centre() {
        assert!((arc_weight(10.0, 10.0, 30.0) - 1.0).abs() < 1e-12);
        assert!((arc_weight(20.0, 10.0, 30.0) - 0.5).abs() < 1e-12);
        assert!(arc_weight(30.0, 10.0, 30.0).abs() < 1e-12);
        // Outside the overlap the weight saturates.
        assert_eq!(arc_weight(5.0, 10.0, 30.0), 1.0);
        assert_eq!(arc_weight(35.0, 10.0, 30.0), 0.0);
    }

    #[test]
    fn arc_is_monotone_and_antisymmetric() {
        let mut prev = 1.0 + 1e-12;
        for i in 0..=200 {
            let d = 10.0 + 20.0 * f64::from(i) / 200.0;
            let q = arc_weight(d, 10.0, 30.0);
            assert!(q <= prev + 1e-12, "not monotone at {d}");
            prev = q;
            // q1(d1 + x) + q1(d2 − x) = 1: the two cameras' weights mirror.
            let mirror = arc_weight(40.0 - d, 10.0, 30.0);
            assert!((q + mirror - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn arc_matches_formula_in_second_branch() {
        let (d1, d2) = (0.0f64, 8.0f64);
        let r = 4.0f64;
        let d = 6.0f64;
        let want = (r - (r * r - (d - d1 - 2.0 * r) * (d - d1 - 2.0 * r)).sqrt()) / (2.0 * r);
        assert!((arc_weight(d, d1, d2) - want).abs() < 1e-12);
        assert!(want < 0.5);
    }

    #[test]
    fn edge_weight_fades_to_border() {
        assert!(edge_weight([0.0, 50.0], 100, 100) < 0.01);
        assert!(edge_weight([49.5, 49.5], 100, 100) > 49.0);
    }
}
