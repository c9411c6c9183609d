//! `hde-bench`: runs the transport, inference, end-to-end and real-camera
//! benchmarks and writes `benches/REPORT.md` with its plots. `make bench` runs the
//! criterion kernels first and then `hde-bench all`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Parser;
use hde_benches::e2e::{self, E2eOptions};
use hde_benches::report::{self, Results};
use hde_benches::transport::{self, Transport};
use hde_benches::{inference, measure, realcam};
use hde_config::{Config, DetectPrecision};

/// Latency benchmarks of hde against baselines measured in the same run.
#[derive(Parser)]
#[command(name = "hde-bench", version, about)]
struct Cli {
    /// Folder for REPORT.md, the plots and results/results.json.
    #[arg(long, default_value = "benches")]
    out: PathBuf,
    /// Criterion's output folder (for the kernel medians).
    #[arg(long, env = "CRITERION_HOME", default_value = "target/criterion")]
    criterion: PathBuf,
    /// The `hde` binary (default: beside this one).
    #[arg(long)]
    hde: Option<PathBuf>,
    /// libonnxruntime.so (default: the daemon's search order).
    #[arg(long)]
    ort_lib: Option<PathBuf>,
    /// The default heading model (default: the daemon's search order).
    #[arg(long)]
    model: Option<PathBuf>,
    /// More models for the inference table (e.g. other width multipliers).
    #[arg(long = "extra-model")]
    extra_models: Vec<PathBuf>,
    /// Length of the fixed-rate end-to-end runs, seconds.
    #[arg(long, default_value_t = 120.0)]
    seconds: f64,
    /// Length of each monolithic baseline run, seconds (one thread, no
    /// queues to overflow: its distribution settles sooner).
    #[arg(long, default_value_t = 60.0)]
    baseline_seconds: f64,
    /// Length of each rate-search run, seconds.
    #[arg(long, default_value_t = 8.0)]
    search_seconds: f64,
    /// Rates tried by the search, fps.
    #[arg(long, value_delimiter = ',', default_value = "60,90,120,180,240,300")]
    search: Vec<f64>,
    /// Hops per transport measurement at full rate.
    #[arg(long, default_value_t = 2000)]
    hops: usize,
    /// Hops per transport measurement at 30 Hz.
    #[arg(long, default_value_t = 150)]
    paced_hops: usize,
    /// Replay-set size of the synthetic source.
    #[arg(long, default_value_t = 60)]
    prerender: u32,
    /// Write the report even if a step failed (the failure is reported).
    #[arg(long)]
    keep_going: bool,
    /// The real camera's video (its decoded frames are replayed).
    #[arg(long, default_value = ".deps/media/vtest.avi")]
    video: PathBuf,
    /// The real camera's configuration (`[camera]`, `[detect]`, `[model]`).
    #[arg(long, default_value = "deploy/vtest.toml")]
    video_config: PathBuf,
    /// The video's first frames played (0-349: 350-794 of vtest.avi are
    /// reserved for evaluating the heading model).
    #[arg(long, default_value_t = 350)]
    video_frames: usize,
    /// The rate they are played at (vtest.avi's own).
    #[arg(long, default_value_t = 10.0)]
    video_fps: f64,
    /// Rounds of `hde run` over the real-camera configurations.
    #[arg(long, default_value_t = 2)]
    video_rounds: usize,
    /// Only the real-camera step (into `--out`, e.g. benches/results/realcam).
    #[arg(long)]
    real_camera_only: bool,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let hde = measure::hde_binary(cli.hde.as_deref()).map_err(anyhow::Error::msg)?;
    let ort = hde_model::paths::ort_library(cli.ort_lib.as_deref(), "")
        .context("ONNX Runtime library (run `make setup`)")?;
    let model =
        hde_model::paths::model(cli.model.as_deref(), "").context("default heading model")?;
    let machine = measure::machine();
    eprintln!(
        "machine: {} × {}, load {:.2}",
        machine.cores, machine.cpu, machine.load_1m
    );
    let tag = format!("hdebench{}", std::process::id());
    let runs = Runs {
        cli: &cli,
        hde: &hde,
        ort: &ort,
        model: &model,
        tag: &tag,
    };
    let mut failures = Vec::new();
    let (mut transport, mut infer, mut pipeline, mut mono, mut search) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    if !cli.real_camera_only {
        transport = measure_transport(&cli, &tag)?;
        infer = measure_inference(&cli, &ort, &model)?;
        (pipeline, mono) = runs.end_to_end(&mut failures)?;
        search = runs.rate_search();
    }
    let real_camera = match runs.real_camera() {
        Ok(r) => Some(r),
        Err(e) if cli.keep_going => {
            failures.push(format!("real camera: {e:#}"));
            None
        }
        Err(e) => return Err(e.context("real camera")),
    };

    let results = Results {
        machine,
        date: measure::utc_date(),
        transport,
        inference: infer,
        pipeline,
        monolithic: mono,
        rate_search: search,
        kernels: report::criterion_medians(&cli.criterion),
        real_camera,
    };
    write(&cli.out, &results, &failures)?;
    for h in report::headline(&results) {
        println!("{h}");
    }
    if !failures.is_empty() {
        bail!("some steps failed: {}", failures.join("; "));
    }
    Ok(())
}

/// Step 1, transport: one frame hop, each transport at full rate and at 30 Hz.
fn measure_transport(cli: &Cli, tag: &str) -> Result<Vec<transport::HopResult>> {
    let mut transport = Vec::new();
    for (label, size) in [("720p", (1280, 720)), ("1080p", (1920, 1080))] {
        for (period, hops) in [
            (None, cli.hops),
            (Some(Duration::from_micros(33_333)), cli.paced_hops),
        ] {
            let rs = transport::measure_interleaved(
                &[
                    Transport::Iceoryx2,
                    Transport::Iceoryx2HeaderOnly,
                    Transport::Socket,
                    Transport::Memcpy,
                ],
                label,
                size,
                hops,
                hops / 50 + 5,
                period,
                &format!("{tag}t{}", transport.len()),
                5,
            )
            .with_context(|| format!("transport {label}"))?;
            for r in rs {
                eprintln!(
                    "transport {label} {:>5} {:?}: p50 {:.1} µs p99 {:.1} µs",
                    if period.is_some() { "30 Hz" } else { "full" },
                    r.transport,
                    r.latency_us.p50,
                    r.latency_us.p99
                );
                transport.push(r);
            }
        }
    }
    Ok(transport)
}

/// Step 2, inference: each model on one and two threads.
fn measure_inference(cli: &Cli, ort: &Path, model: &Path) -> Result<Vec<inference::InferResult>> {
    let mut infer = Vec::new();
    for m in std::iter::once(model).chain(cli.extra_models.iter().map(PathBuf::as_path)) {
        for threads in [1, 2] {
            let r = inference::measure(ort, m, threads, 300, 30)
                .with_context(|| format!("inference {}", m.display()))?;
            eprintln!(
                "inference {} x{threads}: p50 {:.0} µs",
                r.model, r.latency_us.p50
            );
            infer.push(r);
        }
    }
    Ok(infer)
}

/// What the end-to-end runs share.
struct Runs<'a> {
    cli: &'a Cli,
    hde: &'a Path,
    ort: &'a Path,
    model: &'a Path,
    tag: &'a str,
}

impl Runs<'_> {
    /// A run of `seconds` at `fps`, the `k`-th of this benchmark.
    fn opts(&self, fps: f64, seconds: f64, k: usize) -> E2eOptions {
        E2eOptions {
            hde: self.hde.to_owned(),
            fps,
            seconds,
            warmup_s: (seconds * 0.1).clamp(1.0, 5.0),
            prerender: self.cli.prerender,
            prefix: format!("{}e{k}", self.tag),
            model: Some(self.model.to_owned()),
            ort: Some(self.ort.to_owned()),
        }
    }

    /// Step 3, end to end at fixed rates, each with its monolithic baseline;
    /// with `--keep-going` a failed pipeline run is noted in `failures`.
    fn end_to_end(
        &self,
        failures: &mut Vec<String>,
    ) -> Result<(Vec<e2e::PipelineResult>, Vec<e2e::MonoResult>)> {
        let cli = self.cli;
        let mut pipeline = Vec::new();
        let mut mono = Vec::new();
        for (k, fps) in [30.0, 60.0].into_iter().enumerate() {
            let o = self.opts(fps, cli.seconds, k);
            match e2e::pipeline(&o) {
                Ok(p) => {
                    eprintln!(
                        "pipeline {fps} fps: {} frames, {} missing, p50 {:.0} µs p99 {:.0} µs",
                        p.frames, p.missing, p.latency_us.p50, p.latency_us.p99
                    );
                    pipeline.push(p);
                }
                Err(e) if cli.keep_going => failures.push(format!("pipeline {fps} fps: {e}")),
                Err(e) => return Err(e).context(format!("pipeline at {fps} fps")),
            }
            let b = self.opts(fps, cli.baseline_seconds.min(cli.seconds), k);
            let m = e2e::monolithic(&b, self.ort, self.model)
                .with_context(|| format!("monolithic at {fps} fps"))?;
            eprintln!(
                "monolithic {fps} fps: p50 {:.0} µs p99 {:.0} µs",
                m.latency_us.p50, m.latency_us.p99
            );
            mono.push(m);
        }
        Ok((pipeline, mono))
    }

    /// Step 5, the real camera: the video's decoded frames through detect →
    /// crop → infer → raycast, today's fp32 path (the baseline) against the
    /// shipped defaults, through `hde run` and in one process, and the
    /// other levers in one process.
    fn real_camera(&self) -> Result<realcam::RealCamera> {
        let cli = self.cli;
        let base = Config::load(&cli.video_config)
            .with_context(|| format!("{}", cli.video_config.display()))?;
        let with = |f: &dyn Fn(&mut Config)| {
            let mut c = base.clone();
            f(&mut c);
            c
        };
        let today = with(&|c| {
            c.detect.precision = DetectPrecision::Fp32;
            (c.detect.threads, c.detect.spinning) = (1, true);
            (c.detect.every, c.detect.predict_first) = (1, false);
        });
        let lever = |name: &str, f: &dyn Fn(&mut Config)| (name.to_owned(), with(f));
        let int8_first = lever("int8, boxes predicted first", &|c| {
            c.detect.precision = DetectPrecision::Int8;
            c.detect.predict_first = true;
        });
        let configs = [
            ("fp32, boxes wait (today)".to_owned(), today.clone()),
            ("default".to_owned(), base.clone()),
            int8_first,
        ];
        let levers = [
            lever("int8, boxes wait", &|c| {
                c.detect.precision = DetectPrecision::Int8;
                c.detect.predict_first = false;
            }),
            lever("fp32, every 2nd frame, predicted first", &|c| {
                c.detect.precision = DetectPrecision::Fp32;
                (c.detect.every, c.detect.predict_first) = (2, true);
            }),
            lever("int8, every 2nd frame, predicted first", &|c| {
                c.detect.precision = DetectPrecision::Int8;
                (c.detect.every, c.detect.predict_first) = (2, true);
            }),
        ];
        let replay = std::env::temp_dir().join(format!("{}-replay", self.tag));
        let o = realcam::RealCameraOptions {
            hde: self.hde,
            ort: self.ort,
            video: &cli.video,
            frames: cli.video_frames,
            fps: cli.video_fps,
            rounds: cli.video_rounds,
            prefix: &format!("{}v", self.tag),
            replay: &replay,
        };
        let r = realcam::measure(&o, &configs, &levers)?;
        for c in &r.configs {
            eprintln!(
                "real camera {}: p50 {:.0} µs p99 {:.0} µs, detect {:.0} µs CPU/frame",
                c.name, c.latency_us.p50, c.latency_us.p99, c.detect_cpu_us_per_frame
            );
        }
        Ok(r)
    }

    /// Step 4, the highest sustainable rate: short runs up the `--search` rates
    /// until one is not sustained.
    fn rate_search(&self) -> Vec<(f64, bool)> {
        let cli = self.cli;
        let mut search = Vec::new();
        for (k, &fps) in cli.search.iter().enumerate() {
            let o = self.opts(fps, cli.search_seconds, 10 + k);
            let ok = match e2e::pipeline(&o) {
                Ok(p) => {
                    let ok = p.missing == 0
                        && p.dropped == 0
                        && p.frames > 0
                        && p.pace < 1.05
                        && p.latency_us.p99 < 3.0 * 1e6 / fps;
                    eprintln!(
                        "search {fps} fps: missing {} dropped {} pace {:.3} p99 {:.0} µs → {}",
                        p.missing,
                        p.dropped,
                        p.pace,
                        p.latency_us.p99,
                        if ok { "sustained" } else { "not sustained" }
                    );
                    ok
                }
                Err(e) => {
                    eprintln!("search {fps} fps: {e}");
                    false
                }
            };
            search.push((fps, ok));
            if !ok {
                break;
            }
        }
        search
    }
}

fn write(out: &Path, r: &Results, failures: &[String]) -> Result<()> {
    let res = out.join("results");
    std::fs::create_dir_all(&res).with_context(|| format!("creating {}", res.display()))?;
    std::fs::write(
        res.join("results.json"),
        serde_json::to_string_pretty(r).context("serialising results")?,
    )
    .context("writing results.json")?;
    if !r.pipeline.is_empty() {
        report::plot_latency(r, &out.join("latency.png")).context("latency plot")?;
        report::plot_breakdown(r, &out.join("breakdown.png")).context("breakdown plot")?;
    }
    // The hand-written reading of the figures lives beside the report.
    let analysis = std::fs::read_to_string(out.join("analysis.md")).unwrap_or_default();
    let mut md = report::markdown(
        r,
        "make bench        # criterion kernels, then hde-bench all (about 18 minutes)\n\
         make bench-quick  # the same with short runs, to check the harness",
        &analysis,
    );
    if !failures.is_empty() {
        md.push_str("\n## Failed steps\n\n");
        for f in failures {
            md.push_str(&format!("* {f}\n"));
        }
    }
    std::fs::write(out.join("REPORT.md"), md).context("writing REPORT.md")?;
    eprintln!("wrote {}", out.join("REPORT.md").display());
    Ok(())
}
