//! Soak: `halo run --replay REC --replay-loop` as a child for a long time,
//! sampling its resident memory and open file descriptors from /proc. Both
//! must stay flat: a leak per frame set or per replay pass shows as growth.
//!
//! `soak_ci` runs for `HALO_SOAK_S` seconds (default 100, so that with setup
//! and shutdown it stays within two minutes; capped at 120);
//! `soak_one_hour` is ignored by default: `HALO_SOAK_S` sets its length
//! (default 3600). See README "Performance".
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{halo, slow_airframe};

use std::net::UdpSocket;
use std::process::{Child, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn soak_seconds(default: u64, cap: u64) -> u64 {
    std::env::var("HALO_SOAK_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
        .clamp(20, cap)
}

/// `/proc/PID/status` VmRSS in KiB and the number of entries of `/proc/PID/fd`.
fn sample(pid: u32) -> Option<(u64, usize)> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss = status.lines().find_map(|l| {
        l.strip_prefix("VmRSS:")?
            .trim()
            .strip_suffix("kB")?
            .trim()
            .parse()
            .ok()
    })?;
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count();
    Some((rss, fds))
}

struct Peer {
    port: u16,
    received: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
}

/// A MAVLink 2 OBSTACLE_DISTANCE (id 330) whose first bin is known: the
/// pipeline is still producing sector maps, not just heartbeats.
fn fresh_obstacle_distance(d: &[u8]) -> bool {
    if d.len() < 20 || d[0] != 0xFD {
        return false;
    }
    let id = u32::from(d[7]) | u32::from(d[8]) << 8 | u32::from(d[9]) << 16;
    // Payload: time_usec (8 bytes), then distances[72] as u16.
    id == 330 && u16::from_le_bytes([d[18], d[19]]) != u16::MAX
}

/// A loopback UDP peer that counts the fresh sector maps halo sends.
fn peer() -> Peer {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let port = sock.local_addr().unwrap().port();
    let received = Arc::new(AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let (r, s) = (Arc::clone(&received), Arc::clone(&stop));
    std::thread::spawn(move || {
        let mut buf = [0u8; 1024];
        while !s.load(Ordering::Relaxed) {
            if let Ok(n) = sock.recv(&mut buf) {
                if fresh_obstacle_distance(&buf[..n]) {
                    r.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    });
    Peer {
        port,
        received,
        stop,
    }
}

struct Kill(Child);

impl Drop for Kill {
    fn drop(&mut self) {
        // Only our own child, by its pid.
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn mean(xs: &[u64]) -> f64 {
    xs.iter().sum::<u64>() as f64 / xs.len().max(1) as f64
}

fn soak(seconds: u64) {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("loop.mcap");
    // 3 s per pass: a two-minute soak replays it about 40 times.
    halo_hal::recording::synth::write_pattern(&rec, 5, 30, (640, 480), 10.0, 1_000_000_000)
        .unwrap();
    let peer = peer();
    let child = halo()
        .arg("run")
        .arg("--airframe")
        .arg(slow_airframe(dir.path()))
        .arg("--replay")
        .arg(&rec)
        .arg("--replay-loop")
        .arg("--link")
        .arg(format!("udpout:127.0.0.1:{}", peer.port))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut child = Kill(child);
    let pid = child.0.id();
    let start = Instant::now();
    let total = Duration::from_secs(seconds);
    let mut samples: Vec<(u64, usize)> = Vec::new();
    let mut received_at_half = 0;
    while start.elapsed() < total {
        std::thread::sleep(Duration::from_secs(2));
        assert!(
            child.0.try_wait().unwrap().is_none(),
            "halo exited during the soak"
        );
        if let Some(s) = sample(pid) {
            samples.push(s);
        }
        if received_at_half == 0 && start.elapsed() >= total / 2 {
            received_at_half = peer.received.load(Ordering::Relaxed).max(1);
        }
    }
    let received = peer.received.load(Ordering::Relaxed);
    // SIGTERM: a clean stop.
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(pid as i32, libc::SIGTERM) };
    let status = child.0.wait().unwrap();
    peer.stop.store(true, Ordering::Relaxed);
    assert_eq!(status.code(), Some(0), "halo did not stop cleanly");
    assert!(
        received > received_at_half,
        "no fresh sector maps in the second half ({received_at_half} → {received})"
    );
    assert!(samples.len() >= 8, "too few samples: {samples:?}");
    // The first quarter is warm-up (tables, detector arenas, first passes);
    // compare the second quarter with the last.
    let q = samples.len() / 4;
    let early: Vec<u64> = samples[q..2 * q].iter().map(|s| s.0).collect();
    let late: Vec<u64> = samples[3 * q..].iter().map(|s| s.0).collect();
    let (early_kb, late_kb) = (mean(&early), mean(&late));
    eprintln!(
        "soak {seconds} s: rss {:.1} → {:.1} MiB, fds {:?}, {received} fresh OBSTACLE_DISTANCE",
        early_kb / 1024.0,
        late_kb / 1024.0,
        (samples[q].1, samples.last().map(|s| s.1))
    );
    // Allocator arenas breathe: allow 10 % plus 16 MiB, no more.
    assert!(
        late_kb <= early_kb * 1.10 + 16.0 * 1024.0,
        "RSS grew from {early_kb:.0} KiB to {late_kb:.0} KiB: {samples:?}"
    );
    let fd_early = samples[q..2 * q].iter().map(|s| s.1).max().unwrap_or(0);
    let fd_late = samples[3 * q..].iter().map(|s| s.1).max().unwrap_or(0);
    assert!(
        fd_late <= fd_early + 2,
        "open files grew from {fd_early} to {fd_late}: {samples:?}"
    );
}

/// The CI soak: two minutes at most.
#[test]
fn soak_ci() {
    soak(soak_seconds(100, 120));
}

/// The long soak: `cargo test -p halo --test soak -- --ignored soak_one_hour`.
#[test]
#[ignore = "one hour; HALO_SOAK_S sets the length"]
fn soak_one_hour() {
    soak(soak_seconds(3600, 24 * 3600));
}
