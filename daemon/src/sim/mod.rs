//! The rig simulator behind `halo sim-rig`: what the airframe's cameras would
//! see of a real 360° photo, with obstacles composited at known bearings and
//! ranges, and the truth to score the pipeline against.
//!
//! Pure (no I/O): the caller decodes the photo and patches and writes the
//! recording. Obstacles are flat billboards facing the body origin, so an
//! obstacle of height h at range r spans exactly 2·atan(h/2r); each camera
//! ray-casts them from its own `position-m`, so overlaps agree.

pub mod billboard;
mod noise;
pub mod obstacles;
pub mod photo;
pub mod rig;
pub mod scenario;
pub mod survey;
pub mod survey_truth;
pub mod swarm;

pub use billboard::{composite, Placement, TruthObstacle};
pub use noise::add_noise;
pub use obstacles::{parse_obstacles, ObstacleSpec, ObstaclesError, Patch, PatchError};
pub use photo::Photo;
pub use rig::{FrameTruth, Obstacle, Rig, RigError, RigOptions};
pub use scenario::{parse_scenario, Scenario, ScenarioError};
pub use survey::{Aerial, LowTexture, Pose, SurveyCamera};
pub use swarm::{SwarmVehicle, Target};
