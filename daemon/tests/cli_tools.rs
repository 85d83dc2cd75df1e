//! `halo detect` and `halo import` as child processes. Detect needs the
//! default model and onnxruntime (see `detect_support`); import uses the real
//! photos of Debian's `opencv-doc`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod cli_support;
mod detect_support;

use cli_support::{code, halo, stdout};
use detect_support::{fixtures, iou, references};
use halo_hal::recording::{FrameSetReader, ReadMode};
use std::path::{Path, PathBuf};

fn sim_airframe() -> PathBuf {
    let af = detect_support::airframe();
    af.file
}

fn keys(v: &serde_json::Value) -> Vec<&str> {
    let mut k: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    k.sort_unstable();
    k
}

#[test]
fn detect_json_finds_the_labelled_objects() {
    let af = sim_airframe();
    let img = fixtures().join("dog.jpg");
    let o = halo(&[
        "detect".as_ref(),
        "--airframe".as_ref(),
        af.as_os_str(),
        "--image".as_ref(),
        img.as_os_str(),
        "--json".as_ref(),
    ]);
    assert_eq!(code(&o), 0);
    let v: serde_json::Value = serde_json::from_str(stdout(&o).trim()).unwrap();
    assert_eq!(keys(&v), ["detections", "timing_ms"]);
    assert_eq!(keys(&v["timing_ms"]), ["infer", "post", "pre"]);
    assert!(v["timing_ms"]["infer"].as_f64().unwrap() > 0.0);
    let dets = v["detections"].as_array().unwrap();
    for d in dets {
        assert_eq!(keys(d), ["box", "class", "class_id", "score"]);
        assert!(d["class"].is_string() && d["class_id"].is_u64() && d["score"].is_f64());
    }
    let refs = references();
    let dog = refs.iter().find(|r| r.image == "dog.jpg").unwrap();
    for obj in dog.objects.iter().filter(|o| o.required) {
        let best = dets
            .iter()
            .filter(|d| obj.classes.iter().any(|c| d["class"] == c.as_str()))
            .map(|d| {
                let b: Vec<f32> = d["box"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap() as f32)
                    .collect();
                iou([b[0], b[1], b[2], b[3]], obj.bbox)
            })
            .fold(0.0f32, f32::max);
        assert!(
            best >= 0.5,
            "{:?} at {:?}: best IoU {best:.2}",
            obj.classes,
            obj.bbox
        );
    }
}

#[test]
fn detect_table_and_error_exit_codes() {
    let af = sim_airframe();
    let img = fixtures().join("dog.jpg");
    let o = halo(&[
        "detect".as_ref(),
        "--airframe".as_ref(),
        af.as_os_str(),
        "--image".as_ref(),
        img.as_os_str(),
    ]);
    assert_eq!(code(&o), 0);
    let table = stdout(&o);
    assert!(table.lines().any(|l| l.starts_with("dog ")), "{table}");
    assert!(table.lines().any(|l| l.starts_with("bicycle ")), "{table}");
    assert!(table.contains("timing: pre "), "{table}");

    let dir = tempfile::tempdir().unwrap();
    let broken = dir.path().join("broken.jpg");
    let mut bytes = std::fs::read(&img).unwrap();
    bytes.truncate(200);
    std::fs::write(&broken, &bytes).unwrap();
    let o = halo(&[
        "detect".as_ref(),
        "--airframe".as_ref(),
        af.as_os_str(),
        "--image".as_ref(),
        broken.as_os_str(),
        "--json".as_ref(),
    ]);
    assert_eq!(code(&o), 65);
    assert!(o.stdout.is_empty());

    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[panorama]\nwidth = \"wide\"\n").unwrap();
    let o = halo(&[
        "detect".as_ref(),
        "--airframe".as_ref(),
        bad.as_os_str(),
        "--image".as_ref(),
        img.as_os_str(),
    ]);
    assert_eq!(code(&o), 78);

    // A model the file names but the disk lacks is a config error too.
    let missing = dir.path().join("no-model.toml");
    std::fs::write(
        &missing,
        format!(
            "include = [{:?}]\n[detector]\nmodel = \"absent.onnx\"\n",
            af.display().to_string()
        ),
    )
    .unwrap();
    let o = halo(&[
        "detect".as_ref(),
        "--airframe".as_ref(),
        missing.as_os_str(),
        "--image".as_ref(),
        img.as_os_str(),
    ]);
    assert_eq!(code(&o), 78);
}

const OPENCV_DATA: &str = "/usr/share/doc/opencv-doc/examples/data";

fn opencv(name: &str) -> PathBuf {
    let p = Path::new(OPENCV_DATA).join(name);
    assert!(
        p.exists(),
        "{} missing: apt-get install -y opencv-doc",
        p.display()
    );
    p
}

/// A two-camera 640x480 airframe in `dir` (the opencv-doc stereo pair).
fn stereo_airframe(dir: &Path) -> PathBuf {
    let defaults = cli_support::root().join("config/airframes/defaults.toml");
    let mut text = format!(
        "include = [{:?}]\n[vehicle]\nname = \"stereo\"\nradius-m = 0.3\n\
         [link]\naddress = \"udpout:127.0.0.1:14540\"\n",
        defaults.display().to_string()
    );
    for (name, yaw) in [("left", 0.0), ("right", 10.0)] {
        text += &format!(
            "[[camera]]\nname = \"{name}\"\nsource = \"v4l2:/dev/video0\"\nwidth = 640\n\
             height = 480\nfps = 30\n[camera.intrinsics]\nfx = 500.0\nfy = 500.0\n\
             cx = 320.0\ncy = 240.0\n[camera.extrinsics]\nyaw-deg = {yaw:.1}\npitch-deg = 0.0\n\
             roll-deg = 0.0\n"
        );
    }
    let path = dir.join("stereo.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn import_builds_a_recording_that_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let af = stereo_airframe(dir.path());
    let frames = dir.path().join("frames");
    for (cam, side) in [(0, "left"), (1, "right")] {
        let d = frames.join(format!("cam{cam}"));
        std::fs::create_dir_all(&d).unwrap();
        for n in 1..=4 {
            let name = if cam == 0 {
                format!("{n:03}.jpg")
            } else {
                format!("{n}.jpg")
            };
            std::fs::copy(opencv(&format!("{side}0{n}.jpg")), d.join(name)).unwrap();
        }
    }
    std::fs::write(
        frames.join("telemetry.csv"),
        "t_s,roll_deg,pitch_deg,yaw_deg,alt_m,vx,vy,vz\n0.0,1,2,3,10,0.5,0,0\n0.2,1.5,2,3,10.2,0.5,0,-0.1\n",
    )
    .unwrap();
    let rec = dir.path().join("stereo.mcap");
    let args = |fps: &str, frames: &Path| {
        halo(&[
            "import".as_ref(),
            "--airframe".as_ref(),
            af.as_os_str(),
            "--frames".as_ref(),
            frames.as_os_str(),
            "--fps".as_ref(),
            fps.as_ref(),
            "--out".as_ref(),
            rec.as_os_str(),
        ])
    };
    let o = args("5", &frames);
    assert_eq!(code(&o), 0);
    let text = stdout(&o);
    assert!(text.contains("imported 4 frame sets at 5 fps"), "{text}");
    assert!(text.contains("camera 1 (right): 4 frames"), "{text}");
    assert!(text.contains("telemetry rows: 2"), "{text}");

    let mut sets = FrameSetReader::open(&rec, ReadMode::Strict).unwrap();
    let (mut n, mut states) = (0u32, 0);
    while let Some(s) = sets.next_set().unwrap() {
        assert_eq!(s.index, n);
        assert_eq!(s.frames[0].timestamp_ns, u64::from(n) * 200_000_000);
        for (cam, side) in [(0, "left"), (1, "right")] {
            let want = std::fs::read(opencv(&format!("{side}0{}.jpg", n + 1))).unwrap();
            assert!(s.frames[cam].present);
            assert_eq!(s.frames[cam].jpeg, want, "set {n} camera {cam}");
        }
        states += usize::from(!s.vehicle_state.is_empty());
        n += 1;
    }
    assert_eq!((n, states), (4, 2));

    // Errors: a bad rate is usage, a missing camera folder bad data, a bad airframe config.
    assert_eq!(code(&args("0", &frames)), 64);
    std::fs::remove_dir_all(frames.join("cam1")).unwrap();
    let o = args("5", &frames);
    assert_eq!(code(&o), 65);
    assert!(String::from_utf8_lossy(&o.stderr).contains("cam1"));
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[[camera]]\nwidth = 0\n").unwrap();
    let o = halo(&[
        "import".as_ref(),
        "--airframe".as_ref(),
        bad.as_os_str(),
        "--frames".as_ref(),
        frames.as_os_str(),
        "--fps".as_ref(),
        "5".as_ref(),
        "--out".as_ref(),
        rec.as_os_str(),
    ]);
    assert_eq!(code(&o), 78);
}
