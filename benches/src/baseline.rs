//! The crop kernel's baseline, built from the `image` crate the way one
//! would without a custom kernel: crop the box out of the frame, paste it
//! centred on a mid-grey square, resize that to 192×192 (bilinear,
//! `FilterType::Triangle`) and convert to normalised `f32` NCHW. Same
//! geometry as `hde_daemon::crop` up to whole-pixel rounding of the box.

use hde_shm_types::{PixelBox, CROP_SIZE, CROP_TENSOR_LEN};
use image::imageops::{self, FilterType};
use image::{Rgb, RgbImage};

/// Crops `b` out of `frame` into `out` (`3 × 192 × 192`, normalised to
/// `(v − 127.5) / 127.5`). `None` if the box misses the frame.
pub fn image_crate_crop(frame: &RgbImage, b: &PixelBox, out: &mut [f32]) -> Option<()> {
    if out.len() != CROP_TENSOR_LEN {
        return None;
    }
    let (w, h) = frame.dimensions();
    let side = b.width().max(b.height()).round().max(1.0) as u32;
    let x0 = b.x0.round().max(0.0) as u32;
    let y0 = b.y0.round().max(0.0) as u32;
    let x1 = (b.x1.round() as u32).min(w);
    let y1 = (b.y1.round() as u32).min(h);
    if x1 <= x0 || y1 <= y0 {
        return None;
    }
    let cut = imageops::crop_imm(frame, x0, y0, x1 - x0, y1 - y0).to_image();
    let mut square = RgbImage::from_pixel(side, side, Rgb([128, 128, 128]));
    let cx = 0.5 * (b.x0 + b.x1);
    let cy = 0.5 * (b.y0 + b.y1);
    let ox = (x0 as f32 - (cx - side as f32 / 2.0)).round() as i64;
    let oy = (y0 as f32 - (cy - side as f32 / 2.0)).round() as i64;
    imageops::overlay(&mut square, &cut, ox, oy);
    let small = imageops::resize(
        &square,
        CROP_SIZE as u32,
        CROP_SIZE as u32,
        FilterType::Triangle,
    );
    let plane = CROP_SIZE * CROP_SIZE;
    for (i, p) in small.pixels().enumerate() {
        for c in 0..3 {
            out[c * plane + i] = (f32::from(p.0[c]) - 127.5) / 127.5;
        }
    }
    Some(())
}

#[cfg(test)]
mod tests {
    use std::mem::MaybeUninit;

    use hde_vision::crop::{crop_into, BoxLimits, FrameView};

    use super::*;

    /// On a smooth frame (where the baseline's area filter and the kernel's
    /// point sampling agree) both produce the same crop: the baseline is the
    /// same job, so the benchmark compares like with like.
    #[test]
    fn baseline_agrees_with_the_kernel_on_a_smooth_frame() {
        let (w, h) = (640u32, 480u32);
        let frame = RgbImage::from_fn(w, h, |x, y| {
            Rgb([
                (x * 255 / w) as u8,
                (y * 255 / h) as u8,
                ((x + y) * 127 / (w + h)) as u8,
            ])
        });
        let b = PixelBox {
            x0: 200.0,
            y0: 100.0,
            x1: 300.0,
            y1: 380.0,
        };
        let mut ours = vec![MaybeUninit::<f32>::uninit(); CROP_TENSOR_LEN];
        let view = FrameView {
            data: frame.as_raw(),
            width: w,
            height: h,
            stride: w as usize * 3,
        };
        crop_into(&view, &b, &BoxLimits::default(), &mut ours).unwrap();
        // SAFETY: crop_into wrote every element.
        let ours: Vec<f32> = ours.iter().map(|v| unsafe { v.assume_init() }).collect();
        let mut theirs = vec![0f32; CROP_TENSOR_LEN];
        image_crate_crop(&frame, &b, &mut theirs).unwrap();
        let mean_abs: f32 = ours
            .iter()
            .zip(&theirs)
            .map(|(a, b)| (a - b).abs())
            .sum::<f32>()
            / CROP_TENSOR_LEN as f32;
        // Box edges land on different pixels after rounding; the interior
        // agrees to a grey level or two.
        assert!(mean_abs < 0.03, "mean |Δ| = {mean_abs}");
    }
}
