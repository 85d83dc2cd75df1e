//! Real photos (Debian darknet package) through `detect_image` against hand-labelled boxes.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod detect_support;

use detect_support::{airframe, fixtures, iou, references};
use halo::detect::{detect_image, DetectReport, ErrorKind};

fn matches(report: &DetectReport, classes: &[String], bbox: [f32; 4]) -> Option<f32> {
    report
        .detections
        .iter()
        .filter(|d| classes.contains(&d.class))
        .map(|d| iou(d.bbox, bbox))
        .fold(None, |best: Option<f32>, v| {
            Some(best.map_or(v, |b| b.max(v)))
        })
}

#[test]
fn photos_match_hand_labelled_boxes() {
    let af = airframe();
    let mut failures = Vec::new();
    for r in references() {
        let report = detect_image(&af, &fixtures().join(&r.image)).unwrap();
        eprintln!("{}: {:?}", r.image, report.detections);
        for o in &r.objects {
            let best = matches(&report, &o.classes, o.bbox).unwrap_or(0.0);
            eprintln!(
                "  {:?} {:?}: best IoU {best:.2} (required: {})",
                o.classes, o.bbox, o.required
            );
            if o.required && best < 0.5 {
                failures.push(format!(
                    "{}: {:?} at {:?} (best IoU {best:.2})",
                    r.image, o.classes, o.bbox
                ));
            }
        }
    }
    assert!(failures.is_empty(), "not found: {failures:#?}");
}

#[test]
fn report_serialises_as_contract_json() {
    let af = airframe();
    let report = detect_image(&af, &fixtures().join("dog.jpg")).unwrap();
    let v = serde_json::to_value(&report).unwrap();
    let dets = v["detections"].as_array().unwrap();
    assert!(!dets.is_empty());
    for d in dets {
        let keys: Vec<&str> = d.as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(keys.len(), 4, "{keys:?}");
        assert!(d["class"].is_string() && d["class_id"].is_u64() && d["score"].is_f64());
        assert_eq!(d["box"].as_array().unwrap().len(), 4);
    }
    for k in ["pre", "infer", "post"] {
        assert!(v["timing_ms"][k].as_f64().unwrap() >= 0.0);
    }
    assert!(v["timing_ms"]["infer"].as_f64().unwrap() > 0.0);
}

#[test]
fn corrupt_image_is_bad_input() {
    let af = airframe();
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.jpg");
    let mut bytes = std::fs::read(fixtures().join("dog.jpg")).unwrap();
    bytes.truncate(200);
    std::fs::write(&bad, &bytes).unwrap();
    let err = detect_image(&af, &bad).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::BadInput, "{err}");
    assert_eq!(err.kind().exit_code(), 65);
    let missing = detect_image(&af, &dir.path().join("absent.png")).unwrap_err();
    assert_eq!(missing.kind(), ErrorKind::BadInput, "{missing}");
}

#[test]
fn wide_image_is_tiled_and_boxes_map_back() {
    // dog.jpg twice side by side (1536x576): wider than one 512x512 tile at this scale.
    let af = airframe();
    let one = image::open(fixtures().join("dog.jpg")).unwrap().into_rgb8();
    let (w, h) = one.dimensions();
    let mut wide = image::RgbImage::new(w * 2, h);
    image::imageops::replace(&mut wide, &one, 0, 0);
    image::imageops::replace(&mut wide, &one, i64::from(w), 0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wide.png");
    wide.save(&path).unwrap();
    let report = detect_image(&af, &path).unwrap();
    eprintln!("{:?}", report.detections);
    let dog = ["dog".to_string()];
    let car = ["car".to_string(), "truck".to_string()];
    // Objects lying wholly inside one tile: the left dog and the right copy's car.
    assert!(matches(&report, &dog, [133.0, 220.0, 310.0, 540.0]).unwrap_or(0.0) >= 0.5);
    let off = w as f32;
    assert!(matches(&report, &car, [466.0 + off, 75.0, 690.0 + off, 170.0]).unwrap_or(0.0) >= 0.5);
}

#[test]
fn gpu_providers_fall_back_to_cpu_on_a_cpu_build() {
    // The pip onnxruntime build has only the CPU provider: tensorrt and cuda are skipped.
    let mut af = airframe();
    use halo_config::ExecutionProvider as Ep;
    af.detector.execution_providers = vec![Ep::TensorRt, Ep::Cuda, Ep::Cpu];
    af.detector.threads = 2;
    let report = detect_image(&af, &fixtures().join("dog.jpg")).unwrap();
    let dog = ["dog".to_string()];
    assert!(matches(&report, &dog, [133.0, 220.0, 310.0, 540.0]).unwrap_or(0.0) >= 0.5);
}
