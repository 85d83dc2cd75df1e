//! halo: a 360° vision obstacle-avoidance companion for PX4 and ArduPilot.
//!
//! Data flows one way: capture → shm → stitch → detect → avoid → link.
//! Pure stages (`stitch`, `detect`, `avoid`) take data in and give data out;
//! [`run`] wires them to the hardware under the [`supervisor`].

pub mod avoid;
pub mod bench;
pub mod cli;
pub mod detect;
pub mod exit;
pub mod gcs;
pub mod geo;
pub mod health;
pub mod latency;
pub mod live;
pub mod logging;
pub mod notify;
pub mod pace;
pub mod pipeline;
pub mod progress;
pub mod run;
pub mod shutdown;
pub mod sim;
pub mod stitch;
pub mod supervisor;
pub mod swarm;

pub use run::{run, Bus, Pipeline, Platform, Reload, RunError};
