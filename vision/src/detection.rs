//! Decoding the person / vehicle detector, SSD-MobileNetV2 (Open Images v4,
//! 24 classes), as MediaPipe does: everything around the network, without a
//! runtime (the session is `hde_model::detector`).
//!
//! * **Input**: the frame stretched (no letterbox) to 300 × 300 with a
//!   bilinear resize on pixel centres, RGB scaled to [−1, 1]; NHWC or NCHW,
//!   whichever the model declares.
//! * **Anchors**: MediaPipe's `SsdAnchorsCalculator` with the options of its
//!   Open Images graph ([`AnchorOptions::default`]): 1917 anchors over six
//!   feature maps.
//! * **Box coder**: `(y, x, h, w)` offsets scaled by 10, 10, 5, 5, sizes
//!   through `exp`, relative to each anchor.
//! * **Scores**: sigmoid of each class's logit; per-class threshold and
//!   non-maximum suppression.
//!
//! [`decode`] is pure and tested against anchors and boxes computed by hand;
//! the whole detector is tested against an independent NumPy reference on
//! a frame of the test video (`tests/fixtures/detector/`).

use hde_shm_types::ActorClass;

/// Side of the square input the detector takes.
pub const INPUT_SIZE: usize = 300;
/// Open Images class index of "Person".
pub const CLASS_PERSON: usize = 4;
/// Open Images class index of "Car".
pub const CLASS_CAR: usize = 23;
/// Open Images class index of "Vehicle" (a broader class; not kept by
/// default).
pub const CLASS_VEHICLE: usize = 18;

/// One anchor, normalised image coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anchor {
    /// Centre x in [0, 1].
    pub x: f32,
    /// Centre y in [0, 1].
    pub y: f32,
    /// Width.
    pub w: f32,
    /// Height.
    pub h: f32,
}

/// Options of MediaPipe's `SsdAnchorsCalculator`.
#[derive(Debug, Clone, PartialEq)]
pub struct AnchorOptions {
    /// Smallest anchor scale.
    pub min_scale: f32,
    /// Largest anchor scale.
    pub max_scale: f32,
    /// Input side, pixels.
    pub input_size: usize,
    /// Anchor centre offset within a cell.
    pub offset: f32,
    /// Feature map strides, one per layer.
    pub strides: Vec<usize>,
    /// Aspect ratios of every layer but the lowest.
    pub aspect_ratios: Vec<f32>,
    /// The lowest layer has three fixed anchors (scale 0.1 at 1:1, and
    /// 2:1, 1:2).
    pub reduce_boxes_in_lowest_layer: bool,
    /// Extra anchor between two scales with this aspect ratio (0 = none).
    pub interpolated_scale_aspect_ratio: f32,
}

impl Default for AnchorOptions {
    fn default() -> Self {
        AnchorOptions {
            min_scale: 0.2,
            max_scale: 0.95,
            input_size: INPUT_SIZE,
            offset: 0.5,
            strides: vec![16, 32, 64, 128, 256, 512],
            aspect_ratios: vec![1.0, 2.0, 0.5, 3.0, 0.3333],
            reduce_boxes_in_lowest_layer: true,
            interpolated_scale_aspect_ratio: 1.0,
        }
    }
}

fn scale(o: &AnchorOptions, i: usize) -> f32 {
    let n = o.strides.len();
    if n == 1 {
        0.5 * (o.min_scale + o.max_scale)
    } else {
        o.min_scale + (o.max_scale - o.min_scale) * i as f32 / (n - 1) as f32
    }
}

/// The anchors, in the model's output order (layer, row, column, anchor).
pub fn anchors(o: &AnchorOptions) -> Vec<Anchor> {
    let mut out = Vec::new();
    let mut layer = 0;
    while layer < o.strides.len() {
        let (mut ratios, mut scales) = (Vec::new(), Vec::new());
        // Layers of the same stride share one feature map.
        let mut last = layer;
        while last < o.strides.len() && o.strides[last] == o.strides[layer] {
            let s = scale(o, last);
            if last == 0 && o.reduce_boxes_in_lowest_layer {
                ratios.extend([1.0, 2.0, 0.5]);
                scales.extend([0.1, s, s]);
            } else {
                for &r in &o.aspect_ratios {
                    ratios.push(r);
                    scales.push(s);
                }
                if o.interpolated_scale_aspect_ratio > 0.0 {
                    let next = if last == o.strides.len() - 1 {
                        1.0
                    } else {
                        scale(o, last + 1)
                    };
                    scales.push((s * next).sqrt());
                    ratios.push(o.interpolated_scale_aspect_ratio);
                }
            }
            last += 1;
        }
        let sizes: Vec<(f32, f32)> = ratios
            .iter()
            .zip(&scales)
            .map(|(r, s)| (s * r.sqrt(), s / r.sqrt()))
            .collect();
        let cells = o.input_size.div_ceil(o.strides[layer]);
        for y in 0..cells {
            for x in 0..cells {
                for &(w, h) in &sizes {
                    out.push(Anchor {
                        x: (x as f32 + o.offset) / cells as f32,
                        y: (y as f32 + o.offset) / cells as f32,
                        w,
                        h,
                    });
                }
            }
        }
        layer = last;
    }
    out
}

/// A decoded box in normalised coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawDetection {
    /// Open Images class index.
    pub class: usize,
    /// Sigmoid score.
    pub score: f32,
    /// `[x0, y0, x1, y1]` in [0, 1] (may reach outside).
    pub rect: [f32; 4],
}

/// Decoding parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodeParams {
    /// Classes kept (Open Images indices).
    pub classes: Vec<usize>,
    /// Smallest score kept.
    pub min_score: f32,
    /// NMS IoU threshold (per class).
    pub nms_iou: f32,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// The box of anchor `a` for raw offsets `(y, x, h, w)`.
pub fn decode_box(raw: &[f32], a: &Anchor) -> [f32; 4] {
    let yc = raw[0] / 10.0 * a.h + a.y;
    let xc = raw[1] / 10.0 * a.w + a.x;
    let h = (raw[2] / 5.0).exp() * a.h;
    let w = (raw[3] / 5.0).exp() * a.w;
    [xc - 0.5 * w, yc - 0.5 * h, xc + 0.5 * w, yc + 0.5 * h]
}

/// Intersection over union of two `[x0, y0, x1, y1]` boxes; 0 when the
/// union is empty.
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Decodes raw boxes `[anchors × 4]` and class logits `[anchors × classes]`:
/// threshold, then greedy per-class NMS. Sorted by class, then score
/// (highest first). Non-finite values never produce a box; a class listed
/// twice in `p.classes` is decoded once.
pub fn decode(
    boxes: &[f32],
    logits: &[f32],
    num_classes: usize,
    anchors: &[Anchor],
    p: &DecodeParams,
) -> Vec<RawDetection> {
    let mut out = Vec::new();
    let n = anchors
        .len()
        .min(boxes.len() / 4)
        .min(logits.len() / num_classes.max(1));
    for (i, &class) in p.classes.iter().enumerate() {
        if class >= num_classes || p.classes[..i].contains(&class) {
            continue;
        }
        let mut cands: Vec<RawDetection> = (0..n)
            .filter_map(|i| {
                let score = sigmoid(logits[i * num_classes + class]);
                // NaN logits fail this too.
                if score.is_nan() || score < p.min_score {
                    return None;
                }
                let rect = decode_box(&boxes[i * 4..i * 4 + 4], &anchors[i]);
                (rect.iter().all(|v| v.is_finite()) && rect[2] > rect[0] && rect[3] > rect[1])
                    .then_some(RawDetection { class, score, rect })
            })
            .collect();
        cands.sort_by(|a, b| b.score.total_cmp(&a.score));
        let mut kept: Vec<RawDetection> = Vec::new();
        for c in cands {
            if kept.iter().all(|k| iou(&k.rect, &c.rect) <= p.nms_iou) {
                kept.push(c);
            }
        }
        out.extend(kept);
    }
    out
}

/// Bilinear resize (pixel centres aligned, edge clamped) of an RGB8 frame
/// to `INPUT_SIZE²`, scaled to [−1, 1], written NHWC or NCHW.
pub fn preprocess(
    data: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    nchw: bool,
    out: &mut [f32],
) {
    Resize::new(width, height, INPUT_SIZE).run(data, stride, nchw, out);
}

/// The taps of [`preprocess`] from one frame size to an `n × n` input,
/// computed once and kept while the frame size stays.
#[derive(Debug, Clone, PartialEq)]
pub struct Resize {
    width: usize,
    height: usize,
    n: usize,
    /// Per output column: the byte offsets of the two source pixels in a
    /// row, and the weight of the second.
    xs: Vec<(usize, usize, f32)>,
    /// Per output row: the two source rows and the weight of the second.
    ys: Vec<(usize, usize, f32)>,
}

impl Resize {
    /// Taps for a `width × height` frame (both ≥ 1) to `n × n`.
    pub fn new(width: usize, height: usize, n: usize) -> Resize {
        let taps = |len: usize| -> Vec<(usize, usize, f32)> {
            (0..n)
                .map(|i| {
                    let s = ((i as f32 + 0.5) * len as f32 / n as f32 - 0.5).max(0.0);
                    let i0 = (s.floor() as usize).min(len - 1);
                    let i1 = (i0 + 1).min(len - 1);
                    (i0, i1, s - i0 as f32)
                })
                .collect()
        };
        let xs = taps(width)
            .into_iter()
            .map(|(x0, x1, f)| (3 * x0, 3 * x1, f))
            .collect();
        Resize {
            width,
            height,
            n,
            xs,
            ys: taps(height),
        }
    }

    /// Whether these taps are for `width × height` to `n × n`.
    pub fn fits(&self, width: usize, height: usize, n: usize) -> bool {
        (self.width, self.height, self.n) == (width, height, n)
    }

    /// Resizes `data` (`stride` bytes per row, at least
    /// `stride × (height − 1) + 3 × width` bytes) into `out` (`3 n²`
    /// values), NCHW or NHWC.
    pub fn run(&self, data: &[u8], stride: usize, nchw: bool, out: &mut [f32]) {
        let (n, row) = (self.n, 3 * self.width);
        let (planar, packed) = if nchw {
            (Some(out.split_at_mut(n * n)), None)
        } else {
            (None, Some(out))
        };
        let mut planes = planar.map(|(p0, rest)| {
            let (p1, p2) = rest.split_at_mut(n * n);
            (p0, p1, p2)
        });
        let mut packed = packed;
        for (oy, &(y0, y1, fy)) in self.ys.iter().enumerate() {
            let r0 = &data[y0 * stride..y0 * stride + row];
            let r1 = &data[y1 * stride..y1 * stride + row];
            let px = |a: usize, b: usize, fx: f32| {
                let (t0, t1) = (f32::from(r0[a]), f32::from(r0[b]));
                let (b0, b1) = (f32::from(r1[a]), f32::from(r1[b]));
                let top = t0 + fx * (t1 - t0);
                let bot = b0 + fx * (b1 - b0);
                (top + fy * (bot - top)) * (1.0 / 127.5) - 1.0
            };
            if let Some((p0, p1, p2)) = planes.as_mut() {
                let at = oy * n..(oy + 1) * n;
                let outs = p0[at.clone()]
                    .iter_mut()
                    .zip(&mut p1[at.clone()])
                    .zip(&mut p2[at]);
                for (&(a, b, fx), ((o0, o1), o2)) in self.xs.iter().zip(outs) {
                    *o0 = px(a, b, fx);
                    *o1 = px(a + 1, b + 1, fx);
                    *o2 = px(a + 2, b + 2, fx);
                }
            } else if let Some(out) = packed.as_mut() {
                let line = &mut out[3 * oy * n..3 * (oy + 1) * n];
                for (&(a, b, fx), o) in self.xs.iter().zip(line.chunks_exact_mut(3)) {
                    o[0] = px(a, b, fx);
                    o[1] = px(a + 1, b + 1, fx);
                    o[2] = px(a + 2, b + 2, fx);
                }
            }
        }
    }
}

/// The Open Images index the detector keeps for an hde class.
pub fn class_index(class: ActorClass) -> Option<usize> {
    match class {
        ActorClass::Person => Some(CLASS_PERSON),
        ActorClass::Car => Some(CLASS_CAR),
        _ => None,
    }
}

/// The hde class of an Open Images index (a vehicle counts as a car).
pub fn actor_class(index: usize) -> ActorClass {
    match index {
        CLASS_PERSON => ActorClass::Person,
        CLASS_CAR | CLASS_VEHICLE => ActorClass::Car,
        _ => ActorClass::Unknown,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_known_boxes() {
        let a = [0.0, 0.0, 40.0, 100.0];
        assert_eq!(iou(&a, &a), 1.0);
        assert!((iou(&a, &[20.0, 0.0, 60.0, 100.0]) - 1.0 / 3.0).abs() < 1e-6);
        assert_eq!(iou(&a, &[50.0, 0.0, 90.0, 100.0]), 0.0);
        assert_eq!(iou(&[0.0; 4], &[0.0; 4]), 0.0);
    }

    #[test]
    fn the_open_images_graph_has_1917_anchors() {
        let a = anchors(&AnchorOptions::default());
        assert_eq!(a.len(), 1917);
        // Lowest layer, cell (0, 0): 0.1 at 1:1, then the layer's scale 0.2
        // at 2:1 (wide) and 1:2.
        let c = 0.5 / 19.0;
        assert_eq!((a[0].x, a[0].y), (c, c));
        assert!((a[0].w - 0.1).abs() < 1e-6 && (a[0].h - 0.1).abs() < 1e-6);
        assert!(
            (a[1].w - 0.2 * 2f32.sqrt()).abs() < 1e-6 && (a[1].h - 0.2 / 2f32.sqrt()).abs() < 1e-6
        );
        // Second layer starts at 3 × 19², scale 0.35, six anchors a cell;
        // the sixth is the interpolated sqrt(0.35 × 0.5).
        let b = &a[3 * 361..];
        assert_eq!((b[0].x, b[0].y), (0.05, 0.05));
        assert!((b[0].w - 0.35).abs() < 1e-6);
        assert!((b[5].w - (0.35f32 * 0.5).sqrt()).abs() < 1e-6);
        // The last anchor: the 1x1 map's centre, interpolated towards 1.0.
        let z = a[1916];
        assert_eq!((z.x, z.y), (0.5, 0.5));
        assert!((z.w - 0.95f32.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn zero_offsets_give_the_anchor_and_the_coder_scales_apply() {
        let a = Anchor {
            x: 0.5,
            y: 0.4,
            w: 0.2,
            h: 0.3,
        };
        let r = decode_box(&[0.0; 4], &a);
        assert!((r[0] - 0.4).abs() < 1e-6 && (r[1] - 0.25).abs() < 1e-6);
        assert!((r[2] - 0.6).abs() < 1e-6 && (r[3] - 0.55).abs() < 1e-6);
        // y offset 10 moves by one anchor height; w offset 5 multiplies by e.
        let r = decode_box(&[10.0, 0.0, 0.0, 5.0], &a);
        assert!(((r[1] + r[3]) / 2.0 - 0.7).abs() < 1e-6);
        assert!(((r[2] - r[0]) - 0.2 * std::f32::consts::E).abs() < 1e-5);
    }

    #[test]
    fn decoding_thresholds_suppresses_per_class_and_ignores_garbage() {
        let anchors = vec![
            Anchor {
                x: 0.5,
                y: 0.5,
                w: 0.2,
                h: 0.2,
            },
            Anchor {
                x: 0.51,
                y: 0.5,
                w: 0.2,
                h: 0.2,
            },
            Anchor {
                x: 0.1,
                y: 0.1,
                w: 0.1,
                h: 0.1,
            },
            Anchor {
                x: 0.8,
                y: 0.8,
                w: 0.1,
                h: 0.1,
            },
        ];
        let boxes = vec![0.0; 16];
        let classes = 3;
        let logit = |p: f32| (p / (1.0 - p)).ln();
        #[rustfmt::skip]
        let mut logits = vec![
            -9.0, logit(0.9), logit(0.8), // two classes on one box
            -9.0, logit(0.7), -9.0,       // overlaps anchor 0 in class 1
            -9.0, logit(0.6), -9.0,       // separate
            -9.0, logit(0.4), -9.0,       // under the threshold
        ];
        let p = DecodeParams {
            classes: vec![1, 2],
            min_score: 0.5,
            nms_iou: 0.45,
        };
        let d = decode(&boxes, &logits, classes, &anchors, &p);
        let got: Vec<(usize, f32)> = d
            .iter()
            .map(|d| (d.class, (d.score * 100.0).round()))
            .collect();
        assert_eq!(got, vec![(1, 90.0), (1, 60.0), (2, 80.0)]);
        // NaN logits and boxes never produce a detection.
        logits[4] = f32::NAN;
        let mut bad = boxes.clone();
        bad[8] = f32::INFINITY;
        let d = decode(&bad, &logits, classes, &anchors, &p);
        assert!(d.iter().all(|d| d.rect.iter().all(|v| v.is_finite())));
        assert!(!d
            .iter()
            .any(|d| d.class == 1 && (d.score - 0.6).abs() < 1e-3));
        // Short buffers are read only as far as they go.
        assert!(decode(&boxes[..3], &logits, classes, &anchors, &p).is_empty());
        // A class listed twice is decoded once (cargo fuzz found the
        // duplicates this used to emit).
        logits[4] = logit(0.9);
        let twice = DecodeParams {
            classes: vec![1, 1, 2],
            ..p.clone()
        };
        assert_eq!(
            decode(&boxes, &logits, classes, &anchors, &twice),
            decode(&boxes, &logits, classes, &anchors, &p)
        );
    }

    #[test]
    fn preprocessing_resizes_on_pixel_centres_and_scales_to_unit_range() {
        // A 600-wide horizontal ramp halves exactly onto 300 columns.
        let (w, h) = (600usize, 2usize);
        let mut data = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                let v = (x % 256) as u8;
                data[(y * w + x) * 3..][..3].copy_from_slice(&[v, 0, 255]);
            }
        }
        let mut out = vec![0.0; 3 * INPUT_SIZE * INPUT_SIZE];
        preprocess(&data, w, h, w * 3, false, &mut out);
        // Output column 10 samples x = 20.5: between 20 and 21.
        let r = out[10 * 3];
        assert!((r - (20.5 / 127.5 - 1.0)).abs() < 1e-5, "{r}");
        assert_eq!(out[10 * 3 + 1], -1.0);
        assert_eq!(out[10 * 3 + 2], 1.0);
        let mut planar = vec![0.0; out.len()];
        preprocess(&data, w, h, w * 3, true, &mut planar);
        let n = INPUT_SIZE * INPUT_SIZE;
        assert_eq!(planar[10], out[30]);
        assert_eq!(planar[n + 10], out[31]);
        assert_eq!(planar[2 * n + 10], out[32]);
    }

    /// The resize as first written: per output value, taps computed per
    /// call, a division.
    fn reference(data: &[u8], w: usize, h: usize, stride: usize, n: usize) -> Vec<f32> {
        let taps = |len: usize| -> Vec<(usize, usize, f32)> {
            (0..n)
                .map(|i| {
                    let s = ((i as f32 + 0.5) * len as f32 / n as f32 - 0.5).max(0.0);
                    let i0 = (s.floor() as usize).min(len - 1);
                    (i0, (i0 + 1).min(len - 1), s - i0 as f32)
                })
                .collect()
        };
        let (xs, ys) = (taps(w), taps(h));
        let mut out = vec![0.0; 3 * n * n];
        for (oy, &(y0, y1, fy)) in ys.iter().enumerate() {
            for (ox, &(x0, x1, fx)) in xs.iter().enumerate() {
                for c in 0..3 {
                    let p = |y: usize, x: usize| f32::from(data[y * stride + 3 * x + c]);
                    let top = p(y0, x0) + fx * (p(y0, x1) - p(y0, x0));
                    let bot = p(y1, x0) + fx * (p(y1, x1) - p(y1, x0));
                    out[c * n * n + oy * n + ox] = (top + fy * (bot - top)) / 127.5 - 1.0;
                }
            }
        }
        out
    }

    #[test]
    fn the_cached_resize_gives_the_reference_values_for_any_size_and_stride() {
        for (w, h, pad, n) in [(768, 576, 0, 300), (37, 91, 5, 300), (640, 480, 3, 256)] {
            let stride = 3 * w + pad;
            let data: Vec<u8> = (0..stride * h).map(|i| (i * 7919 % 251) as u8).collect();
            let want = reference(&data, w, h, stride, n);
            let r = Resize::new(w, h, n);
            assert!(r.fits(w, h, n) && !r.fits(w + 1, h, n));
            let mut planar = vec![0.0; 3 * n * n];
            r.run(&data, stride, true, &mut planar);
            let worst = want
                .iter()
                .zip(&planar)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-6, "{w}x{h}+{pad} -> {n}: {worst}");
            let mut packed = vec![0.0; 3 * n * n];
            r.run(&data, stride, false, &mut packed);
            assert_eq!(packed[3 * (7 * n + 11) + 2], planar[2 * n * n + 7 * n + 11]);
        }
    }
}
