//! The `halo sim-survey` scenario TOML: an aerial photo as flat ground,
//! vehicles flying waypoint tracks with a deterministic reported-pose error,
//! and world-fixed targets. See tests/fixtures/swarm/scenario.toml.

use super::noise::splitmix;
use super::survey::{LowTexture, Pose};
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct AerialSpec {
    /// North-up photo, relative to the scenario file.
    pub image: PathBuf,
    /// Metres per pixel.
    pub gsd_m: f64,
    /// WGS84 position of the photo's centre.
    pub origin_lat_deg: f64,
    pub origin_lon_deg: f64,
    /// Height of the ground plane above mean sea level.
    #[serde(default)]
    pub ground_amsl_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Waypoint {
    pub t_s: f64,
    pub north_m: f64,
    pub east_m: f64,
    /// Above the ground plane.
    pub alt_m: f64,
    pub yaw_deg: f64,
    #[serde(default)]
    pub roll_deg: f64,
    #[serde(default)]
    pub pitch_deg: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct VehicleSpec {
    pub id: String,
    /// Airframe of this vehicle, relative to the scenario (else `--airframe`).
    #[serde(default)]
    pub airframe: Option<PathBuf>,
    /// Standard deviation of the reported position, per axis, metres.
    #[serde(default)]
    pub gps_noise_m: f64,
    /// Standard deviation of the reported heading.
    #[serde(default)]
    pub yaw_noise_deg: f64,
    #[serde(default)]
    pub seed: u64,
    pub waypoint: Vec<Waypoint>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct TargetSpec {
    pub class: String,
    pub north_m: f64,
    pub east_m: f64,
    /// Billboard photo, relative to the scenario file.
    pub image: PathBuf,
    #[serde(default)]
    pub crop: Option<[u32; 4]>,
    #[serde(default = "default_height")]
    pub height_m: f64,
}

fn default_height() -> f64 {
    1.7
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Scenario {
    pub aerial: AerialSpec,
    #[serde(default)]
    pub low_texture: Vec<LowTexture>,
    pub vehicle: Vec<VehicleSpec>,
    #[serde(default)]
    pub target: Vec<TargetSpec>,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioError {
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// Every rule broken, one `file: field = value (rule)` line each.
    #[error("{}", .0.join("\n"))]
    Invalid(Vec<String>),
}

/// Parses and validates a scenario; `path` names it in errors and anchors
/// relative paths.
pub fn parse_scenario(path: &Path, text: &str) -> Result<Scenario, ScenarioError> {
    let mut s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut errors = Vec::new();
    let mut bad = |field: String, value: String, rule: &str| {
        errors.push(format!("{}: {field} = {value} ({rule})", path.display()));
    };
    let a = &s.aerial;
    if !(a.gsd_m.is_finite() && a.gsd_m > 0.0) {
        bad("aerial.gsd-m".into(), a.gsd_m.to_string(), "must be > 0");
    }
    if !(-85.0..=85.0).contains(&a.origin_lat_deg) {
        bad(
            "aerial.origin-lat-deg".into(),
            a.origin_lat_deg.to_string(),
            "must lie in [-85, 85]",
        );
    }
    if !(-180.0..=180.0).contains(&a.origin_lon_deg) {
        bad(
            "aerial.origin-lon-deg".into(),
            a.origin_lon_deg.to_string(),
            "must lie in [-180, 180]",
        );
    }
    for (i, r) in s.low_texture.iter().enumerate() {
        for (f, v) in [("north-m", r.north_m), ("east-m", r.east_m)] {
            if !(v[0].is_finite() && v[1].is_finite() && v[0] < v[1]) {
                bad(
                    format!("low-texture[{i}].{f}"),
                    format!("{v:?}"),
                    "needs min < max",
                );
            }
        }
    }
    if s.vehicle.is_empty() {
        bad("vehicle".into(), "[]".into(), "at least one vehicle");
    }
    for (i, v) in s.vehicle.iter().enumerate() {
        let ok_id = !v.id.is_empty()
            && v.id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !ok_id {
            bad(
                format!("vehicle[{i}].id"),
                format!("{:?}", v.id),
                "letters, digits, - and _ only",
            );
        }
        if s.vehicle[..i].iter().any(|o| o.id == v.id) {
            bad(
                format!("vehicle[{i}].id"),
                format!("{:?}", v.id),
                "duplicate",
            );
        }
        for (f, x) in [
            ("gps-noise-m", v.gps_noise_m),
            ("yaw-noise-deg", v.yaw_noise_deg),
        ] {
            if !(x.is_finite() && x >= 0.0) {
                bad(format!("vehicle[{i}].{f}"), x.to_string(), "must be >= 0");
            }
        }
        if v.waypoint.is_empty() {
            bad(
                format!("vehicle[{i}].waypoint"),
                "[]".into(),
                "at least one",
            );
        }
        for (k, w) in v.waypoint.iter().enumerate() {
            let all = [w.t_s, w.north_m, w.east_m, w.alt_m, w.yaw_deg];
            if !all.iter().all(|x| x.is_finite()) {
                bad(
                    format!("vehicle[{i}].waypoint[{k}]"),
                    format!("{w:?}"),
                    "must be finite",
                );
            }
            if !(w.alt_m.is_finite() && w.alt_m > 0.0) {
                bad(
                    format!("vehicle[{i}].waypoint[{k}].alt-m"),
                    w.alt_m.to_string(),
                    "must be > 0",
                );
            }
            // A survey drone flies near level; steep angles are not what this models.
            for (f, x) in [("roll-deg", w.roll_deg), ("pitch-deg", w.pitch_deg)] {
                if !(-30.0..=30.0).contains(&x) {
                    bad(
                        format!("vehicle[{i}].waypoint[{k}].{f}"),
                        x.to_string(),
                        "must lie in [-30, 30]",
                    );
                }
            }
            if k > 0
                && w.t_s.partial_cmp(&v.waypoint[k - 1].t_s) != Some(std::cmp::Ordering::Greater)
            {
                bad(
                    format!("vehicle[{i}].waypoint[{k}].t-s"),
                    w.t_s.to_string(),
                    "must increase",
                );
            }
        }
    }
    for (i, t) in s.target.iter().enumerate() {
        if t.class.is_empty() {
            bad(
                format!("target[{i}].class"),
                "\"\"".into(),
                "must not be empty",
            );
        }
        if !(t.north_m.is_finite() && t.east_m.is_finite()) {
            bad(
                format!("target[{i}]"),
                format!("{}, {}", t.north_m, t.east_m),
                "must be finite",
            );
        }
        if !(t.height_m.is_finite() && t.height_m > 0.0) {
            bad(
                format!("target[{i}].height-m"),
                t.height_m.to_string(),
                "must be > 0",
            );
        }
    }
    if !errors.is_empty() {
        return Err(ScenarioError::Invalid(errors));
    }
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    let join = |p: &mut PathBuf| {
        if p.is_relative() {
            *p = base.join(&*p);
        }
    };
    join(&mut s.aerial.image);
    for t in &mut s.target {
        join(&mut t.image);
    }
    for v in &mut s.vehicle {
        if let Some(a) = &mut v.airframe {
            join(a);
        }
    }
    Ok(s)
}

/// Shortest signed difference b − a of two angles, degrees.
fn angle_diff(a: f64, b: f64) -> f64 {
    (b - a + 180.0).rem_euclid(360.0) - 180.0
}

impl VehicleSpec {
    /// True pose at `t_s` (linear between waypoints, held before the first
    /// and after the last) and NED velocity, m/s.
    pub fn pose_at(&self, t_s: f64) -> (Pose, [f64; 3]) {
        let wp = &self.waypoint;
        let Some(first) = wp.first() else {
            return (Pose::default(), [0.0; 3]);
        };
        let k = wp.partition_point(|w| w.t_s <= t_s);
        let (a, b) = if k == 0 {
            (first, first)
        } else if k >= wp.len() {
            (&wp[wp.len() - 1], &wp[wp.len() - 1])
        } else {
            (&wp[k - 1], &wp[k])
        };
        let dt = b.t_s - a.t_s;
        let f = if dt > 0.0 { (t_s - a.t_s) / dt } else { 0.0 };
        let lerp = |x: f64, y: f64| x + (y - x) * f;
        let pose = Pose {
            north_m: lerp(a.north_m, b.north_m),
            east_m: lerp(a.east_m, b.east_m),
            alt_m: lerp(a.alt_m, b.alt_m),
            roll_deg: lerp(a.roll_deg, b.roll_deg),
            pitch_deg: lerp(a.pitch_deg, b.pitch_deg),
            yaw_deg: (a.yaw_deg + angle_diff(a.yaw_deg, b.yaw_deg) * f).rem_euclid(360.0),
        };
        let vel = if dt > 0.0 {
            [
                (b.north_m - a.north_m) / dt,
                (b.east_m - a.east_m) / dt,
                -(b.alt_m - a.alt_m) / dt,
            ]
        } else {
            [0.0; 3]
        };
        (pose, vel)
    }

    /// The pose the vehicle reports at frame `frame`: the true one with
    /// Gaussian position (north, east) and heading errors, a pure function of
    /// (seed, frame) so reruns agree.
    pub fn reported(&self, truth: &Pose, frame: u32) -> Pose {
        let mut state = splitmix(self.seed ^ (u64::from(frame) << 24) ^ 0x5eed);
        let mut gauss = || {
            // Box–Muller on two 53-bit uniforms in (0, 1].
            state = splitmix(state);
            let u1 = ((state >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
            state = splitmix(state);
            let u2 = (state >> 11) as f64 / (1u64 << 53) as f64;
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        };
        let (dn, de, dy) = (gauss(), gauss(), gauss());
        Pose {
            north_m: truth.north_m + dn * self.gps_noise_m,
            east_m: truth.east_m + de * self.gps_noise_m,
            yaw_deg: (truth.yaw_deg + dy * self.yaw_noise_deg).rem_euclid(360.0),
            ..*truth
        }
    }
}

#[cfg(test)]
#[path = "scenario_tests.rs"]
mod tests;
