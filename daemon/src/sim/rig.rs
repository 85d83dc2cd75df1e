//! The simulated camera ring: a static background per camera rendered once
//! from the photo, obstacles composited per frame set, then sensor noise.

use super::billboard::{composite, Placement, TruthObstacle};
use super::noise::add_noise;
use super::obstacles::{ObstacleSpec, Patch};
use crate::stitch::camera_model::{CameraModel, CameraModelError};
use crate::stitch::render::{render_camera, RenderError, SourceImage};
use serde::Serialize;

/// An obstacle ready to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    pub spec: ObstacleSpec,
    pub patch: Patch,
}

/// Knobs of a simulation run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigOptions {
    pub fps: f64,
    /// Sensor noise, grey levels (standard deviation); 0 = none.
    pub noise_sigma: f64,
    pub seed: u64,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RigError {
    #[error("camera {index}: {source}")]
    Camera {
        index: usize,
        #[source]
        source: CameraModelError,
    },
    #[error("camera {index}: {source}")]
    Render {
        index: usize,
        #[source]
        source: RenderError,
    },
    #[error("fps must be finite and positive, got {0}")]
    BadFps(f64),
    #[error("{expected} output buffers needed, got {got}")]
    Outputs { expected: usize, got: usize },
}

/// Ground truth of one frame set (the `/ground_truth` JSON message).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameTruth {
    pub frame: u32,
    pub t_s: f64,
    pub obstacles: Vec<TruthObstacle>,
}

/// The simulated ring.
#[derive(Debug)]
pub struct Rig {
    models: Vec<CameraModel>,
    backgrounds: Vec<Vec<u8>>,
    obstacles: Vec<Obstacle>,
    opts: RigOptions,
}

impl Rig {
    /// Renders every camera's background from `photo` (the slow part, once).
    pub fn new(
        cameras: &[halo_config::Camera],
        photo: &SourceImage<'_>,
        obstacles: Vec<Obstacle>,
        opts: RigOptions,
    ) -> Result<Self, RigError> {
        if !(opts.fps.is_finite() && opts.fps > 0.0) {
            return Err(RigError::BadFps(opts.fps));
        }
        let mut models = Vec::with_capacity(cameras.len());
        let mut backgrounds = Vec::with_capacity(cameras.len());
        for (index, c) in cameras.iter().enumerate() {
            let m = CameraModel::new(c).map_err(|source| RigError::Camera { index, source })?;
            let mut bg = vec![0; m.width() as usize * m.height() as usize * 3];
            render_camera(&m, photo, &mut bg)
                .map_err(|source| RigError::Render { index, source })?;
            models.push(m);
            backgrounds.push(bg);
        }
        Ok(Self {
            models,
            backgrounds,
            obstacles,
            opts,
        })
    }

    pub fn models(&self) -> &[CameraModel] {
        &self.models
    }

    /// The obstacle-free image of camera `i` (before noise).
    pub fn background(&self, i: usize) -> Option<&[u8]> {
        self.backgrounds.get(i).map(Vec::as_slice)
    }

    /// Capture time of frame set `frame`, nanoseconds from the start.
    pub fn timestamp_ns(&self, frame: u32) -> u64 {
        (f64::from(frame) * 1e9 / self.opts.fps).round() as u64
    }

    /// Renders frame set `frame` into `out` (one RGB24 buffer per camera,
    /// resized as needed) and returns its ground truth.
    pub fn render(&self, frame: u32, out: &mut [Vec<u8>]) -> Result<FrameTruth, RigError> {
        if out.len() != self.models.len() {
            return Err(RigError::Outputs {
                expected: self.models.len(),
                got: out.len(),
            });
        }
        let t_s = f64::from(frame) / self.opts.fps;
        let items: Vec<(Placement, &Patch)> = self
            .obstacles
            .iter()
            .map(|o| (Placement::at(&o.spec, &o.patch, t_s), &o.patch))
            .collect();
        for (i, (m, img)) in self.models.iter().zip(out.iter_mut()).enumerate() {
            img.clear();
            img.extend_from_slice(&self.backgrounds[i]);
            composite(m, &items, img);
            add_noise(img, self.opts.noise_sigma, self.opts.seed, frame, i);
        }
        let obstacles = self
            .obstacles
            .iter()
            .zip(&items)
            .map(|(o, (pl, _))| TruthObstacle::new(&o.spec, pl))
            .collect();
        Ok(FrameTruth {
            frame,
            t_s,
            obstacles,
        })
    }
}
