//! The real-camera path: decoded frames of the test video replayed through
//! detect → crop → infer → raycast.
//!
//! * [`decode`] decodes the first frames of a video once (GStreamer, the
//!   daemon's `file:` source), so no decoder is measured afterwards;
//! * [`in_process`] runs the stages as function calls in one thread, frame
//!   by frame in order (paced at the video's rate or back to back), with
//!   the time of every step (the detector split into its pre-processing,
//!   ONNX Runtime's run and the decoding) and what was found on each frame;
//! * [`Quality`] compares two such runs on the same frames: persons
//!   detected and tracked, matched box for box, and actor track switches;
//! * [`pipeline`] plays the same frames through `hde run` (an `images:`
//!   folder of PPM files, read at the video's rate; `capture_ns` is the
//!   instant a frame was read) and measures capture → pose with each
//!   segment, as the planner sees it.

use std::mem::MaybeUninit;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use hde_config::Config;
use hde_daemon::source::gst::GstSource;
use hde_daemon::source::{FrameSource, Next, SourceOptions};
use hde_daemon::stages::{detect, infer};
use hde_model::detector::Detector;
use hde_model::heading::{HeadingModel, SessionOptions};
use hde_shm_types::{
    ActorClass, CameraPose, Detection, FrameMeta, Heading, PixelBox, CROP_TENSOR_LEN,
};
use hde_vision::crop::{crop_into, BoxLimits, FrameView};
use hde_vision::geometry::CameraModel;
use hde_vision::raycast::{self, RaycastParams};
use hde_vision::tracker::{Observation, Selection, Tracker};
use serde::Serialize;

use crate::e2e::E2eError;
use crate::measure::{process_cpu_ns, Distribution};

mod quality;
mod run;

pub use quality::{matched, quality, Quality, MATCH_IOU};
pub use run::{
    measure, pipeline, pipeline_config, settings, write_replay, ConfigRun, RealCamera,
    RealCameraOptions, SEGMENTS,
};

/// The real-camera benchmark failed.
#[derive(Debug, thiserror::Error)]
pub enum RealcamError {
    /// Decoding the video.
    #[error("decoding {path}: {reason}")]
    Decode {
        /// The video.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A model, a path or a stage's kernel.
    #[error("{0}")]
    Stage(String),
    /// Writing the replay folder.
    #[error("replay folder {path}: {reason}")]
    Replay {
        /// The folder.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The multi-process run.
    #[error(transparent)]
    Pipeline(#[from] E2eError),
}

fn stage_err(e: impl std::fmt::Display) -> RealcamError {
    RealcamError::Stage(e.to_string())
}

/// Decoded RGB8 frames, packed rows.
pub struct Frames {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// One `width × height × 3` buffer per frame.
    pub data: Vec<Vec<u8>>,
}

/// Decodes the first `count` frames of `video` (all of them if it has
/// fewer).
pub fn decode(video: &Path, count: usize) -> Result<Frames, RealcamError> {
    let err = |reason: String| RealcamError::Decode {
        path: video.to_owned(),
        reason,
    };
    let opts = SourceOptions {
        uri: format!("file:{}", video.display()),
        fps: 10.0,
        looping: false,
        realtime: false,
    };
    let mut src = GstSource::file(video, &opts).map_err(|e| err(e.to_string()))?;
    let mut frames = Frames {
        width: 0,
        height: 0,
        data: Vec::with_capacity(count),
    };
    while frames.data.len() < count {
        match src
            .next_frame(Duration::from_secs(10))
            .map_err(|e| err(e.to_string()))?
        {
            Next::Frame(f) => {
                if frames.data.is_empty() {
                    (frames.width, frames.height) = (f.width, f.height);
                } else if (f.width, f.height) != (frames.width, frames.height) {
                    return Err(err("the frame size changes".into()));
                }
                let row = 3 * f.width as usize;
                let mut packed = Vec::with_capacity(row * f.height as usize);
                for y in 0..f.height as usize {
                    packed.extend_from_slice(&f.data[y * f.stride..y * f.stride + row]);
                }
                frames.data.push(packed);
            }
            Next::Pending => return Err(err("no frame within 10 s".into())),
            Next::End => break,
        }
    }
    if frames.data.is_empty() {
        return Err(err("no frame".into()));
    }
    Ok(frames)
}

/// What one frame gave.
#[derive(Debug, Clone, Default)]
pub struct FrameFound {
    /// The detector's person boxes, when it ran on this frame.
    pub detected: Option<Vec<PixelBox>>,
    /// The published person tracks (coasting ones at their prediction).
    pub tracked: Vec<(u64, PixelBox)>,
    /// The chosen actor's track (0: none).
    pub actor: u64,
    /// Whether the frame became a valid pose.
    pub pose: bool,
}

/// Medians and tails of each step of the in-process path, µs.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Steps {
    /// Frame resized and normalised into the detector's input (frames the
    /// detector ran on).
    pub preprocess: Distribution,
    /// ONNX Runtime's detector run.
    pub detector: Distribution,
    /// Box decoding and NMS.
    pub decode: Distribution,
    /// The whole detector call (the three above).
    pub detect: Distribution,
    /// The tracker's update (every frame).
    pub tracker: Distribution,
    /// The crop kernel.
    pub crop: Distribution,
    /// The heading model.
    pub infer: Distribution,
    /// Ray-casting.
    pub raycast: Distribution,
    /// Frame → pose, every frame with an actor.
    pub total: Distribution,
}

/// One configuration's in-process run.
#[derive(Debug, Clone, Serialize)]
pub struct InProcess {
    /// Label.
    pub name: String,
    /// Frames played.
    pub frames: usize,
    /// Frames the detector ran on.
    pub detected_frames: usize,
    /// The steps.
    pub steps_us: Steps,
    /// CPU time per frame, µs.
    pub cpu_us_per_frame: f64,
    /// What each frame gave.
    #[serde(skip)]
    pub found: Vec<FrameFound>,
}

fn us(a: Instant, b: Instant) -> f64 {
    (b - a).as_secs_f64() * 1e6
}

/// The per-step samples of a run, µs.
#[derive(Default)]
struct Samples {
    preprocess: Vec<f64>,
    detector: Vec<f64>,
    decode: Vec<f64>,
    detect: Vec<f64>,
    tracker: Vec<f64>,
    crop: Vec<f64>,
    infer: Vec<f64>,
    raycast: Vec<f64>,
    total: Vec<f64>,
}

impl Samples {
    fn steps(&self) -> Steps {
        Steps {
            preprocess: Distribution::of(&self.preprocess),
            detector: Distribution::of(&self.detector),
            decode: Distribution::of(&self.decode),
            detect: Distribution::of(&self.detect),
            tracker: Distribution::of(&self.tracker),
            crop: Distribution::of(&self.crop),
            infer: Distribution::of(&self.infer),
            raycast: Distribution::of(&self.raycast),
            total: Distribution::of(&self.total),
        }
    }
}

/// Plays `frames` through `cfg`'s detector, tracker, crop, heading model
/// and ray-cast in this thread, in order (every frame, none dropped: the
/// detector runs on each `detect.every`-th), paced at `fps` when given;
/// the first `warmup` frames are left out of the times, not of `found`.
pub fn in_process(
    name: &str,
    frames: &Frames,
    cfg: &Config,
    ort: &Path,
    fps: Option<f64>,
    warmup: usize,
) -> Result<InProcess, RealcamError> {
    let d = &cfg.detect;
    let det_path = detect::detector_path(d, None).map_err(stage_err)?;
    let mut detector = detect::load_detector(ort, &det_path, d).map_err(stage_err)?;
    let (w, h) = (frames.width, frames.height);
    let mut after = AfterBoxes::new(cfg, ort, w, h)?;
    let mut tracker = Tracker::new(cfg.tracker());
    if let Selection::Centre(..) = cfg.tracker().selection {
        tracker.set_selection(Selection::Centre(0.5 * w as f32, 0.5 * h as f32));
    }
    let every = d.every.max(1) as usize;
    let mut s = Samples::default();
    let mut found = Vec::with_capacity(frames.data.len());
    let start = Instant::now();
    let cpu0 = process_cpu_ns();
    for (i, px) in frames.data.iter().enumerate() {
        if let Some(fps) = fps {
            let due = start + Duration::from_secs_f64(i as f64 / fps);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        let timed = i >= warmup;
        let t0 = Instant::now();
        let mut f = FrameFound::default();
        let due = i % every == 0;
        let predict_first = cfg.detect.predict_first;
        let observations = if due && !predict_first {
            detect_one(&mut detector, px, w, h, &mut f, timed.then_some(&mut s))?
        } else {
            Vec::new()
        };
        let t1 = Instant::now();
        let det = if predict_first {
            // The prediction goes out first; the frame's detection
            // corrects the tracks after its pose, off the path.
            tracker.predict()
        } else {
            tracker.update(&observations)
        };
        let t2 = Instant::now();
        f.tracked = det
            .valid()
            .iter()
            .filter(|b| b.class == ActorClass::Person as u32)
            .map(|b| (b.track_id, b.rect))
            .collect();
        if timed {
            s.tracker.push(us(t1, t2));
        }
        if let Ok(Some(actor)) = det.chosen() {
            f.actor = actor.track_id;
            if let Some((crop, infer, ray, valid)) = after.pose(px, actor, i as u64)? {
                f.pose = valid;
                if timed {
                    s.crop.push(crop);
                    s.infer.push(infer);
                    s.raycast.push(ray);
                    s.total.push(us(t0, Instant::now()));
                }
            }
        }
        if cfg.detect.predict_first {
            let observations = if due {
                detect_one(&mut detector, px, w, h, &mut f, timed.then_some(&mut s))?
            } else {
                Vec::new()
            };
            tracker.update(&observations);
        }
        found.push(f);
    }
    let cpu = process_cpu_ns().saturating_sub(cpu0);
    Ok(InProcess {
        name: name.to_owned(),
        frames: found.len(),
        detected_frames: found.iter().filter(|f| f.detected.is_some()).count(),
        steps_us: s.steps(),
        cpu_us_per_frame: cpu as f64 / 1e3 / found.len().max(1) as f64,
        found,
    })
}

/// What follows the boxes: crop, heading model, ray-cast.
struct AfterBoxes {
    heading: HeadingModel,
    cam: CameraModel,
    limits: BoxLimits,
    rc: RaycastParams,
    crop: Vec<MaybeUninit<f32>>,
    size: (u32, u32),
}

impl AfterBoxes {
    fn new(cfg: &Config, ort: &Path, w: u32, h: u32) -> Result<AfterBoxes, RealcamError> {
        let model = hde_model::paths::model(None, &cfg.model.path).map_err(stage_err)?;
        let opts = SessionOptions::threads(cfg.model.threads);
        let heading = HeadingModel::load_with(ort, &model, &opts).map_err(stage_err)?;
        let (intrinsics, rotation, translation) = cfg.camera.static_pose(w, h);
        let cam = CameraModel::from_pose(&CameraPose {
            meta: FrameMeta::default(),
            intrinsics,
            rotation,
            translation,
        })
        .map_err(stage_err)?;
        Ok(AfterBoxes {
            heading,
            cam,
            limits: cfg.box_limits(),
            rc: cfg.raycast.params(),
            crop: vec![MaybeUninit::<f32>::uninit(); CROP_TENSOR_LEN],
            size: (w, h),
        })
    }

    /// The actor's pose on frame `px`: the times of the crop, the heading
    /// model and the ray-cast (µs) and whether the pose is valid; `None`
    /// when the crop kernel refuses the box.
    fn pose(
        &mut self,
        px: &[u8],
        actor: &Detection,
        seq: u64,
    ) -> Result<Option<(f64, f64, f64, bool)>, RealcamError> {
        let t0 = Instant::now();
        let (width, height) = self.size;
        let view = FrameView {
            data: px,
            width,
            height,
            stride: 3 * width as usize,
        };
        if crop_into(&view, &actor.rect, &self.limits, &mut self.crop).is_err() {
            return Ok(None);
        }
        let t1 = Instant::now();
        // SAFETY: crop_into returned Ok, so it wrote every element.
        let tensor: &[f32] =
            unsafe { &*(self.crop.as_slice() as *const [MaybeUninit<f32>] as *const [f32]) };
        let raw = self.heading.run(tensor).map_err(stage_err)?;
        let t2 = Instant::now();
        let (theta_image, confidence) = infer::decode(raw);
        let hd = Heading {
            meta: FrameMeta {
                seq,
                ..Default::default()
            },
            source_box: actor.rect,
            class: actor.class,
            raw,
            theta_image,
            confidence,
            track_id: actor.track_id,
            model_id: self.heading.id,
        };
        let pose = raycast::solve(&hd, &self.cam, &self.rc, 0);
        let t3 = Instant::now();
        Ok(Some((us(t0, t1), us(t1, t2), us(t2, t3), pose.is_valid())))
    }
}

/// One detector run on frame `px`; its person boxes into `f`, its times
/// into `s` when given.
fn detect_one(
    detector: &mut Detector,
    px: &[u8],
    w: u32,
    h: u32,
    f: &mut FrameFound,
    s: Option<&mut Samples>,
) -> Result<Vec<Observation>, RealcamError> {
    let t0 = Instant::now();
    let found = detector
        .detect(px, w, h, 3 * w as usize)
        .map_err(stage_err)?;
    let t = detector.times();
    if let Some(s) = s {
        s.preprocess.push(t.preprocess_ns as f64 / 1e3);
        s.detector.push(t.run_ns as f64 / 1e3);
        s.decode.push(t.decode_ns as f64 / 1e3);
        s.detect.push(us(t0, Instant::now()));
    }
    let obs: Vec<Observation> = found.into_iter().map(|(_, o)| o).collect();
    f.detected = Some(persons(obs.iter().map(|o| (o.class, o.rect))));
    Ok(obs)
}

fn persons(boxes: impl Iterator<Item = (ActorClass, PixelBox)>) -> Vec<PixelBox> {
    boxes
        .filter(|(c, _)| *c == ActorClass::Person)
        .map(|(_, b)| b)
        .collect()
}
