//! Bounded load test of `halo gcs`: N simulated vehicles (default 10), each
//! its own Zenoh session in this process, publish what a halo vehicle
//! publishes at its rates and sizes (status 1 Hz, pose 2 Hz, targets 2 Hz,
//! a 320×240 JPEG keyframe of a real aerial photo every 2 s) for a bounded
//! time (default 20 s; `HALO_SWARM_LOAD_S=60` for the README's figures)
//! to a station process on loopback. Checks that the station hears every
//! vehicle, drops nothing from its queue, keeps its latency low, and says
//! what it did with the keyframes. Prints the figures.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use halo::swarm::messages::{self as msg, key};
use halo::swarm::Join;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

const AERIAL: &str = "/usr/share/doc/opencv-doc/examples/data/aero1.jpg";

fn unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// 320×240 JPEG crops of the aerial photo along a track, like a survey camera's.
fn keyframes(n: usize) -> Vec<Vec<u8>> {
    let img = image::open(AERIAL)
        .unwrap_or_else(|e| panic!("{AERIAL} (installed by scripts/setup): {e}"))
        .into_rgb8();
    (0..n)
        .map(|i| {
            let x = (i as u32 * 40) % (img.width() - 320);
            let crop = image::imageops::crop_imm(&img, x, 100, 320, 240).to_image();
            let mut out = Vec::new();
            jpeg_encoder::Encoder::new(&mut out, 60)
                .encode(crop.as_raw(), 320, 240, jpeg_encoder::ColorType::Rgb)
                .unwrap();
            out
        })
        .collect()
}

struct Sent {
    status: AtomicU64,
    pose: AtomicU64,
    targets: AtomicU64,
    keyframes: AtomicU64,
    bytes: AtomicU64,
}

#[allow(clippy::too_many_lines)]
fn vehicle(i: usize, port: u16, stop: Arc<AtomicBool>, sent: Arc<Sent>, jpegs: Arc<Vec<Vec<u8>>>) {
    let id = format!("load-{i:02}");
    let s = Join {
        mode: "peer".into(),
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        listen: vec![],
        multicast_scouting: false,
    }
    .open()
    .unwrap();
    let t0 = Instant::now();
    let mut tick = 0u64;
    // 22 m apart: every vehicle's footprints fit one mosaic.
    let (lat0, lon0) = (46.0 + i as f64 * 2e-4, 5.0);
    while !stop.load(Ordering::Relaxed) {
        let t = unix_s();
        let pose = msg::Pose {
            lat_deg: lat0 + tick as f64 * 1e-6,
            lon_deg: lon0,
            alt_m: 40.0,
            amsl_m: 240.0,
            yaw_deg: 90.0,
            ..msg::Pose::default()
        };
        let put = |topic: &str, payload: Vec<u8>, att: Option<Vec<u8>>, c: &AtomicU64| {
            let n = payload.len() + att.as_ref().map_or(0, Vec::len);
            let mut b = s.put(key(&id, topic), payload);
            if let Some(a) = att {
                b = b.attachment(a);
            }
            b.wait().unwrap();
            c.fetch_add(1, Ordering::Relaxed);
            sent.bytes.fetch_add(n as u64, Ordering::Relaxed);
        };
        // 2 Hz ticks: pose and targets each tick, status every 2nd, keyframe every 4th.
        if tick.is_multiple_of(2) {
            let st = msg::Status {
                vehicle: id.clone(),
                t_s: t,
                uptime_s: t0.elapsed().as_secs_f64(),
                status: "ACTIVE".into(),
                reason: "all stages healthy".into(),
                fps: 10.0,
                cameras: vec!["front".into(), "down".into()],
                cameras_ok: vec![true],
                link: msg::LinkStatus::default(),
                dropped: msg::Dropped::default(),
                sent_bytes: 0,
                budget_kbps: 250.0,
                version: "load".into(),
            };
            put(
                "status",
                serde_json::to_vec(&st).unwrap(),
                None,
                &sent.status,
            );
        }
        let p = msg::PoseMsg {
            vehicle: id.clone(),
            t_s: t,
            pose,
        };
        put("pose", serde_json::to_vec(&p).unwrap(), None, &sent.pose);
        let targets: Vec<msg::Target> = (0..3)
            .map(|k| {
                let (lat, lon) = msg::geo_reference(&pose, f64::from(k) * 100.0, 20.0);
                msg::Target {
                    track: k,
                    class: "person".into(),
                    class_id: 0,
                    score: 0.8,
                    lat_deg: lat,
                    lon_deg: lon,
                    alt_m: 0.0,
                    bearing_deg: k as f32 * 100.0,
                    range_m: 20.0,
                    uncertainty_m: 2.5,
                }
            })
            .collect();
        let tm = msg::TargetsMsg {
            vehicle: id.clone(),
            t_s: t,
            frame: tick,
            targets,
        };
        put(
            "targets",
            serde_json::to_vec(&tm).unwrap(),
            None,
            &sent.targets,
        );
        if tick.is_multiple_of(4) {
            let meta = msg::KeyframeMeta {
                vehicle: id.clone(),
                seq: tick / 4,
                t_s: t,
                camera: "down".into(),
                width: 320,
                height: 240,
                pose,
                camera_model: msg::CameraModel::Pinhole {
                    fx: 250.0,
                    fy: 250.0,
                    cx: 159.5,
                    cy: 119.5,
                    distortion: vec![0.0; 5],
                    yaw_deg: 0.0,
                    pitch_deg: -90.0,
                    roll_deg: 0.0,
                },
                recording_t_s: None,
            };
            let jpeg = jpegs[(tick / 4) as usize % jpegs.len()].clone();
            put(
                "keyframe",
                jpeg,
                Some(serde_json::to_vec(&meta).unwrap()),
                &sent.keyframes,
            );
        }
        tick += 1;
        let next = t0 + Duration::from_millis(500 * tick);
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    drop(s);
}

#[test]
fn the_station_keeps_up_with_ten_vehicles() {
    let n: usize = std::env::var("HALO_SWARM_LOAD_VEHICLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    let secs: u64 = std::env::var("HALO_SWARM_LOAD_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20)
        .min(300);
    let dir = tempfile::tempdir().unwrap();
    let port = common::free_tcp_port();
    let gcs = Command::new(env!("CARGO_BIN_EXE_halo"))
        .args(["gcs", "--listen", &format!("tcp/127.0.0.1:{port}"), "--out"])
        .arg(dir.path())
        .args(["--duration", &(secs + 30).to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(800));
    let jpegs = Arc::new(keyframes(8));
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(Sent {
        status: AtomicU64::new(0),
        pose: AtomicU64::new(0),
        targets: AtomicU64::new(0),
        keyframes: AtomicU64::new(0),
        bytes: AtomicU64::new(0),
    });
    let threads: Vec<_> = (0..n)
        .map(|i| {
            let (stop, sent, jpegs) = (Arc::clone(&stop), Arc::clone(&sent), Arc::clone(&jpegs));
            std::thread::spawn(move || vehicle(i, port, stop, sent, jpegs))
        })
        .collect();
    std::thread::sleep(Duration::from_secs(secs));
    stop.store(true, Ordering::Relaxed);
    for t in threads {
        t.join().unwrap();
    }
    // Let the last messages land, then stop it the way systemd would.
    std::thread::sleep(Duration::from_secs(2));
    let pid = gcs.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let out = gcs.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "gcs exit {:?}\n{log}", out.status);
    let stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("stats.json")).unwrap()).unwrap();
    let vehicles: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("vehicles.json")).unwrap()).unwrap();
    let regs: serde_json::Value = std::fs::read(dir.path().join("keyframes.json"))
        .map(|b| serde_json::from_slice(&b).unwrap())
        .unwrap_or(serde_json::json!([]));
    let got = |topic: &str| -> u64 {
        stats["vehicles"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v[topic]["messages"].as_u64().unwrap_or(0))
            .sum()
    };
    let p99 = |topic: &str| -> f64 {
        stats["vehicles"]
            .as_object()
            .unwrap()
            .values()
            .filter_map(|v| v[topic]["latency_ms_p99"].as_f64())
            .fold(0.0, f64::max)
    };
    let sent_of = |c: &AtomicU64| c.load(Ordering::Relaxed);
    eprintln!(
        "swarm load: {n} vehicles x {secs} s, {:.1} kbit/s per vehicle sent; station CPU {:.1} % of one core; \
         status {}/{} pose {}/{} targets {}/{} received, keyframes {} sent {} received {} registered; \
         worst p99 latency status {:.1} ms pose {:.1} ms targets {:.1} ms; dropped {}",
        sent_of(&sent.bytes) as f64 * 8.0 / 1000.0 / secs as f64 / n as f64,
        stats["cpu_percent"].as_f64().unwrap_or(f64::NAN),
        got("status"),
        sent_of(&sent.status),
        got("pose"),
        sent_of(&sent.pose),
        got("targets"),
        sent_of(&sent.targets),
        sent_of(&sent.keyframes),
        stats["keyframes_received"],
        regs.as_array().map_or(0, Vec::len),
        p99("status"),
        p99("pose"),
        p99("targets"),
        stats["dropped"],
    );
    assert_eq!(vehicles.as_array().map(Vec::len), Some(n), "{vehicles}");
    assert_eq!(stats["dropped"]["queue"], 0, "{stats}");
    for (topic, c) in [
        ("status", &sent.status),
        ("pose", &sent.pose),
        ("targets", &sent.targets),
    ] {
        let (g, s) = (got(topic), sent_of(c));
        assert!(g * 100 >= s * 99, "{topic}: {g} of {s} received");
        assert!(p99(topic) < 250.0, "{topic}: p99 {} ms", p99(topic));
    }
    // Keyframes: every one received is registered or its drop counted.
    let received = stats["keyframes_received"].as_u64().unwrap_or(0);
    let kq = stats["dropped"]["keyframe_queue"].as_u64().unwrap_or(0)
        + stats["dropped"]["keyframes_at_stop"].as_u64().unwrap_or(0);
    assert!(
        received + kq >= sent_of(&sent.keyframes) * 99 / 100,
        "{stats}"
    );
    assert_eq!(
        received as usize,
        regs.as_array().map_or(0, Vec::len),
        "{stats}"
    );
    assert!(
        regs.as_array().map_or(0, Vec::len) > 0,
        "no keyframe registered"
    );
    // 3 targets per vehicle, far apart: fused per vehicle, not across.
    let t: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("targets.geojson")).unwrap())
            .unwrap();
    assert!(t["features"].as_array().map_or(0, Vec::len) >= n, "{t}");
}
