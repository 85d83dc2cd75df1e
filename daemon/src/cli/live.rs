//! `--live ADDR` for `halo run` and `halo replay`: overrides `live.address`
//! and starts the Foxglove live view before the pipeline (one per process;
//! a SIGHUP reload keeps it as it started).

use crate::exit;
use crate::live::LiveTap;
use halo_config::Airframe;
use std::net::{Ipv4Addr, SocketAddr};
use std::sync::Arc;

/// The live view the airframe or `--live` asks for (`Ok(None)`: none), or the
/// exit code after saying what is wrong (64 bad address, 73 cannot bind).
pub(super) fn start(
    command: &str,
    cfg: &mut Airframe,
    arg: Option<&str>,
) -> Result<Option<Arc<LiveTap>>, u8> {
    if let Some(a) = arg {
        // A bare port binds loopback: the default is never exposed.
        let addr = a.parse::<SocketAddr>().ok().or_else(|| {
            a.parse::<u16>()
                .ok()
                .map(|p| SocketAddr::from((Ipv4Addr::LOCALHOST, p)))
        });
        match addr {
            Some(addr) => cfg.live.address = Some(addr),
            None => {
                eprintln!(
                    "halo {command}: --live must be IP:PORT or PORT (loopback), e.g. 127.0.0.1:8765, got {a:?}"
                );
                return Err(exit::USAGE);
            }
        }
    }
    let Some(addr) = cfg.live.address else {
        return Ok(None);
    };
    match LiveTap::start(cfg, addr) {
        Ok(t) => Ok(Some(Arc::new(t))),
        Err(e) => {
            eprintln!("halo {command}: {e}");
            Err(super::tool_io::CANT_CREATE)
        }
    }
}

/// The swarm member the airframe's `[swarm]` asks for (`Ok(None)`: none),
/// or the exit code after saying what is wrong (69: Zenoh could not start,
/// e.g. its listen port is taken).
pub(super) fn start_swarm(
    command: &str,
    cfg: &Airframe,
) -> Result<Option<Arc<crate::swarm::SwarmTap>>, u8> {
    crate::swarm::SwarmTap::start(cfg).map_err(|e| {
        eprintln!("halo {command}: {e}");
        UNAVAILABLE
    })
}

/// EX_UNAVAILABLE: a service halo needs could not be started.
const UNAVAILABLE: u8 = 69;
