//! Per-frame kernels of the hot path: the crop kernel on 720p and 1080p
//! frames for three box sizes against the `image`-crate baseline
//! (`hde_benches::baseline`), the detector's input (a 768×576 frame, the
//! test video's, resized and normalised to 300×300), and one foot-point
//! ray-cast with the heading conversion. `cargo bench -p hde-benches --bench kernels`.

// A benchmark panics on what it set up itself; criterion's macros define
// undocumented entry points.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::mem::MaybeUninit;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use hde_benches::baseline::image_crate_crop;
use hde_scene::look_at;
use hde_shm_types::{PixelBox, CROP_TENSOR_LEN};
use hde_vision::crop::{crop_into, BoxLimits, FrameView};
use hde_vision::detection::{Resize, INPUT_SIZE};
use hde_vision::geometry::{theta_world, CameraModel};
use nalgebra::{Point3, Vector3};

fn crop(c: &mut Criterion) {
    let mut g = c.benchmark_group("crop");
    for (w, h) in [(1280u32, 720u32), (1920, 1080)] {
        let frame: Vec<u8> = (0..(w * h * 3) as usize)
            .map(|i| (i * 31 % 251) as u8)
            .collect();
        let view = FrameView {
            data: &frame,
            width: w,
            height: h,
            stride: w as usize * 3,
        };
        let image = image::RgbImage::from_raw(w, h, frame.clone()).expect("w × h × 3 bytes");
        let mut out = vec![MaybeUninit::<f32>::uninit(); CROP_TENSOR_LEN];
        let mut base = vec![0f32; CROP_TENSOR_LEN];
        for (label, side) in [
            ("small", 40.0f32),
            ("medium", 200.0),
            ("large", h as f32 * 0.9),
        ] {
            let cx = w as f32 / 2.0;
            let cy = h as f32 / 2.0;
            let b = PixelBox {
                x0: cx - side * 0.25,
                y0: cy - side / 2.0,
                x1: cx + side * 0.25,
                y1: cy + side / 2.0,
            };
            g.bench_function(BenchmarkId::new(format!("{h}p/hde"), label), |bench| {
                bench.iter(|| crop_into(&view, &b, &BoxLimits::default(), &mut out).unwrap())
            });
            g.bench_function(BenchmarkId::new(format!("{h}p/image"), label), |bench| {
                bench.iter(|| image_crate_crop(&image, &b, &mut base).unwrap())
            });
        }
    }
    g.finish();
}

fn detector_input(c: &mut Criterion) {
    let mut g = c.benchmark_group("detector_input");
    let (w, h) = (768usize, 576usize);
    let frame: Vec<u8> = (0..w * h * 3).map(|i| (i * 31 % 251) as u8).collect();
    let n = INPUT_SIZE;
    let mut out = vec![0f32; 3 * n * n];
    let resize = Resize::new(w, h, n);
    g.bench_function("576p/nchw", |b| {
        b.iter(|| resize.run(&frame, 3 * w, true, &mut out))
    });
    g.finish();
}

fn raycast(c: &mut Criterion) {
    let eye = Point3::new(-20.0, 5.0, 15.0);
    let cam = CameraModel {
        k: [800.0, 800.0, 639.5, 359.5],
        dist: [-0.05, 0.01, 0.0, 0.0, 0.0],
        rotation: look_at(&eye, &Point3::origin(), 0.0),
        centre: Vector3::new(eye.x, eye.y, eye.z),
    };
    c.bench_function("raycast/foot+heading", |b| {
        b.iter(|| {
            let p = cam.cast(700.0, 420.0, 0.0, 300.0).unwrap();
            let t = theta_world(&cam, (700.0, 420.0), 0.7, 0.0, 300.0).unwrap();
            (p, t)
        })
    });
}

criterion_group!(benches, crop, detector_input, raycast);
criterion_main!(benches);
