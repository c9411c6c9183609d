//! hde's detector (resize, ONNX Runtime, anchors, box coder, NMS) against an
//! independent NumPy reference decoder (`tools/detector_reference.py`) on a
//! committed frame of the test video. The model and the runtime come from
//! `make setup`; without them this test fails and says so.

// Test code: a panic on what it set up itself is its error report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use hde_model::detector::Detector;
use hde_vision::detection::DecodeParams;
use serde_json::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn need(path: PathBuf) -> PathBuf {
    assert!(
        path.is_file(),
        "{} is missing: run `make setup` (it fetches the detector and ONNX Runtime)",
        path.display()
    );
    path
}

fn iou(a: [f64; 4], b: [f64; 4]) -> f64 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let i = w * h;
    i / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - i)
}

fn check(reference: &str) {
    let dir = root().join("tests/fixtures/detector");
    let text = std::fs::read_to_string(dir.join(reference)).unwrap();
    let r: Value = serde_json::from_str(&text).unwrap();
    let p = &r["params"];
    let params = DecodeParams {
        classes: p["classes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap() as usize)
            .collect(),
        min_score: p["min_score"].as_f64().unwrap() as f32,
        nms_iou: p["nms_iou"].as_f64().unwrap() as f32,
    };
    let lib = need(root().join(".deps/onnxruntime/libonnxruntime.so.1.31.1"));
    let model = need(root().join(".deps/models/ssd-mobilenetv2-oidv4.onnx"));
    let mut det = Detector::load(&lib, &model, 1, params).unwrap();
    let img = image::open(dir.join(r["frame"].as_str().unwrap()))
        .unwrap()
        .into_rgb8();
    let (w, h) = img.dimensions();
    let got = det.detect(img.as_raw(), w, h, 3 * w as usize).unwrap();
    let want = r["detections"].as_array().unwrap();
    assert_eq!(
        got.len(),
        want.len(),
        "{reference}: hde found {} boxes, the reference {}",
        got.len(),
        want.len()
    );
    for d in want {
        let class = d["class_index"].as_u64().unwrap() as usize;
        let score = d["score"].as_f64().unwrap();
        let b: Vec<f64> = d["box_px"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let want_box = [b[0], b[1], b[2], b[3]];
        let (best, overlap) = got
            .iter()
            .filter(|(raw, _)| raw.class == class)
            .map(|(raw, _)| {
                let px = [
                    f64::from(raw.rect[0]) * f64::from(w),
                    f64::from(raw.rect[1]) * f64::from(h),
                    f64::from(raw.rect[2]) * f64::from(w),
                    f64::from(raw.rect[3]) * f64::from(h),
                ];
                (raw, iou(px, want_box))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or_else(|| panic!("{reference}: no class {class} box for {d}"));
        assert!(
            overlap > 0.98,
            "{reference}: best IoU {overlap:.4} for reference box {want_box:?}"
        );
        assert!(
            (f64::from(best.score) - score).abs() < 2e-3,
            "{reference}: score {} vs reference {score}",
            best.score
        );
    }
}

#[test]
fn matches_the_reference_at_mediapipes_threshold() {
    check("vtest-frame200.reference.json");
}

#[test]
fn matches_the_reference_at_a_low_threshold_with_cars_and_overlaps() {
    check("vtest-frame200.min-score-0.325.reference.json");
}
