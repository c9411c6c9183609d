//! The real-camera benchmark's runs: the replay folder, `hde run` over
//! it, and each configuration's figures together.

use std::path::Path;

use hde_config::{Config, DetectMode};
use hde_shm_types::Stage;
use serde::Serialize;

use super::{decode, in_process, quality, Frames, InProcess, Quality, RealcamError};
use crate::e2e::{self, PipelineResult};
use crate::measure::Distribution;

/// Writes `frames` as `NNNNN.ppm` into `dir` (created; emptied of earlier
/// PPM files first), the replay set of [`pipeline`].
pub fn write_replay(frames: &Frames, dir: &Path) -> Result<(), RealcamError> {
    let err = |e: std::io::Error| RealcamError::Replay {
        path: dir.to_owned(),
        reason: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(err)?;
    for e in std::fs::read_dir(dir).map_err(err)?.flatten() {
        if e.path().extension().is_some_and(|x| x == "ppm") {
            std::fs::remove_file(e.path()).map_err(err)?;
        }
    }
    for (i, px) in frames.data.iter().enumerate() {
        let mut bytes = format!("P6\n{} {}\n255\n", frames.width, frames.height).into_bytes();
        bytes.extend_from_slice(px);
        std::fs::write(dir.join(format!("{i:05}.ppm")), bytes).map_err(err)?;
    }
    Ok(())
}

/// The capture → pose segments of the real-camera path.
pub const SEGMENTS: [(&str, Stage, Option<Stage>); 5] = [
    ("capture→detect", Stage::Capture, Some(Stage::Detect)),
    ("detect→crop", Stage::Detect, Some(Stage::Crop)),
    ("crop→infer", Stage::Crop, Some(Stage::Infer)),
    ("infer→raycast", Stage::Infer, Some(Stage::Raycast)),
    ("raycast→planner", Stage::Raycast, None),
];

/// `cfg` (a real camera's: `[camera]`, `[detect]`, `[model]`) playing the
/// PPM folder `replay` at `fps` under `hde run`, with its own `prefix`.
pub fn pipeline_config(cfg: &Config, replay: &Path, fps: f64, prefix: &str) -> Config {
    let mut c = cfg.clone();
    c.instance.prefix = prefix.to_owned();
    c.instance.iceoryx2_prefix = format!("{prefix}_");
    c.source.uri = format!("images:{}", replay.display());
    c.source.fps = fps;
    c.source.realtime = true;
    c.source.looping = false;
    c.detect.mode = DetectMode::On;
    c
}

/// Plays `frames` frames of the replay folder through `hde run` with `cfg`
/// (from [`pipeline_config`]) and measures capture → pose, per segment.
pub fn pipeline(
    hde: &Path,
    cfg: Config,
    frames: u64,
    warmup_s: f64,
) -> Result<PipelineResult, RealcamError> {
    let fps = cfg.source.fps;
    Ok(e2e::pipeline_with(
        hde,
        cfg,
        frames,
        fps,
        warmup_s,
        &[],
        &SEGMENTS,
    )?)
}

/// One configuration of the real-camera benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct ConfigRun {
    /// Label.
    pub name: String,
    /// Its `[detect]` and `[model]` choices, in words.
    pub settings: String,
    /// `hde run` over the replayed frames, one per round.
    pub pipeline: Vec<PipelineResult>,
    /// Capture → pose over every round's poses, µs.
    pub latency_us: Distribution,
    /// The detect stage's CPU per frame in the pipeline, µs (median of
    /// the rounds).
    pub detect_cpu_us_per_frame: f64,
    /// The same stages in one process, back to back: each step.
    pub in_process: InProcess,
    /// Its detections against the baseline's, same frames.
    pub quality: Quality,
}

/// The real-camera benchmark: the baseline first.
#[derive(Debug, Clone, Serialize)]
pub struct RealCamera {
    /// The video.
    pub video: String,
    /// Frames played (its first).
    pub frames: usize,
    /// Frame size.
    pub size: (u32, u32),
    /// The rate they were played at.
    pub fps: f64,
    /// Baseline, then the others.
    pub configs: Vec<ConfigRun>,
    /// Configurations measured in one process only (the levers), with
    /// their quality against the baseline.
    pub levers: Vec<(String, InProcess, Quality)>,
}

/// What the real-camera benchmark runs.
pub struct RealCameraOptions<'a> {
    /// `hde`.
    pub hde: &'a Path,
    /// libonnxruntime.
    pub ort: &'a Path,
    /// The video and how many of its first frames.
    pub video: &'a Path,
    /// Frames.
    pub frames: usize,
    /// Its rate.
    pub fps: f64,
    /// Rounds of pipeline runs over the configurations.
    pub rounds: usize,
    /// Unique prefix.
    pub prefix: &'a str,
    /// Where the replay set is written (removed afterwards).
    pub replay: &'a Path,
}

/// `[detect]` and `[model]` of `c`, in words.
pub fn settings(c: &Config) -> String {
    let d = &c.detect;
    let model = Path::new(&c.model.path)
        .file_name()
        .map_or_else(|| "default".into(), |f| f.to_string_lossy().into_owned());
    format!(
        "detector {}{}, {} thread{}, every {}, {}; heading {model}",
        d.precision,
        if d.model.is_empty() {
            String::new()
        } else {
            format!(" ({})", d.model)
        },
        d.threads,
        if d.threads == 1 { "" } else { "s" },
        d.every,
        if d.predict_first {
            "boxes predicted first"
        } else {
            "boxes wait for the detection"
        }
    )
}

/// Runs `configs` (name, config; the first is the baseline) through
/// `hde run` and in one process, and `levers` in one process only.
pub fn measure(
    o: &RealCameraOptions<'_>,
    configs: &[(String, Config)],
    levers: &[(String, Config)],
) -> Result<RealCamera, RealcamError> {
    let frames = decode(o.video, o.frames)?;
    let n = frames.data.len();
    let inproc = |(name, cfg): &(String, Config)| in_process(name, &frames, cfg, o.ort, None, 10);
    let mut runs: Vec<InProcess> = configs.iter().map(inproc).collect::<Result<_, _>>()?;
    let lever_runs: Vec<InProcess> = levers.iter().map(inproc).collect::<Result<_, _>>()?;
    write_replay(&frames, o.replay)?;
    let mut pipelines: Vec<Vec<PipelineResult>> = vec![Vec::new(); configs.len()];
    let result = (|| {
        for round in 0..o.rounds {
            for (k, (_, cfg)) in configs.iter().enumerate() {
                let prefix = format!("{}r{round}c{k}", o.prefix);
                let c = pipeline_config(cfg, o.replay, o.fps, &prefix);
                pipelines[k].push(pipeline(o.hde, c, n as u64, 2.0)?);
            }
        }
        Ok::<(), RealcamError>(())
    })();
    let _ = std::fs::remove_dir_all(o.replay);
    result?;
    let reference = runs[0].found.clone();
    let mut out = Vec::new();
    for (((name, cfg), ip), p) in configs.iter().zip(runs.drain(..)).zip(pipelines) {
        let pooled: Vec<f64> = p
            .iter()
            .flat_map(|r| r.samples_us.iter().copied())
            .collect();
        let mut cpu: Vec<f64> = p
            .iter()
            .filter_map(|r| r.processes.iter().find(|x| x.name == "detect"))
            .map(|x| x.cpu_percent / 100.0 * 1e6 / o.fps)
            .collect();
        cpu.sort_by(f64::total_cmp);
        out.push(ConfigRun {
            name: name.clone(),
            settings: settings(cfg),
            latency_us: Distribution::of(&pooled),
            detect_cpu_us_per_frame: cpu.get(cpu.len() / 2).copied().unwrap_or(0.0),
            quality: quality(&ip.found, &reference),
            in_process: ip,
            pipeline: p,
        });
    }
    let levers = levers
        .iter()
        .zip(lever_runs)
        .map(|((name, _), ip)| (name.clone(), quality(&ip.found, &reference), ip))
        .map(|(n, q, ip)| (n, ip, q))
        .collect();
    Ok(RealCamera {
        video: o.video.display().to_string(),
        frames: n,
        size: (frames.width, frames.height),
        fps: o.fps,
        configs: out,
        levers,
    })
}
