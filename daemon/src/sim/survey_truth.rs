//! `truth.json` of `halo sim-survey`: what the recordings do NOT say (true
//! poses, target positions, the aerial's geo-reference, which frames look at
//! featureless ground), to score the ground station against.

use super::scenario::{Scenario, VehicleSpec};
use super::survey::{Aerial, LowTexture, Pose};
use super::swarm::{SwarmVehicle, Target};
use serde::Serialize;

/// Frames whose survey footprint is at least this much low-texture ground
/// are listed in `low_texture_frames`.
pub const LOW_TEXTURE_SHARE: f64 = 0.5;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseTruth {
    pub frame: u32,
    pub t_s: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Above the ground plane.
    pub alt_m: f64,
    pub amsl_m: f64,
    pub north_m: f64,
    pub east_m: f64,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
    /// Share of the first survey camera's image over low-texture ground (0 without one).
    pub low_texture_share: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VehicleTruth {
    pub id: String,
    /// File name of its recording, beside truth.json.
    pub recording: String,
    pub gps_noise_m: f64,
    pub yaw_noise_deg: f64,
    pub low_texture_frames: Vec<u32>,
    pub frames: Vec<PoseTruth>,
}

impl VehicleTruth {
    pub fn new(v: &VehicleSpec, recording: String) -> Self {
        Self {
            id: v.id.clone(),
            recording,
            gps_noise_m: v.gps_noise_m,
            yaw_noise_deg: v.yaw_noise_deg,
            low_texture_frames: Vec::new(),
            frames: Vec::new(),
        }
    }

    /// Records frame `frame`'s true pose.
    pub fn push(
        &mut self,
        frame: u32,
        t_s: f64,
        pose: &Pose,
        world: &World<'_>,
        sim: &SwarmVehicle,
    ) {
        let (lat_deg, lon_deg) = world.aerial.frame().to_lat_lon([pose.north_m, pose.east_m]);
        let share = sim.survey_cameras().first().map_or(0.0, |c| {
            c.low_texture_share(pose, &world.scenario.low_texture)
        });
        if share >= LOW_TEXTURE_SHARE {
            self.low_texture_frames.push(frame);
        }
        self.frames.push(PoseTruth {
            frame,
            t_s,
            lat_deg,
            lon_deg,
            alt_m: pose.alt_m,
            amsl_m: world.scenario.aerial.ground_amsl_m + pose.alt_m,
            north_m: pose.north_m,
            east_m: pose.east_m,
            roll_deg: pose.roll_deg,
            pitch_deg: pose.pitch_deg,
            yaw_deg: pose.yaw_deg,
            low_texture_share: share,
        });
    }
}

/// What every vehicle of a run shares.
#[derive(Debug, Clone, Copy)]
pub struct World<'a> {
    pub aerial: &'a Aerial,
    pub targets: &'a [Target],
    pub scenario: &'a Scenario,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AerialTruth {
    pub image: String,
    pub width: u32,
    pub height: u32,
    pub gsd_m: f64,
    /// The image centre.
    pub origin_lat_deg: f64,
    pub origin_lon_deg: f64,
    pub ground_amsl_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetTruth {
    pub class: String,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub north_m: f64,
    pub east_m: f64,
    pub height_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SurveyTruth {
    pub fps: f64,
    pub frames: u32,
    /// Targets farther than this are not drawn nor in `/ground_truth`.
    pub max_target_range_m: f64,
    pub aerial: AerialTruth,
    pub low_texture: Vec<LowTextureTruth>,
    pub targets: Vec<TargetTruth>,
    pub vehicles: Vec<VehicleTruth>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LowTextureTruth {
    pub north_m: [f64; 2],
    pub east_m: [f64; 2],
    pub rgb: [u8; 3],
}

impl From<&LowTexture> for LowTextureTruth {
    fn from(r: &LowTexture) -> Self {
        Self {
            north_m: r.north_m,
            east_m: r.east_m,
            rgb: r.rgb,
        }
    }
}

/// The whole document.
pub fn document(
    world: &World<'_>,
    fps: f64,
    frames: u32,
    vehicles: Vec<VehicleTruth>,
) -> SurveyTruth {
    let a = world.aerial;
    let f = a.frame();
    SurveyTruth {
        fps,
        frames,
        max_target_range_m: super::swarm::MAX_TARGET_RANGE_M,
        aerial: AerialTruth {
            image: world.scenario.aerial.image.display().to_string(),
            width: a.width,
            height: a.height,
            gsd_m: a.gsd_m,
            origin_lat_deg: a.origin_lat_deg,
            origin_lon_deg: a.origin_lon_deg,
            ground_amsl_m: world.scenario.aerial.ground_amsl_m,
        },
        low_texture: world.scenario.low_texture.iter().map(Into::into).collect(),
        targets: world
            .targets
            .iter()
            .map(|t| {
                let (lat_deg, lon_deg) = f.to_lat_lon([t.spec.north_m, t.spec.east_m]);
                TargetTruth {
                    class: t.spec.class.clone(),
                    lat_deg,
                    lon_deg,
                    north_m: t.spec.north_m,
                    east_m: t.spec.east_m,
                    height_m: t.spec.height_m,
                }
            })
            .collect(),
        vehicles,
    }
}
