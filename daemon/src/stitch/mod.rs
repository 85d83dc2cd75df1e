//! 360° cylindrical panorama stitching: pure code (no I/O, no async).
//!
//! - [`camera_model`]: body-frame direction ↔ pixel for each camera, the
//!   project's one geometry module.
//! - [`mapping`]: panorama pixel ↔ (azimuth, elevation) per CONTRACT.
//! - [`Stitcher`]: per-frame stitch from a precomputed fixed-point LUT with
//!   arc-function blending, gain compensation and a persistent worker pool.
//! - [`render`]: the inverse, camera images from a 360° photo.

mod blend;
pub mod calib;
pub mod camera_model;
mod export;
mod format;
mod gain;
mod kernel;
mod lens;
mod lut;
pub mod mapping;
mod pool;
pub mod render;
mod simd;
mod stitcher;

pub use blend::{arc_weight, edge_weight};
pub use camera_model::{
    az_el_from_direction, direction_from_az_el, CameraModel, CameraModelError, Mat3, Vec3,
};
pub use export::RemapTable;
pub use format::{yuv_to_rgb, InputFormat, InputImage};
pub use mapping::{MappingError, PanoramaMapping};
pub use stitcher::{ErrorKind, StitchError, StitchOptions, StitchStats, Stitcher};
