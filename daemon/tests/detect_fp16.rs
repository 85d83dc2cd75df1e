//! `detector.fp16`: a float16-input model (built by models/convert-centernet) gives the
//! same detections as the float32 one; a mismatch between flag and model is caught at load.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod detect_support;

use detect_support::{airframe, fixtures, iou, root};
use halo::detect::report::load_rgb;
use halo::detect::{Detector, ErrorKind, RgbImage};

#[test]
fn fp16_input_model_matches_fp32() {
    let af = airframe();
    let model = root().join("models/centernet-mbv3-coco-fp16in.onnx");
    if !model.is_file() {
        panic!("missing {}: run models/convert-centernet", model.display());
    }
    let (w, h, data) = load_rgb(&fixtures().join("dog.jpg")).unwrap();
    let img = RgbImage {
        width: w,
        height: h,
        data: &data,
    };
    let mut full = Detector::new(&af.detector).unwrap();
    let mut a = Vec::new();
    full.detect_image(&img, &mut a).unwrap();

    let mut cfg = af.detector.clone();
    cfg.model = model;
    let e = Detector::new(&cfg).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Config);
    assert!(
        e.to_string().contains("Float16") || e.to_string().contains("f16"),
        "{e}"
    );
    cfg.fp16 = true;
    let mut half = Detector::new(&cfg).unwrap();
    assert!(half.model_io().fp16);
    let mut b = Vec::new();
    half.detect_image(&img, &mut b).unwrap();
    assert!(!a.is_empty());
    for d in &a {
        let best = b
            .iter()
            .filter(|x| x.class_id == d.class_id)
            .map(|x| (iou(x.bbox, d.bbox), (x.score - d.score).abs()))
            .fold((0.0f32, 1.0f32), |m, v| if v.0 > m.0 { v } else { m });
        assert!(
            best.0 > 0.9 && best.1 < 0.02,
            "{d:?}: best match {best:?} in {b:?}"
        );
    }
}
