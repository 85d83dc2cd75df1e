//! The `--obstacles` TOML: what to composite, where, and how it moves.
//!
//! ```toml
//! [[obstacle]]
//! class = "person"                 # ground-truth label (COCO name)
//! image = "../detect/person.jpg"   # patch photo, relative to this file
//! crop = [190, 100, 275, 375]      # optional [x1, y1, x2, y2] in the photo, pixels
//! bearing-deg = 40.0               # of the billboard centre, body frame
//! elevation-deg = -2.0             # of the billboard CENTRE (default 0)
//! ground-m = 1.0                   # optional: body origin this high above flat
//!                                  # ground; the billboard stands on it at every
//!                                  # range (elevation-deg is then ignored)
//! range-m = 8.0                    # body origin to the billboard centre at t = 0
//! height-m = 1.75                  # real-world height; width follows the crop's aspect
//! velocity-mps = -2.0              # optional radial speed, negative = approaching
//! min-range-m = 0.5                # optional: an approach stops here
//! ```

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// One obstacle as the file describes it (paths resolved against the file).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct ObstacleSpec {
    pub class: String,
    pub image: PathBuf,
    #[serde(default)]
    pub crop: Option<[u32; 4]>,
    pub bearing_deg: f64,
    #[serde(default)]
    pub elevation_deg: f64,
    /// Height of the body origin above flat ground the billboard stands on.
    #[serde(default)]
    pub ground_m: Option<f64>,
    pub range_m: f64,
    pub height_m: f64,
    #[serde(default)]
    pub velocity_mps: f64,
    #[serde(default = "default_min_range")]
    pub min_range_m: f64,
}

fn default_min_range() -> f64 {
    0.5
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObstaclesFile {
    #[serde(default)]
    obstacle: Vec<ObstacleSpec>,
}

/// Errors reading an obstacles file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ObstaclesError {
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// Every rule broken, one `file: field = value (rule)` line each.
    #[error("{}", .0.join("\n"))]
    Invalid(Vec<String>),
}

/// Parses and validates the obstacles file text; `path` names it in errors
/// and anchors relative `image` paths.
pub fn parse_obstacles(path: &Path, text: &str) -> Result<Vec<ObstacleSpec>, ObstaclesError> {
    let file: ObstaclesFile = toml::from_str(text).map_err(|e| ObstaclesError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    let mut errors = Vec::new();
    let mut out = Vec::with_capacity(file.obstacle.len());
    for (i, mut o) in file.obstacle.into_iter().enumerate() {
        let mut bad = |field: &str, value: String, rule: &str| {
            errors.push(format!(
                "{}: obstacle[{i}].{field} = {value} ({rule})",
                path.display()
            ));
        };
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if o.class.is_empty() {
            bad("class", "\"\"".into(), "must not be empty");
        }
        if !o.bearing_deg.is_finite() {
            bad("bearing-deg", o.bearing_deg.to_string(), "must be finite");
        }
        // Near the zenith the billboard's "up" is undefined.
        if !(o.elevation_deg.is_finite() && o.elevation_deg.abs() <= 80.0) {
            bad(
                "elevation-deg",
                o.elevation_deg.to_string(),
                "must lie in [-80, 80]",
            );
        }
        if let Some(g) = o.ground_m {
            if !(g.is_finite() && g >= 0.0) {
                bad("ground-m", g.to_string(), "must be finite and >= 0");
            }
        }
        if !positive(o.range_m) {
            bad("range-m", o.range_m.to_string(), "must be > 0");
        }
        if !positive(o.height_m) {
            bad("height-m", o.height_m.to_string(), "must be > 0");
        }
        if !o.velocity_mps.is_finite() {
            bad("velocity-mps", o.velocity_mps.to_string(), "must be finite");
        }
        if !positive(o.min_range_m) {
            bad("min-range-m", o.min_range_m.to_string(), "must be > 0");
        }
        if let Some([x1, y1, x2, y2]) = o.crop {
            if x1 >= x2 || y1 >= y2 {
                bad(
                    "crop",
                    format!("[{x1}, {y1}, {x2}, {y2}]"),
                    "needs x1 < x2 and y1 < y2",
                );
            }
        }
        o.bearing_deg = o.bearing_deg.rem_euclid(360.0);
        if o.image.is_relative() {
            o.image = base.join(&o.image);
        }
        out.push(o);
    }
    if errors.is_empty() {
        Ok(out)
    } else {
        Err(ObstaclesError::Invalid(errors))
    }
}

/// An obstacle's picture: RGB24, already cropped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Patch {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// Errors cutting a patch out of its photo.
#[derive(Debug, thiserror::Error, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum PatchError {
    #[error("crop [{x1}, {y1}, {x2}, {y2}] exceeds the {width}x{height} image")]
    CropOutside {
        x1: u32,
        y1: u32,
        x2: u32,
        y2: u32,
        width: u32,
        height: u32,
    },
    #[error("image buffer is {got} bytes, {width}x{height} RGB24 needs {expected}")]
    Size {
        width: u32,
        height: u32,
        expected: usize,
        got: usize,
    },
}

impl Patch {
    /// Cuts `crop` (the whole image when `None`) out of an RGB24 image.
    pub fn cut(
        width: u32,
        height: u32,
        rgb: &[u8],
        crop: Option<[u32; 4]>,
    ) -> Result<Self, PatchError> {
        let expected = width as usize * height as usize * 3;
        if rgb.len() != expected || width == 0 || height == 0 {
            return Err(PatchError::Size {
                width,
                height,
                expected,
                got: rgb.len(),
            });
        }
        let [x1, y1, x2, y2] = crop.unwrap_or([0, 0, width, height]);
        if x1 >= x2 || y1 >= y2 || x2 > width || y2 > height {
            return Err(PatchError::CropOutside {
                x1,
                y1,
                x2,
                y2,
                width,
                height,
            });
        }
        let (w, row) = ((x2 - x1) as usize, width as usize * 3);
        let mut out = Vec::with_capacity(w * (y2 - y1) as usize * 3);
        for y in y1 as usize..y2 as usize {
            let s = y * row + x1 as usize * 3;
            out.extend_from_slice(&rgb[s..s + w * 3]);
        }
        Ok(Self {
            width: x2 - x1,
            height: y2 - y1,
            rgb: out,
        })
    }

    /// Bilinear sample at a continuous position (pixel centres at +0.5), clamped.
    pub fn sample(&self, x: f64, y: f64) -> [u8; 3] {
        let (w, h) = (i64::from(self.width), i64::from(self.height));
        let (u, v) = (x - 0.5, y - 0.5);
        let (x0, y0) = (u.floor(), v.floor());
        let (fx, fy) = (u - x0, v - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let px = |x: i64, y: i64| {
            let i = (y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize * 3;
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        };
        let (a, b, c, d) = (
            px(x0, y0),
            px(x0 + 1, y0),
            px(x0, y0 + 1),
            px(x0 + 1, y0 + 1),
        );
        crate::stitch::render::bilinear_rgb([a, b, c, d], fx, fy)
    }
}
