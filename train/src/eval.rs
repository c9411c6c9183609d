//! The paper's metrics: MSE between output and ground-truth `(cos, sin)`,
//! AngleDiff (mean absolute angular difference) and accuracy at π/8 and
//! π/4, overall and per class; through burn (validation during training) or
//! through ONNX Runtime on an exported model (the daemon's own path).

use std::path::Path;

use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::data::{push_tensor, Augment, Dataset};
use crate::net::HeadingNet;

/// Metrics of one class (or of all samples).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ClassMetrics {
    /// Labeled samples evaluated.
    pub n: usize,
    /// Mean over samples of ½‖(cos, sin) − (ĉos, ŝin)‖² (per component).
    pub mse: f64,
    /// Mean absolute angular difference, radians.
    pub angle_diff_rad: f64,
    /// The same in degrees.
    pub angle_diff_deg: f64,
    /// Share with angular difference < π/8 (22.5°).
    pub acc_22_5: f64,
    /// Share with angular difference < π/4 (45°).
    pub acc_45: f64,
}

/// Metrics overall and per class.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// All labeled samples.
    pub all: ClassMetrics,
    /// Persons.
    pub person: ClassMetrics,
    /// Cars.
    pub car: ClassMetrics,
}

#[derive(Default)]
struct Acc {
    n: usize,
    se: f64,
    ad: f64,
    a8: usize,
    a4: usize,
}

impl Acc {
    fn add(&mut self, pred: [f32; 2], theta: f32) {
        let (c, s) = (theta.cos() as f64, theta.sin() as f64);
        self.se += 0.5 * ((pred[0] as f64 - c).powi(2) + (pred[1] as f64 - s).powi(2));
        let d = hde_scene::wrap_angle((pred[1] as f64).atan2(pred[0] as f64) - theta as f64).abs();
        self.ad += d;
        self.a8 += (d < std::f64::consts::FRAC_PI_8) as usize;
        self.a4 += (d < std::f64::consts::FRAC_PI_4) as usize;
        self.n += 1;
    }
    fn done(&self) -> ClassMetrics {
        let n = self.n.max(1) as f64;
        ClassMetrics {
            n: self.n,
            mse: self.se / n,
            angle_diff_rad: self.ad / n,
            angle_diff_deg: (self.ad / n).to_degrees(),
            acc_22_5: self.a8 as f64 / n,
            acc_45: self.a4 as f64 / n,
        }
    }
}

/// Metrics of predictions `(cos, sin)` for the labeled crops of `data`, in
/// order.
pub fn metrics(data: &Dataset, preds: &[[f32; 2]]) -> Metrics {
    let (mut all, mut person, mut car) = (Acc::default(), Acc::default(), Acc::default());
    for (c, p) in data.crops.iter().filter(|c| c.theta.is_some()).zip(preds) {
        let t = c.theta.unwrap_or_default();
        all.add(*p, t);
        match c.class {
            1 => person.add(*p, t),
            2 => car.add(*p, t),
            _ => {}
        }
    }
    Metrics {
        all: all.done(),
        person: person.done(),
        car: car.done(),
    }
}

/// Evaluates a burn model (in validation mode) on the labeled crops.
pub fn evaluate_burn(model: &HeadingNet, data: &Dataset, device: &Device) -> Metrics {
    let labeled: Vec<&crate::data::Crop> =
        data.crops.iter().filter(|c| c.theta.is_some()).collect();
    let mut preds = Vec::with_capacity(labeled.len());
    let s = hde_shm_types::CROP_SIZE;
    for chunk in labeled.chunks(32) {
        let mut x = Vec::new();
        for c in chunk {
            push_tensor(&mut x, &c.pixels, Augment::NONE);
        }
        let t = Tensor::<4>::from_data(TensorData::new(x, [chunk.len(), 3, s, s]), device);
        let out: Vec<f32> = model
            .forward(t)
            .into_data()
            .try_to_vec()
            .unwrap_or_default();
        preds.extend(out.chunks_exact(2).map(|p| [p[0], p[1]]));
    }
    metrics(data, &preds)
}

/// Evaluates an exported ONNX model through ONNX Runtime, the daemon's path.
pub fn evaluate_onnx(
    ort_library: &Path,
    model: &Path,
    data: &Dataset,
) -> Result<Metrics, hde_daemon::model::ModelError> {
    let mut m = hde_daemon::model::HeadingModel::load(ort_library, model, 2)?;
    let mut preds = Vec::new();
    let mut x = Vec::new();
    for c in data.crops.iter().filter(|c| c.theta.is_some()) {
        x.clear();
        push_tensor(&mut x, &c.pixels, Augment::NONE);
        preds.push(m.run(&x)?);
    }
    Ok(metrics(data, &preds))
}
