//! The swarm end to end: four vehicle processes (`halo replay --speed 1.0`
//! on the `halo sim-survey` recordings of tests/fixtures/swarm/) and one
//! `halo gcs` process, over Zenoh on loopback. Scored against the
//! recordings' truth.json, which neither the vehicles nor the station read.
//! One vehicle is stopped midway (the station must mark it STALE) and
//! started again (it must come back). One keyframe gets a deliberately
//! corrupted homography (`HALO_TEST_GCS_CORRUPT`): the D/P test must refuse
//! it and a fallback place it.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use serde_json::Value;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const VEHICLES: [&str; 4] = ["uav-1", "uav-2", "uav-3", "uav-4"];
/// Stated bounds (the figures measured are printed; README "Swarm").
const TARGET_ERROR_M: f64 = 4.0;
/// Absolute: a vehicle's chain of keyframes inherits the GPS error of the
/// first one placed by pose (σ 1 m per axis here, 12.5 px at 0.08 m/px).
const MOSAIC_ABS_PX: f64 = 25.0;
/// Relative, each vehicle's mean offset removed: what image registration
/// adds (measured 3-5 px; uav-1's keyframes are thinned by its budget).
const MOSAIC_REL_PX: f64 = 8.0;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn recordings() -> PathBuf {
    let d = root().join("tests/fixtures/recordings/swarm");
    assert!(
        d.join("truth.json").exists(),
        "{} missing: run scripts/setup (tests/fixtures/recordings/make-recordings)",
        d.display()
    );
    d
}

fn read(p: &Path) -> Value {
    std::fs::read(p)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or(Value::Null)
}

/// A radio budget that cannot carry every keyframe (one ~13 KB JPEG a
/// second is ~100 kbit/s): uav-1's.
const TIGHT_KBPS: f64 = 40.0;

/// The vehicle's airframe, pointed at this test's station.
fn airframe(dir: &Path, id: &str, port: u16) -> PathBuf {
    let shipped = root().join(format!("tests/fixtures/swarm/vehicle-{id}.toml"));
    let p = dir.join(format!("{id}.toml"));
    let budget = if id == "uav-1" {
        format!("budget-kbps = {TIGHT_KBPS}\n")
    } else {
        String::new()
    };
    std::fs::write(
        &p,
        format!(
            "include = [{:?}]\n[swarm]\nconnect = [\"tcp/127.0.0.1:{port}\"]\n{budget}",
            shipped.canonicalize().unwrap()
        ),
    )
    .unwrap();
    p
}

fn vehicle(rec: &Path, airframe: &Path, log: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_halo"))
        .arg("replay")
        .arg(rec)
        .arg("--airframe")
        .arg(airframe)
        .args(["--speed", "1.0"])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap()
}

fn term(c: &Child) {
    assert!(Command::new("kill")
        .args(["-TERM", &c.id().to_string()])
        .status()
        .unwrap()
        .success());
}

fn status_of(out: &Path, id: &str) -> Option<String> {
    read(&out.join("vehicles.json"))
        .as_array()?
        .iter()
        .find(|v| v["id"] == id)
        .and_then(|v| v["status"].as_str().map(str::to_string))
}

fn wait_for(what: &str, limit: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Metres north and east of `(lat0, lon0)` (small distances).
fn ne(lat0: f64, lon0: f64, lat: f64, lon: f64) -> [f64; 2] {
    let r = 6_371_000.0;
    [
        (lat - lat0).to_radians() * r,
        (lon - lon0).to_radians() * r * lat0.to_radians().cos(),
    ]
}

/// Where pixel (u, v) of a nadir-ish pinhole camera at `pose` meets flat
/// ground, metres north/east of the pose (independent of halo's own code).
fn ground(u: f64, v: f64, cam: &Value, pose: &Value) -> [f64; 2] {
    let g = |k: &str| cam[k].as_f64().unwrap();
    let d = [(u - g("cx")) / g("fx"), (v - g("cy")) / g("fy"), 1.0];
    // Camera (x right, y down, z optical) → body FRD for a mount pitched
    // -90° (looking down), yaw 0: z_cam = down, x_cam = right, y_cam = back.
    let body = [-d[1], d[0], d[2]];
    let a = |k: &str| pose[k].as_f64().unwrap().to_radians();
    let (r, p, y) = (a("roll_deg"), a("pitch_deg"), a("yaw_deg"));
    let (cr, sr, cp, sp, cy, sy) = (r.cos(), r.sin(), p.cos(), p.sin(), y.cos(), y.sin());
    // NED = Rz(yaw) Ry(pitch) Rx(roll) · body.
    let m = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ];
    let w: Vec<f64> = (0..3)
        .map(|i| m[i][0] * body[0] + m[i][1] * body[1] + m[i][2] * body[2])
        .collect();
    let s = pose["alt_m"].as_f64().unwrap() / w[2];
    [w[0] * s, w[1] * s]
}

/// Per keyframe: vehicle, method, corner offsets in metres (placed − true),
/// and what the reported pose alone would have given.
type Row = (String, String, Vec<[f64; 2]>, Vec<[f64; 2]>);

#[test]
#[allow(clippy::too_many_lines)]
fn four_vehicles_and_a_ground_station() {
    let recs = recordings();
    let truth = read(&recs.join("truth.json"));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("gcs");
    let port = common::free_tcp_port();
    let live = common::free_tcp_port();
    // An independent Foxglove WebSocket client on the station's live view.
    // `$HALO_PYTHON`, else the setup's venv (it has the client's protobuf).
    let python = std::env::var_os("HALO_PYTHON")
        .map_or_else(|| root().join(".venv/bin/python"), PathBuf::from);
    let client = Command::new(python)
        .arg(root().join("tests/peers/foxglove_live.py"))
        .args([
            "collect",
            &format!("ws://127.0.0.1:{live}"),
            "--timeout",
            "45",
            "--out",
        ])
        .arg(dir.path().join("live.json"))
        .spawn()
        .unwrap();
    let gcs = Command::new(env!("CARGO_BIN_EXE_halo"))
        .args([
            "gcs",
            "--listen",
            &format!("tcp/127.0.0.1:{port}"),
            "--live",
            &live.to_string(),
            "--out",
        ])
        .arg(&out)
        .args(["--stale-after", "2", "--duration", "120"])
        // The D/P test must refuse this keyframe's (corrupted) homography.
        .env("HALO_TEST_GCS_CORRUPT", "uav-2:6")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.path().join("gcs.log")).unwrap())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let af: Vec<PathBuf> = VEHICLES
        .iter()
        .map(|id| airframe(dir.path(), id, port))
        .collect();
    let rec = |id: &str| recs.join(format!("{id}.mcap"));
    let log = |id: &str, n: u32| dir.path().join(format!("{id}-{n}.log"));
    let mut first: Vec<Child> = VEHICLES
        .iter()
        .zip(&af)
        .map(|(id, a)| vehicle(&rec(id), a, &log(id, 0)))
        .collect();
    wait_for("all four vehicles", Duration::from_secs(30), || {
        VEHICLES.iter().all(|id| status_of(&out, id).is_some())
    });
    // uav-4 stops: STALE. Then it starts again: back.
    let mut four = first.pop().unwrap();
    std::thread::sleep(Duration::from_secs(3));
    term(&four);
    // `halo replay` has no SIGTERM handler of its own: it ends by the signal.
    let st = four.wait().unwrap();
    assert!(st.success() || st.signal() == Some(15), "{st:?}");
    wait_for("uav-4 marked STALE", Duration::from_secs(10), || {
        status_of(&out, "uav-4").as_deref() == Some("STALE")
    });
    let others_fresh = VEHICLES[..3]
        .iter()
        .all(|id| status_of(&out, id).as_deref() != Some("STALE"));
    assert!(
        others_fresh,
        "only the stopped vehicle is stale: {}",
        read(&out.join("vehicles.json"))
    );
    four = vehicle(&rec("uav-4"), &af[3], &log("uav-4", 1));
    wait_for("uav-4 back", Duration::from_secs(20), || {
        status_of(&out, "uav-4").is_some_and(|s| s != "STALE")
    });
    for mut c in first {
        assert!(c.wait().unwrap().success(), "a vehicle failed: see its log");
    }
    assert!(four.wait().unwrap().success());
    // The last messages land, and every keyframe that reached the station
    // is registered before it stops (bounded): on two cores shared with four
    // vehicles the mosaic falls behind while they fly, and which keyframes
    // a prompt stop would leave unregistered is a matter of timing.
    std::thread::sleep(Duration::from_secs(2));
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(90)
        && read(&out.join("stats.json"))["keyframes_waiting"].as_u64() != Some(0)
    {
        std::thread::sleep(Duration::from_millis(250));
    }
    std::thread::sleep(Duration::from_millis(1500));
    term(&gcs);
    let done = gcs.wait_with_output().unwrap();
    let gcs_log = std::fs::read_to_string(dir.path().join("gcs.log")).unwrap_or_default();
    assert!(done.status.success(), "gcs: {:?}\n{gcs_log}", done.status);

    // Every vehicle seen; uav-4 went stale once and came back.
    let vehicles = read(&out.join("vehicles.json"));
    let rows = vehicles.as_array().unwrap();
    assert_eq!(rows.len(), 4, "{vehicles}");
    let v4 = rows.iter().find(|v| v["id"] == "uav-4").unwrap();
    assert!(v4["times_stale"].as_u64().unwrap() >= 1, "{v4}");
    for v in rows {
        assert!(
            v["config"]["cameras"].is_array(),
            "config reply of {}",
            v["id"]
        );
    }

    // Targets: each truth target found within TARGET_ERROR_M, the car once,
    // with both vehicles that saw it.
    let targets = read(&out.join("targets.geojson"));
    let feats = targets["features"].as_array().unwrap();
    let mut worst: f64 = 0.0;
    for t in truth["targets"].as_array().unwrap() {
        let (tl, tn) = (
            t["lat_deg"].as_f64().unwrap(),
            t["lon_deg"].as_f64().unwrap(),
        );
        let class = t["class"].as_str().unwrap();
        let near: Vec<(f64, &Value)> = feats
            .iter()
            .filter(|f| f["properties"]["class"] == class)
            .map(|f| {
                let c = &f["geometry"]["coordinates"];
                let d = ne(tl, tn, c[1].as_f64().unwrap(), c[0].as_f64().unwrap());
                (d[0].hypot(d[1]), f)
            })
            .filter(|(d, _)| *d < 15.0)
            .collect();
        assert_eq!(
            near.len(),
            1,
            "{class}: one fused target near the truth, got {near:?}"
        );
        let (d, f) = near[0];
        eprintln!(
            "target {class}: {d:.2} m from the truth, seen by {}",
            f["properties"]["vehicles"]
        );
        worst = worst.max(d);
        if class == "car" {
            assert_eq!(
                f["properties"]["vehicles"],
                serde_json::json!(["uav-1", "uav-2"])
            );
        }
    }
    assert!(worst <= TARGET_ERROR_M, "worst target error {worst:.2} m");

    // Mosaic: the world file, and each keyframe against its true pose.
    let pgw = std::fs::read_to_string(out.join("mosaic.pgw")).unwrap();
    let w: Vec<f64> = pgw.lines().map(|l| l.trim().parse().unwrap()).collect();
    assert_eq!(w.len(), 6);
    let gsd_m = w[0].to_radians() * 6_371_000.0 * w[5].to_radians().cos();
    assert!(image::open(out.join("mosaic.png")).is_ok());
    let regs = read(&out.join("keyframes.json"));
    let regs = regs.as_array().unwrap();
    assert!(regs.len() >= 30, "{} keyframes registered", regs.len());
    let first_ns = |id: &str| {
        halo_hal::recording::camera_span(&rec(id), halo_hal::recording::ReadMode::Strict)
            .unwrap()
            .unwrap()
            .first_ns
    };
    let mut methods = std::collections::BTreeMap::new();
    let mut corrupted = None;
    // Per keyframe: vehicle, method, corner offsets (m, placed − true) and
    // what the reported pose alone would have given.
    let mut rows: Vec<Row> = Vec::new();
    for r in regs {
        let id = r["vehicle"].as_str().unwrap();
        *methods
            .entry(r["method"].as_str().unwrap().to_string())
            .or_insert(0) += 1;
        if id == "uav-2" && r["seq"] == 6 {
            corrupted = Some(r.clone());
        }
        let vt = truth["vehicles"]
            .as_array()
            .unwrap()
            .iter()
            .find(|v| v["id"] == id)
            .unwrap();
        let fps = truth["fps"].as_f64().unwrap();
        let rt = r["recording_t_s"].as_f64().unwrap();
        let n = ((rt - first_ns(id) as f64 * 1e-9) * fps).round() as usize;
        let pose = &vt["frames"][n];
        let cam = &r["camera"];
        let (lat0, lon0) = (
            pose["lat_deg"].as_f64().unwrap(),
            pose["lon_deg"].as_f64().unwrap(),
        );
        let (wpx, hpx) = (
            cam["width"].as_f64().unwrap(),
            cam["height"].as_f64().unwrap(),
        );
        let corners = [[0.0, 0.0], [wpx, 0.0], [wpx, hpx], [0.0, hpx]];
        let placed = r["corners_deg"].as_array().unwrap();
        let rep = &r["pose"];
        let rep_ne = ne(
            lat0,
            lon0,
            rep["lat_deg"].as_f64().unwrap(),
            rep["lon_deg"].as_f64().unwrap(),
        );
        let (mut d, mut dp) = (Vec::new(), Vec::new());
        for (c, p) in corners.iter().zip(placed) {
            let t = ground(c[0], c[1], cam, pose);
            let g = ne(lat0, lon0, p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
            d.push([g[0] - t[0], g[1] - t[1]]);
            let q = ground(c[0], c[1], cam, rep);
            dp.push([rep_ne[0] + q[0] - t[0], rep_ne[1] + q[1] - t[1]]);
        }
        rows.push((
            id.to_string(),
            r["method"].as_str().unwrap().to_string(),
            d,
            dp,
        ));
    }
    let px = |v: &[f64; 2]| v[0].hypot(v[1]) / gsd_m;
    let med = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let image: Vec<&Row> = rows.iter().filter(|r| r.1 != "pose").collect();
    let abs: Vec<f64> = image.iter().flat_map(|r| r.2.iter().map(px)).collect();
    // Relative: each vehicle's mean offset (over its image-registered
    // keyframes) removed, for the placement and for the reported pose alike.
    let rel = |pick: &dyn Fn(&Row) -> &Vec<[f64; 2]>| -> Vec<f64> {
        let mut out = Vec::new();
        for id in VEHICLES {
            let mine: Vec<_> = image.iter().filter(|r| r.0 == id).collect();
            let all: Vec<[f64; 2]> = mine.iter().flat_map(|r| pick(r).iter().copied()).collect();
            if all.is_empty() {
                continue;
            }
            let m = [
                all.iter().map(|v| v[0]).sum::<f64>() / all.len() as f64,
                all.iter().map(|v| v[1]).sum::<f64>() / all.len() as f64,
            ];
            out.extend(all.iter().map(|v| px(&[v[0] - m[0], v[1] - m[1]])));
        }
        out
    };
    let rel_img = rel(&|r| &r.2);
    let rel_pose = rel(&|r| &r.3);
    let pose_abs: Vec<f64> = image.iter().flat_map(|r| r.3.iter().map(px)).collect();
    eprintln!(
        "mosaic: {} keyframes {methods:?}, gsd {gsd_m:.3} m/px; corner error vs truth, image-registered keyframes: \
         absolute median {:.1} px (reported pose alone {:.1}), relative to their vehicle's mean median {:.1} px, max {:.1} (reported pose alone {:.1}, max {:.1})",
        regs.len(),
        med(abs.clone()),
        med(pose_abs.clone()),
        med(rel_img.clone()),
        rel_img.iter().copied().fold(0.0, f64::max),
        med(rel_pose.clone()),
        rel_pose.iter().copied().fold(0.0, f64::max),
    );
    assert!(
        image.len() >= regs.len() / 2,
        "most keyframes register by image: {methods:?}"
    );
    assert!(med(abs) <= MOSAIC_ABS_PX, "absolute");
    assert!(med(rel_img.clone()) <= MOSAIC_REL_PX, "relative");
    assert!(
        med(rel_img) * 2.0 < med(rel_pose),
        "image registration beats the reported pose"
    );
    let c = corrupted.expect("uav-2 keyframe 6 registered");
    assert_ne!(c["method"], "homography", "{c}");
    let why = c["rejected"].as_str().unwrap_or_default();
    assert!(why.contains("P =") || why.contains("D ="), "D/P named: {c}");
    // Low-texture ground under uav-3: some keyframes fall back to the pose.
    let low: Vec<&Value> = regs
        .iter()
        .filter(|r| r["vehicle"] == "uav-3" && r["method"] == "pose" && r["seq"].as_u64() > Some(0))
        .collect();
    assert!(
        !low.is_empty(),
        "uav-3's low-texture keyframes fall back to the pose: {methods:?}"
    );

    // The live view: the same fused targets as GeoJSON, every vehicle's
    // LocationFix, the mosaic as PNG, decoded with the advertised schemas.
    let got = client.wait_with_output().unwrap();
    assert!(got.status.success(), "live client: {got:?}");
    let lv = read(&dir.path().join("live.json"));
    let ch = &lv["channels"];
    assert_eq!(ch["/gcs/targets"]["schemaName"], "foxglove.GeoJSON", "{ch}");
    assert_eq!(
        ch["/gcs/vehicles"]["schemaName"], "foxglove.LocationFix",
        "{ch}"
    );
    assert_eq!(
        ch["/gcs/mosaic"]["schemaName"], "foxglove.CompressedImage",
        "{ch}"
    );
    let last = lv["gcs_targets"]
        .as_array()
        .and_then(|v| v.last())
        .cloned()
        .unwrap_or_default();
    let car_live = last["features"].as_array().into_iter().flatten().any(|f| {
        f["properties"]["class"] == "car"
            && f["properties"]["vehicles"].as_array().map(Vec::len) == Some(2)
    });
    assert!(car_live, "the fused car over the live view: {last}");
    let ids: std::collections::BTreeSet<&str> = lv["gcs_vehicles"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|v| v["id"].as_str())
        .collect();
    assert_eq!(ids.len(), 4, "{ids:?}");
    assert!(lv["gcs_mosaic"]
        .as_array()
        .is_some_and(|m| !m.is_empty() && m[0]["format"] == "png"));

    // Bandwidth per vehicle against its budget; every keyframe received
    // was registered or its drop counted.
    let stats = read(&out.join("stats.json"));
    let received = stats["keyframes_received"].as_u64().unwrap();
    let queue_drops = stats["dropped"]["keyframe_queue"].as_u64().unwrap()
        + stats["dropped"]["keyframes_at_stop"].as_u64().unwrap();
    eprintln!("keyframes: {received} received, {queue_drops} dropped at the station's queue, {} registered", regs.len());
    assert_eq!(received as usize, regs.len(), "{}", stats["dropped"]);
    let heard: u64 = VEHICLES
        .iter()
        .map(|id| {
            stats["vehicles"][id]["keyframe"]["messages"]
                .as_u64()
                .unwrap_or(0)
        })
        .sum();
    assert_eq!(heard, received + queue_drops, "{}", stats["dropped"]);
    for id in VEHICLES {
        let topics = stats["vehicles"][id].as_object().unwrap();
        // Over the time the vehicle was heard at all (any topic).
        let f = |k: &str| -> Vec<f64> { topics.values().filter_map(|t| t[k].as_f64()).collect() };
        let span = f("last_rx_s").into_iter().fold(0.0, f64::max)
            - f("first_rx_s").into_iter().fold(f64::INFINITY, f64::min);
        let bytes: f64 = topics.values().filter_map(|t| t["bytes"].as_f64()).sum();
        let kbps = bytes * 8.0 / 1000.0 / span.max(1.0);
        eprintln!(
            "{id}: {kbps:.1} kbit/s ({:?})",
            topics
                .iter()
                .map(|(k, t)| (k.clone(), t["kbps"].as_f64().unwrap_or(0.0).round()))
                .collect::<Vec<_>>()
        );
        let budget = if id == "uav-1" { TIGHT_KBPS } else { 250.0 };
        // The bucket starts full (a 2 s burst) and status is never held
        // back: over a run of `span` s the mean may exceed the budget by that.
        let span = topics
            .values()
            .map(|t| {
                t["last_rx_s"].as_f64().unwrap_or(0.0) - t["first_rx_s"].as_f64().unwrap_or(0.0)
            })
            .fold(1.0, f64::max);
        let status_kbps = topics
            .get("status")
            .and_then(|t| t["kbps"].as_f64())
            .unwrap_or(0.0);
        let allowed = budget * (span + 2.0) / span + status_kbps;
        assert!(
            kbps <= allowed,
            "{id} over its {budget} kbit/s budget: {kbps:.1} > {allowed:.1}"
        );
    }
    // The tight budget dropped keyframes, and the vehicle said so.
    let v1 = vehicles
        .as_array()
        .unwrap()
        .iter()
        .find(|v| v["id"] == "uav-1")
        .unwrap();
    let dropped = v1["dropped"]["keyframes"].as_u64().unwrap_or(0);
    eprintln!("uav-1 at {TIGHT_KBPS} kbit/s: {dropped} keyframes dropped by its budget");
    assert!(dropped > 0, "{v1}");
}
