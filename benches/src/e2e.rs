//! End-to-end latency: the real multi-process pipeline (`hde run`, one
//! process per stage over iceoryx2) against the same stages called as plain
//! functions in one process (the monolithic baseline).
//!
//! Frames come from the synthetic source's replay set
//! (`synthetic.prerender`): rendered once at start-up, then one copy per
//! frame, so the source is not the bottleneck. The benchmark subscribes to
//! `actor_pose` like a planner and measures capture → pose received, split
//! per stage with the `done_ns` stamps of [`FrameMeta`]: each segment is the
//! hop into a stage plus that stage's work (the stage's own work time comes
//! from its `stats`).

use std::collections::BTreeMap;
use std::mem::MaybeUninit;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use hde_config::{self, Config};
use hde_daemon::stages::{capture, infer};
use hde_model::heading::HeadingModel;
use hde_scene::Scene;
use hde_shm_types::{monotonic_ns, FrameMeta, Heading, Stage, CROP_TENSOR_LEN};
use hde_vision::crop::{crop_into, FrameView};
use hde_vision::geometry::CameraModel;
use hde_vision::raycast;
use serde::Serialize;

use crate::measure::{self, Distribution, Resident};
use crate::pipeline::{self, Pipeline, PipelineError};

/// An end-to-end benchmark failed.
#[derive(Debug, thiserror::Error)]
pub enum E2eError {
    /// Starting, watching or stopping `hde run`.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    /// The run did not finish in time.
    #[error("hde run did not finish {frames} frames within {seconds:.0} s")]
    Timeout {
        /// Frames asked for.
        frames: u64,
        /// The limit.
        seconds: f64,
    },
    /// The in-process baseline.
    #[error("monolithic baseline: {0}")]
    Mono(String),
}

fn iox<E: std::fmt::Debug>(e: E) -> E2eError {
    PipelineError::Iceoryx(format!("{e:?}")).into()
}

/// What to run.
#[derive(Debug, Clone)]
pub struct E2eOptions {
    /// The `hde` binary.
    pub hde: PathBuf,
    /// Frame rate.
    pub fps: f64,
    /// Run length.
    pub seconds: f64,
    /// Seconds at the start left out of the statistics.
    pub warmup_s: f64,
    /// Replay-set size.
    pub prerender: u32,
    /// Unique instance prefix.
    pub prefix: String,
    /// Heading model (None: the daemon's default search).
    pub model: Option<PathBuf>,
    /// ONNX Runtime library (None: the daemon's default search).
    pub ort: Option<PathBuf>,
}

/// One segment of the capture → pose path.
#[derive(Debug, Clone, Serialize)]
pub struct Segment {
    /// `capture→crop`, …, `raycast→planner`.
    pub name: String,
    /// Median duration, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// The receiving stage's own median work time (from its stats), µs;
    /// the rest of the segment is the hop (wake-up, transport, queueing).
    pub work_p50_us: Option<f64>,
}

/// Resources of one process at the end of the run.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessResources {
    /// `supervisor` or the stage name.
    pub name: String,
    /// CPU over the measured window, percent of one core.
    pub cpu_percent: f64,
    /// Resident memory at the end.
    pub resident: Resident,
}

/// A multi-process run.
#[derive(Debug, Clone, Serialize)]
pub struct PipelineResult {
    /// Requested frame rate.
    pub fps: f64,
    /// Frames captured.
    pub frames: u64,
    /// Poses the benchmark's subscriber received.
    pub poses_received: u64,
    /// Frames without a pose at the subscriber.
    pub missing: u64,
    /// Dropped frames as the supervisor counted them.
    pub dropped: u64,
    /// Stage restarts.
    pub restarts: u64,
    /// Wall time of the capture timeline over the expected one (1.0 = kept pace).
    pub pace: f64,
    /// Capture → pose received, µs (after the warm-up).
    pub latency_us: Distribution,
    /// Per-segment breakdown.
    pub segments: Vec<Segment>,
    /// CPU and memory per process.
    pub processes: Vec<ProcessResources>,
    /// Shared memory of the instance: (apparent, allocated) bytes.
    pub shm_bytes: (u64, u64),
    /// Latency samples, µs (for plots).
    #[serde(skip)]
    pub samples_us: Vec<f64>,
}

const SEGMENTS: [(&str, Stage, Option<Stage>); 4] = [
    ("capture→crop", Stage::Capture, Some(Stage::Crop)),
    ("crop→infer", Stage::Crop, Some(Stage::Infer)),
    ("infer→raycast", Stage::Infer, Some(Stage::Raycast)),
    ("raycast→planner", Stage::Raycast, None),
];

fn instance_config(o: &E2eOptions) -> Config {
    pipeline::instance_config(&o.prefix, o.fps, o.prerender)
}

/// Runs `hde run` for `o.seconds` and measures it.
pub fn pipeline(o: &E2eOptions) -> Result<PipelineResult, E2eError> {
    let frames = (o.fps * o.seconds).round() as u64;
    let mut args: Vec<std::ffi::OsString> = Vec::new();
    if let Some(m) = &o.model {
        args.extend(["--model".into(), m.into()]);
    }
    if let Some(l) = &o.ort {
        args.extend(["--ort-lib".into(), l.into()]);
    }
    let cfg = instance_config(o);
    pipeline_with(&o.hde, cfg, frames, o.fps, o.warmup_s, &args, &SEGMENTS)
}

/// Runs `hde run --frames frames` with `cfg` (and `args`) at `fps`,
/// subscribed to its poses, and measures capture → pose split into
/// `segments` (from one stage's `done_ns` to the next's, `None`: the pose's
/// arrival here); the first `warmup_s` of the capture timeline are left
/// out.
pub fn pipeline_with(
    hde: &Path,
    cfg: Config,
    frames: u64,
    fps: f64,
    warmup_s: f64,
    args: &[std::ffi::OsString],
    segments: &[(&str, Stage, Option<Stage>)],
) -> Result<PipelineResult, E2eError> {
    let mut all: Vec<std::ffi::OsString> = vec!["--frames".into(), frames.to_string().into()];
    all.extend(args.iter().cloned());
    let seconds = frames as f64 / fps;
    let mut run = Pipeline::start(hde, cfg, &all, "error")?;
    let mut lat = Vec::new();
    let mut seg: Vec<Vec<f64>> = vec![Vec::new(); segments.len()];
    let mut received = 0u64;
    // Each stage's newest median work time, µs.
    let mut work: BTreeMap<u32, f64> = BTreeMap::new();
    let mut first_capture: Option<u64> = None;
    let mut last_capture = 0u64;
    // CPU window: from the end of the warm-up to the last second.
    let mut cpu_start: Option<(Instant, Vec<CpuSample>)> = None;
    let mut cpu_end: Option<(Instant, Vec<CpuSample>, Vec<NamedResident>)> = None;
    let mut shm = (0, 0);
    let limit_s = seconds * 3.0 + 60.0;
    let deadline = Instant::now() + Duration::from_secs_f64(limit_s);
    let mut exited = false;
    loop {
        exited = exited || run.exited()?.is_some();
        let (poses, stats) = (&run.ports().poses, &run.ports().stats);
        // After the supervisor exited, one more pass: the last poses are
        // still queued for this subscriber.
        if exited && !poses.sub.has_samples().unwrap_or(false) {
            break;
        }
        if Instant::now() > deadline {
            return Err(E2eError::Timeout {
                frames,
                seconds: limit_s,
            });
        }
        let _ = poses.listener.timed_wait(|_| {}, Duration::from_millis(50));
        while let Some(s) = poses.sub.receive().map_err(iox)? {
            let now = monotonic_ns();
            let p = *s.payload();
            drop(s);
            received += 1;
            let m = p.meta;
            let first = *first_capture.get_or_insert(m.capture_ns);
            last_capture = last_capture.max(m.capture_ns);
            if (m.capture_ns.saturating_sub(first) as f64) < warmup_s * 1e9 {
                continue;
            }
            lat.push(now.saturating_sub(m.capture_ns) as f64 / 1e3);
            for (k, (_, from, to)) in segments.iter().enumerate() {
                let a = m.done_ns[from.index()];
                let b = to.map_or(now, |t| m.done_ns[t.index()]);
                seg[k].push(b.saturating_sub(a) as f64 / 1e3);
            }
        }
        while let Some(s) = stats.sub.receive().map_err(iox)? {
            let st = *s.payload();
            work.insert(st.stage, st.work_p50_ns as f64 / 1e3);
        }
        let elapsed = first_capture.map(|f| monotonic_ns().saturating_sub(f) as f64 / 1e9);
        if let Some(e) = elapsed {
            if cpu_start.is_none() && e >= warmup_s {
                cpu_start = Some((Instant::now(), cpu_sample(&run)));
            }
            if cpu_end.is_none() && e >= seconds - 1.0 && cpu_start.is_some() {
                let rss = run
                    .processes()
                    .iter()
                    .filter_map(|(n, pid)| measure::resident(*pid).map(|r| (n.clone(), r)))
                    .collect();
                cpu_end = Some((Instant::now(), cpu_sample(&run), rss));
                shm = measure::shm_usage(&run.cfg.instance.iceoryx2_prefix);
            }
        }
    }
    let summary = run.finish()?;
    let num = |k: &str| summary.get(k).and_then(|v| v.as_u64()).unwrap_or(0);

    let processes = process_resources(cpu_start, cpu_end);
    let segments = segment_results(segments, &seg, &work);
    let expected = (frames.saturating_sub(1)) as f64 / fps;
    let actual = first_capture.map_or(0.0, |f| last_capture.saturating_sub(f) as f64 / 1e9);
    Ok(PipelineResult {
        fps,
        frames: num("frames"),
        poses_received: received,
        missing: num("frames").saturating_sub(received),
        dropped: num("dropped"),
        restarts: num("restarts"),
        pace: if expected > 0.0 {
            actual / expected
        } else {
            1.0
        },
        latency_us: Distribution::of(&lat),
        segments,
        processes,
        shm_bytes: shm,
        samples_us: lat,
    })
}

/// Each process's CPU share between the two samples and its memory at the
/// second.
fn process_resources(
    cpu_start: Option<(Instant, Vec<CpuSample>)>,
    cpu_end: Option<(Instant, Vec<CpuSample>, Vec<NamedResident>)>,
) -> Vec<ProcessResources> {
    let mut processes = Vec::new();
    if let (Some((ta, a)), Some((tb, b, rss))) = (cpu_start, cpu_end) {
        let wall = (tb - ta).as_secs_f64().max(1e-3);
        for (name, pid, cb) in &b {
            let ca = a
                .iter()
                .find(|(_, p, _)| p == pid)
                .map_or(*cb, |(_, _, c)| *c);
            processes.push(ProcessResources {
                name: name.clone(),
                cpu_percent: 100.0 * (cb - ca) / wall,
                resident: rss
                    .iter()
                    .find(|(n, _)| n == name)
                    .map_or_else(Resident::default, |(_, r)| *r),
            });
        }
    }
    processes
}

/// The per-segment latency distributions with each stage's work time.
fn segment_results(
    segments: &[(&str, Stage, Option<Stage>)],
    seg: &[Vec<f64>],
    work: &BTreeMap<u32, f64>,
) -> Vec<Segment> {
    segments
        .iter()
        .zip(seg)
        .map(|((name, _, to), v)| {
            let d = Distribution::of(v);
            Segment {
                name: (*name).to_owned(),
                p50_us: d.p50,
                p99_us: d.p99,
                work_p50_us: to.and_then(|t| work.get(&(t as u32)).copied()),
            }
        })
        .collect()
}

/// (process name, pid, CPU seconds so far).
type CpuSample = (String, u32, f64);
/// (process name, its resident memory).
type NamedResident = (String, Resident);

fn cpu_sample(run: &Pipeline) -> Vec<CpuSample> {
    run.processes()
        .into_iter()
        .filter_map(|(n, pid)| measure::cpu_seconds(pid).map(|c| (n, pid, c)))
        .collect()
}

/// The monolithic baseline's result.
#[derive(Debug, Clone, Serialize)]
pub struct MonoResult {
    /// Frame rate.
    pub fps: f64,
    /// Frames measured.
    pub frames: usize,
    /// Frame ready → pose, µs.
    pub latency_us: Distribution,
    /// CPU per frame, µs.
    pub cpu_us_per_frame: f64,
    /// Latency samples, µs (for plots).
    #[serde(skip)]
    pub samples_us: Vec<f64>,
}

/// The same stages as function calls in one thread: copy the replayed
/// frame (the capture stage's one copy), crop, infer, ray-cast; paced at
/// `o.fps` so caches and clocks see what the pipeline sees.
pub fn monolithic(o: &E2eOptions, ort: &Path, model: &Path) -> Result<MonoResult, E2eError> {
    let cfg = instance_config(o);
    let mono = |e: String| E2eError::Mono(e);
    let mut scene = Scene::new(cfg.scene()).map_err(|e| mono(e.to_string()))?;
    let (w, h) = (cfg.synthetic.width as usize, cfg.synthetic.height as usize);
    let replay =
        capture::render_replay(&mut scene, o.prerender.max(1)).map_err(|e| mono(e.to_string()))?;
    let class = capture::actor_class(scene.config().actor) as u32;
    let mut heading =
        HeadingModel::load(ort, model, cfg.model.threads).map_err(|e| mono(e.to_string()))?;
    let limits = cfg.box_limits();
    let rc = cfg.raycast.params();
    let mut frame = vec![0u8; w * h * 3];
    let mut crop = vec![MaybeUninit::<f32>::uninit(); CROP_TENSOR_LEN];
    let frames = (o.fps * o.seconds).round() as usize;
    let warm = (o.fps * o.warmup_s).round() as usize;
    let period = Duration::from_secs_f64(1.0 / o.fps);
    let mut lat = Vec::with_capacity(frames);
    let start = Instant::now();
    let cpu0 = measure::process_cpu_ns();
    for i in 0..frames {
        let due = start + period * i as u32;
        if let Some(d) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        let (state, px) = &replay[i % replay.len()];
        frame.copy_from_slice(px);
        let t0 = monotonic_ns();
        let meta = FrameMeta {
            seq: i as u64,
            capture_ns: t0,
            ..Default::default()
        };
        let rect = capture::actor_box(&state.truth);
        let view = FrameView {
            data: &frame,
            width: w as u32,
            height: h as u32,
            stride: w * 3,
        };
        let pose = match crop_into(&view, &rect, &limits, &mut crop) {
            Ok(_) => {
                // SAFETY: crop_into returned Ok, so it wrote every element.
                let tensor: &[f32] =
                    unsafe { &*(crop.as_slice() as *const [MaybeUninit<f32>] as *const [f32]) };
                let raw = heading.run(tensor).map_err(|e| mono(e.to_string()))?;
                let (theta_image, confidence) = infer::decode(raw);
                let hd = Heading {
                    meta,
                    source_box: rect,
                    class,
                    raw,
                    theta_image,
                    confidence,
                    track_id: 1,
                    model_id: heading.id,
                };
                let cam = CameraModel::from_pose(&capture::camera_pose(state, meta))
                    .map_err(|e| mono(e.to_string()))?;
                raycast::solve(&hd, &cam, &rc, 0)
            }
            Err(_) => raycast::no_pose(
                &Heading {
                    meta,
                    source_box: rect,
                    ..Default::default()
                },
                0,
            ),
        };
        std::hint::black_box(pose);
        if i >= warm {
            lat.push((monotonic_ns() - t0) as f64 / 1e3);
        }
    }
    let cpu = measure::process_cpu_ns().saturating_sub(cpu0);
    Ok(MonoResult {
        fps: o.fps,
        frames: lat.len(),
        latency_us: Distribution::of(&lat),
        cpu_us_per_frame: cpu as f64 / 1e3 / frames.max(1) as f64,
        samples_us: lat,
    })
}
