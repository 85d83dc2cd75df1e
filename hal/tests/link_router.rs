//! halo through MAVProxy as a router: fake autopilot ↔ MAVProxy ↔ halo, the
//! same flight checks as the direct runs, on what reached the autopilot side.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod link_support;

use halo_hal::clock::MonotonicClock;
use halo_hal::link::Link;
use link_support::flight::assert_flight;
use link_support::*;
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_through_mavproxy() {
    let _g = serial().await;
    let dir = tempfile::tempdir().unwrap();
    let master = free_udp_port();
    let out = free_udp_port();
    let router = Proc(
        Command::new(python())
            .args(["-m", "MAVProxy.mavproxy"])
            .arg(format!("--master=udpin:127.0.0.1:{master}"))
            .arg(format!("--out=udpout:127.0.0.1:{out}"))
            .args([
                "--daemon",
                "--non-interactive",
                "--mav20",
                "--streamrate=-1",
            ])
            .arg("--default-modules=link")
            .arg(format!("--state-basedir={}", dir.path().display()))
            .current_dir(dir.path())
            .stdout(std::process::Stdio::null())
            .spawn()
            .expect("start MAVProxy"),
    );
    // The autopilot's clock starts only once the router listens, so the
    // scripted timeline lines up with halo's.
    let t0 = Instant::now();
    while !udp_port_taken(master) {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "MAVProxy never bound its master port"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let url = format!("udpout:127.0.0.1:{master}");
    let peer = start_peer(
        dir.path(),
        "px4",
        &[
            "--url",
            &url,
            "--flavour",
            "px4",
            "--armed",
            "--modes",
            "POSCTL:0,OFFBOARD:1.5,POSCTL:3.5",
            "--duration",
            "7",
        ],
    );
    let mut a = airframe(&format!("udpin:127.0.0.1:{out}"));
    a.link.heartbeat_hz = 2.0;
    a.avoidance.offboard = true;
    a.avoidance.setpoint_hz = 20.0;
    let link = Arc::new(Link::start(&a, Arc::new(MonotonicClock)).await.unwrap());
    wait_alive(&link, Duration::from_secs(10)).await;
    drive(link.clone(), Duration::from_secs(5), Duration::from_secs(3)).await;
    let peer = finish(peer).await;
    let m = link.metrics();
    stop(link).await;
    drop(router);
    assert_flight(&peer.records(), "OFFBOARD");
    assert_eq!(
        m.intervals_confirmed, 5,
        "ACKs came back through the router: {m:?}"
    );
}
