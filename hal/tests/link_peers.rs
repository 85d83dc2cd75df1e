//! halo's link against an independent MAVLink implementation: a pymavlink
//! 2.4.50 fake autopilot (PX4 and ArduPilot flavours) run as a child process
//! on loopback. Needs Python with tests/peers/requirements.txt (see
//! link_support::python).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod link_support;

use halo_hal::clock::MonotonicClock;
use halo_hal::link::{Autopilot, Link};
use link_support::*;
use serde_json::Value;
use std::sync::Arc;
use std::time::Duration;

fn times(recs: &[&Value]) -> Vec<f64> {
    recs.iter().map(|r| r["t"].as_f64().unwrap()).collect()
}

/// Everything a full flight check asserts, shared by the PX4 and ArduPilot runs.
/// Timeline (peer seconds): driver fresh 0–5 s, setpoint mode 1.5–3.5 s, run 7 s.
fn assert_flight(recs: &[Value], setpoint_mode: &str) {
    // HEARTBEAT: fields, rate (2 Hz configured, plus one per health change).
    let hbs = of_type(recs, "HEARTBEAT");
    assert!(!hbs.is_empty(), "no heartbeat from halo");
    for h in &hbs {
        assert_heartbeat_fields(h, 1);
    }
    let hb_rate = rate(recs, "HEARTBEAT", 0.5, 6.5);
    assert!((1.8..=2.6).contains(&hb_rate), "heartbeat rate {hb_rate}");
    let statuses: Vec<u64> = hbs
        .iter()
        .map(|h| h["system_status"].as_u64().unwrap())
        .collect();
    let active = statuses
        .iter()
        .position(|s| *s == 4)
        .expect("ACTIVE heartbeat");
    let critical = statuses
        .iter()
        .position(|s| *s == 5)
        .expect("CRITICAL heartbeat");
    assert!(active < critical, "ACTIVE before CRITICAL: {statuses:?}");

    // OBSTACLE_DISTANCE: field by field while fresh, all unknown once stale, 10 Hz ±10 %.
    let obs = of_type(recs, "OBSTACLE_DISTANCE");
    let fresh: Vec<_> = obs
        .iter()
        .filter(|r| (0.7..4.5).contains(&r["t"].as_f64().unwrap()))
        .collect();
    assert!(fresh.len() > 30, "{} fresh OBSTACLE_DISTANCE", fresh.len());
    for r in fresh {
        assert_obstacle_fields(r, true);
    }
    let stale: Vec<_> = obs
        .iter()
        .filter(|r| r["t"].as_f64().unwrap() > 6.0)
        .collect();
    assert!(
        !stale.is_empty(),
        "no OBSTACLE_DISTANCE after the map went stale"
    );
    for r in stale {
        assert_obstacle_fields(r, false);
    }
    let od_rate = rate(recs, "OBSTACLE_DISTANCE", 0.5, 6.5);
    assert!(
        (9.0..=11.0).contains(&od_rate),
        "OBSTACLE_DISTANCE rate {od_rate}"
    );

    // Setpoints: only while the autopilot was in OFFBOARD/GUIDED (halo learns a mode
    // change from the next heartbeat, 0.5 s apart, so allow that much lag).
    let sps = of_type(recs, "SET_POSITION_TARGET_LOCAL_NED");
    assert!(sps.len() >= 20, "{} setpoints", sps.len());
    for (t, r) in times(&sps).iter().zip(&sps) {
        assert!(
            (1.5..4.2).contains(t),
            "setpoint at {t} outside {setpoint_mode}"
        );
        assert_eq!(r["type_mask"], 1479, "velocity + yaw-rate mask");
        assert_eq!(r["coordinate_frame"], 1, "LOCAL_NED");
        assert_eq!(r["vx"].as_f64(), Some(f64::from(TEST_VX)));
        assert_eq!(
            (r["target_system"].clone(), r["target_component"].clone()),
            (1.into(), 1.into())
        );
    }
    let in_mode = sps.iter().filter(|r| r["_mode"] == setpoint_mode).count();
    assert!(
        in_mode * 10 >= sps.len() * 8,
        "most setpoints arrive in {setpoint_mode}"
    );
    let sp_rate = rate(recs, "SET_POSITION_TARGET_LOCAL_NED", 2.2, 3.4);
    assert!(
        sp_rate >= 15.0,
        "setpoint rate {sp_rate} (20 Hz configured)"
    );

    // STATUSTEXT on health changes; ONBOARD_COMPUTER_STATUS at 1 Hz.
    let texts = of_type(recs, "STATUSTEXT");
    assert!(
        texts
            .iter()
            .any(|t| t["severity"] == 2 && t["text"].as_str().unwrap().contains("CRITICAL")),
        "CRITICAL statustext: {texts:?}"
    );
    assert!(
        texts.iter().any(|t| t["severity"] == 4),
        "WARNING statustext"
    );
    let ocs = of_type(recs, "ONBOARD_COMPUTER_STATUS");
    assert!(ocs.len() >= 5, "{} ONBOARD_COMPUTER_STATUS", ocs.len());
    assert!(ocs.last().unwrap()["ram_total"].as_u64().unwrap() > 0);

    // SET_MESSAGE_INTERVAL requests reached the autopilot.
    let reqs = of_type(recs, "COMMAND_LONG");
    assert!(reqs.iter().all(|r| r["command"] == 511));
    assert!(reqs.len() >= 5, "{} interval requests", reqs.len());
}

async fn flight(
    flavour: &str,
    url_for_peer: String,
    halo_addr: String,
    modes: &str,
    mode: &str,
    drop_first: bool,
) {
    let _g = serial().await;
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec![
        "--url",
        &url_for_peer,
        "--flavour",
        flavour,
        "--armed",
        "--modes",
        modes,
        "--duration",
        "7",
    ];
    if drop_first {
        args.push("--drop-first-interval-request");
    }
    let peer = start_peer(dir.path(), flavour, &args);
    let mut a = airframe(&halo_addr);
    a.link.heartbeat_hz = 2.0;
    a.link.obstacle_hz = 10.0;
    a.avoidance.offboard = true;
    a.avoidance.setpoint_hz = 20.0;
    let link = Arc::new(Link::start(&a, Arc::new(MonotonicClock)).await.unwrap());
    wait_alive(&link, Duration::from_secs(10)).await;
    let driver = tokio::spawn(drive(
        link.clone(),
        Duration::from_secs(5),
        Duration::from_secs(3),
    ));

    tokio::time::sleep(Duration::from_millis(800)).await;
    let v = link.vehicle();
    let want = if flavour == "px4" {
        Autopilot::Px4
    } else {
        Autopilot::ArduPilot
    };
    assert_eq!(v.autopilot, want);
    assert!(v.armed);
    assert_eq!((v.system_id, v.component_id), (1, 1));
    assert_eq!(v.attitude.value.yaw, 1.5);
    assert_eq!(v.local_position.value.z, -3.0);
    let now = halo_hal::clock::monotonic_ns();
    assert!(
        v.attitude.age_ns(now).unwrap() < 500_000_000,
        "attitude is fresh"
    );
    let (agl, _) = v.altitude_above_ground(now, 1_000_000_000).unwrap();
    assert_eq!(agl, 2.5, "downward rangefinder wins");

    driver.await.unwrap();
    let peer = finish(peer).await;
    let m = link.metrics();
    stop(link).await;
    let recs = peer.records();
    assert_flight(&recs, mode);
    assert_eq!(m.intervals_confirmed, 5, "{m:?}");
    if drop_first {
        assert!(m.interval_retries >= 5, "{m:?}");
    }
    assert_eq!(m.dropped_by_gate, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_over_udpin() {
    let port = free_udp_port();
    flight(
        "px4",
        format!("udpout:127.0.0.1:{port}"),
        format!("udpin:127.0.0.1:{port}"),
        "POSCTL:0,OFFBOARD:1.5,POSCTL:3.5",
        "OFFBOARD",
        true,
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ardupilot_over_tcpout() {
    let port = free_tcp_port();
    flight(
        "ardupilot",
        format!("tcpin:127.0.0.1:{port}"),
        format!("tcpout:127.0.0.1:{port}"),
        "LOITER:0,GUIDED:1.5,LOITER:3.5",
        "GUIDED",
        false,
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_over_udpout_without_offboard_sends_no_setpoints() {
    let _g = serial().await;
    let dir = tempfile::tempdir().unwrap();
    let port = free_udp_port();
    let url = format!("udpin:127.0.0.1:{port}");
    let peer = start_peer(
        dir.path(),
        "px4",
        &["--url", &url, "--modes", "OFFBOARD:0", "--duration", "3"],
    );
    let mut a = airframe(&format!("udpout:127.0.0.1:{port}"));
    a.avoidance.offboard = false;
    let link = Arc::new(Link::start(&a, Arc::new(MonotonicClock)).await.unwrap());
    wait_alive(&link, Duration::from_secs(10)).await;
    assert_eq!(link.vehicle().mode_name(), "OFFBOARD");
    let driver = tokio::spawn(drive(
        link.clone(),
        Duration::from_secs(2),
        Duration::from_secs(9),
    ));
    driver.await.unwrap();
    let peer = finish(peer).await;
    let m = link.metrics();
    stop(link).await;
    let recs = peer.records();
    assert!(
        of_type(&recs, "SET_POSITION_TARGET_LOCAL_NED").is_empty(),
        "offboard = false"
    );
    assert_eq!(m.setpoints_sent, 0);
    assert!(!of_type(&recs, "OBSTACLE_DISTANCE").is_empty());
    for h in of_type(&recs, "HEARTBEAT") {
        assert_heartbeat_fields(h, 1);
    }
}
