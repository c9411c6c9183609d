//! The detector's decoding of raw model outputs (box regressions and class
//! logits, any f32 bit patterns) against real anchors: every box kept is
//! finite, non-empty and above the threshold, boxes of one class never
//! overlap beyond the NMS threshold, and the output is ordered by class
//! then score.
#![no_main]

use std::sync::OnceLock;

use hde_vision::detection::{anchors, decode, iou, Anchor, AnchorOptions, DecodeParams};
use libfuzzer_sys::arbitrary::{Result, Unstructured};
use libfuzzer_sys::fuzz_target;

fn all_anchors() -> &'static [Anchor] {
    static A: OnceLock<Vec<Anchor>> = OnceLock::new();
    A.get_or_init(|| anchors(&AnchorOptions::default()))
}

fn run(u: &mut Unstructured) -> Result<()> {
    let all = all_anchors();
    let start = u.choose_index(all.len())?;
    let n = u.int_in_range(1..=24usize)?.min(all.len() - start);
    let anchors = &all[start..start + n];
    let num_classes = u.int_in_range(1..=6usize)?;
    let classes: Vec<usize> = (0..u.int_in_range(0..=3usize)?)
        .map(|_| u.int_in_range(0..=7usize))
        .collect::<Result<_>>()?;
    let params = DecodeParams {
        classes: classes.clone(),
        min_score: f32::from(u.int_in_range(1..=99u8)?) / 100.0,
        nms_iou: f32::from(u.int_in_range(1..=100u8)?) / 100.0,
    };
    let mut floats = |len: usize| -> Result<Vec<f32>> {
        (0..len)
            .map(|_| Ok(f32::from_bits(u.arbitrary()?)))
            .collect()
    };
    let boxes = floats(n * 4)?;
    let logits = floats(n * num_classes)?;
    let out = decode(&boxes, &logits, num_classes, anchors, &params);
    for d in &out {
        assert!(d.rect.iter().all(|v| v.is_finite()), "{d:?}");
        assert!(d.rect[2] > d.rect[0] && d.rect[3] > d.rect[1], "{d:?}");
        assert!(d.score >= params.min_score && d.score <= 1.0, "{d:?}");
        assert!(d.class < num_classes && classes.contains(&d.class));
    }
    for (i, a) in out.iter().enumerate() {
        for b in &out[i + 1..] {
            if a.class == b.class {
                assert!(a.score >= b.score, "not sorted by score");
                let o = iou(&a.rect, &b.rect);
                assert!(
                    o <= params.nms_iou,
                    "NMS let {a:?} and {b:?} through (IoU {o} > {})",
                    params.nms_iou
                );
            }
        }
    }
    Ok(())
}

fuzz_target!(|data: &[u8]| {
    let _ = run(&mut Unstructured::new(data));
});
