//! The command line (CONTRACT "Command line"). Parsing and exit codes live
//! here; each subcommand is a small function over the library.

mod bench;
mod calibrate;
mod calibrate_report;
mod check_config;
mod detect;
mod frames;
mod gcs;
mod import;
mod live;
mod overlay;
mod replay;
mod run;
mod sim_rig;
mod sim_survey;
mod stitch;
mod tool_io;

use crate::exit;
use crate::logging::{self, LogFormat};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "halo",
    version,
    about = "360° vision obstacle detection for PX4 and ArduPilot companions"
)]
pub struct Cli {
    /// Log line format (logs go to stderr).
    #[arg(long, value_enum, default_value = "text", global = true)]
    pub log_format: LogFormat,
    /// No progress bars (they are drawn on stderr only when it is a terminal).
    #[arg(long, short, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the daemon. SIGTERM/SIGINT stop it within 1 s; SIGHUP reloads the airframe file.
    Run(run::RunArgs),
    /// Run the full pipeline on a recording; ends with the recording.
    Replay(replay::ReplayArgs),
    /// Validate airframe files: exit 0, or 78 listing every error.
    CheckConfig {
        /// Airframe files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// Build a recording from image folders (DIR/cam<i>/<n>.png|.jpg, optional DIR/telemetry.csv).
    Import(import::ImportArgs),
    /// Write the stitched panorama (and mask) of one frame set of a recording.
    Stitch(stitch::StitchArgs),
    /// Run the configured detector on one image and print the detections.
    Detect(detect::DetectArgs),
    /// Refine camera extrinsics from image features; print residuals; write the airframe file.
    Calibrate(calibrate::CalibrateArgs),
    /// Measure the pipeline on a recording: fps, latency percentiles, CPU, RSS, allocations.
    Bench(bench::BenchArgs),
    /// Render the airframe's camera ring from a 360° photo, with obstacles and ground truth.
    SimRig(sim_rig::SimRigArgs),
    /// Fly vehicles over an aerial photo: per vehicle a recording (ring with targets, survey cameras), and truth.json.
    SimSurvey(sim_survey::SimSurveyArgs),
    /// Attach to a running daemon's camera frames (HALO_IPC_SERVICE_PREFIX, else halo/<vehicle>) and print per-camera rate and latency.
    Frames(frames::FramesArgs),
    /// The swarm's ground station: every vehicle over Zenoh → vehicles.json, targets.geojson, mosaic.png + .pgw.
    Gcs(gcs::GcsArgs),
}

/// Parse, run, and map the outcome to a CONTRACT exit code.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() {
                exit::USAGE
            } else {
                exit::OK
            });
        }
    };
    logging::init(cli.log_format);
    crate::progress::set_quiet(cli.quiet);
    ExitCode::from(match cli.command {
        Command::Run(args) => run::main(args),
        Command::Replay(args) => replay::main(args),
        Command::CheckConfig { files } => check_config::main(&files),
        Command::Import(args) => import::main(args),
        Command::Stitch(args) => stitch::main(args),
        Command::Detect(args) => detect::main(args),
        Command::Calibrate(args) => calibrate::main(args),
        Command::SimRig(args) => sim_rig::main(args),
        Command::SimSurvey(args) => sim_survey::main(args),
        Command::Bench(args) => bench::main(args),
        Command::Frames(args) => frames::main(&args),
        Command::Gcs(args) => gcs::main(args),
    })
}
