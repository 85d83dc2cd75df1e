//! `halo run`: config first (exit 78 before any hardware is touched), then the
//! runtime, signals, and [`crate::run`].

use crate::exit;
use crate::notify::{self, Notifier};
use crate::run::{Platform, Reload};
use crate::shutdown::shutdown_pair;
use halo_config::{Airframe, ConfigErrors, FieldError, LinkAddress};
use halo_hal::clock::MonotonicClock;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Airframe file.
    #[arg(long)]
    pub airframe: PathBuf,
    /// Take camera frames from this recording instead of V4L2 (paced in real time).
    #[arg(long)]
    pub replay: Option<PathBuf>,
    /// With `--replay`: start the recording again whenever it ends (soak tests).
    #[arg(long, requires = "replay")]
    pub replay_loop: bool,
    /// Override `link.address` (e.g. `udpin:0.0.0.0:14540` for PX4 SITL).
    #[arg(long)]
    pub link: Option<String>,
    /// Write an MCAP recording while running (camera frames, vehicle state,
    /// detections, sectors, health; rotated at `recording.max-file-mb`).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Serve the Foxglove WebSocket live view on IP:PORT, or PORT on
    /// loopback (overrides `live.address`; a non-loopback address is logged).
    #[arg(long, value_name = "ADDR")]
    pub live: Option<String>,
    /// Print once a second on stdout what halo sees: health, rate, each
    /// detection's class, bearing and range (with its track), unknown bins.
    #[arg(long)]
    pub summary: bool,
}

/// Load and validate, applying command-line overrides.
pub(super) fn load(airframe: &Path, link: Option<&str>) -> Result<Airframe, ConfigErrors> {
    let mut cfg = halo_config::load(airframe)?;
    if let Some(addr) = link {
        match addr.parse::<LinkAddress>() {
            Ok(a) => cfg.link.address = a,
            Err(e) => {
                return Err(ConfigErrors(vec![FieldError {
                    file: "--link".into(),
                    field: "link.address".into(),
                    value: format!("{addr:?}"),
                    rule: e.to_string(),
                }]))
            }
        }
    }
    Ok(cfg)
}

/// `recording.enabled` without `--record`: a new file per run in `recording.dir`.
/// [`load`] for a tool that runs on a recording: prints what is wrong and
/// returns the exit code (78 config; 65 damaged recording, 64 unreadable).
/// With `salvage`, damage after the file's start is reported (with its byte
/// offset) and accepted: the tool then reads up to it.
pub(super) fn load_for_recording(
    command: &str,
    airframe: &Path,
    link: Option<&str>,
    recording: &Path,
    salvage: bool,
) -> Result<Airframe, u8> {
    use halo_hal::recording::{FrameSetReader, ReadMode};
    let cfg = load(airframe, link).map_err(|errors| {
        for e in &errors.0 {
            eprintln!("{e}");
        }
        exit::CONFIG
    })?;
    if let Err(e) = FrameSetReader::open(recording, ReadMode::Strict) {
        let readable =
            salvage && e.is_damage() && FrameSetReader::open(recording, ReadMode::Salvage).is_ok();
        if readable {
            eprintln!(
                "halo {command}: {}: {e}; --salvage: replaying what comes before the damage",
                recording.display()
            );
            return Ok(cfg);
        }
        eprintln!("halo {command}: {}: {e}", recording.display());
        return Err(if e.is_damage() {
            exit::DATA
        } else {
            exit::USAGE
        });
    }
    Ok(cfg)
}

/// The daemon's async side (link, lifecycle): two I/O threads; the stages
/// run on their own threads. `None` (logged) when it cannot start.
pub(super) fn runtime() -> Option<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("halo-io")
        .enable_all()
        .build()
        .map_err(|e| tracing::error!(error = %e, "cannot start the runtime"))
        .ok()
}

fn default_record_path(cfg: &Airframe) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    // A missing directory then fails the recorder's create, with its name.
    let _ = std::fs::create_dir_all(&cfg.recording.dir);
    cfg.recording.dir.join(format!("halo-{secs}.mcap"))
}

pub fn main(args: RunArgs) -> u8 {
    let mut cfg = match load(&args.airframe, args.link.as_deref()) {
        Ok(c) => c,
        Err(errors) => {
            for e in &errors.0 {
                eprintln!("{e}");
            }
            return exit::CONFIG;
        }
    };
    // Created before anything runs, so an unwritable path fails at once.
    let path = args
        .record
        .clone()
        .or_else(|| cfg.recording.enabled.then(|| default_record_path(&cfg)));
    let record = match &path {
        None => None,
        Some(p) => match crate::pipeline::RecordTap::start(&cfg, p, None) {
            Ok(t) => Some(Arc::new(t)),
            Err(e) => {
                eprintln!("halo run: --record {}: {e}", p.display());
                return super::tool_io::CANT_CREATE;
            }
        },
    };
    let live = match super::live::start("run", &mut cfg, args.live.as_deref()) {
        Ok(l) => l,
        Err(code) => return code,
    };
    let swarm = match super::live::start_swarm("run", &cfg) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let Some(runtime) = runtime() else {
        return exit::SOFTWARE;
    };
    let code = runtime.block_on(serve(
        cfg,
        args,
        record.clone(),
        live.clone(),
        swarm.clone(),
    ));
    if let Some(l) = live {
        l.close();
    }
    if let Some(s) = swarm {
        s.close();
    }
    if let Some(r) = record.and_then(|r| r.close()) {
        match r {
            Ok((files, stats)) => tracing::info!(
                files = files.len(),
                written = stats.written,
                dropped = stats.dropped,
                failed = stats.failed,
                "recording closed"
            ),
            Err(e) => {
                tracing::error!(error = %e, "recording not closed cleanly");
                return exit::SOFTWARE.max(code);
            }
        }
    }
    code
}

async fn serve(
    cfg: Airframe,
    args: RunArgs,
    record: Option<Arc<crate::pipeline::RecordTap>>,
    live: Option<Arc<crate::live::LiveTap>>,
    swarm: Option<Arc<crate::swarm::SwarmTap>>,
) -> u8 {
    use tokio::signal::unix::{signal, SignalKind};
    let notifier = match Notifier::from_env() {
        Ok(n) => n,
        Err(e) => {
            tracing::error!(error = %e, "NOTIFY_SOCKET is set but unusable");
            return exit::SOFTWARE;
        }
    };
    let (Ok(mut term), Ok(mut int), Ok(mut hup)) = (
        signal(SignalKind::terminate()),
        signal(SignalKind::interrupt()),
        signal(SignalKind::hangup()),
    ) else {
        tracing::error!("cannot install signal handlers");
        return exit::SOFTWARE;
    };
    let (trigger, shutdown) = shutdown_pair();
    let (reload_tx, reload_rx) = tokio::sync::mpsc::unbounded_channel();
    tokio::spawn(async move {
        let mut asked = false;
        loop {
            tokio::select! {
                _ = term.recv() => {}
                _ = int.recv() => {}
                _ = hup.recv() => {
                    tracing::info!("SIGHUP: reloading the airframe file");
                    let _ = reload_tx.send(());
                    continue;
                }
            }
            if asked {
                // A second signal: the operator wants out now.
                tracing::warn!("second stop signal: exiting at once");
                std::process::exit(130);
            }
            asked = true;
            tracing::info!("stop signal received");
            trigger.trigger();
        }
    });
    let platform = Platform {
        clock: Arc::new(MonotonicClock),
        sim: None,
        fail_fast: false,
        notifier,
        watchdog: notify::watchdog_from_env(),
        pipeline: Box::new(crate::pipeline::Daemon::new(crate::pipeline::Options {
            replay: args.replay.clone(),
            record,
            live,
            swarm,
            replay_loop: args.replay_loop,
            summary: args.summary,
            salvage: false,
            ..crate::pipeline::Options::default()
        })),
        reload: Some(Reload {
            requests: reload_rx,
            load: Box::new(move || load(&args.airframe, args.link.as_deref())),
        }),
    };
    tracing::info!(
        airframe = %cfg.vehicle.name,
        file = %cfg.file.display(),
        cameras = cfg.cameras.len(),
        link = %cfg.link.address,
        "starting"
    );
    match crate::run(cfg, platform, shutdown).await {
        Ok(()) => exit::OK,
        Err(crate::RunError::Config(msg)) => {
            eprintln!("{msg}");
            exit::CONFIG
        }
        Err(e) => {
            tracing::error!(error = %e, "daemon failed");
            exit::SOFTWARE
        }
    }
}
