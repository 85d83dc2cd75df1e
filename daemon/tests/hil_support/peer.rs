//! The pymavlink fake autopilot (tests/peers/fake_autopilot.py) as a child.

use super::{python, root};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Autopilot flavour of the fake peer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flavour {
    Px4,
    ArduPilot,
}

impl Flavour {
    pub fn arg(self) -> &'static str {
        match self {
            Self::Px4 => "px4",
            Self::ArduPilot => "ardupilot",
        }
    }
    /// The mode in which halo may send setpoints.
    pub fn offboard_mode(self) -> &'static str {
        match self {
            Self::Px4 => "OFFBOARD",
            Self::ArduPilot => "GUIDED",
        }
    }
    pub fn manual_mode(self) -> &'static str {
        match self {
            Self::Px4 => "POSCTL",
            Self::ArduPilot => "LOITER",
        }
    }
}

/// A running fake autopilot listening on `udpin:127.0.0.1:PORT`; killed when dropped.
pub struct Peer {
    child: Child,
    pub log: PathBuf,
    pub flavour: Flavour,
    pub sysid: u8,
}

impl Peer {
    pub fn start(
        dir: &Path,
        name: &str,
        port: u16,
        flavour: Flavour,
        duration_s: f64,
        args: &[&str],
    ) -> Peer {
        let log = dir.join(format!("{name}.jsonl"));
        let _ = std::fs::remove_file(&log);
        let sysid = args
            .iter()
            .position(|a| *a == "--sysid")
            .and_then(|i| args.get(i + 1))
            .map_or(1, |s| s.parse().unwrap());
        let child = Command::new(python())
            .arg(root().join("tests/peers/fake_autopilot.py"))
            .args(["--url", &format!("udpin:127.0.0.1:{port}")])
            .args(["--flavour", flavour.arg()])
            .args(["--duration", &duration_s.to_string()])
            .args(args)
            .arg("--log")
            .arg(&log)
            .stdout(Stdio::null())
            .spawn()
            .expect("start the fake autopilot");
        let peer = Peer {
            child,
            log,
            flavour,
            sysid,
        };
        // Its first log line is written once the socket is bound.
        let t0 = Instant::now();
        while std::fs::read_to_string(&peer.log).map_or(true, |t| t.is_empty()) {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "fake autopilot did not start"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        peer
    }

    /// Wait for the scripted run to end; it must exit 0.
    pub fn wait(&mut self) {
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                assert!(st.success(), "fake autopilot failed: {st}");
                return;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "fake autopilot did not finish"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    pub fn records(&self) -> Vec<Value> {
        Self::records_of(&self.log)
    }

    /// A peer's log, also after the peer is gone.
    pub fn records_of(log: &Path) -> Vec<Value> {
        std::fs::read_to_string(log)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    }

    /// Poll the log until `pred` holds for one record (or panic after `limit`).
    pub fn wait_for(&self, limit: Duration, pred: impl Fn(&Value) -> bool) -> Value {
        let t0 = Instant::now();
        loop {
            if let Some(r) = self.records().into_iter().find(|r| pred(r)) {
                return r;
            }
            assert!(
                t0.elapsed() < limit,
                "peer never logged what was waited for"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        self.kill();
    }
}
