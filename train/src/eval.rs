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

impl Metrics {
    /// `("all", …)`, `("person", …)`, `("car", …)`: the rows of a report.
    pub fn rows(&self) -> [(&'static str, &ClassMetrics); 3] {
        [
            ("all", &self.all),
            ("person", &self.person),
            ("car", &self.car),
        ]
    }
}

#[derive(Default)]
struct Acc {
    n: usize,
    se: f64,
    ad: f64,
    a8: usize,
    a4: usize,
}

/// Absolute angular difference, radians in [0, π], between the heading of
/// a prediction `(cos, sin)` and θ.
fn angle_error(pred: [f32; 2], theta: f32) -> f64 {
    hde_scene::wrap_angle((pred[1] as f64).atan2(pred[0] as f64) - theta as f64).abs()
}

impl Acc {
    fn add(&mut self, pred: [f32; 2], theta: f32) {
        let (c, s) = (theta.cos() as f64, theta.sin() as f64);
        self.se += 0.5 * ((pred[0] as f64 - c).powi(2) + (pred[1] as f64 - s).powi(2));
        let d = angle_error(pred, theta);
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

/// Predictions of an exported ONNX model through ONNX Runtime (the
/// daemon's path) for the labeled crops of `data`, in order.
pub fn predict_onnx(
    ort_library: &Path,
    model: &Path,
    data: &Dataset,
) -> Result<Vec<[f32; 2]>, hde_model::heading::ModelError> {
    let mut m = hde_model::heading::HeadingModel::load(ort_library, model, 2)?;
    let mut preds = Vec::new();
    let mut x = Vec::new();
    for c in data.crops.iter().filter(|c| c.theta.is_some()) {
        x.clear();
        push_tensor(&mut x, &c.pixels, Augment::NONE);
        preds.push(m.run(&x)?);
    }
    Ok(preds)
}

/// Evaluates an exported ONNX model through ONNX Runtime, the daemon's path.
pub fn evaluate_onnx(
    ort_library: &Path,
    model: &Path,
    data: &Dataset,
) -> Result<Metrics, hde_model::heading::ModelError> {
    Ok(metrics(data, &predict_onnx(ort_library, model, data)?))
}

/// How one sequence fared: where a model's errors come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SequenceMetrics {
    /// Sequence id.
    pub sequence: u32,
    /// Class of its actor.
    pub class: String,
    /// Labeled crops.
    pub n: usize,
    /// Share within π/8.
    pub acc_22_5: f64,
    /// Share off by more than 135° (front and back confused).
    pub flips: f64,
    /// Median absolute error, degrees.
    pub median_deg: f64,
}

/// Per-sequence breakdown of predictions `(cos, sin)` for the labeled crops
/// of `data`, in order (as [`metrics`] takes them).
pub fn per_sequence(data: &Dataset, preds: &[[f32; 2]]) -> Vec<SequenceMetrics> {
    // (sequence, class, errors in degrees); a sequence's crops are contiguous.
    let mut groups: Vec<(u32, crate::data::Class, Vec<f64>)> = Vec::new();
    let labeled = data.crops.iter().filter_map(|c| c.theta.map(|t| (c, t)));
    for ((c, theta), p) in labeled.zip(preds) {
        let d = angle_error(*p, theta).to_degrees();
        match groups.last_mut() {
            Some((seq, _, errs)) if *seq == c.sequence => errs.push(d),
            _ => groups.push((c.sequence, c.class, vec![d])),
        }
    }
    groups
        .into_iter()
        .map(|(sequence, class, mut errs)| {
            errs.sort_by(f64::total_cmp);
            let n = errs.len();
            let share =
                |hit: fn(f64) -> bool| errs.iter().filter(|&&e| hit(e)).count() as f64 / n as f64;
            SequenceMetrics {
                sequence,
                class: crate::data::class_name(class).to_owned(),
                n,
                acc_22_5: share(|e| e < 22.5),
                flips: share(|e| e > 135.0),
                median_deg: if n % 2 == 1 {
                    errs[n / 2]
                } else {
                    0.5 * (errs[n / 2 - 1] + errs[n / 2])
                },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Crop;

    fn crop(sequence: u32, class: u8, theta: Option<f32>) -> Crop {
        Crop {
            pixels: Vec::new(),
            theta,
            class,
            sequence,
            frame: 0,
            source: 0,
            landmarks: None,
            file: None,
        }
    }

    #[test]
    fn per_sequence_counts_hits_flips_and_medians_of_each_sequence() {
        let data = Dataset {
            crops: vec![
                crop(0, 1, Some(0.0)),
                crop(0, 1, None), // unlabeled: not scored, not in preds
                crop(0, 1, Some(0.0)),
                crop(0, 1, Some(0.0)),
                crop(3, 2, Some(1.0)),
                crop(3, 2, Some(1.0)),
            ],
        };
        let at = |deg: f64| {
            let r = deg.to_radians();
            [r.cos() as f32, r.sin() as f32]
        };
        let car = |off: f64| at(1.0f64.to_degrees() + off);
        // Person: 10° off, a flip (170°), 40° off; car: 5° and −60° off.
        let preds = [at(10.0), at(170.0), at(-40.0), car(5.0), car(-60.0)];
        let s = per_sequence(&data, &preds);
        assert_eq!(s.len(), 2);
        assert_eq!(
            (s[0].sequence, s[0].class.as_str(), s[0].n),
            (0, "person", 3)
        );
        assert!((s[0].acc_22_5 - 1.0 / 3.0).abs() < 1e-9);
        assert!((s[0].flips - 1.0 / 3.0).abs() < 1e-9);
        assert!((s[0].median_deg - 40.0).abs() < 1e-3, "{}", s[0].median_deg);
        assert_eq!((s[1].sequence, s[1].class.as_str(), s[1].n), (3, "car", 2));
        assert!((s[1].acc_22_5 - 0.5).abs() < 1e-9 && s[1].flips == 0.0);
        assert!((s[1].median_deg - 32.5).abs() < 1e-3, "{}", s[1].median_deg);
        // The same predictions through the class metrics agree on the hits.
        let m = metrics(&data, &preds);
        assert!((m.all.acc_22_5 - 2.0 / 5.0).abs() < 1e-9);
    }
}
