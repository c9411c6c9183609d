//! The person / vehicle detector's session: SSD-MobileNetV2 (Open Images v4)
//! through ONNX Runtime, its tensors checked at load, decoded by
//! [`hde_vision::detection`] (pure, tested without a runtime).

use std::path::{Path, PathBuf};

use hde_shm_types::PixelBox;
use hde_vision::detection::{
    actor_class, anchors, decode, preprocess, Anchor, AnchorOptions, DecodeParams, RawDetection,
    INPUT_SIZE,
};
use hde_vision::tracker::Observation;
use ort::session::Session;
use ort::value::{TensorElementType, TensorRef, ValueType};

use crate::heading::{open_session, ModelError};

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
    buf: Vec<f32>,
    /// FNV-1a of the model file.
    pub id: u64,
    /// The file.
    pub path: PathBuf,
}

impl Detector {
    /// Loads the model and works out its tensors: one float input of
    /// `[1, 300, 300, 3]` or `[1, 3, 300, 300]`, and two outputs, the box
    /// regressions `[1, anchors, 4]` and the class logits
    /// `[1, anchors, classes]`.
    pub fn load(
        library: &Path,
        path: &Path,
        threads: usize,
        params: DecodeParams,
    ) -> Result<Detector, ModelError> {
        let (session, id) = open_session(library, path, threads)?;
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
        let s = INPUT_SIZE as i64;
        let input_name = input.name().to_owned();
        let nchw = match shape(input.dtype()).as_deref() {
            Some([_, 3, h, w]) if *h == s && *w == s => true,
            Some([_, h, w, 3]) if *h == s && *w == s => false,
            other => return Err(not_ssd(format!("input `{}` is {other:?}", input.name()))),
        };
        let anchors = anchors(&AnchorOptions::default());
        let (mut boxes_out, mut scores_out, mut num_classes) = (None, None, 0);
        for o in session.outputs() {
            match shape(o.dtype()).as_deref() {
                Some([_, a, 4]) if *a == anchors.len() as i64 => {
                    boxes_out = Some(o.name().to_owned())
                }
                Some([_, a, c]) if *a == anchors.len() as i64 && *c > 4 => {
                    scores_out = Some(o.name().to_owned());
                    num_classes = *c as usize;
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
            buf: vec![0.0; 3 * INPUT_SIZE * INPUT_SIZE],
            id,
            path: path.to_owned(),
        })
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
        preprocess(data, w, h, stride, self.nchw, &mut self.buf);
        let n = INPUT_SIZE;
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
        let raw = decode(boxes, logits, self.num_classes, &self.anchors, &self.params);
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
