//! Benchmark (ignored by default; run in release):
//! `cargo test --release -p halo --test detect_bench -- --ignored --nocapture`
//! Per-frame pre / infer / post on a 2048x512 panorama, beside onnxruntime-python on
//! the same model, tile input and thread count.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod detect_support;

use detect_support::{airframe, fixtures, python, root};
use halo::detect::{Detector, PanoramaGeometry, RgbImage, Timing};
use std::process::Command;
use std::time::Duration;

const FRAMES: u32 = 20;

#[test]
#[ignore = "benchmark: run explicitly in release"]
fn panorama_detector_timing_vs_python() {
    let af = airframe();
    let py = python();
    let geom = PanoramaGeometry::from_config(&af.panorama);
    let src = image::open(fixtures().join("horses.jpg"))
        .unwrap()
        .into_rgb8();
    let src = image::imageops::resize(
        &src,
        773,
        geom.height,
        image::imageops::FilterType::Triangle,
    );
    let mut pano =
        image::RgbImage::from_pixel(geom.width, geom.height, image::Rgb([120, 120, 120]));
    image::imageops::replace(&mut pano, &src, 0, 0);
    image::imageops::replace(&mut pano, &src, 1100, 0);
    let data = pano.into_raw();
    let img = RgbImage {
        width: geom.width,
        height: geom.height,
        data: &data,
    };
    let mut det = Detector::new(&af.detector).unwrap();
    let mut out = heapless::Vec::new();
    det.detect_panorama(&img, None, &geom, &[], &mut out)
        .unwrap(); // warm-up, builds plan
    let mut total = Timing::default();
    let mut min_infer = Duration::MAX;
    for _ in 0..FRAMES {
        let t = det
            .detect_panorama(&img, None, &geom, &[], &mut out)
            .unwrap();
        min_infer = min_infer.min(t.infer);
        total.pre += t.pre;
        total.infer += t.infer;
        total.post += t.post;
    }
    let ms = |d: Duration| d.as_secs_f64() * 1e3 / f64::from(FRAMES);
    let tiles = det.tile_count();

    let dir = tempfile::tempdir().unwrap();
    let (inp, outp) = (dir.path().join("in.f32"), dir.path().join("out.f32"));
    let input: Vec<u8> = det
        .last_input()
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    std::fs::write(&inp, input).unwrap();
    let d = &af.detector;
    let shape = format!("1,{},{},3", d.input_height, d.input_width);
    let runs = (FRAMES as usize * tiles).to_string();
    let res = Command::new(&py)
        .arg(root().join("models/ort_reference.py"))
        .args([
            d.model.as_os_str(),
            inp.as_os_str(),
            shape.as_ref(),
            outp.as_os_str(),
        ])
        .args(["--threads", &d.threads.to_string(), "--bench", &runs])
        .output()
        .unwrap();
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let pyres: serde_json::Value = serde_json::from_slice(&res.stdout).unwrap();
    // Per-run times of the bare ort call on the same tile, after Python's runs, so the
    // two sets of runs see similar machine load; min and median resist that load.
    let tile: Vec<f32> = det.last_input().to_vec();
    let mut runs_ms: Vec<f64> = (0..FRAMES as usize * tiles)
        .map(|_| {
            let t0 = std::time::Instant::now();
            det.run_raw(&tile, 1).unwrap();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    runs_ms.sort_by(f64::total_cmp);
    let py_tile = pyres["infer_ms"]["mean"].as_f64().unwrap();
    let rust_tile = ms(total.infer) / tiles as f64;
    // Minimum frame: least disturbed by other load on the machine.
    let rust_tile_min = min_infer.as_secs_f64() * 1e3 / tiles as f64;
    let py_tile_min = pyres["infer_ms"]["min"].as_f64().unwrap();
    println!(
        "{}",
        serde_json::json!({
            "frames": FRAMES, "tiles_per_frame": tiles, "threads": d.threads,
            "rust_ms_per_frame": {"pre": ms(total.pre), "infer": ms(total.infer), "post": ms(total.post)},
            "rust_infer_ms_per_tile": rust_tile,
            "python_infer_ms_per_tile": py_tile,
            "rust_infer_ms_per_tile_best_frame": rust_tile_min,
            "rust_run_ms": {"min": runs_ms[0], "p50": runs_ms[runs_ms.len() / 2]},
            "python_run_ms": {"min": py_tile_min, "p50": pyres["infer_ms"]["p50"]},
            "python_infer_ms_best_run": py_tile_min,
            "python_onnxruntime": pyres["onnxruntime"],
            "pre_post_over_infer": (ms(total.pre) + ms(total.post)) / ms(total.infer),
            "infer_rust_over_python": rust_tile / py_tile,
            "detections": out.len(),
        })
    );
}
