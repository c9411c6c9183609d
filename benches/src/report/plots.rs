//! The report's plots: the latency CDF and the per-stage breakdown.

use std::path::Path;

use plotters::prelude::*;

use super::{ReportError, Results};

const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Registers the plots' font once per process.
fn register_font() -> Result<(), ReportError> {
    static DONE: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    if DONE.get().is_some() {
        return Ok(());
    }
    let font = std::fs::read(FONT)
        .map_err(|e| ReportError::Plot(format!("font {FONT}: {e} (run `make setup`)")))?;
    let font: &'static [u8] = Box::leak(font.into_boxed_slice());
    plotters::style::register_font("sans-serif", FontStyle::Normal, font)
        .map_err(|_| ReportError::Plot("font is not a TrueType font".into()))?;
    let _ = DONE.set(());
    Ok(())
}

fn perr<E: std::fmt::Display>(e: E) -> ReportError {
    ReportError::Plot(e.to_string())
}

const BLUE: RGBColor = RGBColor(31, 119, 180);
const ORANGE: RGBColor = RGBColor(255, 127, 14);
const GREEN: RGBColor = RGBColor(44, 160, 44);
const RED: RGBColor = RGBColor(214, 39, 40);

/// Latency CDFs: multi-process vs monolithic at each fixed rate.
pub fn plot_latency(r: &Results, path: &Path) -> Result<(), ReportError> {
    register_font()?;
    let root = BitMapBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let all = || {
        r.pipeline
            .iter()
            .flat_map(|p| p.samples_us.iter())
            .chain(r.monolithic.iter().flat_map(|m| m.samples_us.iter()))
            .copied()
    };
    let xmin = all().fold(f64::INFINITY, f64::min).clamp(1.0, 1e6) * 0.8;
    let xmax = all().fold(xmin * 10.0, f64::max) * 1.2;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "capture → pose latency (CDF): multi-process pipeline vs one process",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(52)
        .build_cartesian_2d((xmin..xmax).log_scale(), 0f64..1f64)
        .map_err(perr)?;
    chart
        .configure_mesh()
        .x_desc("latency (µs, log scale)")
        .y_desc("share of frames")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(perr)?;
    let colors = [BLUE, ORANGE, GREEN, RED];
    let cdf = |v: &[f64]| -> Vec<(f64, f64)> {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        let n = s.len().max(1) as f64;
        s.iter()
            .enumerate()
            .map(|(i, &x)| (x.clamp(xmin, xmax), (i + 1) as f64 / n))
            .collect()
    };
    for (k, p) in r.pipeline.iter().enumerate() {
        let c = colors[k % colors.len()];
        chart
            .draw_series(LineSeries::new(cdf(&p.samples_us), c.stroke_width(3)))
            .map_err(perr)?
            .label(format!("{} fps, multi-process", p.fps))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
        if let Some(m) = r.monolithic.iter().find(|m| m.fps == p.fps) {
            chart
                .draw_series(LineSeries::new(cdf(&m.samples_us), c.stroke_width(1)))
                .map_err(perr)?
                .label(format!("{} fps, monolithic", m.fps))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(1))
                });
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(perr)?;
    root.present().map_err(perr)
}

/// Per-segment medians of each multi-process run, stacked, with the
/// monolithic median beside them.
pub fn plot_breakdown(r: &Results, path: &Path) -> Result<(), ReportError> {
    register_font()?;
    let root = BitMapBackend::new(path, (900, 360)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    // Each rate's monolithic bar right below its pipeline bar.
    let mut rows: Vec<(String, Vec<f64>)> = Vec::new();
    for p in r.pipeline.iter().rev() {
        if let Some(m) = r.monolithic.iter().find(|m| m.fps == p.fps) {
            rows.push((format!("{} fps mono", m.fps), vec![m.latency_us.p50]));
        }
        rows.push((
            format!("{} fps", p.fps),
            p.segments.iter().map(|s| s.p50_us).collect(),
        ));
    }
    let xmax = rows
        .iter()
        .map(|(_, v)| v.iter().sum::<f64>())
        .fold(100.0f64, f64::max)
        * 1.25;
    let n = rows.len();
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "median latency per segment (hop into a stage + its work)",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(110)
        .build_cartesian_2d(0f64..xmax, 0f64..n as f64)
        .map_err(perr)?;
    let labels: Vec<String> = rows.iter().map(|(l, _)| l.clone()).collect();
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(n * 2 + 1)
        .y_label_formatter(&|y| {
            let i = (*y - 0.5).round();
            if (y - 0.5 - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
                labels[i as usize].clone()
            } else {
                String::new()
            }
        })
        .x_desc("µs")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(perr)?;
    let colors = [BLUE, ORANGE, GREEN, RED];
    let seg_names: Vec<String> = r
        .pipeline
        .first()
        .map(|p| p.segments.iter().map(|s| s.name.clone()).collect())
        .unwrap_or_default();
    for (k, name) in seg_names.iter().enumerate() {
        let c = colors[k % colors.len()];
        let bars: Vec<Rectangle<(f64, f64)>> = rows
            .iter()
            .enumerate()
            .filter(|(_, (_, v))| v.len() == seg_names.len())
            .map(|(i, (_, v))| {
                let x0: f64 = v[..k].iter().sum();
                Rectangle::new(
                    [(x0, i as f64 + 0.2), (x0 + v[k], i as f64 + 0.8)],
                    c.filled(),
                )
            })
            .collect();
        chart
            .draw_series(bars)
            .map_err(perr)?
            .label(name.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled()));
    }
    let mono: Vec<Rectangle<(f64, f64)>> = rows
        .iter()
        .enumerate()
        .filter(|(_, (_, v))| v.len() == 1)
        .map(|(i, (_, v))| {
            Rectangle::new(
                [(0.0, i as f64 + 0.2), (v[0], i as f64 + 0.8)],
                RGBColor(120, 120, 120).filled(),
            )
        })
        .collect();
    chart
        .draw_series(mono)
        .map_err(perr)?
        .label("monolithic (all stages)")
        .legend(|(x, y)| {
            Rectangle::new(
                [(x, y - 5), (x + 14, y + 5)],
                RGBColor(120, 120, 120).filled(),
            )
        });
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(perr)?;
    root.present().map_err(perr)
}
