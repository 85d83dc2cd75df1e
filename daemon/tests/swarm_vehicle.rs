//! A swarm vehicle on the flying path: `halo run --replay sim-5cam.mcap`
//! with its `[swarm]` pointed at a Zenoh session of this test, the pymavlink
//! fake autopilot on the link (its GLOBAL_POSITION_INT and ATTITUDE are the
//! pose), and the real detector and tracker: the person of the recording
//! (bearing 40°, 7.7 m) must arrive as a geo-referenced target where an
//! independent computation from the fake's position and heading puts it.
//! Also the status, the pose, a panorama keyframe and the config reply.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

mod hil_support;

use hil_support::{airframe, fixture, free_udp_port, serial, Flavour, Halo, Peer};
use serde_json::Value;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// What the fake autopilot streams (tests/peers/fake_autopilot.py).
const FAKE_LAT: f64 = 47.397_742;
const FAKE_LON: f64 = 8.545_594;
const FAKE_YAW_RAD: f64 = 1.5;

/// A sample off the air: key, payload, attachment.
type Sample = (String, Vec<u8>, Option<Vec<u8>>);
type Got = Arc<Mutex<Vec<Sample>>>;

#[test]
#[allow(clippy::too_many_lines)]
fn a_vehicle_publishes_its_tracked_person_where_it_stands() {
    let _s = serial();
    let dir = tempfile::tempdir().unwrap();
    let zport = common::free_tcp_port();
    let session = halo::swarm::Join {
        mode: "peer".into(),
        connect: vec![],
        listen: vec![format!("tcp/127.0.0.1:{zport}")],
        multicast_scouting: false,
    }
    .open()
    .unwrap();
    let got: Got = Arc::default();
    let g = Arc::clone(&got);
    let _sub = session
        .declare_subscriber("halo/hil-1/*")
        .callback(move |s| {
            g.lock().unwrap().push((
                s.key_expr().as_str().to_string(),
                s.payload().to_bytes().into_owned(),
                s.attachment().map(|a| a.to_bytes().into_owned()),
            ));
        })
        .wait()
        .unwrap();
    let af = airframe(
        dir.path(),
        "swarm",
        "",
        &format!(
            "[swarm]\nvehicle-id = \"hil-1\"\nconnect = [\"tcp/127.0.0.1:{zport}\"]\nkeyframe-hz = 0.5\nkeyframe-width = 256\n"
        ),
    );
    let port = free_udp_port();
    let peer = Peer::start(dir.path(), "peer", port, Flavour::Px4, 60.0, &["--armed"]);
    let mut halo = Halo::run(dir.path(), &af, &fixture("sim-5cam.mcap"), port, &[]);
    let person = |m: &Value| {
        m["targets"]
            .as_array()
            .into_iter()
            .flatten()
            .find(|t| t["class"] == "person")
            .cloned()
    };
    let t0 = Instant::now();
    let target = loop {
        let found = got
            .lock()
            .unwrap()
            .iter()
            .filter(|(k, _, _)| k.ends_with("/targets"))
            .filter_map(|(_, p, _)| serde_json::from_slice::<Value>(p).ok())
            .find_map(|m| person(&m));
        if let Some(t) = found {
            break t;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(45),
            "no person target in 45 s\n{}",
            halo.log()
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    // A keyframe and a few more seconds of status.
    std::thread::sleep(Duration::from_secs(3));
    let replies = session.get("halo/hil-1/config").wait().unwrap();
    let config: Value = serde_json::from_slice(
        &replies
            .recv_timeout(Duration::from_secs(5))
            .unwrap()
            .unwrap()
            .result()
            .unwrap()
            .payload()
            .to_bytes(),
    )
    .unwrap();
    halo.stop();
    drop(peer);

    // The target: where the fake's position, heading and the target's own
    // bearing and range put it (flat-earth, independent of halo's geo code).
    let b = target["bearing_deg"].as_f64().unwrap();
    let r = target["range_m"].as_f64().unwrap();
    assert!((b - 40.0).abs() < 6.0, "bearing {b}: {target}");
    assert!((r - 7.7).abs() < 2.0, "range {r}: {target}");
    let az = FAKE_YAW_RAD + b.to_radians();
    let earth = 6_371_000.0;
    let lat = FAKE_LAT + (r * az.cos() / earth).to_degrees();
    let lon = FAKE_LON + (r * az.sin() / (earth * FAKE_LAT.to_radians().cos())).to_degrees();
    let dn = (target["lat_deg"].as_f64().unwrap() - lat).to_radians() * earth;
    let de = (target["lon_deg"].as_f64().unwrap() - lon).to_radians()
        * earth
        * FAKE_LAT.to_radians().cos();
    assert!(
        dn.hypot(de) < 0.1,
        "placed {dn:.3} m N {de:.3} m E off: {target}"
    );
    assert!(target["uncertainty_m"].as_f64().unwrap() >= 2.0, "{target}");

    let msgs = got.lock().unwrap();
    let of = |topic: &str| -> Vec<&Sample> {
        msgs.iter().filter(|(k, _, _)| k.ends_with(topic)).collect()
    };
    let status: Vec<Value> = of("/status")
        .iter()
        .map(|(_, p, _)| serde_json::from_slice(p).unwrap())
        .collect();
    assert!(status.len() >= 3, "{} status messages", status.len());
    assert!(status.iter().all(|s| s["vehicle"] == "hil-1"));
    // While it ran (the last one is sent at the stop, the link already down).
    let linked = status
        .iter()
        .find(|s| s["link"]["connected"] == true && s["link"]["gps"] == true)
        .unwrap_or_else(|| panic!("no status with the autopilot and a fix: {status:?}"));
    assert_eq!(linked["link"]["autopilot"], "Px4", "{linked}");
    assert_eq!(linked["cameras"].as_array().map(Vec::len), Some(5));
    let pose: Value = serde_json::from_slice(&of("/pose").last().unwrap().1).unwrap();
    assert!(
        (pose["lat_deg"].as_f64().unwrap() - FAKE_LAT).abs() < 1e-7,
        "{pose}"
    );
    assert!(
        (pose["lon_deg"].as_f64().unwrap() - FAKE_LON).abs() < 1e-7,
        "{pose}"
    );
    assert!(
        (pose["yaw_deg"].as_f64().unwrap() - FAKE_YAW_RAD.to_degrees()).abs() < 0.01,
        "{pose}"
    );
    assert!(
        (pose["alt_m"].as_f64().unwrap() - 3.0).abs() < 1e-6,
        "relative_alt: {pose}"
    );
    // No survey camera: the keyframe is the downscaled panorama.
    let (_, jpeg, att) = of("/keyframe").first().copied().expect("a keyframe");
    let meta: Value = serde_json::from_slice(att.as_ref().unwrap()).unwrap();
    assert_eq!(meta["camera"], "panorama");
    assert_eq!(meta["camera_model"]["model"], "cylindrical");
    let img = image::load_from_memory(jpeg).unwrap();
    assert_eq!(
        (img.width(), img.height()),
        (256, 64),
        "2048x512 shrunk to 256 wide"
    );
    assert_eq!(
        (meta["width"].as_u64(), meta["height"].as_u64()),
        (Some(256), Some(64))
    );
    assert_eq!(config["vehicle"], "hil-1");
    assert_eq!(config["cameras"].as_array().map(Vec::len), Some(5));
}
