//! The HIL harness: `halo run` / `halo replay` as real child processes, the
//! pymavlink fake autopilot (tests/peers/fake_autopilot.py) on the link, a
//! systemd notify socket, and test airframes. What is asserted on the traffic
//! lives in `checks`; recordings with faults and ground truth in `recordings`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, dead_code)]

pub mod checks;
pub mod recordings;

use serde_json::Value;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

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

/// sim-5cam plus overrides. `avoidance` lines go into `[avoidance]` after a
/// long stale-after (the CPU detector needs ~1 s a panorama) and single-hit
/// tracks (so a reported detection shows in its sector at once); `other` is
/// appended as further tables. (A smaller panorama saves the detector little
/// and costs it the sim-5cam person.)
pub fn airframe(dir: &Path, name: &str, avoidance: &str, other: &str) -> PathBuf {
    let base = root().join("config/airframes/sim-5cam.toml");
    over(dir, name, &base, avoidance, other)
}

/// As [`airframe`], with the cameras at 10 fps: a third of the JPEG decoding,
/// so a loaded machine's replay keeps up (a camera falling a second behind
/// counts as lost, which would blur what a fault test looks at).
pub fn airframe_10fps(dir: &Path, name: &str, avoidance: &str, other: &str) -> PathBuf {
    let src = root().join("config/airframes");
    let text = std::fs::read_to_string(src.join("sim-5cam.toml")).unwrap();
    let abs = format!("{}/", root().display());
    let text = text
        .replace(
            "include = [\"defaults.toml\"]",
            &format!("include = [{:?}]", src.join("defaults.toml")),
        )
        .replace("fps = 30", "fps = 10")
        .replace("\"../../", &format!("\"{abs}"))
        .replace("\"replay:../../", &format!("\"replay:{abs}"));
    assert!(text.contains("fps = 10") && !text.contains("../"), "{text}");
    let base = dir.join("sim-5cam-10fps.toml");
    std::fs::write(&base, text).unwrap();
    over(dir, name, &base, avoidance, other)
}

fn over(dir: &Path, name: &str, base: &Path, avoidance: &str, other: &str) -> PathBuf {
    let mut lines = String::new();
    for (key, default) in [("stale-after-ms", "5000"), ("confirm-hits", "1")] {
        if !avoidance.contains(key) {
            lines.push_str(&format!("{key} = {default}\n"));
        }
    }
    let text = format!(
        "include = [{:?}]\n[avoidance]\n{lines}{avoidance}\n{other}\n",
        base.to_str().unwrap()
    );
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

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

/// The binary under test: `$HALO_BIN` (a copy, where several checkouts share
/// one target dir and overwrite each other's `target/debug/halo`), else this
/// build's.
pub fn halo_bin() -> PathBuf {
    std::env::var_os("HALO_BIN")
        .map_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_halo")), PathBuf::from)
}

/// `halo` as a child; stderr goes to a file; killed when dropped.
pub struct Halo {
    child: Child,
    pub stderr: PathBuf,
}

impl Halo {
    /// `halo run --airframe A --replay REC --link udpout:127.0.0.1:PORT`.
    pub fn run(dir: &Path, airframe: &Path, rec: &Path, port: u16, env: &[(&str, &str)]) -> Halo {
        let mut cmd = Command::new(halo_bin());
        cmd.args(["run", "--airframe"])
            .arg(airframe)
            .arg("--replay")
            .arg(rec)
            .args(["--link", &format!("udpout:127.0.0.1:{port}")]);
        Self::spawn(dir, cmd, env)
    }

    /// `halo replay REC --airframe A --speed 1.0 --link udpout:… --out-json OUT`:
    /// the same pipeline, paced in real time, with one JSON line per
    /// processed frame set to hold what was sent against.
    pub fn replay(dir: &Path, airframe: &Path, rec: &Path, port: u16, out: &Path) -> Halo {
        let mut cmd = Command::new(halo_bin());
        cmd.arg("replay")
            .arg(rec)
            .arg("--airframe")
            .arg(airframe)
            .args(["--speed", "1.0"])
            .args(["--link", &format!("udpout:127.0.0.1:{port}")])
            .arg("--out-json")
            .arg(out);
        Self::spawn(dir, cmd, &[])
    }

    fn spawn(dir: &Path, mut cmd: Command, env: &[(&str, &str)]) -> Halo {
        let stderr = dir.join("halo.stderr");
        for (k, v) in env {
            cmd.env(k, v);
        }
        let child = cmd
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap();
        Halo { child, stderr }
    }

    pub fn pid(&self) -> i32 {
        i32::try_from(self.child.id()).unwrap()
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        assert_eq!(unsafe { libc::kill(self.pid(), sig) }, 0);
    }

    /// Exit code and how long it took to come, waiting at most `limit`.
    pub fn wait_exit(&mut self, limit: Duration) -> (Option<i32>, Duration) {
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                return (st.code(), t0.elapsed());
            }
            if t0.elapsed() > limit {
                let _ = self.child.kill();
                panic!("halo did not exit within {limit:?}:\n{}", self.log());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// SIGTERM; the CONTRACT's clean exit (0 within 1 s) is asserted.
    pub fn stop(&mut self) {
        self.signal(libc::SIGTERM);
        let (code, took) = self.wait_exit(Duration::from_secs(5));
        assert_eq!(code, Some(0), "exit after SIGTERM:\n{}", self.log());
        assert!(took < Duration::from_secs(1), "SIGTERM took {took:?}");
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }
}

impl Drop for Halo {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A systemd notify socket (AF_UNIX datagram) for `NOTIFY_SOCKET`.
pub struct Notify {
    sock: UnixDatagram,
    pub path: PathBuf,
}

impl Notify {
    pub fn new(dir: &Path) -> Self {
        let path = dir.join("notify.sock");
        let sock = UnixDatagram::bind(&path).unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        Self { sock, path }
    }

    /// Every message that arrives within `d`.
    pub fn collect(&self, d: Duration) -> Vec<(Instant, String)> {
        let t0 = Instant::now();
        let mut out = Vec::new();
        let mut buf = [0u8; 4096];
        while t0.elapsed() < d {
            if let Ok(n) = self.sock.recv(&mut buf) {
                out.push((
                    Instant::now(),
                    String::from_utf8_lossy(&buf[..n]).into_owned(),
                ));
            }
        }
        out
    }

    /// Messages until one satisfies `pred` (panic after `limit`).
    pub fn until(&self, limit: Duration, pred: impl Fn(&str) -> bool) -> Vec<String> {
        let t0 = Instant::now();
        let mut seen = Vec::new();
        let mut buf = [0u8; 4096];
        loop {
            assert!(t0.elapsed() < limit, "notify: not seen; got {seen:?}");
            let Ok(n) = self.sock.recv(&mut buf) else {
                continue;
            };
            let m = String::from_utf8_lossy(&buf[..n]).into_owned();
            let hit = pred(&m);
            seen.push(m);
            if hit {
                return seen;
            }
        }
    }
}

/// JSON lines of `halo replay --out-json`.
pub fn json_lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}
