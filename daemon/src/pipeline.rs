//! The daemon's real pipeline: which stages exist and how they are wired.
//! capture → shm → stitch → detect → avoid → link, each added as it lands.

use crate::run::{Bus, Pipeline, RunError};
use crate::supervisor::StageSpec;
use halo_config::Airframe;

/// Builds the stages this build has for an airframe.
#[derive(Debug, Default)]
pub struct Daemon {}

impl Pipeline for Daemon {
    fn build(&mut self, _cfg: &Airframe, _bus: &Bus) -> Result<Vec<StageSpec>, RunError> {
        Ok(Vec::new())
    }
}
