//! `halo replay REC --airframe FILE [--link ADDR] [--speed F|max] [--out-json FILE]`:
//! the daemon's stage graph on a recording, ending when the recording does,
//! with the vehicle taken from the recording's `/vehicle_state`. A speed
//! factor runs the stages on threads on a scaled clock, as `halo run
//! --replay` does; `max` steps the same stages on virtual time
//! (deterministic: the same recording gives the same bytes).

use crate::exit;
use crate::pipeline::replay::ReplayStart;
use crate::pipeline::{Counters, Daemon, JsonSink, Options};
use crate::run::{Platform, RunError};
use crate::shutdown::shutdown_pair;
use halo_hal::clock::ScaledClock;
use halo_hal::recording::{camera_span, ReadMode};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The recording.
    pub recording: PathBuf,
    #[arg(long)]
    pub airframe: PathBuf,
    /// Send MAVLink here (default: no link).
    #[arg(long)]
    pub link: Option<String>,
    /// Playback speed factor (1.0 = real time), or `max`: every frame set on
    /// virtual time, deterministic (MAVLink only to `file:` or `udpout:`).
    #[arg(long, default_value = "1.0")]
    pub speed: String,
    /// One JSON line per processed frame set (CONTRACT).
    #[arg(long)]
    pub out_json: Option<PathBuf>,
    /// A damaged recording: replay what comes before the damage instead of
    /// refusing it (exit 65).
    #[arg(long)]
    pub salvage: bool,
    /// Serve the Foxglove WebSocket live view on IP:PORT (or PORT, on
    /// loopback) while replaying
    /// (overrides `live.address`). It only watches: `--speed max` output
    /// stays byte for byte the same.
    #[arg(long, value_name = "ADDR")]
    pub live: Option<String>,
}

pub fn main(args: ReplayArgs) -> u8 {
    let speed = match args.speed.as_str() {
        "max" => None,
        s => match s.parse::<f64>() {
            Ok(f) if f.is_finite() && f > 0.0 => Some(f),
            _ => {
                eprintln!("halo replay: --speed must be a positive number, got {s:?}");
                return exit::USAGE;
            }
        },
    };
    let mut cfg = match super::run::load_for_recording(
        "replay",
        &args.airframe,
        args.link.as_deref(),
        &args.recording,
        args.salvage,
    ) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let json = match &args.out_json {
        None => None,
        Some(p) => match std::fs::File::create(p) {
            Ok(f) => Some(JsonSink::new(Box::new(std::io::BufWriter::new(f)))),
            Err(e) => {
                eprintln!("halo replay: cannot create {}: {e}", p.display());
                return exit::USAGE;
            }
        },
    };
    let live = match super::live::start("replay", &mut cfg, args.live.as_deref()) {
        Ok(l) => l,
        Err(code) => return code,
    };
    let swarm = match super::live::start_swarm("replay", &cfg) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let counters = Arc::new(Counters::default());
    let opts = Options {
        live: live.clone(),
        swarm: swarm.clone(),
        replay: Some(args.recording.clone()),
        virtual_time: speed.is_none(),
        json,
        no_link: args.link.is_none(),
        recorded_vehicle: true,
        counters: Some(Arc::clone(&counters)),
        salvage: args.salvage,
        ..Options::default()
    };
    let mode = if args.salvage {
        ReadMode::Salvage
    } else {
        ReadMode::Strict
    };
    let platform = match speed {
        None => {
            let span = match camera_span(&args.recording, mode) {
                Ok(Some(s)) => s,
                Ok(None) => {
                    eprintln!(
                        "halo replay: {}: no camera frames",
                        args.recording.display()
                    );
                    return exit::DATA;
                }
                Err(e) => {
                    eprintln!("halo replay: {e}");
                    return exit::DATA;
                }
            };
            Platform::virtual_time(
                ReplayStart::virtual_start_ns(&span),
                Box::new(Daemon::new(opts)),
            )
        }
        Some(f) => Platform {
            fail_fast: true,
            ..Platform::new(Arc::new(ScaledClock::new(f)), Box::new(Daemon::new(opts)))
        },
    };
    let Some(runtime) = super::run::runtime() else {
        return exit::SOFTWARE;
    };
    let virtual_time = speed.is_none();
    let watched = live.clone();
    let code = runtime.block_on(async move {
        let (trigger, shutdown) = shutdown_pair();
        let c = Arc::clone(&counters);
        let progress = crate::progress::bar("replay", None, "frame sets processed");
        {
            let (c, progress) = (Arc::clone(&counters), progress.clone());
            tokio::spawn(async move {
                let mut tick = tokio::time::interval(Duration::from_millis(100));
                loop {
                    tick.tick().await;
                    progress.set_position(c.processed.load(Ordering::Relaxed));
                }
            });
        }
        // Real time: done once every source has ended and the last frame set
        // was processed (virtual time ends by itself).
        tokio::spawn(async move {
            if virtual_time {
                let _ = tokio::signal::ctrl_c().await;
                trigger.trigger();
                return;
            }
            loop {
                tokio::time::sleep(Duration::from_millis(50)).await;
                // Every capture stage (ring and survey) has ended; none
                // counted yet means the graph has not started.
                let cameras = match c.capture_stages.load(Ordering::Relaxed) {
                    0 => u64::MAX,
                    n => n,
                };
                let ended = c.sources_ended.load(Ordering::Relaxed) >= cameras;
                let last = c.last_set_ns.load(Ordering::Relaxed);
                let done = c.last_processed_set_ns.load(Ordering::Relaxed);
                if ended && (last == 0 || done == last) {
                    tokio::time::sleep(Duration::from_millis(200)).await;
                    trigger.trigger();
                    return;
                }
            }
        });
        let result = crate::run(cfg, platform, shutdown).await;
        progress.finish_and_clear();
        match result {
            Ok(()) => {
                eprintln!(
                    "replayed: {} frame sets stitched, {} processed, {} frames dropped",
                    counters.frame_sets.load(Ordering::Relaxed),
                    counters.processed.load(Ordering::Relaxed),
                    counters.frames_dropped.load(Ordering::Relaxed),
                );
                if let Some(l) = watched {
                    let (sent, dropped) = l.stats();
                    eprintln!("live view: {sent} frame sets sent, {dropped} dropped (worker busy)");
                }
                exit::OK
            }
            Err(e) => {
                eprintln!("halo replay: {e}");
                match e {
                    RunError::Config(_) => exit::CONFIG,
                    RunError::Usage(_) => exit::USAGE,
                    RunError::Input(_) => exit::DATA,
                    RunError::Io(_) => exit::SOFTWARE,
                }
            }
        }
    });
    if let Some(l) = live {
        l.close();
    }
    if let Some(s) = swarm {
        s.close();
    }
    code
}
