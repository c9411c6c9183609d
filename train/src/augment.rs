//! Augmentation at batch time and at rendering: the mirror (with its
//! heading), gain, contrast, what real footage adds (grey crops, a box
//! blur), the detector's box jitter (shift, zoom, an occluding patch); the
//! motion blur of the synthetic crops.

use hde_shm_types::{PixelBox, CROP_SIZE, CROP_TENSOR_LEN};
use hde_vision::crop::{crop_to_vec, tensor_to_rgb8, BoxLimits, FrameView};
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
    /// Scale about the crop's centre (> 1 enlarges the actor): a detector
    /// box drawn tighter or looser than the one the crop was made from.
    pub zoom: f32,
    /// Shift of the content in crop pixels (x right, y down): a box off
    /// centre.
    pub shift: (f32, f32),
    /// A mid-grey rectangle `[x, y, width, height]` in crop pixels painted
    /// over the result (width 0: none): an occluder, so no single part of
    /// the actor decides the heading.
    pub erase: [u8; 4],
}

impl Augment {
    /// No change.
    pub const NONE: Augment = Augment {
        flip: false,
        gain: 1.0,
        contrast: 1.0,
        grey: false,
        blur: 0,
        zoom: 1.0,
        shift: (0.0, 0.0),
        erase: [0; 4],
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

    /// Adds the detector's box jitter to `self` (`train --augment-box`):
    /// a zoom of 0.85–1.15, a shift of up to 8 % of the crop each way, and
    /// one time in three a grey patch 20–40 % of the crop on each side.
    /// None of them turns the crop, so the label stays.
    pub fn with_box_jitter(mut self, rng: &mut ChaCha8Rng) -> Augment {
        let n = CROP_SIZE as f32;
        self.zoom = rng.random_range(0.85..1.15);
        self.shift = (
            rng.random_range(-0.08..0.08) * n,
            rng.random_range(-0.08..0.08) * n,
        );
        if rng.random_bool(1.0 / 3.0) {
            let side = |rng: &mut ChaCha8Rng| rng.random_range(0.2..0.4) * n;
            let (w, h) = (side(rng), side(rng));
            let x = rng.random_range(0.0..n - w);
            let y = rng.random_range(0.0..n - h);
            self.erase = [x as u8, y as u8, w as u8, h as u8];
        }
        self
    }

    /// Whether the crop's geometry changes (zoom or shift): then it is
    /// resampled.
    fn moves(&self) -> bool {
        self.zoom != 1.0 || self.shift != (0.0, 0.0)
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
    if aug.grey || aug.blur > 0 || aug.moves() || aug.erase[2] > 0 {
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
        if aug.moves() {
            owned = jitter(&owned, aug.zoom, aug.shift);
        }
        let [ex, ey, ew, eh] = aug.erase.map(usize::from);
        let ew = ew.min(CROP_SIZE.saturating_sub(ex));
        for y in ey..(ey + eh).min(CROP_SIZE) {
            let row = (y * CROP_SIZE + ex) * 3;
            owned[row..row + ew * 3].fill(MID_GREY);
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

/// The contract's padding grey as a stored crop holds it
/// (`hde_vision::crop::tensor_to_rgb8` of 0).
const MID_GREY: u8 = 128;

/// A 192² HWC RGB8 crop cut again by the crop kernel itself
/// (`hde_vision::crop`): a square of side 192 / `zoom` centred on the
/// crop's centre moved against `shift`, so the content is scaled by `zoom`
/// about the centre and moved by `shift`; beyond the crop it is the
/// contract's grey, as infer's padding is.
fn jitter(pixels: &[u8], zoom: f32, shift: (f32, f32)) -> Vec<u8> {
    let n = CROP_SIZE as f32;
    let frame = FrameView {
        data: pixels,
        width: CROP_SIZE as u32,
        height: CROP_SIZE as u32,
        stride: CROP_SIZE * 3,
    };
    let side = n / zoom;
    let (cx, cy) = (0.5 * n - shift.0 / zoom, 0.5 * n - shift.1 / zoom);
    let square = PixelBox {
        x0: cx - 0.5 * side,
        y0: cy - 0.5 * side,
        x1: cx + 0.5 * side,
        y1: cy + 0.5 * side,
    };
    let mut out = Vec::new();
    match crop_to_vec(&frame, &square, &BoxLimits::default()) {
        Ok((t, _)) => tensor_to_rgb8(&t, &mut out),
        // Only a square wholly off the crop (a shift beyond its size, which
        // `with_box_jitter` never draws): nothing of the crop is left.
        Err(_) => out.resize(pixels.len(), MID_GREY),
    }
    out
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
    fn box_jitter_moves_and_scales_the_crop_pads_grey_and_keeps_the_label() {
        // A black crop with one white 2×2 block.
        let mut px = vec![0u8; CROP_SIZE * CROP_SIZE * 3];
        for (x, y) in [(100, 60), (101, 60), (100, 61), (101, 61)] {
            let i = (y * CROP_SIZE + x) * 3;
            px[i..i + 3].fill(255);
        }
        let plane = CROP_SIZE * CROP_SIZE;
        let at = |t: &[f32], x: usize, y: usize| t[plane + y * CROP_SIZE + x];
        // Grey is the padding as stored crops hold it (128, as infer's 0
        // quantised by `tensor_to_rgb8`).
        let (white, black, grey) = (1.0, -1.0, f32::from(MID_GREY) / 127.5 - 1.0);
        // A whole-pixel shift moves it exactly; what comes in from beyond
        // the edge is the contract's mid-grey.
        let shifted = Augment {
            shift: (10.0, -5.0),
            ..Augment::NONE
        };
        let mut t = Vec::new();
        push_tensor(&mut t, &px, shifted);
        assert_eq!(at(&t, 110, 55), white);
        assert_eq!(at(&t, 111, 56), white);
        assert_eq!(at(&t, 100, 60), black);
        assert_eq!(at(&t, 5, 100), grey, "left of the source crop");
        assert_eq!(at(&t, 100, 190), grey, "below it");
        assert_eq!(shifted.theta(0.7), 0.7, "no turn, no new label");
        // Zooming out about the centre (95.5) halves distances: the block
        // at 100.5 from the centre's 95.5 lands at 98, the border is grey.
        let mut t = Vec::new();
        push_tensor(
            &mut t,
            &px,
            Augment {
                zoom: 0.5,
                ..Augment::NONE
            },
        );
        assert!(at(&t, 98, 78) > 0.0, "{}", at(&t, 98, 78));
        assert_eq!(at(&t, 100, 60), black);
        assert_eq!(at(&t, 2, 2), grey);
        // The patch is grey over whatever was there.
        let mut t = Vec::new();
        push_tensor(
            &mut t,
            &px,
            Augment {
                erase: [90, 50, 20, 20],
                ..Augment::NONE
            },
        );
        assert_eq!(at(&t, 100, 60), grey);
        assert_eq!(at(&t, 89, 60), black);
        // Drawn within their ranges, the patch inside the crop one time in
        // three.
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let augs: Vec<Augment> = (0..3000)
            .map(|_| Augment::NONE.with_box_jitter(&mut rng))
            .collect();
        let lim = 0.08 * CROP_SIZE as f32;
        assert!(augs.iter().all(|a| (0.85..1.15).contains(&a.zoom)
            && a.shift.0.abs() <= lim
            && a.shift.1.abs() <= lim));
        let erased: Vec<_> = augs.iter().filter(|a| a.erase[2] > 0).collect();
        assert!((900..1100).contains(&erased.len()), "{}", erased.len());
        assert!(erased.iter().all(|a| {
            let [x, y, w, h] = a.erase.map(usize::from);
            x + w <= CROP_SIZE && y + h <= CROP_SIZE && w >= 38 && h >= 38
        }));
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
