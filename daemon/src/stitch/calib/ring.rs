//! Joint ring solve: yaw/pitch/roll corrections of every camera from the
//! matched pixels of all accepted neighbour pairs at once.
//!
//! Each match gives two rays that must coincide in the body frame (scene at
//! infinity). Gauss–Newton over all cameras' angles minimises the ray
//! differences. Overlaps only fix the cameras relative to each other, so a
//! weak L1 prior toward the configured pose (iteratively reweighted) picks,
//! among the equivalent solutions, the one that moves the fewest cameras:
//! a few mis-mounted cameras are corrected, the rest stay put.

use super::linalg::Normal;
use super::pair::Match;
use crate::stitch::camera_model::{CameraModel, CameraModelError, Vec3};
use halo_config::Extrinsics;

/// Inlier matches of one accepted pair: `src` in camera `a`, `dst` in camera `b`.
#[derive(Debug, Clone, PartialEq)]
pub struct PairMatches {
    pub a: usize,
    pub b: usize,
    pub matches: Vec<Match>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PairResidual {
    pub a: usize,
    pub b: usize,
    /// RMS distance in camera b between the match and camera a's ray projected there.
    pub rms_px: f64,
    pub rms_deg: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RingSolution {
    /// Refined extrinsics per camera (positions unchanged).
    pub extrinsics: Vec<Extrinsics>,
    /// Correction applied per camera: (yaw, pitch, roll) in degrees.
    pub corrections_deg: Vec<[f64; 3]>,
    pub before: Vec<PairResidual>,
    pub after: Vec<PairResidual>,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RingError {
    #[error("no accepted pair to solve from")]
    NoPairs,
    #[error("pair ({a}, {b}) names a camera outside the rig")]
    BadPair { a: usize, b: usize },
    #[error("camera model: {0}")]
    Model(#[from] CameraModelError),
    #[error("the normal equations are singular")]
    Singular,
}

const ITERATIONS: usize = 25;
/// Weight of the L1 prior relative to one match's ray residual.
const PRIOR: f64 = 1e-3;

fn with_angles(m: &CameraModel, d: &[f64]) -> Result<CameraModel, CameraModelError> {
    let e = m.extrinsics();
    let ext = Extrinsics {
        yaw_deg: e.yaw_deg + d[0],
        pitch_deg: e.pitch_deg + d[1],
        roll_deg: e.roll_deg + d[2],
        ..*e
    };
    CameraModel::from_parts(m.width(), m.height(), m.intrinsics(), &ext)
}

/// Camera-frame rays of every match, computed once (intrinsics do not change).
fn rays(models: &[CameraModel], pairs: &[PairMatches]) -> Vec<Vec<(Vec3, Vec3)>> {
    pairs
        .iter()
        .map(|p| {
            p.matches
                .iter()
                .filter_map(|m| {
                    Some((
                        models[p.a].unproject_camera(m.src)?,
                        models[p.b].unproject_camera(m.dst)?,
                    ))
                })
                .collect()
        })
        .collect()
}

fn residuals(
    models: &[CameraModel],
    pairs: &[PairMatches],
    rays: &[Vec<(Vec3, Vec3)>],
    out: &mut Vec<f64>,
) {
    out.clear();
    for (p, rs) in pairs.iter().zip(rays) {
        let (ra, rb) = (models[p.a].camera_to_body(), models[p.b].camera_to_body());
        for (ca, cb) in rs {
            let (da, db) = (ra.mul_vec(*ca), rb.mul_vec(*cb));
            out.extend_from_slice(&[da[0] - db[0], da[1] - db[1], da[2] - db[2]]);
        }
    }
}

fn pair_residuals(models: &[CameraModel], pairs: &[PairMatches]) -> Vec<PairResidual> {
    pairs
        .iter()
        .map(|p| {
            let (mut px, mut ang, mut n) = (0.0, 0.0, 0usize);
            for m in &p.matches {
                let (Some(da), Some(db)) = (
                    models[p.a].unproject_dir(m.src),
                    models[p.b].unproject_dir(m.dst),
                ) else {
                    continue;
                };
                let dot = (da[0] * db[0] + da[1] * db[1] + da[2] * db[2]).clamp(-1.0, 1.0);
                ang += dot.acos().to_degrees().powi(2);
                if let Some(q) = models[p.b].project_dir(da) {
                    px += (q[0] - m.dst[0]).powi(2) + (q[1] - m.dst[1]).powi(2);
                }
                n += 1;
            }
            let n = n.max(1) as f64;
            PairResidual {
                a: p.a,
                b: p.b,
                rms_px: (px / n).sqrt(),
                rms_deg: (ang / n).sqrt(),
            }
        })
        .collect()
}

/// Solves the corrections for every camera of `models` from `pairs`.
pub fn solve_ring(
    models: &[CameraModel],
    pairs: &[PairMatches],
) -> Result<RingSolution, RingError> {
    if pairs.is_empty() {
        return Err(RingError::NoPairs);
    }
    if let Some(p) = pairs
        .iter()
        .find(|p| p.a >= models.len() || p.b >= models.len() || p.a == p.b)
    {
        return Err(RingError::BadPair { a: p.a, b: p.b });
    }
    let n = models.len() * 3;
    let rays = rays(models, pairs);
    let mut delta = vec![0.0; n];
    let mut cur: Vec<CameraModel> = models.to_vec();
    let (mut r0, mut r1) = (Vec::new(), Vec::new());
    let step = 1e-4;
    for _ in 0..ITERATIONS {
        residuals(&cur, pairs, &rays, &mut r0);
        // Numerical Jacobian, one camera angle at a time.
        let mut jac = vec![Vec::new(); n];
        for (j, col) in jac.iter_mut().enumerate() {
            let (cam, k) = (j / 3, j % 3);
            let mut d = [delta[cam * 3], delta[cam * 3 + 1], delta[cam * 3 + 2]];
            d[k] += step;
            let mut trial = cur.clone();
            trial[cam] = with_angles(&models[cam], &d)?;
            residuals(&trial, pairs, &rays, &mut r1);
            *col = r0.iter().zip(&r1).map(|(a, b)| (b - a) / step).collect();
        }
        let mut ne = Normal::new(n);
        let mut row = vec![0.0; n];
        for i in 0..r0.len() {
            for (j, col) in jac.iter().enumerate() {
                row[j] = col[i];
            }
            ne.add(&row, -r0[i], 1.0);
        }
        // IRLS form of the L1 prior toward the configured angles, in radians:
        // weight w·(c·(δ + dx))² with w = PRIOR / |c·δ| behaves like PRIOR·|c·δ|.
        let c = std::f64::consts::PI / 180.0;
        for j in 0..n {
            row.fill(0.0);
            row[j] = c;
            let w = PRIOR / ((c * delta[j]).abs() + 1e-5);
            ne.add(&row, -c * delta[j], w);
        }
        let dx = ne.solve().ok_or(RingError::Singular)?;
        for (d, x) in delta.iter_mut().zip(&dx) {
            *d += x;
        }
        for (cam, m) in models.iter().enumerate() {
            cur[cam] = with_angles(m, &delta[cam * 3..cam * 3 + 3])?;
        }
        if dx.iter().all(|v| v.abs() < 1e-7) {
            break;
        }
    }
    Ok(RingSolution {
        extrinsics: cur.iter().map(|m| *m.extrinsics()).collect(),
        corrections_deg: delta.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
        before: pair_residuals(models, pairs),
        after: pair_residuals(&cur, pairs),
    })
}
