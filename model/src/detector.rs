//! The person / vehicle detector's session: SSD-MobileNetV2 (Open Images v4)
//! through ONNX Runtime, its tensors checked at load, decoded by
//! [`hde_vision::detection`] (pure, tested without a runtime).

use std::path::{Path, PathBuf};
use std::time::Instant;

use hde_shm_types::PixelBox;
use hde_vision::detection::{
    actor_class, anchors, decode, Anchor, AnchorOptions, DecodeParams, RawDetection, Resize,
};
use hde_vision::tracker::Observation;
use ort::session::Session;
use ort::value::{TensorElementType, TensorRef, ValueType};

use crate::heading::{open_session, ModelError, SessionOptions};

/// Where the last [`Detector::detect`] spent its time, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DetectTimes {
    /// The frame resized and normalised into the input tensor.
    pub preprocess_ns: u64,
    /// ONNX Runtime's run.
    pub run_ns: u64,
    /// Boxes decoded, thresholded and suppressed.
    pub decode_ns: u64,
}

/// Smallest side of a square detector input accepted.
const MIN_INPUT: i64 = 64;
/// Largest.
const MAX_INPUT: i64 = 1024;

/// A loaded detector.
pub struct Detector {
    session: Session,
    input: String,
    nchw: bool,
    boxes_out: String,
    scores_out: String,
    num_classes: usize,
    anchors: Vec<Anchor>,
    params: DecodeParams,
    /// Side of the square input.
    side: usize,
    /// The taps for the last frame size.
    resize: Option<Resize>,
    buf: Vec<f32>,
    times: DetectTimes,
    /// FNV-1a of the model file.
    pub id: u64,
    /// The file.
    pub path: PathBuf,
}

impl Detector {
    /// Loads the model and works out its tensors: one float input of
    /// `[1, 300, 300, 3]` or `[1, 3, 300, 300]` (or another square side:
    /// the anchors follow it), and two outputs, the box regressions
    /// `[1, anchors, 4]` and the class logits `[1, anchors, classes]`.
    pub fn load(
        library: &Path,
        path: &Path,
        threads: usize,
        params: DecodeParams,
    ) -> Result<Detector, ModelError> {
        Self::load_with(library, path, &SessionOptions::threads(threads), params)
    }

    /// [`Detector::load`] with every session option.
    pub fn load_with(
        library: &Path,
        path: &Path,
        opts: &SessionOptions,
        params: DecodeParams,
    ) -> Result<Detector, ModelError> {
        let (session, id) = open_session(library, path, opts)?;
        let load_err = |reason: String| ModelError::Load {
            path: path.to_owned(),
            reason,
        };
        let shape = |t: &ValueType| -> Option<Vec<i64>> {
            match t {
                ValueType::Tensor {
                    ty: TensorElementType::Float32,
                    shape,
                    ..
                } => Some(shape.to_vec()),
                _ => None,
            }
        };
        let not_ssd =
            |what: String| load_err(format!("not an SSD detector of the expected shape: {what}"));
        let [input] = session.inputs() else {
            return Err(not_ssd(format!("{} inputs", session.inputs().len())));
        };
        let input_name = input.name().to_owned();
        let square = |h: i64, w: i64| h == w && (MIN_INPUT..=MAX_INPUT).contains(&h);
        let (nchw, side) = match shape(input.dtype()).as_deref() {
            Some(&[_, 3, h, w]) if square(h, w) => (true, h as usize),
            Some(&[_, h, w, 3]) if square(h, w) => (false, h as usize),
            other => return Err(not_ssd(format!("input `{}` is {other:?}", input.name()))),
        };
        let anchors = anchors(&AnchorOptions {
            input_size: side,
            ..AnchorOptions::default()
        });
        // The anchor axis may be left dynamic (−1) by a re-sized model.
        let fits = |a: i64| a == anchors.len() as i64 || a == -1;
        let (mut boxes_out, mut scores_out, mut num_classes) = (None, None, 0);
        for o in session.outputs() {
            match shape(o.dtype()).as_deref() {
                Some(&[_, a, 4]) if fits(a) => boxes_out = Some(o.name().to_owned()),
                Some(&[_, a, c]) if fits(a) && c > 4 => {
                    scores_out = Some(o.name().to_owned());
                    num_classes = c as usize;
                }
                other => return Err(not_ssd(format!("output `{}` is {other:?}", o.name()))),
            }
        }
        let (Some(boxes_out), Some(scores_out)) = (boxes_out, scores_out) else {
            return Err(not_ssd(format!(
                "expected outputs [1, {n}, 4] and [1, {n}, classes]",
                n = anchors.len()
            )));
        };
        Ok(Detector {
            session,
            input: input_name,
            nchw,
            boxes_out,
            scores_out,
            num_classes,
            anchors,
            params,
            side,
            resize: None,
            buf: vec![0.0; 3 * side * side],
            times: DetectTimes::default(),
            id,
            path: path.to_owned(),
        })
    }

    /// Where the last [`Detector::detect`] spent its time.
    pub fn times(&self) -> DetectTimes {
        self.times
    }

    /// Detects in an RGB8 frame (`stride` bytes per row); boxes in frame
    /// pixels, clamped to the frame.
    pub fn detect(
        &mut self,
        data: &[u8],
        width: u32,
        height: u32,
        stride: usize,
    ) -> Result<Vec<(RawDetection, Observation)>, ModelError> {
        let (w, h) = (width as usize, height as usize);
        if w == 0 || h == 0 || stride < 3 * w || data.len() < stride * (h - 1) + 3 * w {
            return Err(ModelError::Run(format!(
                "frame {width}x{height} with stride {stride} does not fit its {} bytes",
                data.len()
            )));
        }
        let t0 = Instant::now();
        let n = self.side;
        let resize = match self.resize.take() {
            Some(r) if r.fits(w, h, n) => r,
            _ => Resize::new(w, h, n),
        };
        resize.run(data, stride, self.nchw, &mut self.buf);
        self.resize = Some(resize);
        let t1 = Instant::now();
        let dims = if self.nchw {
            [1, 3, n, n]
        } else {
            [1, n, n, 3]
        };
        let input = TensorRef::from_array_view((dims, &self.buf[..]))
            .map_err(|e| ModelError::Run(e.to_string()))?;
        let outputs = self
            .session
            .run(ort::inputs![self.input.as_str() => input])
            .map_err(|e| ModelError::Run(e.to_string()))?;
        let (_, boxes) = outputs[self.boxes_out.as_str()]
            .try_extract_tensor::<f32>()
            .map_err(|e| ModelError::Run(e.to_string()))?;
        let (_, logits) = outputs[self.scores_out.as_str()]
            .try_extract_tensor::<f32>()
            .map_err(|e| ModelError::Run(e.to_string()))?;
        let a = self.anchors.len();
        if boxes.len() != 4 * a || logits.len() != a * self.num_classes {
            return Err(ModelError::Run(format!(
                "the detector gave {} box values and {} scores for {a} anchors",
                boxes.len(),
                logits.len()
            )));
        }
        let t2 = Instant::now();
        let raw = decode(boxes, logits, self.num_classes, &self.anchors, &self.params);
        let ns = |a: Instant, b: Instant| (b - a).as_nanos() as u64;
        self.times = DetectTimes {
            preprocess_ns: ns(t0, t1),
            run_ns: ns(t1, t2),
            decode_ns: ns(t2, Instant::now()),
        };
        let (fw, fh) = (width as f32, height as f32);
        Ok(raw
            .into_iter()
            .map(|d| {
                let rect = PixelBox {
                    x0: (d.rect[0] * fw).clamp(0.0, fw),
                    y0: (d.rect[1] * fh).clamp(0.0, fh),
                    x1: (d.rect[2] * fw).clamp(0.0, fw),
                    y1: (d.rect[3] * fh).clamp(0.0, fh),
                };
                let obs = Observation {
                    rect,
                    class: actor_class(d.class),
                    score: d.score,
                };
                (d, obs)
            })
            .collect())
    }
}
