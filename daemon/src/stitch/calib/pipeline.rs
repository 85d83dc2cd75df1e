//! `halo calibrate` core: from one frame set, refine the cameras' extrinsics.
//!
//! Each camera is warped alone into the panorama with the configured pose;
//! in every overlap the two warps differ only by the pose errors, so the pair
//! relation there is close to a translation and the homography validity test
//! is meaningful. Features are detected in a window around each overlap,
//! matched, and a pairwise model estimated; the inliers, traced back to
//! camera pixels through the configured models, feed the joint ring solve.

use super::descriptor::Orientation;
use super::features::{detect, GrayImage};
use super::kdtree::match_descriptors;
use super::pair::{estimate_pair, Match, ModelKind, PairRejection, RansacParams};
use super::ring::{solve_ring, PairMatches, RingError, RingSolution};
use crate::stitch::{
    direction_from_az_el, CameraModel, InputImage, PanoramaMapping, StitchError, StitchOptions,
    Stitcher,
};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrateParams {
    pub hessian_threshold: f64,
    pub max_features: usize,
    pub ratio: f32,
    pub ransac: RansacParams,
    pub orientation: Orientation,
}

impl Default for CalibrateParams {
    fn default() -> Self {
        Self {
            hessian_threshold: 2.0,
            max_features: 1500,
            ratio: 0.75,
            ransac: RansacParams::default(),
            orientation: Orientation::Upright,
        }
    }
}

/// What happened to one neighbouring pair.
#[derive(Debug, Clone, PartialEq)]
pub enum PairOutcome {
    Accepted {
        kind: ModelKind,
        matches: usize,
        inliers: usize,
        rms_px: f64,
    },
    Rejected {
        matches: usize,
        reason: PairRejection,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub struct PairReport {
    pub a: usize,
    pub b: usize,
    pub outcome: PairOutcome,
}

#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationReport {
    pub pairs: Vec<PairReport>,
    /// `None` when no pair was accepted (the configured extrinsics stand).
    pub solution: Option<RingSolution>,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrateError {
    #[error("stitcher: {0}")]
    Stitch(#[from] StitchError),
    #[error("ring solve: {0}")]
    Ring(#[from] RingError),
}

/// The overlap of two warps: a window of columns (wrapping) and rows.
struct Window {
    col0: usize,
    cols: usize,
    row0: usize,
    rows: usize,
}

fn overlap_window(cov: &[u32], w: usize, h: usize, a: usize, b: usize) -> Option<Window> {
    let both = (1u32 << a) | (1u32 << b);
    let col_has = |c: usize| (0..h).any(|r| cov[r * w + c] & both == both);
    let cols: Vec<bool> = (0..w).map(col_has).collect();
    let rows: Vec<usize> = (0..h)
        .filter(|&r| (0..w).any(|c| cov[r * w + c] & both == both))
        .collect();
    let (&row0, &row1) = (rows.first()?, rows.last()?);
    // Start after a column without overlap so a wrapping run stays whole.
    let gap = (0..w).find(|&c| !cols[c])?;
    let mut best: Option<(usize, usize)> = None;
    let mut c = 0;
    while c < w {
        let col = (gap + c) % w;
        if cols[col] {
            let start = col;
            let mut len = 0;
            while c < w && cols[(gap + c) % w] {
                len += 1;
                c += 1;
            }
            if best.is_none_or(|(_, l)| len > l) {
                best = Some((start, len));
            }
        } else {
            c += 1;
        }
    }
    let (col0, cols) = best?;
    Some(Window {
        col0,
        cols,
        row0,
        rows: row1 - row0 + 1,
    })
}

fn crop(rgb: &[u8], w: usize, win: &Window) -> GrayImage {
    let mut out = Vec::with_capacity(win.cols * win.rows * 3);
    for r in win.row0..win.row0 + win.rows {
        for c in 0..win.cols {
            let i = (r * w + (win.col0 + c) % w) * 3;
            out.extend_from_slice(&rgb[i..i + 3]);
        }
    }
    GrayImage::from_rgb(win.cols, win.rows, &out)
}

/// Camera pixel of a window position, through the configured model.
fn to_camera(
    map: &PanoramaMapping,
    win: &Window,
    m: &CameraModel,
    p: [f64; 2],
) -> Option<[f64; 2]> {
    let w = f64::from(map.width());
    let x = (win.col0 as f64 + p[0] + 0.5).rem_euclid(w);
    let y = win.row0 as f64 + p[1] + 0.5;
    let d = direction_from_az_el(map.azimuth_at(x), map.elevation_at(y));
    m.project_dir(d).filter(|q| m.in_image(*q))
}

/// Calibrates the ring from one frame set (`frames[i]` for camera i).
pub fn calibrate(
    models: &[CameraModel],
    map: &PanoramaMapping,
    frames: &[InputImage<'_>],
    p: &CalibrateParams,
) -> Result<CalibrationReport, CalibrateError> {
    let opts = StitchOptions {
        threads: 1,
        gain_compensation: false,
        ..StitchOptions::default()
    };
    let mut st = Stitcher::from_models(models.to_vec(), *map, opts)?;
    let (w, h) = (map.width() as usize, map.height() as usize);
    let mut warps = Vec::with_capacity(models.len());
    let mut inputs: Vec<Option<InputImage<'_>>> = vec![None; models.len()];
    for (k, f) in frames.iter().enumerate().take(models.len()) {
        inputs.fill(None);
        inputs[k] = Some(*f);
        let (mut rgb, mut mask) = (vec![0u8; w * h * 3], vec![0u8; w * h]);
        st.stitch(&inputs, &mut rgb, &mut mask)?;
        warps.push(rgb);
    }
    let cov = st.coverage();
    let mut reports = Vec::new();
    let mut accepted = Vec::new();
    for &[a, b] in st.overlap_pairs() {
        let (a, b) = (usize::from(a), usize::from(b));
        let (Some(wa), Some(wb)) = (warps.get(a), warps.get(b)) else {
            continue;
        };
        let Some(win) = overlap_window(&cov, w, h, a, b) else {
            continue;
        };
        let in_overlap = |f: &super::features::Feature| {
            let c = (win.col0 + f.x as usize) % w;
            let r = win.row0 + f.y as usize;
            cov[r * w + c] & (1 << a) != 0 && cov[r * w + c] & (1 << b) != 0
        };
        let features = |warp: &[u8]| -> Vec<super::features::Feature> {
            let img = crop(warp, w, &win);
            detect(&img, p.hessian_threshold, p.max_features, p.orientation)
                .into_iter()
                .filter(in_overlap)
                .collect()
        };
        let (fa, fb) = (features(wa), features(wb));
        let da: Vec<[f32; 64]> = fa.iter().map(|f| f.descriptor).collect();
        let db: Vec<[f32; 64]> = fb.iter().map(|f| f.descriptor).collect();
        let pairs: Vec<Match> = match_descriptors(&da, &db, p.ratio)
            .into_iter()
            .map(|(i, j)| Match {
                src: [fa[i].x, fa[i].y],
                dst: [fb[j].x, fb[j].y],
            })
            .collect();
        let centre = [win.cols as f64 / 2.0, win.rows as f64 / 2.0];
        let outcome = match estimate_pair(&pairs, centre, &p.ransac) {
            Ok(model) => {
                let cam: Vec<Match> = model
                    .inliers
                    .iter()
                    .filter_map(|&i| {
                        let src = to_camera(map, &win, &models[a], pairs[i].src)?;
                        let dst = to_camera(map, &win, &models[b], pairs[i].dst)?;
                        Some(Match { src, dst })
                    })
                    .collect();
                accepted.push(PairMatches { a, b, matches: cam });
                PairOutcome::Accepted {
                    kind: model.kind,
                    matches: pairs.len(),
                    inliers: model.inliers.len(),
                    rms_px: model.rms_px,
                }
            }
            Err(reason) => PairOutcome::Rejected {
                matches: pairs.len(),
                reason,
            },
        };
        reports.push(PairReport { a, b, outcome });
    }
    let solution = if accepted.is_empty() {
        None
    } else {
        Some(solve_ring(models, &accepted)?)
    };
    Ok(CalibrationReport {
        pairs: reports,
        solution,
    })
}
