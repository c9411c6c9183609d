//! The label-efficiency experiment of the paper's Figure 4 on synthetic
//! data: supervised vs semi-supervised training with a fraction of the
//! labels, same steps and seeds; a Markdown table and a PNG of the
//! validation loss curves.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::Dataset;
use crate::train::{CurvePoint, TrainConfig, TrainError, Trainer};

/// Font used for the plot's text (Debian's fonts-dejavu-core, installed by
/// setup).
pub const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// One training run of the experiment.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Run {
    /// Share of labels kept.
    pub fraction: f64,
    /// Semi-supervised (continuity loss on) or supervised.
    pub semi: bool,
    /// Labels actually used.
    pub labels: usize,
    /// Validation curve.
    pub curve: Vec<CurvePoint>,
    /// Training seconds.
    pub seconds: f64,
}

impl Run {
    /// "semi-supervised, 10 %".
    pub fn name(&self) -> String {
        format!(
            "{}, {}% labels",
            if self.semi {
                "semi-supervised"
            } else {
                "supervised"
            },
            self.fraction * 100.0
        )
    }
}

/// How [`label_efficiency`] carries out its trainings.
#[derive(Debug, Clone)]
pub struct Execution {
    /// Work folder: each run checkpoints into `<work>/<run id>/` every
    /// `checkpoint_every` iterations and a later call resumes it where it
    /// stopped (a finished run is read back, not trained again). `None`
    /// keeps everything in memory.
    pub work: Option<PathBuf>,
    /// Checkpoint interval with a work folder.
    pub checkpoint_every: u64,
    /// Only the runs with these ids ([`run_id`]); `None`: all. Separate
    /// processes sharing one work folder split the experiment this way
    /// (burn's autodiff keeps process-wide state, so trainings in threads
    /// of one process are not reproducible; in processes they are).
    pub only: Option<Vec<String>>,
}

impl Default for Execution {
    fn default() -> Self {
        Execution {
            work: None,
            checkpoint_every: 50,
            only: None,
        }
    }
}

/// The runs of the experiment in the order they are reported: each
/// fraction supervised, then semi-supervised.
pub fn plan(fractions: &[f64]) -> Vec<(f64, bool)> {
    fractions
        .iter()
        .flat_map(|&f| [(f, false), (f, true)])
        .collect()
}

/// The folder name of one run in the work folder: `labels-10-semi`.
pub fn run_id(fraction: f64, semi: bool) -> String {
    format!(
        "labels-{}-{}",
        fraction * 100.0,
        if semi { "semi" } else { "supervised" }
    )
}

/// The training configuration of one run of the experiment.
fn run_config(base: &TrainConfig, semi: bool, checkpoint_every: u64) -> TrainConfig {
    TrainConfig {
        sequence: if semi { base.sequence.max(3) } else { 0 },
        lambda: if semi { base.lambda } else { 0.0 },
        checkpoint_every,
        ..base.clone()
    }
}

/// Trains (or resumes, or reads back) one run.
fn one_run(
    data: &Dataset,
    val: &Dataset,
    base: &TrainConfig,
    (fraction, semi): (f64, bool),
    exec: &Execution,
    step: &mut impl FnMut(u64),
) -> Result<Run, TrainError> {
    let dir = exec.work.as_ref().map(|w| w.join(run_id(fraction, semi)));
    let cfg = run_config(
        base,
        semi,
        if dir.is_some() {
            exec.checkpoint_every
        } else {
            0
        },
    );
    if let Some(d) = &dir {
        if let Some(old) = Trainer::checkpoint_state(d)?.map(|s| s.config) {
            if old != cfg {
                return Err(TrainError::Checkpoint {
                    path: d.clone(),
                    message: format!(
                        "holds a run with other settings ({}); delete the folder or pass another --work",
                        differences(&old, &cfg)
                    ),
                });
            }
        }
    }
    let mut d = data.clone();
    d.keep_labels(fraction, base.seed);
    let mut t = Trainer::new(cfg, dir.as_deref())?;
    step(t.iteration);
    t.run(&d, val, dir.as_deref(), |_, _, _| step(1), |_| {})?;
    Ok(Run {
        fraction,
        semi,
        labels: d.labeled().len(),
        curve: t.curve.clone(),
        seconds: t.seconds,
    })
}

/// "iterations 300 (now 3000), lr 0.002 (now 0.001)".
fn differences(old: &TrainConfig, new: &TrainConfig) -> String {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(old), serde_json::to_value(new))
    else {
        return "unreadable settings".into();
    };
    let diffs: Vec<String> = a
        .iter()
        .filter(|(k, v)| b.get(*k) != Some(v))
        .map(|(k, v)| match b.get(k) {
            Some(n) => format!("{k} {v} (now {n})"),
            None => format!("{k} {v}"),
        })
        .collect();
    diffs.join(", ")
}

/// Runs supervised and semi-supervised training for each label fraction
/// (those `exec.only` names). `base` gives iterations, seed, α, λ;
/// `report(run)` after each run, `step(n)` with the iterations done since
/// the last call (a resumed run first reports the ones it had done). Runs
/// come back in [`plan`]'s order.
pub fn label_efficiency(
    data: &Dataset,
    val: &Dataset,
    base: &TrainConfig,
    fractions: &[f64],
    exec: &Execution,
    mut report: impl FnMut(&Run),
    mut step: impl FnMut(u64),
) -> Result<Vec<Run>, TrainError> {
    let specs = plan(fractions);
    if let Some(only) = &exec.only {
        let ids: Vec<String> = specs.iter().map(|&(f, s)| run_id(f, s)).collect();
        if let Some(unknown) = only.iter().find(|o| !ids.contains(o)) {
            return Err(TrainError::Config(format!(
                "{unknown:?} is no run of this experiment (its runs: {})",
                ids.join(", ")
            )));
        }
    }
    let mut runs = Vec::new();
    for spec in specs {
        if let Some(only) = &exec.only {
            if !only.contains(&run_id(spec.0, spec.1)) {
                continue;
            }
        }
        let run = one_run(data, val, base, spec, exec, &mut step)?;
        report(&run);
        runs.push(run);
    }
    Ok(runs)
}

/// Plotting failed.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub struct PlotError {
    path: String,
    message: String,
}

/// Draws the validation-MSE curves of `runs` into a PNG.
pub fn plot(runs: &[Run], path: &Path) -> Result<(), PlotError> {
    let err = |m: String| PlotError {
        path: path.display().to_string(),
        message: m,
    };
    let font =
        std::fs::read(FONT).map_err(|e| err(format!("font {FONT}: {e} (run `make setup`)")))?;
    let font: &'static [u8] = Box::leak(font.into_boxed_slice());
    plotters::style::register_font("sans-serif", FontStyle::Normal, font)
        .map_err(|_| err("font is not a TrueType font".into()))?;
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let max_it = runs
        .iter()
        .flat_map(|r| r.curve.iter().map(|p| p.iteration))
        .max()
        .unwrap_or(1);
    let max_mse = runs
        .iter()
        .flat_map(|r| r.curve.iter().map(|p| p.val.all.mse))
        .fold(0.1f64, f64::max)
        * 1.05;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Validation MSE: supervised (thin) vs semi-supervised (thick)",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0u64..max_it, 0f64..max_mse)
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("iteration")
        .y_desc("validation MSE (cos, sin)")
        .draw()
        .map_err(|e| err(e.to_string()))?;
    let colors = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
    ];
    let mut fractions: Vec<f64> = runs.iter().map(|r| r.fraction).collect();
    fractions.dedup();
    for r in runs {
        let ci = fractions.iter().position(|&f| f == r.fraction).unwrap_or(0) % colors.len();
        let color = colors[ci];
        let width = if r.semi { 3 } else { 1 };
        chart
            .draw_series(LineSeries::new(
                r.curve.iter().map(|p| (p.iteration, p.val.all.mse)),
                color.stroke_width(width),
            ))
            .map_err(|e| err(e.to_string()))?
            .label(r.name())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(width))
            });
    }
    chart
        .configure_series_labels()
        // Every curve starts near the zero prediction's 0.5 and falls to
        // the right: the lower left stays free.
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))
}

/// The Markdown table of the final validation metrics.
pub fn table(runs: &[Run]) -> String {
    let mut s = String::from(
        "| labels | method | labeled crops | val MSE | AngleDiff (deg) | acc < 22.5° | acc < 45° | train s |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in runs {
        let Some(last) = r.curve.last() else { continue };
        let v = &last.val.all;
        let _ = writeln!(
            s,
            "| {}% | {} | {} | {:.4} | {:.1} | {:.3} | {:.3} | {:.0} |",
            r.fraction * 100.0,
            if r.semi {
                "semi-supervised"
            } else {
                "supervised"
            },
            r.labels,
            v.mse,
            v.angle_diff_deg,
            v.acc_22_5,
            v.acc_45,
            r.seconds
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{ClassMetrics, Metrics};

    fn run(fraction: f64, semi: bool, scale: f64) -> Run {
        Run {
            fraction,
            semi,
            labels: (1000.0 * fraction) as usize,
            curve: (1..=10)
                .map(|i| CurvePoint {
                    iteration: i * 10,
                    train_mse: 0.0,
                    train_continuity: 0.0,
                    train_aux: 0.0,
                    val: Metrics {
                        all: ClassMetrics {
                            n: 100,
                            mse: scale / i as f64,
                            acc_22_5: 0.1 * i as f64 / scale,
                            ..ClassMetrics::default()
                        },
                        ..Metrics::default()
                    },
                })
                .collect(),
            seconds: 12.0,
        }
    }

    #[test]
    fn report_table_and_plot_are_written() {
        let runs = vec![
            run(1.0, false, 1.0),
            run(1.0, true, 0.8),
            run(0.1, false, 1.5),
            run(0.1, true, 1.2),
        ];
        let t = table(&runs);
        assert_eq!(t.lines().count(), 2 + runs.len());
        assert!(
            t.contains("| 10% | semi-supervised | 100 | 0.1200 |"),
            "{t}"
        );
        let path = std::env::temp_dir().join(format!("hde-plot-{}.png", std::process::id()));
        plot(&runs, &path).expect("plot (needs fonts-dejavu-core from `make setup`)");
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(
            bytes.len() > 5000,
            "a near-empty image: {} bytes",
            bytes.len()
        );
    }
}
