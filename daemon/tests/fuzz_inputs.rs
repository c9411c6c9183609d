//! Fuzzing of everything the daemon accepts from outside: config text, and
//! the checks applied to data that other processes put in shared memory
//! (frame headers, box sets, camera poses, headings). Property-based with
//! proptest on the stable toolchain: `make test` runs the default 256 cases
//! per target, `make fuzz` runs `FUZZ_CASES` (default 1 000 000) each.
//!
//! Every target asserts more than "no panic": a refusal is a typed error
//! with a message, and whatever is accepted satisfies the invariant the
//! next stage relies on.

// Test code: a panic on what it set up itself is its error report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::mem::MaybeUninit;

use hde_config::Config;
use hde_shm_types::{
    pose_status, CameraPose, Detection, Detections, FrameHeader, Heading, Intrinsics, PixelBox,
    CROP_TENSOR_LEN, MAX_DETECTIONS,
};
use hde_vision::crop::{check_box, crop_into, BoxLimits, FrameView};
use hde_vision::geometry::CameraModel;
use hde_vision::raycast;
use nalgebra::Matrix3;
use proptest::prelude::*;

/// Floats as another process might write them: ordinary values, huge ones,
/// zero, negative zero, NaN and infinities.
fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -2000.0f32..4000.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(f32::NEG_INFINITY),
        1 => Just(0.0f32),
        1 => Just(-0.0f32),
        1 => any::<f32>(),
    ]
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -100.0f64..100.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(0.0f64),
        1 => any::<f64>(),
    ]
}

fn any_box() -> impl Strategy<Value = PixelBox> {
    (any_f32(), any_f32(), any_f32(), any_f32()).prop_map(|(x0, y0, x1, y1)| PixelBox {
        x0,
        y0,
        x1,
        y1,
    })
}

/// Keys of the config, so generated documents reach the validation code
/// instead of stopping at the first unknown key.
const KEYS: &[(&str, &str)] = &[
    ("instance", "prefix"),
    ("source", "uri"),
    ("source", "fps"),
    ("source", "frames"),
    ("synthetic", "actor"),
    ("synthetic", "width"),
    ("synthetic", "range_m"),
    ("synthetic", "noise"),
    ("synthetic", "prerender"),
    ("model", "threads"),
    ("crop", "min_box_px"),
    ("crop", "max_box_frames"),
    ("raycast", "max_range_m"),
    ("raycast", "min_confidence"),
    ("supervisor", "restart_backoff_min_ms"),
    ("supervisor", "start_timeout_ms"),
    ("nosuch", "key"),
    ("source", "nosuch"),
];

fn toml_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        "[a-z/:._-]{0,12}".prop_map(|s| format!("{s:?}")),
        any::<bool>().prop_map(|b| b.to_string()),
        (any::<f64>(), any::<f64>()).prop_map(|(a, b)| format!("[{a:?}, {b:?}]")),
        Just("nan".to_owned()),
        Just("inf".to_owned()),
        Just("{ x = 1 }".to_owned()),
    ]
}

fn toml_doc() -> impl Strategy<Value = String> {
    proptest::collection::vec((0..KEYS.len(), toml_value()), 0..6).prop_map(|entries| {
        let mut by_section: Vec<(&str, Vec<String>)> = Vec::new();
        for (k, v) in entries {
            let (section, key) = KEYS[k];
            let line = format!("{key} = {v}");
            match by_section.iter_mut().find(|(s, _)| *s == section) {
                Some((_, lines)) if !lines.iter().any(|l| l.starts_with(&format!("{key} ="))) => {
                    lines.push(line)
                }
                Some(_) => {}
                None => by_section.push((section, vec![line])),
            }
        }
        by_section
            .iter()
            .map(|(s, lines)| format!("[{s}]\n{}\n", lines.join("\n")))
            .collect()
    })
}

proptest! {
    /// Arbitrary bytes as a config file: parsed or refused with a message
    /// that names the file.
    #[test]
    fn config_text_never_panics(text in "\\PC{0,200}") {
        if let Err(e) = Config::parse(&text, "fuzz.toml") {
            let msg = e.to_string();
            prop_assert!(msg.starts_with("fuzz.toml"), "{msg}");
        }
    }

    /// Structured documents over the real keys: an accepted config passes
    /// its own validation again after a round trip through TOML; a refused
    /// one names the file and a key or a position.
    #[test]
    fn config_documents_are_validated_or_refused_precisely(doc in toml_doc()) {
        match Config::parse(&doc, "fuzz.toml") {
            Ok(cfg) => {
                let again = Config::parse(&cfg.to_toml(), "again.toml");
                prop_assert!(again.is_ok(), "{doc}\n→ {:?}", again.err());
                prop_assert_eq!(again.unwrap(), cfg);
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(msg.starts_with("fuzz.toml") && msg.contains('`'), "{msg}\nfor\n{doc}");
            }
        }
    }

    /// A frame header from another process: validated before any pixel is
    /// read, and the crop of an arbitrary box out of an accepted frame writes
    /// every element of the tensor or refuses the box.
    #[test]
    fn frame_headers_and_boxes_are_checked_before_use(
        width in 0u32..300, height in 0u32..300, extra in 0u32..16, format in 0u32..3,
        len in 0usize..300_000, b in any_box(),
    ) {
        let h = FrameHeader { width, height, stride: width * 3 + extra, format, ..Default::default() };
        let data = vec![7u8; len];
        if h.validate(data.len()).is_ok() {
            let view = FrameView { data: &data, width, height, stride: h.stride as usize };
            let mut out = vec![MaybeUninit::<f32>::uninit(); CROP_TENSOR_LEN];
            match crop_into(&view, &b, &BoxLimits::default(), &mut out) {
                Ok(_) => {
                    prop_assert!(b.is_well_formed());
                    // SAFETY: crop_into returned Ok, so it wrote every element.
                    let t: Vec<f32> = out.iter().map(|v| unsafe { v.assume_init() }).collect();
                    prop_assert!(t.iter().all(|v| v.is_finite() && v.abs() <= 1.0 + 1e-6));
                }
                Err(e) => prop_assert!(!e.to_string().is_empty()),
            }
        }
    }

    /// A box set from an external tracker: whatever `count` and
    /// `actor_index` say, the chosen actor is one of the valid boxes, and a
    /// box that passes `check_box` is finite, non-empty and overlaps the frame.
    #[test]
    fn detections_never_index_out_of_bounds(
        count in any::<u32>(), actor_index in any::<i32>(), boxes in proptest::collection::vec(any_box(), 0..4),
    ) {
        let mut d = Detections { count, actor_index, ..Default::default() };
        for (i, b) in boxes.iter().enumerate() {
            d.boxes[i] = Detection { rect: *b, class: 1, score: 1.0, track_id: i as u64 };
        }
        prop_assert!(d.valid().len() <= MAX_DETECTIONS);
        if let Some(a) = d.actor() {
            prop_assert!(actor_index >= 0 && (actor_index as usize) < d.valid().len());
            if check_box(&a.rect, 640, 480, &BoxLimits::default()).is_ok() {
                let r = a.rect;
                prop_assert!(r.is_well_formed() && r.x1 > 0.0 && r.y1 > 0.0 && r.x0 < 640.0 && r.y0 < 480.0);
            }
        }
    }

    /// A camera pose from a flight controller: accepted only if every
    /// number is finite, the focal lengths positive and the rotation proper;
    /// casting any pixel with an accepted camera never panics, and a hit is
    /// on the ground plane.
    #[test]
    fn camera_poses_are_accepted_only_when_usable(
        rot in proptest::array::uniform9(any_f64()), t in proptest::array::uniform3(any_f64()),
        f in any_f64(), u in any_f64(), v in any_f64(), axis in 0usize..3, angle in -3.2f64..3.2,
        use_rotation in any::<bool>(),
    ) {
        let rotation = if use_rotation {
            // A proper rotation about one axis (so accepted poses happen).
            let (s, c) = angle.sin_cos();
            match axis {
                0 => [1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c],
                1 => [c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c],
                _ => [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0],
            }
        } else {
            rot
        };
        let pose = CameraPose {
            intrinsics: Intrinsics { fx: f, fy: f.abs(), cx: 320.0, cy: 240.0, distortion: [0.0; 5], width: 640, height: 480 },
            rotation,
            translation: t,
            ..Default::default()
        };
        match CameraModel::from_pose(&pose) {
            Ok(cam) => {
                prop_assert!((1.0..=1e6).contains(&f) && t.iter().all(|x| x.is_finite()));
                let m = Matrix3::from_row_slice(&rotation);
                prop_assert!((m * m.transpose() - Matrix3::identity()).norm() < 1e-5);
                if let Ok(p) = cam.cast(u, v, 0.0, 1e6) {
                    prop_assert!(p.z.abs() < 1e-6 && p.x.is_finite() && p.y.is_finite());
                }
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    /// A heading from the infer stage with arbitrary numbers: the pose is
    /// either valid with finite numbers or flagged with NaN numbers; never a
    /// wrong number with the VALID bit.
    #[test]
    fn headings_give_valid_poses_or_flagged_ones(b in any_box(), theta in any_f32(), conf in any_f32()) {
        let (s, c) = 45f64.to_radians().sin_cos();
        let pose = CameraPose {
            intrinsics: Intrinsics { fx: 554.0, fy: 554.0, cx: 319.5, cy: 239.5, distortion: [0.0; 5], width: 640, height: 480 },
            rotation: [0.0, -s, c, -1.0, 0.0, 0.0, 0.0, -c, -s],
            translation: [0.0, 0.0, 10.0],
            ..Default::default()
        };
        let cam = CameraModel::from_pose(&pose).unwrap();
        let h = Heading { source_box: b, theta_image: theta, confidence: conf, class: 1, ..Default::default() };
        let p = raycast::solve(&h, &cam, &hde_config::Raycast::default().params(), 0);
        if p.status & pose_status::VALID != 0 {
            prop_assert!(b.is_well_formed() && theta.is_finite());
            prop_assert!(p.x.is_finite() && p.y.is_finite() && p.theta_world.is_finite() && p.range_m.is_finite());
        } else {
            prop_assert!(p.x.is_nan() && p.y.is_nan() && p.theta_world.is_nan());
        }
    }
}
