//! The crop kernel: pad the actor's box to a square around its centre,
//! resample it bilinearly to 192×192 and normalise to `(v − 127.5) / 127.5`,
//! writing the NCHW `f32` tensor straight into the destination (a loaned
//! shared-memory sample on the hot path).
//!
//! Geometry (`docs/architecture.md`, "The crop"): for box `(x0, y0, x1, y1)` in
//! continuous pixel coordinates, `s = max(x1 − x0, y1 − y0)`; output pixel
//! `(i, j)` samples the frame at pixel-index coordinates
//! `x = cx − s/2 + (j + 0.5)·s/192 − 0.5`, `y = cy − s/2 + (i + 0.5)·s/192 − 0.5`.
//! Sample points outside the box or outside the frame are mid-grey
//! (normalised 0). No low-pass filter is applied before downscaling.

use std::mem::MaybeUninit;

use hde_shm_types::{PixelBox, CROP_SIZE, CROP_TENSOR_LEN};

/// The square a crop samples, in continuous source-pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropGeometry {
    /// Centre x.
    pub cx: f32,
    /// Centre y.
    pub cy: f32,
    /// Side of the square.
    pub side: f32,
}

impl CropGeometry {
    /// The square of `b`: side = the box's longer side, same centre.
    pub fn of(b: &PixelBox) -> CropGeometry {
        CropGeometry {
            cx: 0.5 * (b.x0 + b.x1),
            cy: 0.5 * (b.y0 + b.y1),
            side: b.width().max(b.height()),
        }
    }

    /// Continuous source coordinate of the centre of output column `j`
    /// (or row, with `cy`).
    #[inline]
    pub fn sample_centre(centre: f32, side: f32, k: usize) -> f32 {
        centre - side / 2.0 + (k as f32 + 0.5) * side / CROP_SIZE as f32
    }
}

/// A box or frame the kernel refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CropError {
    /// Box coordinates are not finite or the box has no area.
    #[error("box ({x0}, {y0}, {x1}, {y1}) is not finite or has no area")]
    MalformedBox {
        /// Left.
        x0: f32,
        /// Top.
        y0: f32,
        /// Right.
        x1: f32,
        /// Bottom.
        y1: f32,
    },
    /// The box is smaller than the configured minimum.
    #[error("box {w:.1}x{h:.1} px is smaller than the minimum {min} px")]
    TooSmall {
        /// Width.
        w: f32,
        /// Height.
        h: f32,
        /// Minimum side.
        min: f32,
    },
    /// The box is absurdly large compared with the frame.
    #[error("box side {side:.0} px exceeds {limit:.0} px ({factor} x the frame's larger side)")]
    TooLarge {
        /// Box side.
        side: f32,
        /// Limit.
        limit: f32,
        /// Configured factor.
        factor: f32,
    },
    /// The box does not overlap the frame at all.
    #[error("box ({x0}, {y0}, {x1}, {y1}) lies entirely outside the {width}x{height} frame")]
    OutsideFrame {
        /// Left.
        x0: f32,
        /// Top.
        y0: f32,
        /// Right.
        x1: f32,
        /// Bottom.
        y1: f32,
        /// Frame width.
        width: u32,
        /// Frame height.
        height: u32,
    },
    /// The destination is not `3 × 192 × 192` long.
    #[error("destination holds {0} floats, the tensor needs {CROP_TENSOR_LEN}")]
    Destination(usize),
    /// The source slice is shorter than `height × stride`.
    #[error("frame slice of {len} bytes is too short for {width}x{height} with stride {stride}")]
    Source {
        /// Slice length.
        len: usize,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Stride.
        stride: usize,
    },
}

/// A borrowed RGB8 frame.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// Pixels, rows `stride` bytes apart.
    pub data: &'a [u8],
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Bytes per row.
    pub stride: usize,
}

/// Limits on boxes (from `[crop]` in the config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxLimits {
    /// Smallest accepted box side, pixels.
    pub min_box_px: f32,
    /// Largest accepted square side as a multiple of the frame's larger side.
    pub max_box_frames: f32,
}

impl Default for BoxLimits {
    fn default() -> Self {
        BoxLimits {
            min_box_px: 4.0,
            max_box_frames: 4.0,
        }
    }
}

/// Checks a box from another process before any arithmetic on it.
pub fn check_box(
    b: &PixelBox,
    width: u32,
    height: u32,
    limits: &BoxLimits,
) -> Result<(), CropError> {
    let (x0, y0, x1, y1) = (b.x0, b.y0, b.x1, b.y1);
    if !b.is_well_formed() {
        return Err(CropError::MalformedBox { x0, y0, x1, y1 });
    }
    let (w, h) = (b.width(), b.height());
    if w < limits.min_box_px || h < limits.min_box_px {
        return Err(CropError::TooSmall {
            w,
            h,
            min: limits.min_box_px,
        });
    }
    let limit = limits.max_box_frames * width.max(height) as f32;
    if w.max(h) > limit {
        return Err(CropError::TooLarge {
            side: w.max(h),
            limit,
            factor: limits.max_box_frames,
        });
    }
    if x1 <= 0.0 || y1 <= 0.0 || x0 >= width as f32 || y0 >= height as f32 {
        return Err(CropError::OutsideFrame {
            x0,
            y0,
            x1,
            y1,
            width,
            height,
        });
    }
    Ok(())
}

/// One axis of the resampling: for each output index, the two source
/// indices (clamped to the frame), the weight of the second, and whether the
/// sample point is valid (inside both the box and the frame).
struct Axis {
    i0: [u32; CROP_SIZE],
    i1: [u32; CROP_SIZE],
    w1: [f32; CROP_SIZE],
    valid: [bool; CROP_SIZE],
}

impl Axis {
    fn new(centre: f32, side: f32, lo: f32, hi: f32, len: u32) -> Axis {
        let mut a = Axis {
            i0: [0; CROP_SIZE],
            i1: [0; CROP_SIZE],
            w1: [0.0; CROP_SIZE],
            valid: [false; CROP_SIZE],
        };
        let last = len as i64 - 1;
        for k in 0..CROP_SIZE {
            let c = CropGeometry::sample_centre(centre, side, k);
            a.valid[k] = c >= lo && c < hi && c >= 0.0 && c < len as f32;
            let x = c - 0.5; // pixel-index coordinate
            let xf = x.floor();
            let base = xf as i64;
            a.i0[k] = base.clamp(0, last) as u32;
            a.i1[k] = (base + 1).clamp(0, last) as u32;
            a.w1[k] = x - xf;
        }
        a
    }
}

/// Crops `b` out of `frame` into `out` (`[3, 192, 192]`, NCHW, normalised).
/// Every element of `out` is written.
pub fn crop_into(
    frame: &FrameView<'_>,
    b: &PixelBox,
    limits: &BoxLimits,
    out: &mut [MaybeUninit<f32>],
) -> Result<CropGeometry, CropError> {
    if out.len() != CROP_TENSOR_LEN {
        return Err(CropError::Destination(out.len()));
    }
    let needed = (frame.height as usize)
        .checked_sub(1)
        .and_then(|r| r.checked_mul(frame.stride))
        .and_then(|n| n.checked_add(frame.width as usize * 3));
    if frame.stride < frame.width as usize * 3 || needed.is_none_or(|n| n > frame.data.len()) {
        return Err(CropError::Source {
            len: frame.data.len(),
            width: frame.width,
            height: frame.height,
            stride: frame.stride,
        });
    }
    check_box(b, frame.width, frame.height, limits)?;
    let g = CropGeometry::of(b);
    let cols = Axis::new(g.cx, g.side, b.x0, b.x1, frame.width);
    let rows = Axis::new(g.cy, g.side, b.y0, b.y1, frame.height);
    const PLANE: usize = CROP_SIZE * CROP_SIZE;
    const INV: f32 = 1.0 / 127.5;
    // Valid columns are one contiguous run (the box ∩ the frame); outside
    // it the crop is padding.
    let j_lo = cols.valid.iter().position(|&v| v).unwrap_or(CROP_SIZE);
    let j_hi = cols.valid.iter().rposition(|&v| v).map_or(j_lo, |k| k + 1);
    let row_bytes = frame.width as usize * 3;
    let (r_plane, rest) = out.split_at_mut(PLANE);
    let (g_plane, b_plane) = rest.split_at_mut(PLANE);
    let pad = |p: &mut [MaybeUninit<f32>]| {
        for v in p {
            v.write(0.0);
        }
    };
    for i in 0..CROP_SIZE {
        let o = i * CROP_SIZE;
        let (rr, gg, bb) = (
            &mut r_plane[o..o + CROP_SIZE],
            &mut g_plane[o..o + CROP_SIZE],
            &mut b_plane[o..o + CROP_SIZE],
        );
        if !rows.valid[i] || j_lo >= j_hi {
            pad(rr);
            pad(gg);
            pad(bb);
            continue;
        }
        pad(&mut rr[..j_lo]);
        pad(&mut gg[..j_lo]);
        pad(&mut bb[..j_lo]);
        pad(&mut rr[j_hi..]);
        pad(&mut gg[j_hi..]);
        pad(&mut bb[j_hi..]);
        let r0 = rows.i0[i] as usize * frame.stride;
        let r1 = rows.i1[i] as usize * frame.stride;
        // Rows as pixels: one bounds check per pixel read instead of one
        // per byte.
        let (row0, _) = frame.data[r0..r0 + row_bytes].as_chunks::<3>();
        let (row1, _) = frame.data[r1..r1 + row_bytes].as_chunks::<3>();
        let wy = rows.w1[i];
        for j in j_lo..j_hi {
            let (a, c) = (cols.i0[j] as usize, cols.i1[j] as usize);
            let wx = cols.w1[j];
            let (p00, p01, p10, p11) = (row0[a], row0[c], row1[a], row1[c]);
            let mut px = [0.0f32; 3];
            for (ch, v) in px.iter_mut().enumerate() {
                let top = p00[ch] as f32 + (p01[ch] as f32 - p00[ch] as f32) * wx;
                let bot = p10[ch] as f32 + (p11[ch] as f32 - p10[ch] as f32) * wx;
                *v = (top + (bot - top) * wy) * INV - 1.0;
            }
            rr[j].write(px[0]);
            gg[j].write(px[1]);
            bb[j].write(px[2]);
        }
    }
    Ok(g)
}

/// The crop tensor (normalised NCHW, as [`crop_into`] writes it) as HWC
/// RGB8: `(t · 127.5 + 127.5).round().clamp(0, 255)` per element, the
/// quantisation of the trainer's PNG crops and of recorded tracks; reading
/// it back as `v / 127.5 − 1` gives the tensor within `0.5 / 127.5`.
/// `t` must hold at least [`CROP_TENSOR_LEN`] values; `out` is resized to
/// `3 · 192²` bytes.
pub fn tensor_to_rgb8(t: &[f32], out: &mut Vec<u8>) {
    let plane = CROP_SIZE * CROP_SIZE;
    out.clear();
    out.resize(plane * 3, 0);
    for c in 0..3 {
        let Some(src) = t.get(c * plane..(c + 1) * plane) else {
            return;
        };
        for (i, v) in src.iter().enumerate() {
            out[i * 3 + c] = (v * 127.5 + 127.5).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// Convenience for tests and tools: crops into a new vector.
pub fn crop_to_vec(
    frame: &FrameView<'_>,
    b: &PixelBox,
    limits: &BoxLimits,
) -> Result<(Vec<f32>, CropGeometry), CropError> {
    let mut v: Vec<MaybeUninit<f32>> = vec![MaybeUninit::uninit(); CROP_TENSOR_LEN];
    let g = crop_into(frame, b, limits, &mut v)?;
    // SAFETY: crop_into wrote every element (it returned Ok).
    let v = v.into_iter().map(|x| unsafe { x.assume_init() }).collect();
    Ok((v, g))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Frame whose pixel (x, y) has R = x, G = y, B = 200 (a linear ramp
    /// makes bilinear sampling exactly predictable).
    fn ramp(w: u32, h: u32) -> Vec<u8> {
        let mut v = vec![0u8; (w * h * 3) as usize];
        for y in 0..h {
            for x in 0..w {
                let o = ((y * w + x) * 3) as usize;
                v[o] = x as u8;
                v[o + 1] = y as u8;
                v[o + 2] = 200;
            }
        }
        v
    }

    fn at(t: &[f32], c: usize, i: usize, j: usize) -> f32 {
        t[c * CROP_SIZE * CROP_SIZE + i * CROP_SIZE + j]
    }

    fn denorm(v: f32) -> f32 {
        v * 127.5 + 127.5
    }

    #[test]
    fn identity_scale_samples_pixel_centres_exactly() {
        // A 192×192 box at integer coordinates maps output (i, j) to source
        // pixel (x0 + j, y0 + i) with zero bilinear weight.
        let data = ramp(250, 250);
        let f = FrameView {
            data: &data,
            width: 250,
            height: 250,
            stride: 750,
        };
        let b = PixelBox {
            x0: 20.0,
            y0: 30.0,
            x1: 212.0,
            y1: 222.0,
        };
        let (t, g) = crop_to_vec(&f, &b, &BoxLimits::default()).unwrap();
        assert_eq!(g.side, 192.0);
        for (i, j) in [(0, 0), (5, 100), (191, 191)] {
            assert!((denorm(at(&t, 0, i, j)) - (20 + j) as f32).abs() < 1e-3);
            assert!((denorm(at(&t, 1, i, j)) - (30 + i) as f32).abs() < 1e-3);
            assert!((denorm(at(&t, 2, i, j)) - 200.0).abs() < 1e-3);
        }
    }

    #[test]
    fn tall_box_is_padded_with_grey_bars_not_neighbours() {
        let data = ramp(200, 200);
        let f = FrameView {
            data: &data,
            width: 200,
            height: 200,
            stride: 600,
        };
        // 48 wide, 96 tall: square side 96, bars of 24 source px = 48 output
        // columns on each side.
        let b = PixelBox {
            x0: 50.0,
            y0: 40.0,
            x1: 98.0,
            y1: 136.0,
        };
        let (t, g) = crop_to_vec(&f, &b, &BoxLimits::default()).unwrap();
        assert_eq!((g.cx, g.cy, g.side), (74.0, 88.0, 96.0));
        for c in 0..3 {
            for i in [0, 77, 191] {
                for j in (0..48).chain(144..192) {
                    assert_eq!(at(&t, c, i, j), 0.0, "bar at ({i},{j})");
                }
            }
        }
        // Column 48 samples x = 74 − 48 + 48.5·0.5 − 0.5 = 49.75: R = 49.75.
        assert!((denorm(at(&t, 0, 10, 48)) - 49.75).abs() < 1e-3);
        // Row 0 samples y = 88 − 48 + 0.25 − 0.5 = 39.75; the first source
        // row used is clamped to the frame only at its border, so G = 39.75.
        assert!((denorm(at(&t, 1, 0, 100)) - 39.75).abs() < 1e-3);
    }

    #[test]
    fn outside_the_frame_is_grey_and_edges_clamp() {
        let data = ramp(100, 100);
        let f = FrameView {
            data: &data,
            width: 100,
            height: 100,
            stride: 300,
        };
        // Box hanging off the left edge by 20 px.
        let b = PixelBox {
            x0: -20.0,
            y0: 10.0,
            x1: 76.0,
            y1: 106.0,
        };
        let (t, _) = crop_to_vec(&f, &b, &BoxLimits::default()).unwrap();
        // Output column j samples x_c = −20 + (j + 0.5)/2; outside for j < 40.
        assert_eq!(at(&t, 2, 50, 39), 0.0);
        assert!((denorm(at(&t, 2, 50, 40)) - 200.0).abs() < 1e-3);
        // Rows below the frame (y_c >= 100 → i >= 180) are grey.
        assert_eq!(at(&t, 2, 185, 100), 0.0);
    }

    #[test]
    fn malformed_boxes_are_refused() {
        let data = ramp(64, 64);
        let f = FrameView {
            data: &data,
            width: 64,
            height: 64,
            stride: 192,
        };
        let l = BoxLimits::default();
        let bad = [
            PixelBox {
                x0: f32::NAN,
                y0: 0.0,
                x1: 10.0,
                y1: 10.0,
            },
            PixelBox {
                x0: 0.0,
                y0: 0.0,
                x1: f32::INFINITY,
                y1: 10.0,
            },
            PixelBox {
                x0: 10.0,
                y0: 0.0,
                x1: 10.0,
                y1: 10.0,
            },
            PixelBox {
                x0: 10.0,
                y0: 10.0,
                x1: 5.0,
                y1: 20.0,
            },
            PixelBox {
                x0: 100.0,
                y0: 0.0,
                x1: 120.0,
                y1: 20.0,
            },
            PixelBox {
                x0: 0.0,
                y0: 0.0,
                x1: 1e6,
                y1: 10.0,
            },
            PixelBox {
                x0: 0.0,
                y0: 0.0,
                x1: 2.0,
                y1: 2.0,
            },
        ];
        for b in bad {
            assert!(crop_to_vec(&f, &b, &l).is_err(), "{b:?} accepted");
        }
        let short = FrameView {
            data: &data[..100],
            ..f
        };
        let ok = PixelBox {
            x0: 0.0,
            y0: 0.0,
            x1: 20.0,
            y1: 20.0,
        };
        assert!(matches!(
            crop_to_vec(&short, &ok, &l),
            Err(CropError::Source { .. })
        ));
    }

    proptest! {
        #[test]
        fn every_sample_matches_the_formula(
            x0 in -50.0f32..250.0, y0 in -50.0f32..150.0,
            w in 4.0f32..300.0, h in 4.0f32..300.0,
            i in 0usize..192, j in 0usize..192,
        ) {
            let (fw, fh) = (256u32, 160u32);
            let data = ramp(fw, fh);
            let f = FrameView { data: &data, width: fw, height: fh, stride: fw as usize * 3 };
            let b = PixelBox { x0, y0, x1: x0 + w, y1: y0 + h };
            let res = crop_to_vec(&f, &b, &BoxLimits::default());
            if x0 + w <= 0.0 || y0 + h <= 0.0 || x0 >= fw as f32 || y0 >= fh as f32 {
                prop_assert!(res.is_err());
                return Ok(());
            }
            let (t, g) = res.unwrap();
            prop_assert!(t.iter().all(|v| v.is_finite() && *v >= -1.0 - 1e-6 && *v <= 1.0 + 1e-6));
            let s = w.max(h);
            let xc = g.cx - s / 2.0 + (j as f32 + 0.5) * s / 192.0;
            let yc = g.cy - s / 2.0 + (i as f32 + 0.5) * s / 192.0;
            let inside = xc >= x0 && xc < x0 + w && yc >= y0 && yc < y0 + h
                && xc >= 0.0 && xc < fw as f32 && yc >= 0.0 && yc < fh as f32;
            let r = denorm(at(&t, 0, i, j));
            let gch = denorm(at(&t, 1, i, j));
            if inside {
                // R ramps with x and G with y; clamping only at the border.
                let ex = (xc - 0.5).clamp(0.0, fw as f32 - 1.0);
                let ey = (yc - 0.5).clamp(0.0, fh as f32 - 1.0);
                prop_assert!((r - ex).abs() < 0.02, "r {} vs {}", r, ex);
                prop_assert!((gch - ey).abs() < 0.02, "g {} vs {}", gch, ey);
            } else {
                prop_assert_eq!(at(&t, 0, i, j), 0.0);
                prop_assert_eq!(at(&t, 2, i, j), 0.0);
            }
        }
    }

    #[test]
    fn the_tensor_quantises_to_rgb8_and_back_within_half_a_level() {
        let mut t = vec![0.0f32; CROP_TENSOR_LEN];
        let plane = CROP_SIZE * CROP_SIZE;
        t[0] = -1.0; // R of pixel 0
        t[plane] = 1.0; // G of pixel 0
        t[2 * plane] = 3.0; // B of pixel 0: clamped
        t[1] = 0.1;
        let mut px = Vec::new();
        tensor_to_rgb8(&t, &mut px);
        assert_eq!(px.len(), plane * 3);
        assert_eq!(&px[..3], &[0, 255, 255]);
        assert_eq!(px[3], (0.1f32 * 127.5 + 127.5).round() as u8);
        assert_eq!(px[4], 128, "0 is mid-grey 127.5, rounded up");
        let back = px[3] as f32 / 127.5 - 1.0;
        assert!((back - 0.1).abs() <= 0.5 / 127.5 + 1e-6);
    }
}
