//! `benches/REPORT.md` and its plots from the results of one `hde-bench all`
//! run (and the criterion kernel estimates of the same `make bench`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::e2e::{MonoResult, PipelineResult};
use crate::inference::InferResult;
use crate::measure::Machine;
use crate::realcam::RealCamera;
use crate::transport::{HopResult, Transport};

mod markdown;
mod plots;
mod realcam;

pub use markdown::markdown;
pub use plots::{plot_breakdown, plot_latency};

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
    /// The real camera (decoded test-video frames through detect).
    pub real_camera: Option<RealCamera>,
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
    if let Some(rc) = &r.real_camera {
        v.extend(realcam::headline(rc));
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
    if let Some(rc) = &r.real_camera {
        v.extend(realcam::targets(rc));
    }
    v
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
            real_camera: None,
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
