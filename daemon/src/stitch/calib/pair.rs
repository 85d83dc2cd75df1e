//! Pairwise model between two neighbouring cameras' overlap images:
//! RANSAC homography scored with the position-weighted error
//! η = (r_max + r_i)/r_max · ‖X' − HX‖ (r_i = distance of match i from the
//! overlap centre), the validity test D = h11·h22 − h12·h21 > 0 and
//! P = √(h31² + h32²) ≤ 0.002 (H in pixels, h33 = 1), an affine fallback,
//! and otherwise a rejection the caller reports (keeping the configured pose).

use super::linalg::Normal;

/// One feature match: pixel in the first camera → pixel in the second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    pub src: [f64; 2],
    pub dst: [f64; 2],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelKind {
    Homography,
    Affine,
}

/// An accepted pairwise model (row-major, h33 = 1).
#[derive(Debug, Clone, PartialEq)]
pub struct PairModel {
    pub kind: ModelKind,
    pub h: [[f64; 3]; 3],
    /// Indices of the inlier matches.
    pub inliers: Vec<usize>,
    /// RMS transfer error of the inliers, pixels.
    pub rms_px: f64,
}

/// Why a homography (or the pair as a whole) was not accepted.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Invalid {
    #[error("only {0} matches (at least {1} needed)")]
    TooFewMatches(usize, usize),
    #[error("only {inliers} of {matches} matches agree on a model")]
    TooFewInliers { inliers: usize, matches: usize },
    #[error("mirrored (D = {0:.4} <= 0)")]
    Mirrored(f64),
    #[error("strong perspective (P = {0:.5} > 0.002)")]
    StrongPerspective(f64),
    #[error("degenerate point configuration")]
    Degenerate,
}

/// Rejection of a pair: what the homography and the affine fallback said.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("homography: {homography}; affine fallback: {affine}")]
pub struct PairRejection {
    pub homography: Invalid,
    pub affine: Invalid,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacParams {
    pub iterations: usize,
    /// Inlier bound on the weighted error η, pixels.
    pub threshold_px: f64,
    pub min_matches: usize,
    /// Minimum inliers, as a fraction of the matches.
    pub min_inlier_ratio: f64,
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self {
            iterations: 500,
            threshold_px: 3.0,
            min_matches: 12,
            min_inlier_ratio: 0.3,
            seed: 0x5eed_1234,
        }
    }
}

/// Largest tolerated perspective term of a valid homography.
pub const MAX_PERSPECTIVE: f64 = 0.002;

pub fn apply(h: &[[f64; 3]; 3], p: [f64; 2]) -> Option<[f64; 2]> {
    let w = h[2][0] * p[0] + h[2][1] * p[1] + h[2][2];
    if w.abs() < 1e-12 {
        return None;
    }
    Some([
        (h[0][0] * p[0] + h[0][1] * p[1] + h[0][2]) / w,
        (h[1][0] * p[0] + h[1][1] * p[1] + h[1][2]) / w,
    ])
}

/// The validity test for a homography in pixel coordinates.
pub fn check_validity(h: &[[f64; 3]; 3]) -> Result<(), Invalid> {
    let s = h[2][2];
    if s.abs() < 1e-12 {
        return Err(Invalid::Degenerate);
    }
    let n = |r: usize, c: usize| h[r][c] / s;
    let d = n(0, 0) * n(1, 1) - n(0, 1) * n(1, 0);
    if d <= 0.0 {
        return Err(Invalid::Mirrored(d));
    }
    let p = n(2, 0).hypot(n(2, 1));
    if p > MAX_PERSPECTIVE {
        return Err(Invalid::StrongPerspective(p));
    }
    Ok(())
}

/// Least-squares homography (h33 = 1) through the given matches, with
/// Hartley normalisation for conditioning.
pub fn fit_homography(m: &[Match], idx: &[usize]) -> Option<[[f64; 3]; 3]> {
    if idx.len() < 4 {
        return None;
    }
    let (ts, td) = (
        normaliser(idx.iter().map(|&i| m[i].src)),
        normaliser(idx.iter().map(|&i| m[i].dst)),
    );
    let mut ne = Normal::new(8);
    for &i in idx {
        let ([x, y], [u, v]) = (norm(&ts, m[i].src), norm(&td, m[i].dst));
        ne.add(&[x, y, 1.0, 0.0, 0.0, 0.0, -x * u, -y * u], u, 1.0);
        ne.add(&[0.0, 0.0, 0.0, x, y, 1.0, -x * v, -y * v], v, 1.0);
    }
    let h = ne.solve()?;
    let hn = [[h[0], h[1], h[2]], [h[3], h[4], h[5]], [h[6], h[7], 1.0]];
    // Undo the normalisation: H = Td⁻¹ · Hn · Ts.
    let ts_m = [
        [ts[2], 0.0, -ts[2] * ts[0]],
        [0.0, ts[2], -ts[2] * ts[1]],
        [0.0, 0.0, 1.0],
    ];
    let td_inv = [
        [1.0 / td[2], 0.0, td[0]],
        [0.0, 1.0 / td[2], td[1]],
        [0.0, 0.0, 1.0],
    ];
    let full = mul(&td_inv, &mul(&hn, &ts_m));
    let s = full[2][2];
    (s.abs() > 1e-12).then(|| full.map(|r| r.map(|v| v / s)))
}

/// Least-squares affine model through the given matches.
pub fn fit_affine(m: &[Match], idx: &[usize]) -> Option<[[f64; 3]; 3]> {
    if idx.len() < 3 {
        return None;
    }
    let (mut nu, mut nv) = (Normal::new(3), Normal::new(3));
    for &i in idx {
        let [x, y] = m[i].src;
        nu.add(&[x, y, 1.0], m[i].dst[0], 1.0);
        nv.add(&[x, y, 1.0], m[i].dst[1], 1.0);
    }
    let (a, b) = (nu.solve()?, nv.solve()?);
    Some([[a[0], a[1], a[2]], [b[0], b[1], b[2]], [0.0, 0.0, 1.0]])
}

/// (centroid x, centroid y, scale) taking points to mean distance √2.
fn normaliser(pts: impl Iterator<Item = [f64; 2]> + Clone) -> [f64; 3] {
    let n = pts.clone().count().max(1) as f64;
    let (cx, cy) = pts
        .clone()
        .fold((0.0, 0.0), |a, p| (a.0 + p[0] / n, a.1 + p[1] / n));
    let d = pts.map(|p| (p[0] - cx).hypot(p[1] - cy)).sum::<f64>() / n;
    [
        cx,
        cy,
        if d > 1e-12 {
            std::f64::consts::SQRT_2 / d
        } else {
            1.0
        },
    ]
}

fn norm(t: &[f64; 3], p: [f64; 2]) -> [f64; 2] {
    [(p[0] - t[0]) * t[2], (p[1] - t[1]) * t[2]]
}

fn mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    r
}

/// Position-weighted transfer errors η_i of all matches under `h`.
pub fn weighted_errors(h: &[[f64; 3]; 3], m: &[Match], centre: [f64; 2]) -> Vec<f64> {
    let r: Vec<f64> = m
        .iter()
        .map(|x| (x.src[0] - centre[0]).hypot(x.src[1] - centre[1]))
        .collect();
    let r_max = r.iter().copied().fold(0.0, f64::max).max(1e-9);
    m.iter()
        .zip(&r)
        .map(|(x, &ri)| match apply(h, x.src) {
            Some(p) => (r_max + ri) / r_max * (p[0] - x.dst[0]).hypot(p[1] - x.dst[1]),
            None => f64::INFINITY,
        })
        .collect()
}

/// Deterministic xorshift for reproducible calibration runs.
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 % n as u64) as usize
    }
}

pub type Fit = fn(&[Match], &[usize]) -> Option<[[f64; 3]; 3]>;

/// RANSAC over `sample`-point fits of `fit`, keeping models `valid` accepts.
pub fn ransac(
    m: &[Match],
    centre: [f64; 2],
    p: &RansacParams,
    sample: usize,
    fit: Fit,
    valid: fn(&[[f64; 3]; 3]) -> Result<(), Invalid>,
) -> Result<PairModel, Invalid> {
    if m.len() < p.min_matches.max(sample) {
        return Err(Invalid::TooFewMatches(m.len(), p.min_matches.max(sample)));
    }
    let mut rng = Rng(p.seed | 1);
    let mut best: Option<(Vec<usize>, f64)> = None;
    let mut last_invalid = Invalid::Degenerate;
    let mut pick = vec![0usize; sample];
    for _ in 0..p.iterations {
        for k in 0..sample {
            let mut i = rng.below(m.len());
            while pick[..k].contains(&i) {
                i = rng.below(m.len());
            }
            pick[k] = i;
        }
        let Some(h) = fit(m, &pick) else { continue };
        if let Err(e) = valid(&h) {
            last_invalid = e;
            continue;
        }
        let err = weighted_errors(&h, m, centre);
        let inl: Vec<usize> = (0..m.len()).filter(|&i| err[i] < p.threshold_px).collect();
        let score: f64 = inl.iter().map(|&i| err[i]).sum();
        if best
            .as_ref()
            .is_none_or(|(b, s)| inl.len() > b.len() || (inl.len() == b.len() && score < *s))
        {
            best = Some((inl, score));
        }
    }
    let need = ((m.len() as f64 * p.min_inlier_ratio).ceil() as usize).max(sample + 4);
    let Some((inl, _)) = best else {
        return Err(last_invalid);
    };
    if inl.len() < need {
        return Err(Invalid::TooFewInliers {
            inliers: inl.len(),
            matches: m.len(),
        });
    }
    let h = fit(m, &inl).ok_or(Invalid::Degenerate)?;
    valid(&h)?;
    let err = weighted_errors(&h, m, centre);
    let inliers: Vec<usize> = (0..m.len()).filter(|&i| err[i] < p.threshold_px).collect();
    let rms = (inliers
        .iter()
        .filter_map(|&i| {
            apply(&h, m[i].src).map(|q| (q[0] - m[i].dst[0]).powi(2) + (q[1] - m[i].dst[1]).powi(2))
        })
        .sum::<f64>()
        / inliers.len().max(1) as f64)
        .sqrt();
    Ok(PairModel {
        kind: ModelKind::Homography,
        h,
        inliers,
        rms_px: rms,
    })
}

/// An affine model is valid unless it mirrors (D <= 0).
pub fn affine_valid(h: &[[f64; 3]; 3]) -> Result<(), Invalid> {
    let d = h[0][0] * h[1][1] - h[0][1] * h[1][0];
    if d <= 0.0 {
        Err(Invalid::Mirrored(d))
    } else {
        Ok(())
    }
}

/// Estimates a pair's model: a valid homography, else a valid affine model,
/// else a rejection carrying both reasons. `centre` is the overlap centre in
/// the first camera's pixels.
pub fn estimate_pair(
    m: &[Match],
    centre: [f64; 2],
    p: &RansacParams,
) -> Result<PairModel, PairRejection> {
    let homography = match ransac(m, centre, p, 4, fit_homography, check_validity) {
        Ok(model) => return Ok(model),
        Err(e) => e,
    };
    match ransac(m, centre, p, 3, fit_affine, affine_valid) {
        Ok(model) => Ok(PairModel {
            kind: ModelKind::Affine,
            ..model
        }),
        Err(affine) => Err(PairRejection { homography, affine }),
    }
}
