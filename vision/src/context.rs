//! The pose teacher's *context crop*: a square of 1.25 × the box height
//! around the box centre **with the frame's context** (no grey padding),
//! resized to 256 × 256 RGB8; what `tools/pose_teacher.py` consumes as an
//! already cut square (`{"id": …, "crop": "file.png"}`) and cuts itself
//! from a frame and a box.
//!
//! Geometry (the script's `context_square`): `side = max(1, round(1.25 ·
//! (y1 − y0)))` pixels, `left = ⌊cx − side/2 + ½⌋`, `top = ⌊cy − side/2 + ½⌋`
//! with `(cx, cy)` the box centre, in whole frame pixels. Square pixels
//! outside the frame take the nearest frame pixel (the script's `--pad
//! edge`): the network sees the scene continued, never a border. The
//! square is resized as Pillow's `BILINEAR` does: a triangle filter whose
//! support widens with the shrink factor (an area-like average when
//! shrinking, plain bilinear when enlarging), horizontally first, the
//! intermediate rounded to 8 bits.
//!
//! The contract crop the model sees is [`crate::crop`] (grey-padded 192²);
//! this one is only for labelling.

use hde_shm_types::PixelBox;

use crate::crop::FrameView;

/// Side of the context crop, pixels (the teacher's input size).
pub const CONTEXT_SIZE: usize = 256;
/// Square side / box height.
pub const CONTEXT_SCALE: f64 = 1.25;
/// Bytes of one context crop (HWC RGB8).
pub const CONTEXT_BYTES: usize = CONTEXT_SIZE * CONTEXT_SIZE * 3;

/// The context square in whole frame pixels; it may reach outside the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ContextSquare {
    /// Leftmost column (may be negative).
    pub left: i64,
    /// Top row (may be negative).
    pub top: i64,
    /// Side, pixels (≥ 1).
    pub side: u32,
}

/// The square `scale` × the box height around the box centre; `None` for a
/// box that is not finite or has no positive height, or whose square would
/// be absurdly large (over 2¹⁶ pixels a side).
pub fn context_square(b: &PixelBox, scale: f64) -> Option<ContextSquare> {
    let (x0, y0, x1, y1) = (b.x0 as f64, b.y0 as f64, b.x1 as f64, b.y1 as f64);
    if ![x0, y0, x1, y1, scale].iter().all(|v| v.is_finite()) || y1 <= y0 || scale <= 0.0 {
        return None;
    }
    let side = (scale * (y1 - y0)).round().max(1.0);
    if side > 65_536.0 {
        return None;
    }
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    Some(ContextSquare {
        left: (cx - side / 2.0 + 0.5).floor() as i64,
        top: (cy - side / 2.0 + 0.5).floor() as i64,
        side: side as u32,
    })
}

/// One output pixel's source window and normalised weights.
struct Taps {
    first: usize,
    weights: Vec<f64>,
}

/// Pillow's bilinear coefficients for resizing `input` samples to `output`.
fn taps(input: usize, output: usize) -> Vec<Taps> {
    let scale = input as f64 / output as f64;
    let filterscale = scale.max(1.0);
    let support = filterscale;
    (0..output)
        .map(|i| {
            let centre = (i as f64 + 0.5) * scale;
            // Truncation as Pillow's (int) cast; clamped to the input.
            let lo = ((centre - support + 0.5) as i64).max(0) as usize;
            let hi = ((centre + support + 0.5) as i64).clamp(0, input as i64) as usize;
            let mut weights: Vec<f64> = (lo..hi)
                .map(|x| {
                    let t = ((x as f64 - centre + 0.5) / filterscale).abs();
                    (1.0 - t).max(0.0)
                })
                .collect();
            let sum: f64 = weights.iter().sum();
            if sum > 0.0 {
                weights.iter_mut().for_each(|w| *w /= sum);
            }
            Taps { first: lo, weights }
        })
        .collect()
}

fn to_u8(v: f64) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// Cuts `sq` out of `frame` (edge pixels outside it) and resizes it to
/// [`CONTEXT_SIZE`]², writing HWC RGB8 into `out` (resized to
/// [`CONTEXT_BYTES`]). A frame without pixels leaves `out` black.
pub fn context_crop(frame: &FrameView<'_>, sq: &ContextSquare, out: &mut Vec<u8>) {
    out.clear();
    out.resize(CONTEXT_BYTES, 0);
    let (w, h) = (frame.width as i64, frame.height as i64);
    let side = sq.side as usize;
    if w == 0 || h == 0 || side == 0 || frame.data.len() < frame.stride * (h as usize - 1) {
        return;
    }
    let pixel = |x: i64, y: i64| -> [u8; 3] {
        let (x, y) = (x.clamp(0, w - 1) as usize, y.clamp(0, h - 1) as usize);
        let o = y * frame.stride + x * 3;
        match frame.data.get(o..o + 3) {
            Some(p) => [p[0], p[1], p[2]],
            None => [0, 0, 0],
        }
    };
    let tx = taps(side, CONTEXT_SIZE);
    let ty = taps(side, CONTEXT_SIZE);
    // Horizontal pass over every square row: side × 256, rounded to 8 bits.
    let mut mid = vec![0u8; side * CONTEXT_SIZE * 3];
    for r in 0..side {
        let y = sq.top + r as i64;
        for (j, t) in tx.iter().enumerate() {
            let mut acc = [0.0f64; 3];
            for (k, wgt) in t.weights.iter().enumerate() {
                let p = pixel(sq.left + (t.first + k) as i64, y);
                for c in 0..3 {
                    acc[c] += wgt * p[c] as f64;
                }
            }
            let o = (r * CONTEXT_SIZE + j) * 3;
            for c in 0..3 {
                mid[o + c] = to_u8(acc[c]);
            }
        }
    }
    // Vertical pass.
    for (i, t) in ty.iter().enumerate() {
        for j in 0..CONTEXT_SIZE {
            let mut acc = [0.0f64; 3];
            for (k, wgt) in t.weights.iter().enumerate() {
                let o = ((t.first + k) * CONTEXT_SIZE + j) * 3;
                for c in 0..3 {
                    acc[c] += wgt * mid[o + c] as f64;
                }
            }
            let o = (i * CONTEXT_SIZE + j) * 3;
            for c in 0..3 {
                out[o + c] = to_u8(acc[c]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bx(x0: f32, y0: f32, x1: f32, y1: f32) -> PixelBox {
        PixelBox { x0, y0, x1, y1 }
    }

    fn view(data: &[u8], w: u32, h: u32) -> FrameView<'_> {
        FrameView {
            data,
            width: w,
            height: h,
            stride: w as usize * 3,
        }
    }

    fn at(out: &[u8], x: usize, y: usize) -> [u8; 3] {
        let o = (y * CONTEXT_SIZE + x) * 3;
        [out[o], out[o + 1], out[o + 2]]
    }

    #[test]
    fn the_square_is_1_25_times_the_height_around_the_box_centre() {
        // A 20 × 80 box centred on (20, 60): side 100, whatever the width.
        let s = context_square(&bx(10.0, 20.0, 30.0, 100.0), CONTEXT_SCALE).unwrap();
        assert_eq!(
            s,
            ContextSquare {
                left: -30,
                top: 10,
                side: 100
            }
        );
        // A wide box (a car) still gets 1.25 × its height, not its width.
        let s = context_square(&bx(100.0, 50.0, 300.0, 90.0), CONTEXT_SCALE).unwrap();
        assert_eq!((s.left, s.top, s.side), (175, 45, 50));
        // Fractional boxes round as the script does: side round(1.25 · 37)
        // = 46, left ⌊15.6 − 23 + ½⌋ = −7, top ⌊23.5 − 23 + ½⌋ = 1.
        let s = context_square(&bx(10.3, 5.0, 20.9, 42.0), CONTEXT_SCALE).unwrap();
        assert_eq!((s.left, s.top, s.side), (-7, 1, 46));
        // No height, NaN: no square.
        assert!(context_square(&bx(0.0, 5.0, 10.0, 5.0), CONTEXT_SCALE).is_none());
        assert!(context_square(&bx(f32::NAN, 0.0, 1.0, 1.0), CONTEXT_SCALE).is_none());
    }

    #[test]
    fn a_square_of_256_inside_the_frame_is_copied_exactly() {
        let (w, h) = (300u32, 300u32);
        let mut f = vec![0u8; (w * h * 3) as usize];
        for (i, v) in f.iter_mut().enumerate() {
            *v = (i * 7 % 251) as u8;
        }
        let sq = ContextSquare {
            left: 20,
            top: 30,
            side: 256,
        };
        let mut out = Vec::new();
        context_crop(&view(&f, w, h), &sq, &mut out);
        for (x, y) in [(0, 0), (17, 200), (255, 255)] {
            let o = ((y + 30) * w as usize + x + 20) * 3;
            assert_eq!(at(&out, x, y), [f[o], f[o + 1], f[o + 2]], "({x}, {y})");
        }
    }

    #[test]
    fn outside_the_frame_the_edge_pixels_continue_with_no_grey() {
        // Left half red, right half blue; a box at the frame's left edge
        // whose square reaches 30 px beyond it.
        let (w, h) = (200u32, 200u32);
        let mut f = vec![0u8; (w * h * 3) as usize];
        for y in 0..h as usize {
            for x in 0..w as usize {
                let o = (y * w as usize + x) * 3;
                f[o..o + 3].copy_from_slice(if x < 100 { &[200, 0, 0] } else { &[0, 0, 200] });
            }
        }
        let sq = context_square(&bx(0.0, 0.0, 40.0, 160.0), CONTEXT_SCALE).unwrap();
        assert_eq!((sq.left, sq.top, sq.side), (-80, -20, 200));
        let mut out = Vec::new();
        context_crop(&view(&f, w, h), &sq, &mut out);
        // The part left of the frame and above it is the edge's red.
        assert_eq!(at(&out, 0, 0), [200, 0, 0]);
        assert_eq!(at(&out, 60, 10), [200, 0, 0]);
        // Output column 250 samples square column 195, frame column 115: blue.
        assert_eq!(at(&out, 250, 128), [0, 0, 200]);
        assert!(out
            .chunks(3)
            .all(|p| p != [128, 128, 128] && p != [0, 0, 0]));
    }

    #[test]
    fn shrinking_averages_instead_of_skipping_pixels() {
        // Alternating black and white columns, shrunk 2:1, average to grey
        // (a plain bilinear sample would hit whole columns).
        let (w, h) = (512u32, 512u32);
        let mut f = vec![0u8; (w * h * 3) as usize];
        for y in 0..h as usize {
            for x in (0..w as usize).step_by(2) {
                let o = (y * w as usize + x) * 3;
                f[o..o + 3].copy_from_slice(&[255, 255, 255]);
            }
        }
        let sq = ContextSquare {
            left: 0,
            top: 0,
            side: 512,
        };
        let mut out = Vec::new();
        context_crop(&view(&f, w, h), &sq, &mut out);
        for x in [10, 100, 200] {
            let v = at(&out, x, 100)[0];
            assert!((120..=136).contains(&v), "column {x}: {v}");
        }
    }

    #[test]
    fn enlarging_a_constant_frame_keeps_it_constant() {
        let f = vec![77u8; 40 * 30 * 3];
        let sq = context_square(&bx(5.0, 5.0, 15.0, 25.0), CONTEXT_SCALE).unwrap();
        let mut out = Vec::new();
        context_crop(&view(&f, 40, 30), &sq, &mut out);
        assert_eq!(out.len(), CONTEXT_BYTES);
        assert!(out.iter().all(|&v| v == 77));
    }
}
