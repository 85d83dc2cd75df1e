//! One geo-referenced aerial mosaic of the swarm's keyframes, built as they
//! arrive. Each keyframe is predicted onto flat ground from its pose
//! (`ground`), registered against the painted mosaic with the calibration's
//! pair model — position-weighted RANSAC homography, D/P validity test,
//! affine fallback (`register`) — else placed by its pose alone, then
//! inverse-warped into a north-up canvas of fixed GSD (`canvas`) that is
//! written as an RGBA PNG with a WGS84 world file (`output`).

mod canvas;
pub mod ground;
mod output;
mod place;
mod refine;
pub mod register;
#[cfg(test)]
mod tests;

use crate::geo::LocalFrame;
use crate::stitch::calib::{Orientation, RansacParams};
use canvas::Canvas;
use ground::{mul, normalise};
use std::path::PathBuf;

pub use ground::{image_to_ground, GroundError, H3};
pub use register::{choose_model, find_matches, ModelChoice, PoseGuard};

/// Capture pose of a keyframe: WGS84 position, height above the ground, attitude (ZYX Euler, NED→body).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct KeyframePose {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
}

/// Pinhole camera of the keyframe image AS SENT (intrinsics already scaled
/// to the JPEG's size) and its mount on the body (CONTRACT extrinsics).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct KeyframeCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Keyframe {
    pub vehicle: String,
    pub seq: u64,
    pub t_s: f64,
    pub width: u32,
    pub height: u32,
    /// RGB24, row-major.
    pub rgb: Vec<u8>,
    pub pose: KeyframePose,
    pub camera: KeyframeCamera,
}

/// How a keyframe was placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Homography,
    Affine,
    Pose,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Registration {
    pub vehicle: String,
    pub seq: u64,
    pub t_s: f64,
    pub method: Method,
    pub matches: usize,
    pub inliers: usize,
    /// RMS of the inliers in mosaic px; 0 for pose.
    pub residual_px: f64,
    /// Why the homography (and the affine fallback) were refused, or why
    /// the keyframe was not painted.
    pub rejected: Option<String>,
    /// Image corners (0,0), (w,0), (w,h), (0,h) as placed, `[lat, lon]`.
    pub corners_deg: [[f64; 2]; 4],
    pub centre_deg: [f64; 2],
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MosaicParams {
    /// Metres per mosaic pixel; 0 = from the first keyframe's footprint.
    pub gsd_m: f64,
    /// Canvas cap per side, pixels.
    pub max_size_px: u32,
    pub ransac: RansacParams,
    /// Least fraction of the predicted footprint already painted to try matching.
    pub min_overlap: f64,
    /// Search window around the predicted footprint, fraction of its size.
    pub search_margin: f64,
    pub hessian_threshold: f64,
    pub max_features: usize,
    /// Descriptor orientation. Upright suits the pose-warped keyframe (the
    /// pose removes the heading); dominant copes with a heading error of
    /// tens of degrees (a poor compass, or an unknown relation).
    pub orientation: Orientation,
    pub ratio: f32,
    /// An image model may move the keyframe centre from the pose prediction
    /// by max(`max_shift_m`, `max_shift_frac` · footprint size).
    pub max_shift_m: f64,
    pub max_shift_frac: f64,
}

impl Default for MosaicParams {
    fn default() -> Self {
        Self {
            gsd_m: 0.0,
            max_size_px: 4096,
            ransac: RansacParams::default(),
            min_overlap: 0.15,
            search_margin: 0.3,
            hessian_threshold: 2.0,
            max_features: 1500,
            orientation: Orientation::Upright,
            ratio: 0.8,
            max_shift_m: 20.0,
            max_shift_frac: 0.5,
        }
    }
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MosaicError {
    #[error("the mosaic is empty: nothing painted yet")]
    Empty,
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("png: {0}")]
    Png(#[from] png::EncodingError),
}

#[derive(Debug, Clone)]
pub struct Mosaic {
    p: MosaicParams,
    /// Local frame at the first keyframe's position.
    frame: Option<LocalFrame>,
    canvas: Canvas,
    regs: Vec<Registration>,
}

impl Mosaic {
    pub fn new(p: MosaicParams) -> Self {
        Self {
            p,
            frame: None,
            canvas: Canvas::new(p.gsd_m),
            regs: Vec::new(),
        }
    }

    pub fn params(&self) -> &MosaicParams {
        &self.p
    }

    /// Metres per pixel (0 until the first keyframe fixes it).
    pub fn gsd_m(&self) -> f64 {
        self.canvas.gsd_m
    }

    pub fn frame(&self) -> Option<&LocalFrame> {
        self.frame.as_ref()
    }

    pub fn registrations(&self) -> &[Registration] {
        &self.regs
    }

    pub fn size(&self) -> (u32, u32) {
        let c = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
        (c(self.canvas.width), c(self.canvas.height))
    }

    /// RGBA pixels, row-major; alpha 0 where nothing was painted.
    pub fn rgba(&self) -> &[u8] {
        &self.canvas.rgba
    }

    /// `(lat, lon)` of a canvas pixel centre (integer = pixel centre).
    pub fn lat_lon_of_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        let f = self.frame.unwrap_or_else(|| LocalFrame::new(0.0, 0.0));
        f.to_lat_lon(self.canvas.px_to_ground(x, y))
    }

    /// Canvas pixel of a position (inverse of [`Self::lat_lon_of_pixel`]).
    pub fn pixel_of_lat_lon(&self, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
        let f = self.frame.unwrap_or_else(|| LocalFrame::new(0.0, 0.0));
        let ne = f.to_ne(lat_deg, lon_deg);
        let g = self.canvas.ground_to_px();
        (
            g[0][0] * ne[0] + g[0][1] * ne[1] + g[0][2],
            g[1][0] * ne[0] + g[1][1] * ne[1] + g[1][2],
        )
    }

    /// Keyframe px → canvas px from the keyframe's pose alone (needs the
    /// mosaic's frame and GSD, i.e. a first keyframe).
    pub fn pose_homography(&self, kf: &Keyframe) -> Result<H3, String> {
        let f = self.frame.ok_or("no mosaic frame yet")?;
        if !(self.canvas.gsd_m > 0.0 && self.canvas.gsd_m.is_finite()) {
            return Err("no mosaic GSD yet".into());
        }
        let ne = f.to_ne(kf.pose.lat_deg, kf.pose.lon_deg);
        let g = image_to_ground(&kf.pose, &kf.camera, kf.width, kf.height, ne)
            .map_err(|e| e.to_string())?;
        Ok(normalise(&mul(&self.canvas.ground_to_px(), &g)))
    }

    /// Registers and paints one keyframe; the result is also kept in
    /// [`Self::registrations`].
    pub fn add(&mut self, kf: &Keyframe) -> Registration {
        self.add_with_candidate(kf, None)
    }

    /// [`Self::add`] with the homography candidate (keyframe px → canvas px)
    /// given instead of estimated: the same validity test, pose guard and
    /// fallbacks then decide (to check the decision on a known-bad model).
    pub fn add_with_candidate(&mut self, kf: &Keyframe, candidate: Option<H3>) -> Registration {
        let r = self.place(kf, candidate);
        self.regs.push(r.clone());
        r
    }
}
