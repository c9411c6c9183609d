//! The paper's Table II on real video: a model trained on synthetic scenes
//! scored on real people as it is, then fine-tuned on real footage with
//! its labels only (supervised) and with its labels plus the continuity
//! loss on the recorded sequences (semi-supervised), each with every label
//! and with only a few labels per video.
//!
//! Every run starts from the same weights (`base.init`), trains on the
//! same folders with the same mix, seed and iterations; only the label
//! budget of the real folders and λ differ. The synthetic folders keep
//! their labels (they keep the cars from getting worse). Scored on the
//! validation set by the plain network (burn), as the training curves.

use std::fmt::Write as _;
use std::path::PathBuf;

use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::data::Dataset;
use crate::eval::Metrics;
use crate::train::{TrainConfig, TrainError, Trainer};

/// How many labels each real folder keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Budget {
    /// Every label.
    All,
    /// This many per folder (per video), spread over its labelled crops.
    PerVideo(usize),
}

impl Budget {
    /// "all", "6 per video".
    pub fn name(self) -> String {
        match self {
            Budget::All => "all".into(),
            Budget::PerVideo(n) => format!("{n} per video"),
        }
    }
}

/// One row of the table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Row {
    /// "synthetic only", "SL fine-tune", "SSL fine-tune".
    pub method: String,
    /// The real folders' label budget (`None`: no fine-tune).
    pub budget: Option<Budget>,
    /// Real labels used.
    pub real_labels: usize,
    /// On the validation set, at the end.
    pub val: Metrics,
    /// Training seconds.
    pub seconds: f64,
}

/// Keeps `n` labels of `data`, spread evenly over its labelled crops in
/// sequence order (the first of each of `n` equal stretches); the rest
/// become unlabelled.
pub fn keep_spread(data: &mut Dataset, n: usize) {
    let labeled = data.labeled();
    let m = labeled.len();
    let keep: std::collections::BTreeSet<usize> = (0..n.min(m))
        .map(|k| labeled[k * m / n.min(m).max(1)])
        .collect();
    for i in labeled {
        if !keep.contains(&i) {
            data.crops[i].theta = None;
        }
    }
}

/// The folders of the fine-tune: each with whether it is real footage
/// (its labels follow the budget) or synthetic (kept).
#[derive(Debug, Clone)]
pub struct Folders {
    /// `(dataset, real)` in `--data` order (the mix follows it).
    pub folders: Vec<(Dataset, bool)>,
}

impl Folders {
    fn with_budget(&self, budget: Budget) -> (Dataset, usize) {
        let mut all = Dataset::default();
        let mut real = 0;
        for (k, (d, is_real)) in self.folders.iter().enumerate() {
            let mut d = d.clone();
            if *is_real {
                if let Budget::PerVideo(n) = budget {
                    keep_spread(&mut d, n);
                }
                real += d.labeled().len();
            }
            d.set_source(k as u16);
            all.append(d);
        }
        (all, real)
    }
}

/// The runs: `(method, budget, semi)`.
pub fn plan(few: usize) -> Vec<(&'static str, Budget, bool)> {
    let mut v = Vec::new();
    for b in [Budget::All, Budget::PerVideo(few)] {
        v.push(("SL fine-tune", b, false));
        v.push(("SSL fine-tune", b, true));
    }
    v
}

/// The folder of one run under the work folder.
pub fn run_id(budget: Budget, semi: bool) -> String {
    let b = match budget {
        Budget::All => "all".to_owned(),
        Budget::PerVideo(n) => format!("{n}-per-video"),
    };
    format!("{b}-{}", if semi { "ssl" } else { "sl" })
}

/// Scores `base.init` as it is, then trains (or resumes, or reads back:
/// each run checkpoints into `work/<run id>/`) every run of [`plan`].
pub fn real_table(
    folders: &Folders,
    val: &Dataset,
    base: &TrainConfig,
    few: usize,
    work: &std::path::Path,
    mut report: impl FnMut(&Row),
) -> Result<Vec<Row>, TrainError> {
    let init = base
        .init
        .clone()
        .ok_or_else(|| TrainError::Config("Table II fine-tunes a model: give --init".into()))?;
    let untouched = Trainer::new(
        TrainConfig {
            iterations: 0,
            init: Some(init),
            ..base.clone()
        },
        None,
    )?;
    let first = Row {
        method: "synthetic only (no fine-tune)".into(),
        budget: None,
        real_labels: 0,
        val: crate::eval::evaluate_burn(&untouched.model.valid(), val, &Device::default()),
        seconds: 0.0,
    };
    report(&first);
    let mut rows = vec![first];
    for (method, budget, semi) in plan(few) {
        let (data, real_labels) = folders.with_budget(budget);
        let cfg = TrainConfig {
            sequence: if semi { base.sequence.max(3) } else { 0 },
            lambda: if semi { base.lambda } else { 0.0 },
            ..base.clone()
        };
        let dir: PathBuf = work.join(run_id(budget, semi));
        let mut t = Trainer::new(cfg, Some(&dir))?;
        t.run(&data, val, Some(&dir), |_, _, _| {}, |_| {})?;
        let val = t.curve.last().map(|p| p.val.clone()).unwrap_or_else(|| {
            crate::eval::evaluate_burn(&t.model.valid(), val, &Device::default())
        });
        let row = Row {
            method: method.into(),
            budget: Some(budget),
            real_labels,
            val,
            seconds: t.seconds,
        };
        report(&row);
        rows.push(row);
    }
    Ok(rows)
}

/// The Markdown table.
pub fn table(rows: &[Row]) -> String {
    let mut s = String::from(
        "| method | real labels | val MSE | AngleDiff (deg) | acc < 22.5° | acc < 45° | train s |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let v = &r.val.all;
        let labels = match r.budget {
            None => "—".to_owned(),
            Some(b) => format!("{} ({})", r.real_labels, b.name()),
        };
        let _ = writeln!(
            s,
            "| {} | {labels} | {:.4} | {:.1} | {:.3} | {:.3} | {:.0} |",
            r.method, v.mse, v.angle_diff_deg, v.acc_22_5, v.acc_45, r.seconds
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Crop;

    fn data(seqs: u32, frames: u32) -> Dataset {
        let mut d = Dataset::default();
        for s in 0..seqs {
            for f in 0..frames {
                d.crops.push(Crop {
                    pixels: Vec::new(),
                    theta: Some(0.1 * f as f32),
                    class: 1,
                    sequence: s,
                    frame: f,
                    source: 0,
                    landmarks: None,
                    file: None,
                });
            }
        }
        d
    }

    #[test]
    fn a_few_labels_are_spread_over_the_video_and_synthetic_folders_keep_theirs() {
        let mut d = data(3, 10);
        keep_spread(&mut d, 6);
        let kept: Vec<(u32, u32)> = d
            .crops
            .iter()
            .filter(|c| c.theta.is_some())
            .map(|c| (c.sequence, c.frame))
            .collect();
        assert_eq!(kept, [(0, 0), (0, 5), (1, 0), (1, 5), (2, 0), (2, 5)]);
        let folders = Folders {
            folders: vec![
                (data(2, 10), false),
                (data(3, 10), true),
                (data(1, 4), true),
            ],
        };
        let (all, real) = folders.with_budget(Budget::PerVideo(6));
        assert_eq!(real, 6 + 4, "a video with fewer labels keeps them all");
        assert_eq!(all.labeled().len(), 20 + 10);
        let sources: Vec<u16> = all.crops.iter().map(|c| c.source).collect();
        assert_eq!(sources.iter().filter(|&&s| s == 2).count(), 4);
        let (_, real) = folders.with_budget(Budget::All);
        assert_eq!(real, 34);
    }

    #[test]
    fn the_plan_and_its_folders() {
        let p = plan(6);
        assert_eq!(p.len(), 4);
        let ids: Vec<String> = p.iter().map(|(_, b, s)| run_id(*b, *s)).collect();
        assert_eq!(
            ids,
            ["all-sl", "all-ssl", "6-per-video-sl", "6-per-video-ssl"]
        );
        let row = Row {
            method: "SSL fine-tune".into(),
            budget: Some(Budget::PerVideo(6)),
            real_labels: 12,
            val: Metrics::default(),
            seconds: 3.0,
        };
        assert!(table(&[row]).contains("| SSL fine-tune | 12 (6 per video) |"));
    }
}
