//! Registration of a keyframe against the mosaic so far: features on the
//! pose-warped keyframe and on the mosaic crop, ratio-test matches, then the
//! calibration's pair model (RANSAC homography with the position-weighted
//! error, D/P validity test, affine fallback), each checked against the pose.
//!
//! Features are detected on the keyframe warped into mosaic space by its
//! pose (as `halo calibrate` warps each camera by its configured pose): the
//! two images then differ only by the pose error, so upright descriptors
//! match whatever the heading and scale, and the homography stays close to
//! the pose one. Match sources are mapped back to keyframe pixels.

use super::canvas::{bbox, bilinear, Canvas};
use super::ground::{apply, corners, invert, quad_area, H3};
use super::refine::refine;
use super::{Keyframe, Method, MosaicParams};
use crate::stitch::calib::pair::{affine_valid, ransac, PairModel};
use crate::stitch::calib::{
    check_validity, detect, fit_affine, fit_homography, match_descriptors, weighted_errors,
    Feature, GrayImage, Match, ModelKind, RansacParams,
};

/// The pose prediction an image model must stay near.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseGuard {
    /// Keyframe px → mosaic px from the reported pose.
    pub h_pose: H3,
    pub width: u32,
    pub height: u32,
    /// Largest tolerated move of the keyframe centre, mosaic px.
    pub max_shift_px: f64,
}

/// Largest tolerated footprint area ratio between an image model and the pose.
const MAX_AREA_RATIO: f64 = 2.0;

impl PoseGuard {
    /// Refuses a model that puts the keyframe far from (or much larger or
    /// smaller than) where the pose says: matches on repeated texture can
    /// agree on a wrong place.
    pub fn check(&self, h: &H3) -> Result<(), String> {
        let c = [f64::from(self.width) / 2.0, f64::from(self.height) / 2.0];
        let (Some(a), Some(b)) = (apply(h, c), apply(&self.h_pose, c)) else {
            return Err("maps the keyframe centre to infinity".into());
        };
        let d = (a[0] - b[0]).hypot(a[1] - b[1]);
        if d.is_nan() || d > self.max_shift_px {
            return Err(format!(
                "moves the keyframe centre {d:.0} px from the pose prediction (bound {:.0} px)",
                self.max_shift_px
            ));
        }
        let quad = |h: &H3| {
            let q = corners(self.width, self.height).map(|p| apply(h, p));
            match q {
                [Some(a), Some(b), Some(c), Some(d)] => quad_area(&[a, b, c, d]),
                _ => f64::NAN,
            }
        };
        let r = quad(h) / quad(&self.h_pose);
        if !(1.0 / MAX_AREA_RATIO..=MAX_AREA_RATIO).contains(&r) {
            return Err(format!(
                "footprint area {r:.2}x the pose prediction's (bound {MAX_AREA_RATIO}x)"
            ));
        }
        Ok(())
    }
}

/// The placement decided for one keyframe.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelChoice {
    pub method: Method,
    /// Keyframe px → mosaic px.
    pub h: H3,
    pub inliers: usize,
    /// RMS transfer error of the inliers, mosaic px (0 for pose).
    pub residual_px: f64,
    /// Why the homography (and the affine fallback) were refused.
    pub rejected: Option<String>,
}

/// Validity + fallback decision: homography (RANSAC, or `forced` to test
/// the decision with a given candidate) passing D/P and the pose guard, else
/// a RANSAC affine model passing the guard, else the pose. `add` calls this
/// with `forced = None`.
pub fn choose_model(
    m: &[Match],
    centre: [f64; 2],
    p: &RansacParams,
    guard: &PoseGuard,
    forced: Option<H3>,
) -> ModelChoice {
    let hom = match forced {
        Some(h) => check_validity(&h)
            .map(|()| stats(h, m, centre, p))
            .map_err(|e| e.to_string()),
        None => ransac(m, centre, p, 4, fit_homography, check_validity).map_err(|e| e.to_string()),
    };
    let hom = hom.and_then(|model| guard.check(&model.h).map(|()| model));
    let why_h = match hom {
        Ok(model) => return accepted(Method::Homography, model, None),
        Err(e) => format!("homography: {e}"),
    };
    let aff = ransac(m, centre, p, 3, fit_affine, affine_valid)
        .map_err(|e| e.to_string())
        .and_then(|model| guard.check(&model.h).map(|()| model));
    match aff {
        Ok(model) => accepted(Method::Affine, model, Some(why_h)),
        Err(e) => ModelChoice {
            method: Method::Pose,
            h: guard.h_pose,
            inliers: 0,
            residual_px: 0.0,
            rejected: Some(format!("{why_h}; affine fallback: {e}")),
        },
    }
}

fn accepted(method: Method, model: PairModel, rejected: Option<String>) -> ModelChoice {
    ModelChoice {
        method,
        h: model.h,
        inliers: model.inliers.len(),
        residual_px: model.rms_px,
        rejected,
    }
}

/// Inliers and RMS of a given model, scored as RANSAC scores its own.
fn stats(h: H3, m: &[Match], centre: [f64; 2], p: &RansacParams) -> PairModel {
    let err = weighted_errors(&h, m, centre);
    let inliers: Vec<usize> = (0..m.len()).filter(|&i| err[i] < p.threshold_px).collect();
    let sq: f64 = inliers
        .iter()
        .filter_map(|&i| {
            apply(&h, m[i].src).map(|q| (q[0] - m[i].dst[0]).powi(2) + (q[1] - m[i].dst[1]).powi(2))
        })
        .sum();
    let rms_px = (sq / inliers.len().max(1) as f64).sqrt();
    PairModel {
        kind: ModelKind::Homography,
        h,
        inliers,
        rms_px,
    }
}

/// Matches (keyframe px → mosaic px) between a keyframe and the painted
/// mosaic around its pose-predicted footprint, or why there is nothing to
/// match against.
pub fn find_matches(
    canvas: &Canvas,
    kf: &Keyframe,
    h_pose: &H3,
    p: &MosaicParams,
) -> Result<Vec<Match>, String> {
    let (kw, kh) = (kf.width as usize, kf.height as usize);
    let q = corners(kf.width, kf.height).map(|c| apply(h_pose, c));
    let [Some(a), Some(b), Some(c), Some(d)] = q else {
        return Err("pose footprint reaches infinity".into());
    };
    let bx = bbox(&[a, b, c, d]);
    let margin = p.search_margin * (bx[1] - bx[0]).max(bx[3] - bx[2]);
    let hinv = invert(h_pose).ok_or("singular pose homography")?;
    let r = canvas
        .clip(bx, margin)
        .ok_or("predicted footprint does not overlap the mosaic")?;
    // The keyframe seen through its pose, on the crop's grid.
    let (mut warped, mut valid) = (Vec::with_capacity(r.w * r.h), Vec::with_capacity(r.w * r.h));
    let (mut inside, mut both, mut sum) = (0usize, 0usize, 0.0f64);
    for y in r.y..r.y + r.h {
        for x in r.x..r.x + r.w {
            let s = apply(&hinv, [x as f64, y as f64])
                .and_then(|[u, v]| bilinear::<3>(&kf.rgb, kw, kh, u, v));
            let l = s.map_or(0.0, luma_f);
            if s.is_some() {
                inside += 1;
                sum += f64::from(l);
                both += usize::from(canvas.painted(x, y));
            }
            warped.push(l);
            valid.push(s.is_some());
        }
    }
    let overlap = both as f64 / inside.max(1) as f64;
    if inside == 0 || overlap < p.min_overlap {
        return Err(format!(
            "predicted footprint overlaps the painted mosaic by {:.0} % (at least {:.0} % needed)",
            overlap * 100.0,
            p.min_overlap * 100.0
        ));
    }
    let mean = (sum / inside as f64) as f32;
    for (l, &v) in warped.iter_mut().zip(&valid) {
        if !v {
            *l = mean;
        }
    }
    let kimg = GrayImage {
        width: r.w,
        height: r.h,
        data: warped,
    };
    let (mimg, painted) = canvas.gray(r);
    let fk = features(&kimg, &valid, p);
    let fm = features(&mimg, &painted, p);
    let dk: Vec<[f32; 64]> = fk.iter().map(|f| f.descriptor).collect();
    let dm: Vec<[f32; 64]> = fm.iter().map(|f| f.descriptor).collect();
    let off = [r.x as f64, r.y as f64];
    Ok(match_descriptors(&dk, &dm, p.ratio)
        .into_iter()
        .filter_map(|(i, j)| {
            let src = apply(&hinv, [fk[i].x + off[0], fk[i].y + off[1]])?;
            let (k, m) = (
                [fk[i].x as i64, fk[i].y as i64],
                [fm[j].x as i64, fm[j].y as i64],
            );
            let d = refine(&kimg, &valid, k, &mimg, &painted, m).unwrap_or([fm[j].x, fm[j].y]);
            Some(Match {
                src,
                dst: [d[0] + off[0], d[1] + off[1]],
            })
        })
        .collect())
}

/// BT.601 luma (as `GrayImage::from_rgb`) of an interpolated pixel.
fn luma_f(px: [f32; 3]) -> f32 {
    0.299 * px[0] + 0.587 * px[1] + 0.114 * px[2]
}

/// Features whose descriptor neighbourhood lies on valid pixels: the fill
/// outside is flat, but a feature straddling it would describe the border.
fn features(img: &GrayImage, mask: &[bool], p: &MosaicParams) -> Vec<Feature> {
    let (w, h) = (img.width as i64, img.height as i64);
    let ok = |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h && mask[(y * w + x) as usize];
    detect(img, p.hessian_threshold, p.max_features, p.orientation)
        .into_iter()
        .filter(|f| {
            let r = (4.0 * f.scale).ceil() as i64;
            let (x, y) = (f.x as i64, f.y as i64);
            (-1..=1).all(|dy| (-1..=1).all(|dx| ok(x + dx * r, y + dy * r)))
        })
        .collect()
}
