//! Rust (ort) and onnxruntime-python give the same model output on the same input.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod detect_support;

use detect_support::{airframe, fixtures, python, root};
use halo::detect::report::load_rgb;
use halo::detect::{Detector, RgbImage};
use std::process::Command;

#[test]
fn rust_output_equals_onnxruntime_python() {
    let af = airframe();
    let py = python();
    let mut det = Detector::new(&af.detector).unwrap();
    // The input buffer holds the last tile run (batch 1 for this model).
    let (w, h, data) = load_rgb(&fixtures().join("person.jpg")).unwrap();
    let mut out = Vec::new();
    det.detect_image(
        &RgbImage {
            width: w,
            height: h,
            data: &data,
        },
        &mut out,
    )
    .unwrap();
    let tiles = det.tile_count();
    let d = &af.detector;
    let batch = 1usize;
    let input = det.last_input().to_vec();
    assert_eq!(input.len(), (d.input_width * d.input_height * 3) as usize);
    let input = &input[..];
    let (shape, rust_out) = det.run_raw(input, batch).unwrap();

    let dir = tempfile::tempdir().unwrap();
    let (inp, outp) = (dir.path().join("in.f32"), dir.path().join("out.f32"));
    std::fs::write(
        &inp,
        input
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>(),
    )
    .unwrap();
    let shape_arg = format!("1,{},{},3", d.input_height, d.input_width);
    let status = Command::new(&py)
        .arg(root().join("models/ort_reference.py"))
        .args([
            d.model.as_os_str(),
            inp.as_os_str(),
            shape_arg.as_ref(),
            outp.as_os_str(),
        ])
        .args(["--threads", &d.threads.to_string()])
        .status()
        .unwrap();
    assert!(status.success(), "python reference failed");
    let bytes = std::fs::read(&outp).unwrap();
    let py_out: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    assert_eq!(shape, vec![1, 100, 6]);
    assert_eq!(py_out.len(), rust_out.len());
    let max_diff = rust_out
        .iter()
        .zip(&py_out)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    eprintln!("tiles {tiles}, max |rust - python| = {max_diff:e}");
    assert!(max_diff <= 1e-4, "max difference {max_diff}");
    assert!(
        rust_out.iter().any(|v| *v > 0.3),
        "output should hold real detections"
    );
}
