//! `halo sim-survey` on the shipped swarm scenario as a child process: one
//! recording per vehicle with ring + survey cameras, a noisy reported pose,
//! truth.json, targets in `/ground_truth` where the true poses put them, and
//! `halo replay` accepting a recording.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use halo::geo::LocalFrame;
use halo_hal::recording::{FrameSetReader, ReadMode};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const AERIAL: &str = "/usr/share/doc/opencv-doc/examples/data/aero1.jpg";
const FRAMES: u32 = 5;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn halo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_halo"))
        .args(args)
        .output()
        .unwrap()
}

fn fixture(name: &str) -> String {
    repo()
        .join("tests/fixtures/swarm")
        .join(name)
        .display()
        .to_string()
}

struct Run {
    _dir: tempfile::TempDir,
    out: PathBuf,
    truth: Value,
}

fn run_shipped() -> Run {
    assert!(
        Path::new(AERIAL).exists(),
        "{AERIAL} missing: apt-get install opencv-doc (scripts/setup)"
    );
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("swarm");
    let n = FRAMES.to_string();
    let o = halo(&[
        "sim-survey",
        "--scenario",
        &fixture("scenario.toml"),
        "--frames",
        &n,
        "--out-dir",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let truth = serde_json::from_slice(&std::fs::read(out.join("truth.json")).unwrap()).unwrap();
    Run {
        _dir: dir,
        out,
        truth,
    }
}

/// Per frame set: (ground truth, vehicle state) JSON, checking every camera.
fn read(path: &Path) -> Vec<(Value, Value)> {
    let mut r = FrameSetReader::open(path, ReadMode::Strict).unwrap();
    let mut out = Vec::new();
    while let Some(set) = r.next_set().unwrap() {
        // Ring (front) then survey (down), as in vehicle.toml.
        assert_eq!(set.frames.len(), 2, "{}", path.display());
        for f in &set.frames {
            assert!(f.present);
            let img = image::load_from_memory(&f.jpeg).unwrap();
            assert_eq!((img.width(), img.height()), (320, 240));
        }
        out.push((
            serde_json::from_slice(&set.ground_truth).unwrap(),
            serde_json::from_slice(&set.vehicle_state).unwrap(),
        ));
    }
    out
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

#[test]
fn shipped_scenario_gives_recordings_truth_and_a_replayable_vehicle() {
    let run = run_shipped();
    let t = &run.truth;
    let origin = (
        f(&t["aerial"]["origin_lat_deg"]),
        f(&t["aerial"]["origin_lon_deg"]),
    );
    assert_eq!(t["aerial"]["gsd_m"], 0.15);
    let frame = LocalFrame::new(origin.0, origin.1);
    let targets = t["targets"].as_array().unwrap();
    let classes: Vec<&str> = targets
        .iter()
        .map(|x| x["class"].as_str().unwrap())
        .collect();
    assert_eq!(classes, ["car", "person", "bicycle"]);
    for x in targets {
        let ne = frame.to_ne(f(&x["lat_deg"]), f(&x["lon_deg"]));
        assert!((ne[0] - f(&x["north_m"])).abs() < 1e-3 && (ne[1] - f(&x["east_m"])).abs() < 1e-3);
    }
    let vehicles = t["vehicles"].as_array().unwrap();
    assert_eq!(vehicles.len(), 4);
    let (mut sq, mut samples) = (0.0, 0);
    // Which vehicles' ground truth holds each class, every frame.
    let mut seen: Vec<(String, String)> = Vec::new();
    for v in vehicles {
        let id = v["id"].as_str().unwrap();
        let rec = run.out.join(format!("{id}.mcap"));
        assert_eq!(v["recording"].as_str().unwrap(), format!("{id}.mcap"));
        let sets = read(&rec);
        assert_eq!(sets.len(), FRAMES as usize, "{id}");
        let poses = v["frames"].as_array().unwrap();
        for ((gt, state), p) in sets.iter().zip(poses) {
            let (lat, lon) = (f(&p["lat_deg"]), f(&p["lon_deg"]));
            let err =
                halo::geo::distance_m((lat, lon), (f(&state["lat_deg"]), f(&state["lon_deg"])));
            sq += err * err;
            samples += 1;
            assert!((f(&state["alt_m"]) - f(&p["alt_m"])).abs() < 1e-9);
            assert!((f(&state["amsl_m"]) - 190.0).abs() < 1e-9);
            assert_eq!(state["armed"], true);
            let dyaw = (f(&state["yaw_deg"]) - f(&p["yaw_deg"]) + 180.0).rem_euclid(360.0) - 180.0;
            assert!(dyaw.abs() < 5.0, "{id}: yaw error {dyaw}");
            // Every target in the ground truth sits where the TRUE pose puts it.
            let me = frame.to_ne(lat, lon);
            for o in gt["obstacles"].as_array().unwrap() {
                let class = o["class"].as_str().unwrap();
                let x = targets.iter().find(|x| x["class"] == class).unwrap();
                let tne = frame.to_ne(f(&x["lat_deg"]), f(&x["lon_deg"]));
                let (dn, de) = (tne[0] - me[0], tne[1] - me[1]);
                let bearing = (de.atan2(dn).to_degrees() - f(&p["yaw_deg"])).rem_euclid(360.0);
                let range = dn.hypot(de).hypot(f(&p["alt_m"]) - f(&x["height_m"]) / 2.0);
                let db = (f(&o["bearing_deg"]) - bearing + 180.0).rem_euclid(360.0) - 180.0;
                assert!(
                    db.abs() < 0.01,
                    "{id} {class}: bearing {} vs {bearing}",
                    o["bearing_deg"]
                );
                assert!(
                    (f(&o["range_m"]) - range).abs() < 0.01,
                    "{id} {class}: range"
                );
                // Ahead (the forward camera spans ±45° at its centre row, more
                // below it) and within range.
                assert!(!(60.0..300.0).contains(&bearing), "{id} {class}: {bearing}");
                assert!(range <= f(&t["max_target_range_m"]));
                if !seen.iter().any(|(v, c)| v == id && c == class) {
                    seen.push((id.to_string(), class.to_string()));
                }
            }
        }
    }
    // Reported positions differ from the truth by about the σ = 1 m per axis
    // of the scenario (RMS horizontal error √2 m).
    let rms = (sq / f64::from(samples)).sqrt();
    assert!(
        (0.5..3.0).contains(&rms),
        "rms reported-position error {rms}"
    );
    seen.sort();
    let want = [("uav-1", "car"), ("uav-2", "car"), ("uav-4", "person")];
    let want: Vec<(String, String)> = want
        .iter()
        .map(|(v, c)| (v.to_string(), c.to_string()))
        .collect();
    assert_eq!(seen, want, "who sees what in the first {FRAMES} frames");
    // The first frame of each seer holds its target.
    for (id, class) in &want {
        let sets = read(&run.out.join(format!("{id}.mcap")));
        let obs = sets[0].0["obstacles"].as_array().unwrap().clone();
        assert!(
            obs.iter().any(|o| o["class"] == class.as_str()),
            "{id} frame 0: {obs:?}"
        );
    }

    // The recording describes every camera, the survey one with its geometry.
    let mut r = FrameSetReader::open(&run.out.join("uav-1.mcap"), ReadMode::Strict).unwrap();
    // Metadata records are met while reading.
    while r.next_set().unwrap().is_some() {}
    let meta = r.reader().metadata();
    let (_, af) = meta.iter().find(|(name, _)| name == "airframe").unwrap();
    let cams: Value = serde_json::from_str(&af["cameras"]).unwrap();
    assert_eq!(cams.as_array().unwrap().len(), 2, "{cams}");
    assert_eq!(cams[1]["role"], "survey");
    assert_eq!(
        (
            cams[1]["intrinsics"]["fx"].as_f64(),
            cams[1]["extrinsics"]["pitch_deg"].as_f64()
        ),
        (Some(250.0), Some(-90.0))
    );

    // The ground station's side: the daemon replays a survey recording.
    let json = run.out.join("uav-1.jsonl");
    let o = halo(&[
        "replay",
        run.out.join("uav-1.mcap").to_str().unwrap(),
        "--airframe",
        &fixture("vehicle-uav-1.toml"),
        "--speed",
        "max",
        "--out-json",
        json.to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "replay: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let lines = std::fs::read_to_string(&json).unwrap();
    assert_eq!(lines.lines().count(), FRAMES as usize, "{lines}");
}

#[test]
fn shipped_airframes_load_and_bad_input_gives_contract_exit_codes() {
    let mut files = vec![fixture("vehicle-uav-1.toml")];
    files.extend((2..=4).map(|i| fixture(&format!("vehicle-uav-{i}.toml"))));
    let mut args = vec!["check-config"];
    args.extend(files.iter().map(String::as_str));
    let o = halo(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let sim = |scenario: &str, frames: &str| {
        halo(&[
            "sim-survey",
            "--scenario",
            scenario,
            "--frames",
            frames,
            "--out-dir",
            out.to_str().unwrap(),
        ])
    };
    assert_eq!(sim(&fixture("scenario.toml"), "0").status.code(), Some(64));
    let text = std::fs::read_to_string(fixture("scenario.toml")).unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, text.replacen("gps-noise-m", "gps-noise", 1)).unwrap();
    let o = sim(bad.to_str().unwrap(), "1");
    assert_eq!(o.status.code(), Some(78));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("gps-noise"),
        "{err}"
    );
    // The airframes are relative to the scenario: copy them beside it.
    for i in 1..=4 {
        let name = format!("vehicle-uav-{i}.toml");
        let body = std::fs::read_to_string(fixture(&name)).unwrap();
        std::fs::write(
            dir.path().join(&name),
            body.replace("vehicle.toml", &fixture("vehicle.toml")),
        )
        .unwrap();
    }
    let aerial = dir.path().join("aerial.jpg");
    std::fs::write(&aerial, b"not a jpeg").unwrap();
    std::fs::write(&bad, text.replace(AERIAL, aerial.to_str().unwrap())).unwrap();
    assert_eq!(sim(bad.to_str().unwrap(), "1").status.code(), Some(65));
    assert!(!out.join("truth.json").exists());
}

/// Ground bounding box `[n_min, n_max, e_min, e_max]` of the survey image.
fn footprint(cam: &halo::sim::SurveyCamera, pose: &halo::sim::Pose) -> [f64; 4] {
    let (w, h) = (
        f64::from(cam.model().width()),
        f64::from(cam.model().height()),
    );
    let mut b = [f64::MAX, f64::MIN, f64::MAX, f64::MIN];
    for px in [
        [-0.5, -0.5],
        [w - 0.5, -0.5],
        [-0.5, h - 0.5],
        [w - 0.5, h - 0.5],
    ] {
        let [n, e] = cam.ground_at(pose, px).unwrap();
        b = [b[0].min(n), b[1].max(n), b[2].min(e), b[3].max(e)];
    }
    b
}

fn overlap(a: [f64; 4], b: [f64; 4]) -> f64 {
    let dn = (a[1].min(b[1]) - a[0].max(b[0])).max(0.0);
    let de = (a[3].min(b[3]) - a[2].max(b[2])).max(0.0);
    dn * de / ((a[1] - a[0]) * (a[3] - a[2]))
}

#[test]
fn shipped_footprints_overlap_along_and_across_track_and_stay_on_the_photo() {
    let path = repo().join("tests/fixtures/swarm/scenario.toml");
    let sc = halo::sim::parse_scenario(&path, &std::fs::read_to_string(&path).unwrap()).unwrap();
    let af = halo_config::load(&repo().join("tests/fixtures/swarm/vehicle-uav-1.toml")).unwrap();
    let cam = halo::sim::SurveyCamera::new(&af.survey_cameras[0]).unwrap();
    // aero1.jpg: 640 x 480 at the scenario's gsd, centred on the origin.
    let (half_n, half_e) = (240.0 * sc.aerial.gsd_m, 320.0 * sc.aerial.gsd_m);
    // The low-texture rectangle lies mostly under uav-3's leg alone.
    for v in &sc.vehicle {
        let share = (0..=20)
            .map(|t| cam.low_texture_share(&v.pose_at(f64::from(t)).0, &sc.low_texture))
            .fold(0.0, f64::max);
        assert_eq!(share >= 0.5, v.id == "uav-3", "{}: {share}", v.id);
    }
    let mut by_east: Vec<_> = sc.vehicle.iter().collect();
    by_east.sort_by(|a, b| a.waypoint[0].east_m.total_cmp(&b.waypoint[0].east_m));
    for t in 0..20 {
        let t = f64::from(t);
        let fp: Vec<[f64; 4]> = by_east
            .iter()
            .map(|v| footprint(&cam, &v.pose_at(t).0))
            .collect();
        for (v, f) in by_east.iter().zip(&fp) {
            assert!(
                f[0] > -half_n && f[1] < half_n && f[2] > -half_e && f[3] < half_e,
                "{} t {t}: {f:?}",
                v.id
            );
            // Consecutive keyframes (1 Hz).
            let next = footprint(&cam, &v.pose_at(t + 1.0).0);
            assert!(overlap(*f, next) > 0.6, "{} t {t}", v.id);
        }
        // Every keyframe overlaps some keyframe of each neighbouring leg
        // (they fly opposite ways, so not at the same instant).
        for (k, f) in fp.iter().enumerate().skip(1) {
            let best = (0..=20)
                .map(|u| overlap(*f, footprint(&cam, &by_east[k - 1].pose_at(f64::from(u)).0)))
                .fold(0.0, f64::max);
            assert!(
                best > 0.2,
                "{} t {t}: best overlap with its neighbour {best}",
                by_east[k].id
            );
        }
    }
}
