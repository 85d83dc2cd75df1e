//! The HIL harness: `halo run` / `halo replay` as real child processes, the
//! pymavlink fake autopilot (tests/peers/fake_autopilot.py) on the link, a
//! systemd notify socket, and test airframes. What is asserted on the traffic
//! lives in `checks`; recordings with faults and ground truth in `recordings`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, dead_code)]

mod airframes;
pub mod checks;
mod child;
pub mod faults;
mod peer;
pub mod recordings;

// Each test binary uses a part of the harness.
#[allow(unused_imports)]
pub use airframes::{airframe, airframe_10fps};
#[allow(unused_imports)]
pub use child::{halo_bin, Halo, Notify};
#[allow(unused_imports)]
pub use peer::{Flavour, Peer};

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// Each test loads both cores (stitch + detector): one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

pub fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A shipped recording (built by `tests/fixtures/recordings/make-recordings`).
pub fn fixture(name: &str) -> PathBuf {
    let p = root().join("tests/fixtures/recordings").join(name);
    assert!(
        p.exists(),
        "{} missing: run scripts/setup (tests/fixtures/recordings/make-recordings)",
        p.display()
    );
    p
}

/// `$HALO_PYTHON`, else `<workspace>/.venv/bin/python`.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("HALO_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = root().join(".venv/bin/python");
    assert!(
        venv.exists(),
        "no Python for the MAVLink peers: set HALO_PYTHON or run scripts/setup"
    );
    venv
}

pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// JSON lines of `halo replay --out-json`.
pub fn json_lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}
