//! `halo replay REC --airframe FILE [--link ADDR] [--speed F] [--out-json FILE]`:
//! the full pipeline on a recording, ending when the recording does. A speed
//! factor paces the cameras through iceoryx2 as `halo run --replay` does;
//! `max` runs every frame set in lockstep on recording time (deterministic).

use crate::exit;
use crate::notify::Notifier;
use crate::pipeline::{Counters, Daemon, JsonSink, Options};
use crate::run::Platform;
use crate::shutdown::shutdown_pair;
use halo_hal::clock::MonotonicClock;
use halo_hal::recording::ReadMode;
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
    /// Playback speed factor (1.0 = real time), or `max`: every frame set in
    /// lockstep, deterministic (MAVLink only to `file:` or `udpout:`).
    #[arg(long, default_value = "1.0")]
    pub speed: String,
    /// One JSON line per processed frame set (CONTRACT).
    #[arg(long)]
    pub out_json: Option<PathBuf>,
    /// A damaged recording: replay what comes before the damage instead of
    /// refusing it (exit 65).
    #[arg(long)]
    pub salvage: bool,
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
    let cfg = match super::run::load_for_recording(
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
    let Some(speed) = speed else {
        return lockstep(&cfg, &args, json.as_ref());
    };
    let counters = Arc::new(Counters::default());
    let cameras = cfg.cameras.len() as u64;
    let Some(runtime) = super::run::runtime() else {
        return exit::SOFTWARE;
    };
    runtime.block_on(async move {
        let (trigger, shutdown) = shutdown_pair();
        let c = Arc::clone(&counters);
        // Done once every source has ended and the last frame set was processed.
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(Duration::from_millis(50)).await;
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
        let platform = Platform {
            clock: Arc::new(MonotonicClock),
            notifier: Notifier::disabled(),
            watchdog: None,
            pipeline: Box::new(Daemon::new(Options {
                replay: Some(args.recording.clone()),
                speed: Some(speed),
                json,
                no_link: args.link.is_none(),
                counters: Some(Arc::clone(&counters)),
                record: None,
                tracer: None,
                replay_loop: false,
                salvage: args.salvage,
            })),
            reload: None,
        };
        match crate::run(cfg, platform, shutdown).await {
            Ok(()) => {
                eprintln!(
                    "replayed: {} frame sets stitched, {} processed",
                    counters.frame_sets.load(Ordering::Relaxed),
                    counters.processed.load(Ordering::Relaxed)
                );
                exit::OK
            }
            Err(crate::RunError::Config(m)) => {
                eprintln!("{m}");
                exit::CONFIG
            }
            Err(e) => {
                eprintln!("halo replay: {e}");
                exit::SOFTWARE
            }
        }
    })
}

fn lockstep(cfg: &halo_config::Airframe, args: &ReplayArgs, json: Option<&JsonSink>) -> u8 {
    use crate::pipeline::LockstepError as E;
    use halo_hal::link::LockstepError as L;
    let mode = if args.salvage {
        ReadMode::Salvage
    } else {
        ReadMode::Strict
    };
    match crate::pipeline::lockstep(cfg, &args.recording, mode, json, args.link.is_some()) {
        Ok(r) => {
            eprintln!(
                "replayed in lockstep: {} frame sets, {} MAVLink frames",
                r.frame_sets, r.mavlink_frames
            );
            exit::OK
        }
        Err(e) => {
            eprintln!("halo replay: {e}");
            match e {
                E::Setup(_) | E::Link(L::Config(_)) => exit::CONFIG,
                E::Recording(r) if !r.is_damage() => exit::USAGE,
                E::Recording(_) | E::BadFrame { .. } => exit::DATA,
                E::Link(L::Unsupported(_) | L::Open { .. }) => exit::USAGE,
                E::Stitch(_) | E::Detect(_) | E::Link(_) => exit::SOFTWARE,
            }
        }
    }
}
