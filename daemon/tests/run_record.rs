//! `halo run --replay REC --record OUT` as a child process, stopped by SIGTERM
//! mid-run: the recording closes valid up to the stop, with camera frames,
//! detections, sectors, health and the airframe snapshot, and reads back with
//! halo's reader and with the Python `mcap` package.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;
use common::{halo, repo, slow_airframe};

use halo_hal::recording::{FrameSetReader, ReadMode, RecordingReader};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

fn python() -> PathBuf {
    let p = std::env::var_os("HALO_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo(".venv/bin/python"));
    assert!(
        p.exists(),
        "no Python at {}: run scripts/setup or set HALO_PYTHON",
        p.display()
    );
    p
}

/// `halo run --replay REC [--record OUT]` on a `file:` link in `dir`, stderr to `log`.
fn run_recording(
    dir: &Path,
    airframe: &Path,
    rec: &Path,
    extra: &[&str],
    out: Option<&Path>,
    log: &Path,
) -> Child {
    let mut cmd = halo();
    cmd.args(["run", "--airframe"])
        .arg(airframe)
        .arg("--replay")
        .arg(rec)
        .args(extra)
        .arg("--link")
        .arg(format!("file:{}", dir.join("link.mavlink").display()));
    if let Some(out) = out {
        cmd.arg("--record").arg(out);
    }
    cmd.stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap()
}

/// Reads `watched` every 250 ms until `done` says so or `limit` passes (halo
/// exiting on its own first fails the test), then stops halo with SIGTERM.
/// Returns its exit status and its stderr.
fn stop_when(
    mut child: Child,
    log: &Path,
    watched: &Path,
    limit: Duration,
    mut done: impl FnMut(&[u8]) -> bool,
) -> (ExitStatus, String) {
    let t0 = Instant::now();
    while t0.elapsed() < limit && !done(&std::fs::read(watched).unwrap_or_default()) {
        std::thread::sleep(Duration::from_millis(250));
        if let Ok(Some(st)) = child.try_wait() {
            panic!(
                "halo exited early with {st}:\n{}",
                std::fs::read_to_string(log).unwrap()
            );
        }
    }
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(i32::try_from(child.id()).unwrap(), libc::SIGTERM) };
    let st = child.wait().unwrap();
    (st, std::fs::read_to_string(log).unwrap())
}

/// `mcap_check.py read`: the recording as the Python `mcap` package and
/// Foxglove's own classes decode it.
fn mcap_read(path: &Path) -> serde_json::Value {
    let py = Command::new(python())
        .arg(repo("tests/recording-tools/mcap_check.py"))
        .arg("read")
        .arg(path)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    serde_json::from_slice(&py.stdout).unwrap()
}

/// Messages per topic, read with halo's strict reader (a damaged file fails here).
fn topics(path: &Path) -> BTreeMap<String, u64> {
    let mut r = RecordingReader::open(path, ReadMode::Strict).unwrap();
    let mut n = BTreeMap::new();
    while let Some(m) = r.next_message().unwrap() {
        *n.entry(m.channel.topic.clone()).or_insert(0) += 1;
    }
    // Metadata records are read as they come.
    assert!(
        r.metadata()
            .iter()
            .any(|(name, m)| name == "airframe" && m.contains_key("cameras")),
        "no airframe snapshot: {:?}",
        r.metadata()
    );
    n
}

#[test]
fn sigterm_mid_run_leaves_a_valid_recording() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("in.mcap");
    // The daemon runs on after the recording ends; the stop is mid-run either way.
    halo_hal::recording::synth::write_pattern(&rec, 5, 60, (640, 480), 30.0, 1_000_000_000)
        .unwrap();
    let out = dir.path().join("out.mcap");
    let log = dir.path().join("stderr.log");
    let child = run_recording(
        dir.path(),
        &slow_airframe(dir.path()),
        &rec,
        &[],
        Some(&out),
        &log,
    );
    // Wait (bounded) until perception has recorded something: its health
    // message (the schema has `"status":{`, a message `"status":"`).
    let mut seen = false;
    let needle = br#""status":""#;
    let (st, text) = stop_when(child, &log, &out, Duration::from_secs(90), |b| {
        seen = b.windows(needle.len()).any(|w| w == needle);
        seen
    });
    assert!(seen, "nothing recorded in 90 s:\n{text}");
    assert_eq!(st.code(), Some(0), "{text}");
    assert!(text.contains("recording closed"), "{text}");

    // The `file:` link of `halo run` captured whole MAVLink 2 frames.
    let cap = std::fs::read(dir.path().join("link.mavlink")).unwrap();
    let mut d = halo_hal::link::frame::Decoder::new();
    let mut heartbeats = 0;
    d.push(&cap, |raw| {
        if raw.message_id() == 0 {
            heartbeats += 1;
        }
    });
    assert!(heartbeats >= 1, "no HEARTBEAT in the file link");
    assert_eq!((d.stats.garbage_bytes, d.stats.bad_crc), (0, 0));

    let n = topics(&out);
    for t in ["/detections", "/obstacle_sectors", "/health"] {
        assert!(n.get(t).copied().unwrap_or(0) >= 1, "{t} missing: {n:?}");
    }
    let mut sets = FrameSetReader::open(&out, ReadMode::Strict).unwrap();
    let mut full = 0;
    while let Some(s) = sets.next_set().unwrap() {
        full += usize::from(s.frames.iter().filter(|f| f.present).count() == 5);
    }
    assert!(full >= 1, "no complete frame set: {n:?}");

    let v = mcap_read(&out);
    for (topic, count) in &n {
        assert_eq!(v["topics"][topic].as_u64(), Some(*count), "{topic}: {v}");
    }
    assert_eq!(
        v["schemas"]["/camera/0/image"][0],
        "foxglove.CompressedImage"
    );
    assert_eq!(v["foxglove"]["schema_matches"], true, "{}", v["foxglove"]);
    assert!(v["foxglove"]["decoded"].as_u64().unwrap() >= 1);
    assert!(v["metadata"]["airframe"]
        .as_array()
        .unwrap()
        .iter()
        .any(|k| k == "airframe.toml"));
}

/// The recording's Foxglove panel channels, read with Foxglove's own Python
/// classes: one scan and one scene per frame set processed, the person of
/// `sim-5cam.mcap` (40°, 7.7 m) in both, health logged on change.
#[test]
fn recorded_panel_channels_open_with_foxglove_classes_and_show_the_person() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mcap");
    let log = dir.path().join("stderr.log");
    // The light student, with a stale-after long enough for a loaded machine.
    // Looped: a loaded machine detects a few frame sets of each 3 s pass.
    let child = run_recording(
        dir.path(),
        &common::slow_airframe_of(dir.path(), "sim-5cam-student"),
        &repo("tests/fixtures/recordings/sim-5cam.mcap"),
        &["--replay-loop"],
        Some(&out),
        &log,
    );
    // Until 25 sector maps were recorded and 10 of them show the person at
    // 40° (bins 7..=9, 6..9.5 m), bounded: on a loaded machine the recorder
    // drops what its pool cannot take (JSON included) and late frame sets
    // keep the person's track from confirming for a while, so the test
    // waits for the content rather than for a number of maps.
    let (mut recorded, mut with_person) = (0, 0);
    let (st, text) = stop_when(child, &log, &out, Duration::from_secs(150), |b| {
        (recorded, with_person) = sector_maps(b);
        recorded >= 25 && with_person >= 10
    });
    assert!(
        recorded >= 25 && with_person >= 10,
        "{recorded} sector maps, {with_person} with the person, in 150 s:\n{text}"
    );
    assert_eq!(st.code(), Some(0), "{text}");

    let n = topics(&out);
    let v = mcap_read(&out);
    let panels = &v["panels"];
    for (topic, schema, json) in [
        ("/obstacle_scan", "foxglove.LaserScan", "/obstacle_sectors"),
        ("/detections_3d", "foxglove.SceneUpdate", "/detections"),
    ] {
        let p = &panels[topic];
        assert_eq!(p["schema"], schema, "{topic}: {p}");
        assert_eq!(p["schema_matches"], true, "{topic}: {p}");
        assert_eq!(
            p["count"].as_u64(),
            n.get(json).copied(),
            "{topic}: one per {json}"
        );
        // LaserScan carries its stamp, SceneUpdate its entity's.
        let stamp = if p["stamp_ns"].is_null() {
            &p["last"]["stamp_ns"]
        } else {
            &p["stamp_ns"]
        };
        assert_eq!(
            stamp, &p["log_time"],
            "{topic}: stamped with the capture time"
        );
    }
    let health = &panels["/health_log"];
    assert_eq!(health["schema"], "foxglove.Log");
    let logged = health["count"].as_u64().unwrap();
    assert!(
        // On change only (unit-tested in hal's recording::panels); the
        // recorder may drop JSON under load, so just bounded here.
        logged >= 1 && logged <= n["/health"],
        "{logged} of {} health messages logged",
        n["/health"]
    );

    // The person at 40° (bin 8), 7.7 m, in the scan; and as a box on that bearing.
    let scans = panels["/obstacle_scan"]["all"].as_array().unwrap();
    assert!(scans
        .iter()
        .all(|s| s["bins"] == 72 && s["frame_id"] == "body"));
    let person_bin = scans
        .iter()
        .filter(|s| {
            s["near"].as_array().unwrap().iter().any(|b| {
                let (m, bin) = (b[0].as_f64().unwrap(), b[1].as_u64().unwrap());
                (7..=9).contains(&bin) && (6.0..9.5).contains(&m)
            })
        })
        .count();
    // Every JSON map the recording holds has its LaserScan twin, so the
    // scans show the person as often as the maps counted while it ran (not
    // "most of them": under load the first maps of each pass come before the
    // track is confirmed; 3 of 49 once, beside the suite's heaviest tests).
    assert!(
        person_bin >= 10,
        "{person_bin} of {} scans with the person: {scans:?}",
        scans.len()
    );
    let boxes: Vec<(f64, f64)> = panels["/detections_3d"]["all"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|s| s["boxes"].as_array().unwrap().clone())
        .map(|b| {
            let (x, y) = (b["x"].as_f64().unwrap(), b["y"].as_f64().unwrap());
            (y.atan2(x).to_degrees(), x.hypot(y))
        })
        .collect();
    assert!(
        boxes
            .iter()
            .filter(|(deg, r)| (deg - 40.0).abs() < 4.0 && (6.0..9.5).contains(r))
            .count()
            >= 3,
        "{boxes:?}"
    );
}

#[test]
fn an_unwritable_record_path_fails_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = halo()
        .args(["run", "--airframe"])
        .arg(slow_airframe(dir.path()))
        .arg("--record")
        .arg(dir.path().join("no/such/dir/out.mcap"))
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(73),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Sector maps in the (uncompressed) recording so far, and how many of them
/// have the person: a bin in 7..=9 at 6..9.5 m. A map cut off at the file's
/// end is not counted.
fn sector_maps(bytes: &[u8]) -> (usize, usize) {
    let key = br#""obstacle_distance_cm":["#;
    let (mut maps, mut person) = (0, 0);
    let mut i = 0;
    while let Some(at) = bytes[i..].windows(key.len()).position(|w| w == key) {
        let start = i + at + key.len();
        let Some(len) = bytes[start..].iter().position(|&b| b == b']') else {
            break;
        };
        let bins: Vec<u32> = std::str::from_utf8(&bytes[start..start + len])
            .unwrap_or("")
            .split(',')
            .filter_map(|v| v.trim().parse().ok())
            .collect();
        if bins.len() == 72 {
            maps += 1;
            if bins[7..=9].iter().any(|&cm| (600..950).contains(&cm)) {
                person += 1;
            }
        }
        i = start + len;
    }
    (maps, person)
}

/// The swarm fixture's vehicle (a front ring camera and a downward survey
/// camera) without its `[swarm]` section, so no Zenoh session is opened.
fn survey_airframe(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(repo("tests/fixtures/swarm/vehicle.toml")).unwrap();
    let text = text[..text.find("\n[swarm]").unwrap()]
        .replace("fragment = true\n", "")
        .replace("../../../config", &repo("config").display().to_string())
        .replace("[vehicle]\n", "[vehicle]\nname = \"uav-rec\"\n");
    let p = dir.join("survey.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn survey_cameras_are_recorded_and_replay_from_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let airframe = survey_airframe(dir.path());
    let out = dir.path().join("out.mcap");
    let log = dir.path().join("stderr.log");
    let rec = repo("tests/fixtures/recordings/swarm/uav-1.mcap");
    assert!(rec.exists(), "{} missing: run scripts/setup", rec.display());
    let child = run_recording(dir.path(), &airframe, &rec, &[], Some(&out), &log);
    // Until 15 survey frames (camera 1, "cam1" in each image) were written.
    let needle = b"cam1";
    let (st, text) = stop_when(child, &log, &out, Duration::from_secs(60), |b| {
        b.windows(needle.len()).filter(|w| w == needle).count() >= 15
    });
    assert_eq!(st.code(), Some(0), "{text}");
    let n = topics(&out);
    let (ring, down) = (n["/camera/0/image"], n.get("/camera/1/image").copied());
    assert!(down.is_some_and(|d| d >= 15), "{n:?}\n{text}");
    assert!(ring >= 10, "{n:?}");

    // The metadata lists the survey camera with its role and geometry, and
    // Foxglove's own classes decode its images.
    let v = mcap_read(&out);
    assert_eq!(
        v["schemas"]["/camera/1/image"][0], "foxglove.CompressedImage",
        "{}",
        v["schemas"]
    );
    let mut r = RecordingReader::open(&out, ReadMode::Strict).unwrap();
    while r.next_message().unwrap().is_some() {}
    let cams = r
        .metadata()
        .iter()
        .find(|(name, _)| name == "airframe")
        .and_then(|(_, m)| m.get("cameras").cloned())
        .unwrap();
    let cams: serde_json::Value = serde_json::from_str(&cams).unwrap();
    assert_eq!(cams[1]["name"], "down", "{cams}");
    assert_eq!(cams[1]["role"], "survey", "{cams}");
    assert_eq!(cams[1]["extrinsics"]["pitch_deg"], -90.0, "{cams}");

    // Replayed, the recording feeds the survey camera again (a recording
    // without its frames is replayed without it, with a warning).
    let log2 = dir.path().join("replay.log");
    let child = run_recording(dir.path(), &airframe, &out, &[], None, &log2);
    let (st, text) = stop_when(child, &log2, &log2, Duration::from_secs(60), |b| {
        b.windows(14).any(|w| w == b"health changed")
    });
    assert_eq!(st.code(), Some(0), "{text}");
    assert!(text.contains("health changed"), "{text}");
    assert!(!text.contains("no frames of this survey camera"), "{text}");
}
