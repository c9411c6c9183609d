//! The real-camera path under several configurations, in one process:
//! decoded test-video frames through detect → crop → infer → raycast, each
//! step timed, and each configuration's detections compared with the
//! first's on the same frames (persons found, box for box; tracks; actor
//! switches). The levers of decision 0011 were measured with it:
//!
//! ```sh
//! cargo run --release -p hde-benches --example realcam -- \
//!     --variant fp32:precision=fp32 --variant int8:precision=int8 \
//!     --variant int8-every2:precision=int8,every=2
//! ```
//!
//! Frames 0–349 of `vtest.avi` by default (350–794 are reserved for
//! evaluating the heading model). Configurations are run in turn,
//! `--rounds` times over, so a change in the machine's load reaches each
//! alike; the times are the median of the rounds' medians.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Parser;
use hde_benches::realcam::{self, InProcess};
use hde_config::{Config, DetectPrecision};

/// Times the real-camera path under configurations, against the first.
#[derive(Parser)]
struct Cli {
    /// `NAME:KEY=VALUE,...` with keys precision (fp32, int8), detector (a
    /// file), threads, spinning (true, false), every, predict_first (true,
    /// false), heading (a file),
    /// heading_threads; the first is the reference.
    #[arg(long = "variant", required = true)]
    variants: Vec<String>,
    /// The base configuration (a real camera's).
    #[arg(long, default_value = "deploy/vtest.toml")]
    config: PathBuf,
    /// The video.
    #[arg(long, default_value = ".deps/media/vtest.avi")]
    video: PathBuf,
    /// Its first frames played.
    #[arg(long, default_value_t = 350)]
    frames: usize,
    /// Pace at this rate (the video's is 10 fps); 0 = back to back.
    #[arg(long, default_value_t = 0.0)]
    pace: f64,
    /// Rounds over all configurations.
    #[arg(long, default_value_t = 1)]
    rounds: usize,
    /// Frames left out of the times.
    #[arg(long, default_value_t = 10)]
    warmup: usize,
    /// libonnxruntime.so (default: the daemon's search order).
    #[arg(long)]
    ort_lib: Option<PathBuf>,
}

fn variant(base: &Config, spec: &str) -> Result<(String, Config)> {
    let (name, keys) = spec.split_once(':').unwrap_or((spec, ""));
    let mut c = base.clone();
    for kv in keys.split(',').filter(|k| !k.is_empty()) {
        let (k, v) = kv.split_once('=').context("KEY=VALUE")?;
        match k {
            "precision" => {
                c.detect.precision = match v {
                    "fp32" => DetectPrecision::Fp32,
                    "int8" => DetectPrecision::Int8,
                    _ => bail!("precision {v}"),
                }
            }
            "detector" => c.detect.model = v.to_owned(),
            "threads" => c.detect.threads = v.parse()?,
            "spinning" => c.detect.spinning = v.parse()?,
            "every" => c.detect.every = v.parse()?,
            "predict_first" => c.detect.predict_first = v.parse()?,
            "misses" => c.detect.track_max_misses = v.parse()?,
            "min_score" => c.detect.min_score = v.parse()?,
            "select" => c.detect.select = v.parse().map_err(anyhow::Error::msg)?,
            "heading" => c.model.path = v.to_owned(),
            "heading_threads" => c.model.threads = v.parse()?,
            _ => bail!("unknown key {k}"),
        }
    }
    c.validate(spec)?;
    Ok((name.to_owned(), c))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let ort = hde_model::paths::ort_library(cli.ort_lib.as_deref(), "")
        .context("ONNX Runtime library")?;
    let base = Config::load(&cli.config)?;
    let variants: Vec<(String, Config)> = cli
        .variants
        .iter()
        .map(|v| variant(&base, v))
        .collect::<Result<_>>()?;
    let frames = realcam::decode(&cli.video, cli.frames)?;
    eprintln!(
        "{} frames {}x{}; machine: {}",
        frames.data.len(),
        frames.width,
        frames.height,
        hde_benches::measure::machine().cpu
    );
    let pace = (cli.pace > 0.0).then_some(cli.pace);
    let mut runs: Vec<Vec<InProcess>> = vec![Vec::new(); variants.len()];
    for round in 0..cli.rounds {
        for (k, (name, cfg)) in variants.iter().enumerate() {
            let r = realcam::in_process(name, &frames, cfg, &ort, pace, cli.warmup)?;
            eprintln!(
                "round {round} {name}: detect p50 {:.0} µs (run {:.0}), infer {:.0}, total p50 {:.0} p99 {:.0} µs, cpu {:.0} µs/frame",
                r.steps_us.detect.p50,
                r.steps_us.detector.p50,
                r.steps_us.infer.p50,
                r.steps_us.total.p50,
                r.steps_us.total.p99,
                r.cpu_us_per_frame
            );
            runs[k].push(r);
        }
    }
    let med = |v: &[InProcess], f: &dyn Fn(&InProcess) -> f64| {
        let mut x: Vec<f64> = v.iter().map(f).collect();
        x.sort_by(f64::total_cmp);
        x[x.len() / 2]
    };
    println!("| config | preprocess | detector run | decode | tracker | crop | infer | raycast | total p50 | total p99 | CPU/frame | × first |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let first = med(&runs[0], &|r| r.steps_us.total.p50);
    for (name, v) in variants.iter().map(|v| &v.0).zip(&runs) {
        let t = med(v, &|r| r.steps_us.total.p50);
        println!(
            "| {name} | {:.0} | {:.0} | {:.0} | {:.1} | {:.0} | {:.0} | {:.1} | {t:.0} | {:.0} | {:.0} | {:.2} |",
            med(v, &|r| r.steps_us.preprocess.p50),
            med(v, &|r| r.steps_us.detector.p50),
            med(v, &|r| r.steps_us.decode.p50),
            med(v, &|r| r.steps_us.tracker.p50),
            med(v, &|r| r.steps_us.crop.p50),
            med(v, &|r| r.steps_us.infer.p50),
            med(v, &|r| r.steps_us.raycast.p50),
            med(v, &|r| r.steps_us.total.p99),
            med(v, &|r| r.cpu_us_per_frame),
            t / first
        );
    }
    println!();
    println!("| config | persons detected (ref) | matched | tracked (ref) | matched | person tracks (ref) | actor switches (ref) | poses (ref) |");
    println!("|---|---|---|---|---|---|---|---|");
    let reference = &runs[0][0].found;
    for (name, v) in variants.iter().map(|v| &v.0).zip(&runs) {
        println!(
            "{}",
            realcam::quality(&v[0].found, reference).markdown_row(name)
        );
    }
    if std::env::var_os("REALCAM_ACTORS").is_some() {
        for (name, v) in variants.iter().map(|v| &v.0).zip(&runs) {
            let mut spans: Vec<(u64, usize, usize)> = Vec::new();
            for (i, f) in v[0].found.iter().enumerate() {
                match spans.last_mut() {
                    Some(s) if s.0 == f.actor => s.2 = i,
                    _ => spans.push((f.actor, i, i)),
                }
            }
            let text: Vec<String> = spans
                .iter()
                .map(|(a, i, j)| format!("{a}@{i}-{j}"))
                .collect();
            eprintln!("{name} actors: {}", text.join(" "));
        }
    }
    Ok(())
}
