//! `benches/REPORT.md` and its plots from the results of one `hde-bench all`
//! run (and the criterion kernel estimates of the same `make bench`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::e2e::{MonoResult, PipelineResult};
use crate::inference::InferResult;
use crate::measure::Machine;
use crate::transport::{HopResult, Transport};

/// Everything one run measured.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    /// Where it ran.
    pub machine: Machine,
    /// UTC date of the run.
    pub date: String,
    /// Transport hops.
    pub transport: Vec<HopResult>,
    /// Inference.
    pub inference: Vec<InferResult>,
    /// Multi-process pipeline runs at fixed rates.
    pub pipeline: Vec<PipelineResult>,
    /// Monolithic baseline at the same rates.
    pub monolithic: Vec<MonoResult>,
    /// The rate search: (fps, sustained).
    pub rate_search: Vec<(f64, bool)>,
    /// Criterion kernel medians.
    pub kernels: Vec<Kernel>,
}

/// One criterion benchmark's median.
#[derive(Debug, Clone, Serialize)]
pub struct Kernel {
    /// `crop/720p/hde/large` and so on.
    pub id: String,
    /// Median time, µs.
    pub median_us: f64,
}

/// Reading results or drawing failed.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// File I/O.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// Plotting.
    #[error("plot: {0}")]
    Plot(String),
}

#[derive(Deserialize)]
struct CriterionBenchmark {
    full_id: String,
}

#[derive(Deserialize)]
struct CriterionEstimate {
    point_estimate: f64,
}

#[derive(Deserialize)]
struct CriterionEstimates {
    median: CriterionEstimate,
}

/// Medians of every criterion benchmark under `dir` (criterion's output
/// folder), sorted by id.
pub fn criterion_medians(dir: &Path) -> Vec<Kernel> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                if p.file_name().is_some_and(|n| n == "new") {
                    let b = std::fs::read_to_string(p.join("benchmark.json")).ok();
                    let s = std::fs::read_to_string(p.join("estimates.json")).ok();
                    if let (Some(b), Some(s)) = (b, s) {
                        if let (Ok(b), Ok(s)) = (
                            serde_json::from_str::<CriterionBenchmark>(&b),
                            serde_json::from_str::<CriterionEstimates>(&s),
                        ) {
                            out.push(Kernel {
                                id: b.full_id,
                                median_us: s.median.point_estimate / 1e3,
                            });
                        }
                    }
                } else {
                    stack.push(p);
                }
            }
        }
    }
    out.sort_by(|a, b| a.id.cmp(&b.id));
    out
}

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

fn hop<'a>(r: &'a Results, t: Transport, frame: &str, paced: bool) -> Option<&'a HopResult> {
    r.transport
        .iter()
        .find(|h| h.transport == t && h.frame == frame && (h.period_us > 0) == paced)
}

fn kernel(r: &Results, id: &str) -> Option<f64> {
    r.kernels.iter().find(|k| k.id == id).map(|k| k.median_us)
}

/// The headline figures, one line each (also quoted in the README).
pub fn headline(r: &Results) -> Vec<String> {
    let mut v = Vec::new();
    if let Some(s) = hop(r, Transport::Socket, "720p", false) {
        let socket = s.latency_us.p50;
        if let Some(i) = hop(r, Transport::Iceoryx2, "720p", false) {
            v.push(format!(
                "720p frame hop, full rate: iceoryx2 {:.1} µs vs Unix socket {socket:.0} µs median — **{:.0}× faster**",
                i.latency_us.p50,
                socket / i.latency_us.p50
            ));
        }
        if let Some(i) = hop(r, Transport::Iceoryx2HeaderOnly, "720p", false) {
            v.push(format!(
                "the same hop touching no page of the frame (as `crop` reads a frame: header and box only): iceoryx2 {:.1} µs — **{:.0}× faster** than the socket",
                i.latency_us.p50,
                socket / i.latency_us.p50
            ));
        }
    }
    for p in &r.pipeline {
        if let Some(m) = r.monolithic.iter().find(|m| m.fps == p.fps) {
            v.push(format!(
                "{} fps end to end: multi-process median {:.0} µs, p99 {:.0} µs vs monolithic {:.0} / {:.0} µs — the split costs **{:+.0} µs** median ({:.2}×), {:+.0} µs at p99",
                p.fps,
                p.latency_us.p50,
                p.latency_us.p99,
                m.latency_us.p50,
                m.latency_us.p99,
                p.latency_us.p50 - m.latency_us.p50,
                p.latency_us.p50 / m.latency_us.p50,
                p.latency_us.p99 - m.latency_us.p99
            ));
        }
    }
    if let (Some(ours), Some(base)) = (
        kernel(r, "crop/1080p/hde/large"),
        kernel(r, "crop/1080p/image/large"),
    ) {
        v.push(format!(
            "crop kernel, large box in a 1080p frame: {ours:.0} µs vs `image` crate {base:.0} µs — **{:.1}× faster**",
            base / ours
        ));
    }
    if let Some(max) = r
        .rate_search
        .iter()
        .filter(|(_, ok)| *ok)
        .map(|(f, _)| *f)
        .reduce(f64::max)
    {
        v.push(format!(
            "highest sustained rate (every frame a pose, latency bounded): **{max:.0} fps**"
        ));
    }
    v
}

/// One target of the benchmark issue: what it asks, what this run
/// measured, and whether it was met.
#[derive(Debug, Clone, Serialize)]
pub struct Target {
    /// The goal.
    pub goal: String,
    /// The measured figure.
    pub measured: String,
    /// Met?
    pub met: bool,
}

/// The targets, judged on this run's numbers.
pub fn targets(r: &Results) -> Vec<Target> {
    let mut v = Vec::new();
    if let (Some(i), Some(s)) = (
        hop(r, Transport::Iceoryx2, "720p", false),
        hop(r, Transport::Socket, "720p", false),
    ) {
        let ratio = s.latency_us.p50 / i.latency_us.p50;
        v.push(Target {
            goal: "iceoryx2 720p hop ≥ 40× faster than the socket (full rate, median)".into(),
            measured: format!("{ratio:.1}×"),
            met: ratio >= 40.0,
        });
    }
    if let (Some(p), Some(m)) = (
        r.pipeline.iter().find(|p| p.fps == 30.0),
        r.monolithic.iter().find(|m| m.fps == 30.0),
    ) {
        let d50 = p.latency_us.p50 - m.latency_us.p50;
        let d99 = p.latency_us.p99 - m.latency_us.p99;
        v.push(Target {
            goal: "30 fps: multi-process median within 300 µs of monolithic".into(),
            measured: format!("{d50:+.0} µs"),
            met: d50 <= 300.0,
        });
        v.push(Target {
            goal: "30 fps: multi-process p99 within 2 ms of monolithic".into(),
            measured: format!("{:+.2} ms", d99 / 1e3),
            met: d99 <= 2000.0,
        });
    }
    if let (Some(ours), Some(base)) = (
        kernel(r, "crop/1080p/hde/large"),
        kernel(r, "crop/1080p/image/large"),
    ) {
        v.push(Target {
            goal: "crop kernel ≤ 150 µs, large box, 1080p".into(),
            measured: format!("{ours:.0} µs"),
            met: ours <= 150.0,
        });
        v.push(Target {
            goal: "crop kernel ≥ 5× faster than the `image` crate".into(),
            measured: format!("{:.1}×", base / ours),
            met: base / ours >= 5.0,
        });
    }
    for fps in [30.0, 60.0] {
        if let Some(p) = r.pipeline.iter().find(|p| p.fps == fps) {
            v.push(Target {
                goal: format!("no dropped frame at {fps} fps over the run"),
                measured: format!(
                    "{} dropped, {} missing at the planner, of {} frames in {:.0} s",
                    p.dropped,
                    p.missing,
                    p.frames,
                    p.frames as f64 / fps
                ),
                met: p.dropped == 0 && p.missing == 0,
            });
        }
    }
    if let Some(p) = r.pipeline.iter().find(|p| p.fps == 30.0) {
        let cpu: f64 = p
            .processes
            .iter()
            .filter(|x| x.name != "infer")
            .map(|x| x.cpu_percent)
            .sum();
        v.push(Target {
            goal: "whole daemon < 15 % of one core at 30 fps, excluding inference".into(),
            measured: format!("{cpu:.1} %"),
            met: cpu < 15.0,
        });
    }
    v
}

/// The Markdown report; `analysis` (hand-written Markdown, kept in
/// `benches/analysis.md`) follows the targets table.
pub fn markdown(r: &Results, commands: &str, analysis: &str) -> String {
    let mut s = String::new();
    let m = &r.machine;
    let _ = writeln!(s, "# hde benchmark report\n");
    let _ = writeln!(
        s,
        "Generated by `make bench` on {} — {} × {} (load {:.2} at start), Linux {}. \
         Every figure below was measured in the same run as its baseline; ratios compare \
         numbers from this run only.\n",
        r.date, m.cores, m.cpu, m.load_1m, m.kernel
    );
    let _ = writeln!(s, "## Headline\n");
    for h in headline(r) {
        let _ = writeln!(s, "* {h}");
    }
    let _ = writeln!(s, "\n| target | this run | |\n|---|---|---|");
    for t in targets(r) {
        let verdict = if t.met { "met" } else { "**missed**" };
        let _ = writeln!(s, "| {} | {} | {verdict} |", t.goal, t.measured);
    }
    if !analysis.trim().is_empty() {
        let _ = writeln!(s, "\n{}", analysis.trim());
    }
    let _ = writeln!(
        s,
        "\n![latency CDF](latency.png)\n\n![per-stage breakdown](breakdown.png)\n"
    );

    let _ = writeln!(s, "## 1. Transport: one frame hop\n");
    let _ = writeln!(
        s,
        "Producer thread → consumer thread. iceoryx2 uses the `frames` service exactly as the \
         stages open it (loan, write header, send, notify → wake, receive, read); the socket \
         copies the frame into and out of the kernel; `memcpy` is one copy in one thread. \
         Producer and consumer touch one byte per 4 KiB page in every case (see \
         `benches/src/transport.rs`). *Full rate*: the next frame leaves when the previous was \
         read; *30 Hz*: frames leave on a 33.3 ms period (every hop wakes a sleeping consumer). \
         CPU: both threads, per hop.\n"
    );
    let _ = writeln!(
        s,
        "| frame | rate | transport | median µs | p99 µs | max µs | CPU µs/hop | socket : this |\n|---|---|---|---|---|---|---|---|"
    );
    for h in &r.transport {
        let sock = hop(r, Transport::Socket, &h.frame, h.period_us > 0);
        let ratio = sock.map_or(String::new(), |s| {
            format!("{:.1}×", s.latency_us.p50 / h.latency_us.p50)
        });
        let _ = writeln!(
            s,
            "| {} | {} | {:?} | {:.1} | {:.1} | {:.1} | {:.1} | {} |",
            h.frame,
            if h.period_us > 0 { "30 Hz" } else { "full" },
            h.transport,
            h.latency_us.p50,
            h.latency_us.p99,
            h.latency_us.max,
            h.cpu_us_per_hop,
            ratio
        );
    }

    let _ = writeln!(s, "\n## 2. Crop kernel (criterion medians)\n");
    let _ = writeln!(
        s,
        "Crop + square pad + resize to 192×192 + normalise to f32 NCHW. `hde` is \
         `hde_vision::crop::crop_into` (bilinear point sampling straight into the output); \
         `image` is the same job with the `image` crate (crop, paste on a grey square, \
         `resize` with `FilterType::Triangle`, convert). Boxes: small 20×40 px, medium \
         100×200 px, large 0.45·h × 0.9·h.\n"
    );
    let _ = writeln!(
        s,
        "| frame | box | hde µs | image µs | image : hde |\n|---|---|---|---|---|"
    );
    for f in ["720p", "1080p"] {
        for b in ["small", "medium", "large"] {
            let ours = kernel(r, &format!("crop/{f}/hde/{b}"));
            let base = kernel(r, &format!("crop/{f}/image/{b}"));
            if let (Some(o), Some(b2)) = (ours, base) {
                let _ = writeln!(s, "| {f} | {b} | {o:.1} | {b2:.1} | {:.1}× |", b2 / o);
            }
        }
    }
    for k in r.kernels.iter().filter(|k| !k.id.starts_with("crop/")) {
        let _ = writeln!(s, "\nOther kernel: `{}` {:.2} µs.", k.id, k.median_us);
    }

    let _ = writeln!(s, "\n## 3. Inference (ONNX Runtime, batch 1)\n");
    let _ = writeln!(
        s,
        "| model | size | threads | median µs | p99 µs | CPU µs/run |\n|---|---|---|---|---|---|"
    );
    for i in &r.inference {
        let _ = writeln!(
            s,
            "| {} | {:.2} MB | {} | {:.0} | {:.0} | {:.0} |",
            i.model,
            i.bytes as f64 / 1e6,
            i.threads,
            i.latency_us.p50,
            i.latency_us.p99,
            i.cpu_us_per_run
        );
    }

    let _ = writeln!(s, "\n## 4. End to end: capture → pose at the planner\n");
    let _ = writeln!(
        s,
        "`hde run` with the replayed synthetic source (640×480, `synthetic.prerender`), the \
         default model, one process per stage; the benchmark subscribes to `actor_pose` like \
         a planner. The monolithic baseline runs the same functions (crop kernel, \
         `HeadingModel::run`, `raycast::solve`) in one thread at the same rate, from the \
         same frames. Statistics leave out the first seconds (warm-up).\n"
    );
    let _ = writeln!(
        s,
        "| rate | frames | poses | missing | dropped | restarts | pace | median µs | p99 µs | max µs | monolithic median / p99 µs | split costs (median / p99) |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for p in &r.pipeline {
        let m = r.monolithic.iter().find(|m| m.fps == p.fps);
        let (mono, cost) = m.map_or((String::new(), String::new()), |m| {
            (
                format!("{:.0} / {:.0}", m.latency_us.p50, m.latency_us.p99),
                format!(
                    "{:+.0} µs / {:+.0} µs",
                    p.latency_us.p50 - m.latency_us.p50,
                    p.latency_us.p99 - m.latency_us.p99
                ),
            )
        });
        let _ = writeln!(
            s,
            "| {} fps | {} | {} | {} | {} | {} | {:.3} | {:.0} | {:.0} | {:.0} | {} | {} |",
            p.fps,
            p.frames,
            p.poses_received,
            p.missing,
            p.dropped,
            p.restarts,
            p.pace,
            p.latency_us.p50,
            p.latency_us.p99,
            p.latency_us.max,
            mono,
            cost
        );
    }
    for p in &r.pipeline {
        let _ = writeln!(
            s,
            "\nPer segment at {} fps (segment = hop into the stage + its work; work from the \
             stage's stats):\n\n| segment | median µs | p99 µs | stage work median µs | hop ≈ µs |\n|---|---|---|---|---|",
            p.fps
        );
        for g in &p.segments {
            let (w, hop) = g.work_p50_us.map_or(("—".into(), "—".into()), |w| {
                (format!("{w:.0}"), format!("{:.0}", (g.p50_us - w).max(0.0)))
            });
            let _ = writeln!(
                s,
                "| {} | {:.0} | {:.0} | {} | {} |",
                g.name, g.p50_us, g.p99_us, w, hop
            );
        }
    }
    if !r.rate_search.is_empty() {
        let _ = writeln!(
            s,
            "\nRate search (short runs; sustained = every frame gave a pose, capture kept pace \
             within 5 %, p99 below 3 frame periods): {}",
            r.rate_search
                .iter()
                .map(|(f, ok)| format!("{f:.0} fps {}", if *ok { "✓" } else { "✗" }))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }

    let _ = writeln!(s, "\n## 5. Resources at 30 fps\n");
    if let Some(p) = r.pipeline.iter().find(|p| p.fps == 30.0) {
        let _ = writeln!(
            s,
            "| process | CPU % of one core | RSS MB | own (anon) MB | files MB | shared memory touched MB |\n|---|---|---|---|---|---|"
        );
        let mb = |b: u64| b as f64 / 1048576.0;
        let mut total = 0.0;
        let mut excl_infer = 0.0;
        for pr in &p.processes {
            total += pr.cpu_percent;
            if pr.name != "infer" {
                excl_infer += pr.cpu_percent;
            }
            let _ = writeln!(
                s,
                "| {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
                pr.name,
                pr.cpu_percent,
                mb(pr.resident.total),
                mb(pr.resident.anon),
                mb(pr.resident.file),
                mb(pr.resident.shmem)
            );
        }
        let _ = writeln!(
            s,
            "\nWhole daemon: **{total:.1} %** of one core; without inference **{excl_infer:.1} %**. \
             Shared memory of the instance: {:.1} MB of segments ({:.1} MB allocated). The \
             capture process's own memory includes its replay set.",
            mb(p.shm_bytes.0),
            mb(p.shm_bytes.1)
        );
    }
    let _ = writeln!(s, "\n## Regenerate\n\n```\n{commands}\n```");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::e2e::{ProcessResources, Segment};
    use crate::measure::{Distribution, Resident};

    fn dist(p50: f64) -> Distribution {
        Distribution::of(&[p50 * 0.8, p50, p50, p50 * 1.1, p50 * 2.0])
    }

    fn results() -> Results {
        let hop = |t, us| HopResult {
            transport: t,
            frame: "720p".into(),
            bytes: 2_764_800,
            period_us: 0,
            hops: 5,
            latency_us: dist(us),
            cpu_us_per_hop: us,
            samples_us: Vec::new(),
        };
        Results {
            machine: crate::measure::machine(),
            date: "today".into(),
            transport: vec![hop(Transport::Iceoryx2, 5.0), hop(Transport::Socket, 300.0)],
            inference: Vec::new(),
            pipeline: vec![PipelineResult {
                fps: 30.0,
                frames: 100,
                poses_received: 100,
                missing: 0,
                dropped: 0,
                restarts: 0,
                pace: 1.0,
                latency_us: dist(1500.0),
                segments: vec![
                    Segment {
                        name: "capture→crop".into(),
                        p50_us: 200.0,
                        p99_us: 400.0,
                        work_p50_us: Some(150.0),
                    },
                    Segment {
                        name: "crop→infer".into(),
                        p50_us: 1200.0,
                        p99_us: 2000.0,
                        work_p50_us: Some(1100.0),
                    },
                ],
                processes: vec![
                    ProcessResources {
                        name: "capture".into(),
                        cpu_percent: 2.0,
                        resident: Resident::default(),
                    },
                    ProcessResources {
                        name: "infer".into(),
                        cpu_percent: 5.0,
                        resident: Resident::default(),
                    },
                ],
                shm_bytes: (1 << 20, 1 << 19),
                samples_us: vec![1400.0, 1500.0, 1600.0],
            }],
            monolithic: vec![MonoResult {
                fps: 30.0,
                frames: 100,
                latency_us: dist(1300.0),
                cpu_us_per_frame: 1300.0,
                samples_us: vec![1200.0, 1300.0, 1400.0],
            }],
            rate_search: vec![(120.0, true), (200.0, false)],
            kernels: vec![
                Kernel {
                    id: "crop/1080p/hde/large".into(),
                    median_us: 120.0,
                },
                Kernel {
                    id: "crop/1080p/image/large".into(),
                    median_us: 9000.0,
                },
            ],
        }
    }

    #[test]
    fn targets_are_judged_on_the_numbers() {
        let t = targets(&results());
        let get = |g: &str| t.iter().find(|t| t.goal.contains(g)).unwrap();
        assert!(get("40×").met && get("40×").measured == "60.0×");
        assert!(get("within 300 µs").met && get("within 300 µs").measured == "+200 µs");
        assert!(get("≤ 150 µs").met && get("5× faster").measured == "75.0×");
        assert!(get("15 %").met && get("15 %").measured == "2.0 %");
        assert!(get("at 30 fps over").met);
    }

    #[test]
    fn report_and_plots_are_written() {
        let r = results();
        let md = markdown(&r, "make bench", "Reading: fine.");
        assert!(md.contains("| 720p | full | Iceoryx2 | 5.0 |"), "{md}");
        assert!(md.contains("Reading: fine."));
        assert!(md.contains("highest sustained rate"));
        assert!(md.contains("**120 fps**"));
        let dir = std::env::temp_dir().join(format!("hde-bench-report-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        plot_latency(&r, &dir.join("l.png")).expect("plot (needs fonts-dejavu-core)");
        plot_breakdown(&r, &dir.join("b.png")).expect("plot");
        let sizes: Vec<u64> = ["l.png", "b.png"]
            .iter()
            .map(|f| std::fs::metadata(dir.join(f)).unwrap().len())
            .collect();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(sizes.iter().all(|&s| s > 5_000), "{sizes:?}");
    }
}
