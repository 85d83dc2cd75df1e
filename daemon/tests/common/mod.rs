//! What the tests that run the `halo` binary on recordings share.
#![allow(clippy::unwrap_used, dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A path in the repository.
pub fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

/// The halo under test; `HALO_BIN` points at another build (a shared target
/// directory's `debug/halo` may be another checkout's by the time tests run).
pub fn halo() -> Command {
    Command::new(std::env::var_os("HALO_BIN").unwrap_or_else(|| env!("CARGO_BIN_EXE_halo").into()))
}

/// sim-5cam with the longest allowed stale-after (written into `dir`), so a
/// loaded machine's slow CPU detector still yields fresh sector maps.
pub fn slow_airframe(dir: &Path) -> PathBuf {
    slow_airframe_of(dir, "sim-5cam")
}

/// `config/airframes/<name>.toml` with the longest allowed stale-after,
/// written into `dir` as `<name>-slow.toml`.
pub fn slow_airframe_of(dir: &Path, name: &str) -> PathBuf {
    let p = dir.join(format!("{name}-slow.toml"));
    let base = repo(&format!("config/airframes/{name}.toml"));
    std::fs::write(
        &p,
        format!(
            "include = [{:?}]\n[avoidance]\nstale-after-ms = 5000\n",
            base.to_str().unwrap()
        ),
    )
    .unwrap();
    p
}

/// Asserts a child exited 0, showing its stderr otherwise.
pub fn assert_ok(res: &Output) {
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
}

/// A loopback TCP port nobody listens on (the process under test binds it right after).
pub fn free_tcp_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}
