//! Augmentation at batch time and at rendering: the mirror (with its
//! heading), gain, contrast, and what real footage adds (grey crops, a box
//! blur); the motion blur of the synthetic crops.

use hde_shm_types::{CROP_SIZE, CROP_TENSOR_LEN};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Averages each pixel with its neighbours along direction `angle` over
/// `len` pixels (a linear motion-blur kernel), clamping at the border.
pub fn motion_blur(pixels: &mut [u8], angle: f64, len: usize) {
    if len < 2 {
        return;
    }
    let src = pixels.to_vec();
    let (dx, dy) = (angle.cos(), angle.sin());
    let offsets: Vec<(isize, isize)> = (0..len)
        .map(|k| {
            let t = k as f64 - (len - 1) as f64 / 2.0;
            (
                (t * dx + 0.5).floor() as isize,
                (t * dy + 0.5).floor() as isize,
            )
        })
        .collect();
    let n = CROP_SIZE as isize;
    for y in 0..n {
        for x in 0..n {
            let mut acc = [0u32; 3];
            for &(ox, oy) in &offsets {
                let (sx, sy) = ((x + ox).clamp(0, n - 1), (y + oy).clamp(0, n - 1));
                let i = ((sy * n + sx) * 3) as usize;
                for c in 0..3 {
                    acc[c] += src[i + c] as u32;
                }
            }
            let o = ((y * n + x) * 3) as usize;
            for c in 0..3 {
                pixels[o + c] = (acc[c] / len as u32) as u8;
            }
        }
    }
}

/// Photometric and geometric augmentation of one crop at batch time.
#[derive(Debug, Clone, Copy)]
pub struct Augment {
    /// Mirror left-right (θ → π − θ).
    pub flip: bool,
    /// Multiplicative brightness.
    pub gain: f32,
    /// Contrast around mid-grey.
    pub contrast: f32,
    /// Turn the crop grey (luma) first: black-and-white film, night
    /// cameras.
    pub grey: bool,
    /// Box-blur radius in pixels (0: none): defocus, small actors
    /// upscaled.
    pub blur: u8,
}

impl Augment {
    /// No change.
    pub const NONE: Augment = Augment {
        flip: false,
        gain: 1.0,
        contrast: 1.0,
        grey: false,
        blur: 0,
    };

    /// A random augmentation.
    pub fn random(rng: &mut ChaCha8Rng) -> Augment {
        Augment {
            flip: rng.random_bool(0.5),
            gain: rng.random_range(0.7..1.3),
            contrast: rng.random_range(0.75..1.25),
            ..Augment::NONE
        }
    }

    /// [`random`](Self::random) and what real footage adds (`train
    /// --augment-real`): a grey crop one time in four, a 1–2 px box blur
    /// one time in four, and a wider contrast range.
    pub fn random_real(rng: &mut ChaCha8Rng) -> Augment {
        let mut a = Augment::random(rng);
        a.contrast = rng.random_range(0.6..1.4);
        a.grey = rng.random_bool(0.25);
        a.blur = if rng.random_bool(0.25) {
            rng.random_range(1..=2)
        } else {
            0
        };
        a
    }

    /// The label under this augmentation.
    pub fn theta(&self, theta: f32) -> f32 {
        if self.flip {
            std::f32::consts::PI - theta
        } else {
            theta
        }
    }
}

/// Appends the normalised NCHW tensor of `pixels` to `out`.
pub fn push_tensor(out: &mut Vec<f32>, pixels: &[u8], aug: Augment) {
    let base = out.len();
    out.resize(base + CROP_TENSOR_LEN, 0.0);
    let plane = CROP_SIZE * CROP_SIZE;
    let mut owned;
    let mut pixels = pixels;
    if aug.grey || aug.blur > 0 {
        owned = pixels.to_vec();
        if aug.grey {
            for p in owned.chunks_exact_mut(3) {
                let y = 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32;
                p.fill(y.round().clamp(0.0, 255.0) as u8);
            }
        }
        if aug.blur > 0 {
            box_blur(&mut owned, aug.blur as usize);
        }
        pixels = &owned;
    }
    for y in 0..CROP_SIZE {
        for x in 0..CROP_SIZE {
            let sx = if aug.flip { CROP_SIZE - 1 - x } else { x };
            let src = (y * CROP_SIZE + sx) * 3;
            for c in 0..3 {
                let v = pixels[src + c] as f32;
                let v = ((v * aug.gain - 127.5) * aug.contrast + 127.5).clamp(0.0, 255.0);
                out[base + c * plane + y * CROP_SIZE + x] = v / 127.5 - 1.0;
            }
        }
    }
}

/// A separable box blur of radius `r` over a 192² HWC RGB8 crop, clamping
/// at the border.
fn box_blur(pixels: &mut [u8], r: usize) {
    let mut tmp = vec![0u8; pixels.len()];
    blur_axis(pixels, &mut tmp, r, true);
    blur_axis(&tmp, pixels, r, false);
}

/// One pass of [`box_blur`], along x or along y.
fn blur_axis(src: &[u8], dst: &mut [u8], r: usize, along_x: bool) {
    let n = CROP_SIZE as isize;
    let w = (2 * r + 1) as u32;
    for y in 0..n {
        for x in 0..n {
            for c in 0..3 {
                let mut sum = 0u32;
                for k in -(r as isize)..=r as isize {
                    let (xx, yy) = if along_x {
                        ((x + k).clamp(0, n - 1), y)
                    } else {
                        (x, (y + k).clamp(0, n - 1))
                    };
                    sum += u32::from(src[((yy * n + xx) * 3) as usize + c]);
                }
                dst[((y * n + x) * 3) as usize + c] = ((sum + w / 2) / w) as u8;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Dataset, SyntheticSpec, CROP_BYTES};
    use rand::SeedableRng;

    fn tiny() -> Dataset {
        Dataset::synthetic(
            &SyntheticSpec {
                seed: 5,
                sequences: 1,
                frames: 1,
                width: 320,
                height: 240,
                range_m: (5.0, 20.0),
                ..SyntheticSpec::default()
            },
            |_| {},
        )
        .unwrap()
    }

    #[test]
    fn flipping_mirrors_pixels_and_heading() {
        let d = tiny();
        let c = &d.crops[0];
        let (mut a, mut b) = (Vec::new(), Vec::new());
        push_tensor(&mut a, &c.pixels, Augment::NONE);
        push_tensor(
            &mut b,
            &c.pixels,
            Augment {
                flip: true,
                ..Augment::NONE
            },
        );
        assert_eq!(a[10 * CROP_SIZE + 3], b[10 * CROP_SIZE + CROP_SIZE - 4]);
        let f = Augment {
            flip: true,
            ..Augment::NONE
        };
        let t = 0.3f32;
        assert!(
            (f.theta(t).cos() + t.cos()).abs() < 1e-6 && (f.theta(t).sin() - t.sin()).abs() < 1e-6
        );
    }

    #[test]
    fn motion_blur_smears_along_its_direction_only() {
        // A single bright column blurred horizontally spreads sideways but
        // not up or down.
        let mut p = vec![0u8; CROP_BYTES];
        for y in 0..CROP_SIZE {
            let i = (y * CROP_SIZE + 96) * 3;
            p[i..i + 3].copy_from_slice(&[240, 240, 240]);
        }
        motion_blur(&mut p, 0.0, 4);
        let at = |x: usize, y: usize| p[(y * CROP_SIZE + x) * 3];
        assert_eq!(at(96, 50), 60);
        assert_eq!(at(95, 50), 60);
        assert_eq!(at(90, 50), 0);
        assert_eq!(at(96, 0), at(96, 191));
    }

    #[test]
    fn real_footage_augmentation_greys_and_blurs_without_moving_the_crop() {
        // A crop: red left half, blue right half.
        let mut px = vec![0u8; CROP_SIZE * CROP_SIZE * 3];
        for y in 0..CROP_SIZE {
            for x in 0..CROP_SIZE {
                let i = (y * CROP_SIZE + x) * 3;
                px[i..i + 3].copy_from_slice(if x < 96 { &[200, 0, 0] } else { &[0, 0, 200] });
            }
        }
        let plane = CROP_SIZE * CROP_SIZE;
        let at = |t: &[f32], c: usize, x: usize| t[c * plane + 50 * CROP_SIZE + x];
        let mut grey = Vec::new();
        push_tensor(
            &mut grey,
            &px,
            Augment {
                grey: true,
                ..Augment::NONE
            },
        );
        // Luma of (200, 0, 0) is 60: all three channels alike.
        let want = 60.0 / 127.5 - 1.0;
        for c in 0..3 {
            assert!(
                (at(&grey, c, 10) - want).abs() < 1e-6,
                "{}",
                at(&grey, c, 10)
            );
        }
        let mut blur = Vec::new();
        push_tensor(
            &mut blur,
            &px,
            Augment {
                blur: 2,
                ..Augment::NONE
            },
        );
        // Away from the edge nothing changes; across it the red fades over
        // 2 px on each side; the border clamps.
        assert_eq!(at(&blur, 0, 10), 200.0 / 127.5 - 1.0);
        assert_eq!(at(&blur, 0, 0), 200.0 / 127.5 - 1.0);
        let mid = at(&blur, 0, 95);
        assert!((mid - (120.0 / 127.5 - 1.0)).abs() < 1e-6, "{mid}");
        assert_eq!(at(&blur, 0, 98), -1.0);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let augs: Vec<Augment> = (0..4000).map(|_| Augment::random_real(&mut rng)).collect();
        let greys = augs.iter().filter(|a| a.grey).count();
        let blurs = augs.iter().filter(|a| a.blur > 0).count();
        assert!(
            (800..1200).contains(&greys) && (800..1200).contains(&blurs),
            "{greys} {blurs}"
        );
    }
}
