//! What other processes put in shared memory about frames: a frame header
//! with its pixel slice, and a box set from an external tracker. The header
//! is validated before any pixel is read; the crop of any box out of an
//! accepted frame writes every element of the tensor (finite, in [-1, 1])
//! or refuses the box; the chosen actor is always one of the valid boxes.
#![no_main]

use std::mem::MaybeUninit;

use hde_shm_types::{
    Detection, Detections, FrameHeader, PixelBox, CROP_TENSOR_LEN, MAX_DETECTIONS,
};
use hde_vision::crop::{check_box, crop_into, BoxLimits, FrameView};
use libfuzzer_sys::arbitrary::{Result, Unstructured};
use libfuzzer_sys::fuzz_target;

fn any_box(u: &mut Unstructured) -> Result<PixelBox> {
    let mut f = || -> Result<f32> {
        Ok(if u.arbitrary::<bool>()? {
            f32::from_bits(u.arbitrary()?)
        } else {
            f32::from(u.arbitrary::<i16>()?) / 8.0
        })
    };
    Ok(PixelBox {
        x0: f()?,
        y0: f()?,
        x1: f()?,
        y1: f()?,
    })
}

fn run(u: &mut Unstructured) -> Result<()> {
    let h = FrameHeader {
        width: u.int_in_range(0..=400u32)?,
        height: u.int_in_range(0..=300u32)?,
        stride: u.arbitrary::<u16>()?.into(),
        format: u.int_in_range(0..=2u32)?,
        ..Default::default()
    };
    let len = u.int_in_range(0..=400_000usize)?;
    let data = vec![200u8; len];
    let b = any_box(u)?;
    let limits = BoxLimits::default();
    if h.validate(data.len()).is_ok() {
        let view = FrameView {
            data: &data,
            width: h.width,
            height: h.height,
            stride: h.stride as usize,
        };
        let mut out = vec![MaybeUninit::<f32>::uninit(); CROP_TENSOR_LEN];
        if crop_into(&view, &b, &limits, &mut out).is_ok() {
            assert!(b.is_well_formed());
            // SAFETY: crop_into returned Ok, so it wrote every element.
            assert!(out.iter().all(|v| {
                let v = unsafe { v.assume_init() };
                v.is_finite() && v.abs() <= 1.0 + 1e-6
            }));
        }
    }
    let mut d = Detections {
        count: u.arbitrary()?,
        actor_index: u.arbitrary()?,
        actor_track_id: u.int_in_range(0..=4u64)?,
        ..Default::default()
    };
    for i in 0..u.int_in_range(0..=MAX_DETECTIONS)? {
        d.boxes[i] = Detection {
            rect: any_box(u)?,
            class: u.arbitrary()?,
            score: 1.0,
            track_id: i as u64,
        };
    }
    assert!(d.valid().len() <= MAX_DETECTIONS);
    if let Ok(Some(a)) = d.chosen() {
        let i = usize::try_from(d.actor_index).expect("a chosen actor has a non-negative index");
        assert!(i < d.valid().len());
        assert!(d.actor_track_id == 0 || a.track_id == d.actor_track_id);
        if check_box(&a.rect, 640, 480, &limits).is_ok() {
            let r = a.rect;
            assert!(r.is_well_formed() && r.x1 > 0.0 && r.y1 > 0.0 && r.x0 < 640.0 && r.y0 < 480.0);
        }
    }
    Ok(())
}

fuzz_target!(|data: &[u8]| {
    let _ = run(&mut Unstructured::new(data));
});
