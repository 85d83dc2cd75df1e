//! The daemon's real pipeline: which stages exist and how they are wired.
//! capture → shm → stitch → detect → avoid → link, each added as it lands.

use crate::run::{BoxFuture, Bus, Pipeline, RunError};
use crate::supervisor::StageSpec;
use halo_config::Airframe;

/// Builds the stages this build has for an airframe.
#[derive(Debug, Default)]
pub struct Daemon {}

impl Pipeline for Daemon {
    fn start<'a>(
        &'a mut self,
        _cfg: &'a Airframe,
        _bus: &'a Bus,
    ) -> BoxFuture<'a, Result<Vec<StageSpec>, RunError>> {
        Box::pin(async { Ok(Vec::new()) })
    }
}
