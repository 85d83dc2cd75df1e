//! One simulated swarm vehicle: its ring as `sim-rig` renders it, with the
//! world-fixed targets composited where they are seen from the vehicle's
//! true pose, plus its survey cameras over the aerial photo.
//!
//! The ring background is the still photo (it does not turn with the
//! heading) and the ring is rendered level: the targets and the survey
//! cameras are what the swarm's ground station consumes.

use super::billboard::{composite, Placement, TruthObstacle};
use super::noise::add_noise;
use super::obstacles::{ObstacleSpec, Patch};
use super::rig::{FrameTruth, Rig, RigError, RigOptions};
use super::scenario::TargetSpec;
use super::survey::{Aerial, Pose, SurveyCamera, SurveyError};
use crate::stitch::camera_model::direction_from_az_el;
use crate::stitch::render::SourceImage;

/// Targets farther than this from the body origin are not drawn (too small
/// to matter, and far beyond the ranging the GCS trusts).
pub const MAX_TARGET_RANGE_M: f64 = 60.0;

/// Near the nadir a billboard's "up" is undefined; `sim-rig` allows ±80°.
const MAX_TARGET_DEPRESSION_DEG: f64 = 80.0;

/// A world-fixed target ready to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    pub spec: TargetSpec,
    pub patch: Patch,
}

/// The billboard of a target standing on the ground, seen from `pose` (level
/// body frame): bearing relative to the heading, range and elevation of its
/// centre. `None` beyond `max_range_m` or too steeply below.
pub fn target_in_body(t: &TargetSpec, pose: &Pose, max_range_m: f64) -> Option<ObstacleSpec> {
    let dn = t.north_m - pose.north_m;
    let de = t.east_m - pose.east_m;
    let ground = dn.hypot(de);
    let drop = pose.alt_m - t.height_m / 2.0;
    let range_m = ground.hypot(drop);
    let elevation_deg = -drop.atan2(ground).to_degrees();
    if range_m > max_range_m || elevation_deg.abs() > MAX_TARGET_DEPRESSION_DEG {
        return None;
    }
    Some(ObstacleSpec {
        class: t.class.clone(),
        image: t.image.clone(),
        crop: t.crop,
        bearing_deg: (de.atan2(dn).to_degrees() - pose.yaw_deg).rem_euclid(360.0),
        elevation_deg,
        ground_m: None,
        range_m,
        height_m: t.height_m,
        velocity_mps: 0.0,
        min_range_m: range_m.min(0.5),
    })
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SwarmSimError {
    #[error(transparent)]
    Rig(#[from] RigError),
    #[error("survey camera {index}: {source}")]
    Survey {
        index: usize,
        #[source]
        source: SurveyError,
    },
}

/// A vehicle's cameras: ring (background rendered once) then survey.
#[derive(Debug)]
pub struct SwarmVehicle {
    rig: Rig,
    survey: Vec<SurveyCamera>,
    opts: RigOptions,
}

impl SwarmVehicle {
    pub fn new(
        ring: &[halo_config::Camera],
        survey: &[halo_config::Camera],
        photo: &SourceImage<'_>,
        opts: RigOptions,
    ) -> Result<Self, SwarmSimError> {
        let rig = Rig::new(ring, photo, Vec::new(), opts)?;
        let survey = survey
            .iter()
            .enumerate()
            .map(|(index, c)| {
                SurveyCamera::new(c).map_err(|source| SwarmSimError::Survey { index, source })
            })
            .collect::<Result<_, _>>()?;
        Ok(Self { rig, survey, opts })
    }

    pub fn survey_cameras(&self) -> &[SurveyCamera] {
        &self.survey
    }

    /// Renders frame set `frame` from the TRUE pose into `out` (ring cameras
    /// then survey cameras, one RGB24 buffer each) and returns the ring's
    /// ground truth: the targets within range whose centre a ring camera sees.
    pub fn render(
        &self,
        frame: u32,
        pose: &Pose,
        aerial: &Aerial,
        targets: &[Target],
        out: &mut [Vec<u8>],
    ) -> Result<FrameTruth, RigError> {
        let ring = self.rig.models();
        let expected = ring.len() + self.survey.len();
        if out.len() != expected {
            return Err(RigError::Outputs {
                expected,
                got: out.len(),
            });
        }
        let t_s = f64::from(frame) / self.opts.fps;
        // Only what the ring sees (its centre in some ring image) is truth.
        let seen = |s: &ObstacleSpec| {
            let d = direction_from_az_el(s.bearing_deg, s.elevation_deg);
            ring.iter()
                .any(|m| m.project_dir(d).is_some_and(|px| m.in_image(px)))
        };
        let specs: Vec<(ObstacleSpec, &Patch)> = targets
            .iter()
            .filter_map(|t| {
                target_in_body(&t.spec, pose, MAX_TARGET_RANGE_M).map(|s| (s, &t.patch))
            })
            .filter(|(s, _)| seen(s))
            .collect();
        let items: Vec<(Placement, &Patch)> = specs
            .iter()
            .map(|(s, p)| (Placement::at(s, p, t_s), *p))
            .collect();
        let (ring_out, survey_out) = out.split_at_mut(ring.len());
        for (i, (m, img)) in ring.iter().zip(ring_out.iter_mut()).enumerate() {
            img.clear();
            img.extend_from_slice(self.rig.background(i).unwrap_or_default());
            composite(m, &items, img);
            add_noise(img, self.opts.noise_sigma, self.opts.seed, frame, i);
        }
        for (k, (cam, img)) in self.survey.iter().zip(survey_out.iter_mut()).enumerate() {
            cam.render(aerial, pose, img);
            let i = ring.len() + k;
            add_noise(img, self.opts.noise_sigma, self.opts.seed, frame, i);
        }
        let obstacles = specs
            .iter()
            .zip(&items)
            .map(|((s, _), (pl, _))| TruthObstacle::new(s, pl))
            .collect();
        Ok(FrameTruth {
            frame,
            t_s,
            obstacles,
        })
    }

    /// Capture time of frame set `frame`, nanoseconds from the start.
    pub fn timestamp_ns(&self, frame: u32) -> u64 {
        self.rig.timestamp_ns(frame)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;

    fn target(n: f64, e: f64) -> TargetSpec {
        TargetSpec {
            class: "car".into(),
            north_m: n,
            east_m: e,
            image: "car.jpg".into(),
            crop: None,
            height_m: 2.0,
        }
    }

    #[test]
    fn a_target_is_placed_relative_to_the_heading() {
        let pose = Pose {
            north_m: 10.0,
            east_m: 0.0,
            alt_m: 21.0,
            yaw_deg: 90.0,
            ..Pose::default()
        };
        // Due north of a vehicle heading east: on its left, 20 m away.
        let s = target_in_body(&target(30.0, 0.0), &pose, 60.0).unwrap();
        assert!((s.bearing_deg - 270.0).abs() < 1e-9, "{}", s.bearing_deg);
        assert!((s.range_m - 20.0f64.hypot(20.0)).abs() < 1e-9);
        assert!((s.elevation_deg + 45.0).abs() < 1e-9);
        assert!(target_in_body(&target(80.0, 0.0), &pose, 60.0).is_none());
        // Straight below: too steep for a billboard.
        assert!(target_in_body(&target(10.0, 1.0), &pose, 60.0).is_none());
    }
}
