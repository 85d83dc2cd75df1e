//! `halo gcs`: the swarm's ground station (CONTRACT). Subscribes over Zenoh
//! to every vehicle's `halo/<vehicle>/…` keys and keeps DIR's files up to
//! date; SIGTERM/SIGINT write them a last time and exit 0.

use crate::exit;
use crate::gcs::fusion::FusionParams;
use crate::gcs::mosaic::MosaicParams;
use crate::gcs::station::{self, StationParams};
use crate::swarm::Join;
use clap::Args;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Listened on when neither --connect nor --listen is given: loopback, so
/// a station started without thought exposes nothing.
const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

#[derive(Debug, Args)]
pub struct GcsArgs {
    /// Zenoh endpoint to connect to (a router, or a vehicle that listens), e.g. tcp/10.0.0.2:7447. Repeatable.
    #[arg(long)]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on for vehicles, e.g. tcp/0.0.0.0:7447. Repeatable [default: tcp/127.0.0.1:7447 when no --connect either].
    #[arg(long)]
    pub listen: Vec<String>,
    /// Directory kept up to date: vehicles.json, targets.geojson, mosaic.png + mosaic.pgw, keyframes.json, stats.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Stop after this many seconds (else at SIGTERM/SIGINT).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Zenoh session mode.
    #[arg(long, default_value = "peer", value_parser = ["peer", "client"])]
    pub mode: String,
    /// Find vehicles by UDP multicast scouting too (off: only the endpoints).
    #[arg(long)]
    pub multicast_scouting: bool,
    /// A vehicle not heard from for this long is STALE, seconds.
    #[arg(long, default_value_t = 3.0)]
    pub stale_after: f64,
    /// Same class within this many metres (and --fuse-window) is one target.
    #[arg(long, default_value_t = 8.0)]
    pub fuse_m: f64,
    /// A target not seen for this long takes no new tracks, seconds.
    #[arg(long, default_value_t = 30.0)]
    pub fuse_window: f64,
    /// Mosaic ground resolution, metres per pixel [default: from the first keyframe].
    #[arg(long)]
    pub gsd_m: Option<f64>,
    /// Keyframes that may wait for the mosaic (registering is the station's
    /// heaviest work); one arriving when they are all waiting is dropped and
    /// counted in stats.json.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u16).range(1..=4096))]
    pub keyframe_queue: u16,
    /// Serve targets, vehicles and the mosaic over the Foxglove WebSocket
    /// protocol on IP:PORT, or PORT on loopback (Foxglove's Map panel).
    #[arg(long)]
    pub live: Option<String>,
}

pub fn main(a: GcsArgs) -> u8 {
    for (what, v) in [
        ("--stale-after", a.stale_after),
        ("--fuse-m", a.fuse_m),
        ("--fuse-window", a.fuse_window),
    ] {
        if !(v.is_finite() && v > 0.0) {
            eprintln!("halo gcs: {what} must be positive, got {v}");
            return exit::USAGE;
        }
    }
    if let Some(bad) = a
        .connect
        .iter()
        .chain(&a.listen)
        .find(|e| !e.starts_with("tcp/"))
    {
        eprintln!("halo gcs: {bad:?} is not a tcp/HOST:PORT endpoint");
        return exit::USAGE;
    }
    let mut listen = a.listen.clone();
    if listen.is_empty() && a.connect.is_empty() {
        listen.push(DEFAULT_LISTEN.to_string());
    }
    let live = match a.live.as_deref().map(parse_live) {
        None => None,
        Some(None) => {
            eprintln!("halo gcs: --live must be IP:PORT or PORT (loopback)");
            return exit::USAGE;
        }
        Some(Some(addr)) => match crate::gcs::live::GcsLive::start(addr) {
            Ok(l) => Some(Arc::new(l)),
            Err(e) => {
                eprintln!("halo gcs: --live {addr}: {e}");
                return super::tool_io::CANT_CREATE;
            }
        },
    };
    let mut mosaic = MosaicParams::default();
    if let Some(g) = a.gsd_m {
        mosaic.gsd_m = g;
    }
    let p = StationParams {
        join: Join {
            mode: a.mode.clone(),
            connect: a.connect.clone(),
            listen: listen.clone(),
            multicast_scouting: a.multicast_scouting,
        },
        out: a.out.clone(),
        stale_after_s: a.stale_after,
        fusion: FusionParams {
            distance_m: a.fuse_m,
            window_s: a.fuse_window,
        },
        mosaic,
        tty: std::io::stderr().is_terminal(),
        keyframe_queue: usize::from(a.keyframe_queue),
        live: live.clone(),
    };
    let stop = Arc::new(AtomicBool::new(false));
    if let Err(e) = watch_signals(Arc::clone(&stop)) {
        eprintln!("halo gcs: cannot install signal handlers: {e}");
        return exit::SOFTWARE;
    }
    tracing::info!(listen = ?listen, connect = ?a.connect, out = %a.out.display(), "ground station up");
    let result = station::run(&p, &stop, a.duration.map(Duration::from_secs_f64));
    if let Some(l) = live {
        l.close();
    }
    match result {
        Ok(s) => {
            eprintln!(
                "halo gcs: {} vehicles, {} targets, {} keyframes, {} messages",
                s.vehicles, s.targets, s.keyframes, s.messages
            );
            exit::OK
        }
        Err(e) => {
            eprintln!("halo gcs: {e}");
            match e {
                station::GcsError::Write { .. } => super::tool_io::CANT_CREATE,
                _ => 69,
            }
        }
    }
}

/// A bare port binds loopback: the default never exposes the station.
fn parse_live(a: &str) -> Option<std::net::SocketAddr> {
    a.parse().ok().or_else(|| {
        a.parse::<u16>()
            .ok()
            .map(|p| std::net::SocketAddr::from((std::net::Ipv4Addr::LOCALHOST, p)))
    })
}

/// SIGTERM/SIGINT set `stop` (on a thread with a small runtime of its own).
fn watch_signals(stop: Arc<AtomicBool>) -> std::io::Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .build()?;
    let (mut term, mut int) = rt.block_on(async {
        use tokio::signal::unix::{signal, SignalKind};
        Ok::<_, std::io::Error>((
            signal(SignalKind::terminate())?,
            signal(SignalKind::interrupt())?,
        ))
    })?;
    std::thread::Builder::new()
        .name("halo-gcs-signals".into())
        .spawn(move || {
            rt.block_on(async {
                tokio::select! {
                    _ = term.recv() => {}
                    _ = int.recv() => {}
                }
            });
            stop.store(true, Ordering::Relaxed);
        })?;
    Ok(())
}
