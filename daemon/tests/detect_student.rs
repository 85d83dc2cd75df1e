//! The shipped pruned student (`models/student/halo-student.onnx`, selected by
//! `sim-5cam-student.toml`) on the shipped recording, whose landscape and
//! billboard photos the student never saw in training: the person at
//! 40° / 8 m is found at its bearing and ranged within 25 % in at least 90 %
//! of the frame sets (lockstep replay: every frame set).  The pickup at
//! 200° / 15 m is counted and printed, not required: the pruned student
//! misses it (models/README.md).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{assert_ok, halo, repo};

#[test]
fn student_finds_the_shipped_recordings_obstacles() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.jsonl");
    let res = halo()
        .arg("replay")
        .arg("--airframe")
        .arg(repo("config/airframes/sim-5cam-student.toml"))
        .args(["--speed", "max", "--out-json"])
        .arg(&out)
        .arg(repo("tests/fixtures/recordings/sim-5cam.mcap"))
        .output()
        .unwrap();
    assert_ok(&res);
    let rows: Vec<serde_json::Value> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 90);
    let near = |d: &serde_json::Value, class: &str, bearing: f64| {
        d["class"] == class && (d["bearing_deg"].as_f64().unwrap() - bearing).abs() < 5.0
    };
    let (mut person, mut ranged, mut car) = (0, 0, 0);
    for r in &rows {
        let dets = r["detections"].as_array().unwrap();
        if let Some(p) = dets.iter().find(|d| near(d, "person", 40.0)) {
            person += 1;
            if (p["range_m"].as_f64().unwrap() - 8.0).abs() <= 2.0 {
                ranged += 1;
            }
        }
        if dets
            .iter()
            .any(|d| near(d, "car", 200.0) || near(d, "truck", 200.0))
        {
            car += 1;
        }
    }
    eprintln!("of 90 frame sets: person {person} (ranged within 25 %: {ranged}), car {car}");
    assert!(
        person >= 81 && ranged >= 81,
        "person {person}, ranged {ranged}"
    );
}
