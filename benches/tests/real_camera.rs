//! The real-camera path on frames 0–149 of the test video, in one process:
//! numbers and invariants, never speed. With the boxes predicted first the
//! detector sees the same frames and finds the same persons as when the
//! boxes wait for it, and the filmed actor changes no more often; the int8
//! detector agrees with the float one box for box on nearly every person.
//! Needs `make setup` (ONNX Runtime, both detectors, the video).

// Test code: a panic on what it set up itself is its error report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use hde_benches::realcam::{self, quality};
use hde_config::{Config, DetectPrecision};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn predicted_boxes_find_the_same_persons_and_the_int8_detector_agrees() {
    let root = root();
    std::env::set_current_dir(&root).unwrap();
    let ort = hde_model::paths::ort_library(None, "").expect("run `make setup`");
    let video = root.join(".deps/media/vtest.avi");
    assert!(
        video.is_file(),
        "{} missing: run `make setup`",
        video.display()
    );
    // Frames 0-149 only: 350-794 are reserved for evaluating the heading model.
    let frames = realcam::decode(&video, 150).unwrap();
    assert_eq!(
        (frames.data.len(), frames.width, frames.height),
        (150, 768, 576)
    );
    let base = Config::load(&root.join("deploy/vtest.toml")).unwrap();
    let with = |precision, predict_first| {
        let mut c = base.clone();
        (c.detect.precision, c.detect.predict_first) = (precision, predict_first);
        c
    };
    let run = |c: &Config| realcam::in_process("t", &frames, c, &ort, None, 0).unwrap();
    let wait = run(&with(DetectPrecision::Fp32, false));
    let first = run(&with(DetectPrecision::Fp32, true));
    let int8 = run(&with(DetectPrecision::Int8, false));

    let q = quality(&first.found, &wait.found);
    assert_eq!(q.persons_detected, q.reference_detected, "{q:?}");
    assert_eq!(q.detected_matched, q.reference_detected, "{q:?}");
    assert!(q.reference_detected > 500, "{q:?}");
    assert!(q.actor_switches <= q.reference_switches, "{q:?}");
    // A frame whose actor's track just ended waits for the next detection.
    assert!(q.poses + 3 >= q.reference_poses, "{q:?}");
    // Predicted boxes lag a walker by at most a frame's motion.
    assert!(q.tracked_matched * 10 >= q.reference_tracked * 9, "{q:?}");

    let q = quality(&int8.found, &wait.found);
    assert!(
        q.detected_matched * 100 >= q.reference_detected * 95,
        "{q:?}"
    );
    assert!(
        q.persons_detected * 100 >= q.reference_detected * 98,
        "{q:?}"
    );
    assert_eq!(int8.detected_frames, 150);
}
