//! `hde stage capture`: frames into shared memory, plus camera pose, the
//! actor's box (as an external tracker would) and ground truth for the
//! synthetic source.
//!
//! Real sources (`file:`, `gst:`, `images:`, see [`crate::source`]) are
//! copied once from the decoder's buffer into the loaned sample, with the
//! static camera pose of `[camera]` when `camera.pose = "static"`. Their
//! `capture_ns` is the instant the frame was received.
//!
//! Frame `seq` is the index on the source's timeline, anchored at an epoch:
//! the first capture process starts at seq 0 and reports its epoch on
//! `stats`; the supervisor hands it to a restarted capture (`HDE_EPOCH_NS`),
//! which continues the sequence instead of starting over. `capture_ns` of a
//! synthetic frame is the instant its rendering completed (its "receipt").

use std::alloc::Layout;
use std::time::Duration;

use hde_scene::{ActorKind, FrameState, Scene, Truth};
use hde_shm_types::open;
use hde_shm_types::{
    monotonic_ns, ActorClass, CameraPose, Detection, Detections, FrameHeader, FrameMeta,
    GroundTruth, Intrinsics, PixelBox, PixelFormat, Stage, StageState,
};
use iceoryx2::prelude::*;
use tracing::{debug, debug_span, error, info, warn};

use super::{
    publish_err, wait_once, waitset, ws_err, StageCtx, StageError, StageExit, STATS_PERIOD,
};
use crate::ipc::{self, StatsReporter, Svc};
use crate::shm_budget::{self, Need, TooSmall};
use crate::source::{self, FrameSource, Next, OpenError, RawFrame, SourceOptions, SourceUri};
use hde_config::Config;

/// Runs the capture stage until a signal, the frame limit or the end of
/// the source.
pub fn run(cfg: &Config, epoch_ns: Option<u64>) -> Result<StageExit, StageError> {
    let uri = SourceUri::parse(&cfg.source.uri)?;
    if uri.is_real() {
        return run_real(cfg, &uri, epoch_ns);
    }
    let scene_cfg = cfg.scene();
    let (w, h) = (scene_cfg.width as usize, scene_cfg.height as usize);
    let mut scene = Scene::new(scene_cfg)?;
    let class = actor_class(scene.config().actor);

    // Before a segment exists: /dev/shm must hold them (or no SIGBUS later).
    shm_budget::enforce(&Need::capture(cfg, (w as u32, h as u32), w * h * 3), cfg)?;
    let ctx = StageCtx::new(cfg, "capture")?;
    let n = &ctx.names;
    let frames =
        ipc::output_slice::<u8, FrameHeader>(&ctx.node, &n.frames(), &open::FRAMES, w * h * 3)?;
    // Without them, an external tracker owns `detections` and a flight
    // controller bridge `camera_pose`.
    let detections = cfg
        .synthetic
        .publish_boxes
        .then(|| ipc::output::<Detections, ()>(&ctx.node, &n.detections(), &open::DETECTIONS))
        .transpose()?;
    let poses = cfg
        .synthetic
        .publish_camera_pose
        .then(|| ipc::output::<CameraPose, ()>(&ctx.node, &n.camera_pose(), &open::CAMERA_POSE))
        .transpose()?;
    let truth = ipc::output::<GroundTruth, ()>(&ctx.node, &n.ground_truth(), &open::GROUND_TRUTH)?;
    let mut stats = StatsReporter::new(&ctx.node, n, Stage::Capture)?;

    // Replay set: rendered before Running, so start-up takes longer but
    // every frame then costs one copy.
    let replay = render_replay(&mut scene, cfg.synthetic.prerender)?;
    if !replay.is_empty() {
        info!(frames = replay.len(), "replaying pre-rendered frames");
    }

    let ws = waitset()?;
    let tick = ws.attach_interval(STATS_PERIOD).map_err(ws_err)?;
    super::accept_termination(&ws);
    let period_ns = (1e9 / cfg.source.fps).round() as u64;
    let (epoch, mut index) = first_seq(epoch_ns, monotonic_ns(), cfg.source.fps);
    stats.stats.epoch_ns = epoch;
    let limit = cfg.source.frames;
    info!(source = %cfg.source.uri, width = w, height = h, fps = cfg.source.fps, first_seq = index, "capture running");
    stats.publish(StageState::Running);

    loop {
        if limit > 0 && index >= limit {
            info!(frames = index, "frame limit reached");
            stats.publish(StageState::Finished);
            return Ok(StageExit::SourceFinished);
        }
        let due = epoch + index * period_ns;
        let now = monotonic_ns();
        if now < due {
            if !idle(&ws, &tick, &mut stats, Duration::from_nanos(due - now))? {
                return Ok(StageExit::Signalled);
            }
            continue;
        }
        let _span = debug_span!("capture", seq = index).entered();
        let sample = frames
            .publisher
            .loan_slice_uninit(w * h * 3)
            .map_err(|e| publish_err(&n.frames(), e))?;
        let live;
        let (state, mut sample) = if replay.is_empty() {
            live = scene.state_at(index);
            let mut sample = sample.write_from_fn(|_| 0u8);
            scene.render(&live, sample.payload_mut(), w * 3)?;
            (&live, sample)
        } else {
            let (state, px) = &replay[(index % replay.len() as u64) as usize];
            (state, sample.write_from_slice(px))
        };
        // A rendered frame is "received" when it is complete; a late frame
        // is rendered late rather than skipped, so seq has no gaps.
        let capture_ns = monotonic_ns();
        let mut meta = FrameMeta {
            seq: index,
            capture_ns,
            source_id: cfg.source.source_id,
            ..Default::default()
        };
        if let Some(poses) = &poses {
            publish_pose(poses, state, meta, &n.camera_pose())?;
        }
        meta.stamp(Stage::Capture);
        *sample.user_header_mut() = FrameHeader {
            meta,
            width: w as u32,
            height: h as u32,
            stride: (w * 3) as u32,
            format: PixelFormat::Rgb8 as u32,
        };
        sample.send().map_err(|e| publish_err(&n.frames(), e))?;
        frames.notify();

        publish_truth(detections.as_ref(), &truth, &state.truth, meta, class, n)?;
        stats.stats.published += 1;
        stats.stats.last_seq = index;
        let done = monotonic_ns();
        stats.record(done.saturating_sub(now), done.saturating_sub(capture_ns));
        if done > due + 2 * period_ns {
            debug!(
                seq = index,
                late_ms = (done - due) / 1_000_000,
                "capture running late"
            );
        }
        index += 1;
    }
}

/// The synthetic frame's true box on `detections` (as a perfect tracker
/// would, when `synthetic.publish_boxes`) and its ground truth.
fn publish_truth(
    detections: Option<&ipc::Output<Detections, ()>>,
    truth: &ipc::Output<GroundTruth, ()>,
    t: &Truth,
    meta: FrameMeta,
    class: ActorClass,
    n: &hde_shm_types::ServiceNames,
) -> Result<(), StageError> {
    let rect = actor_box(t);
    if let Some(detections) = detections {
        let mut det = Detections {
            meta,
            ..Default::default()
        };
        if t.visible {
            det.count = 1;
            det.actor_index = 0;
            det.actor_track_id = 1;
            det.boxes[0] = Detection {
                rect,
                class: class as u32,
                score: 1.0,
                track_id: 1,
            };
        }
        detections
            .publisher
            .send_copy(det)
            .map_err(|e| publish_err(&n.detections(), e))?;
        detections.notify();
    }
    truth
        .publisher
        .send_copy(GroundTruth {
            meta,
            x: t.position[0],
            y: t.position[1],
            theta_world: t.theta_world,
            theta_image: t.theta_image,
            range_m: t.range_m,
            rect,
            class: class as u32,
            visible: t.visible as u32,
        })
        .map_err(|e| publish_err(&n.ground_truth(), e))?;
    truth.notify();
    Ok(())
}

/// The shared-memory class of a synthetic actor.
pub fn actor_class(kind: ActorKind) -> ActorClass {
    match kind {
        ActorKind::Person => ActorClass::Person,
        ActorKind::Car => ActorClass::Car,
    }
}

/// The actor's true box as published on `detections`.
pub fn actor_box(t: &Truth) -> PixelBox {
    PixelBox {
        x0: t.rect.x0 as f32,
        y0: t.rect.y0 as f32,
        x1: t.rect.x1 as f32,
        y1: t.rect.y1 as f32,
    }
}

/// Frames `0..n` of `scene` with their state, rendered once (the replay set
/// of `synthetic.prerender`).
pub fn render_replay(
    scene: &mut Scene,
    n: u32,
) -> Result<Vec<(FrameState, Vec<u8>)>, hde_scene::SceneError> {
    let (w, h) = (
        scene.config().width as usize,
        scene.config().height as usize,
    );
    (0..u64::from(n))
        .map(|i| {
            let state = scene.state_at(i);
            let mut px = vec![0u8; w * h * 3];
            scene.render(&state, &mut px, w * 3).map(|()| (state, px))
        })
        .collect()
}

/// The camera pose of a synthetic frame as published on `camera_pose`.
pub fn camera_pose(state: &FrameState, meta: FrameMeta) -> CameraPose {
    let c = &state.camera;
    CameraPose {
        meta,
        intrinsics: Intrinsics {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            distortion: [0.0; 5],
            width: c.width,
            height: c.height,
        },
        rotation: c.rotation_row_major(),
        translation: [c.translation.x, c.translation.y, c.translation.z],
    }
}

fn publish_pose(
    out: &ipc::Output<CameraPose, ()>,
    state: &FrameState,
    meta: FrameMeta,
    service: &str,
) -> Result<(), StageError> {
    out.publisher
        .send_copy(camera_pose(state, meta))
        .map_err(|e| publish_err(service, e))?;
    out.notify();
    Ok(())
}

/// Sleeps up to `timeout` for the stats tick (publishing the stats on it)
/// or a stop request; `false` once a stop was requested (after publishing
/// `Stopping`).
fn idle(
    ws: &WaitSet<Svc>,
    tick: &WaitSetGuard<'_, '_, Svc>,
    stats: &mut StatsReporter,
    timeout: Duration,
) -> Result<bool, StageError> {
    let keep_going = wait_once(ws, timeout, |id| {
        if id.has_event_from(tick) {
            stats.publish(StageState::Running);
        }
        CallbackProgression::Continue
    })?;
    if !keep_going {
        stats.publish(StageState::Stopping);
    }
    Ok(keep_going)
}

/// The first `seq` of a capture process: 0 for the first one, and for a
/// restarted one the index on the timeline at `fps` since the run's epoch,
/// so sequence numbers never repeat within a run.
fn first_seq(epoch_ns: Option<u64>, now: u64, fps: f64) -> (u64, u64) {
    let period_ns = (1e9 / fps).round().max(1.0) as u64;
    let epoch = epoch_ns.filter(|&e| e <= now).unwrap_or(now);
    (epoch, (now - epoch).div_ceil(period_ns))
}

/// A source's failure as the stage's error: permanent (the run ends) unless
/// it is a live pipeline's stream error, which a restart may cure.
fn source_failed(error: OpenError, live: bool) -> StageError {
    let permanent = error.is_permanent() || !live;
    StageError::SourceFailed { error, permanent }
}

/// Waits for the source's first frame (it sizes the shared-memory segment,
/// which grows if a later frame is larger), warning every `stall` without
/// one.
fn first_frame(
    src: &mut dyn FrameSource,
    uri: &str,
    stall: Duration,
) -> Result<OwnedFrame, OpenError> {
    loop {
        match src.next_frame(stall)? {
            Next::Frame(f) => return Ok(OwnedFrame::from(f)),
            Next::Pending => {
                warn!(source = %uri, waited_ms = stall.as_millis() as u64, error_kind = "source_stalled", "no first frame yet")
            }
            Next::End => {
                return Err(OpenError::BadFrame {
                    uri: uri.to_owned(),
                    reason: "the stream ended before its first frame".into(),
                })
            }
        }
    }
}

/// Runs a real source: frames as they come, one copy into shared memory.
fn run_real(cfg: &Config, uri: &SourceUri, epoch_ns: Option<u64>) -> Result<StageExit, StageError> {
    let opts = SourceOptions {
        uri: cfg.source.uri.clone(),
        fps: cfg.source.fps,
        looping: cfg.source.looping,
        realtime: cfg.source.realtime,
    };
    // A live pipeline's stream error may pass (a camera replugged): the
    // supervisor restarts capture. Anything else ends the run.
    let live = matches!(uri, SourceUri::Gst(_));
    let failed = |error: OpenError| source_failed(error, live);
    let mut src: Box<dyn FrameSource> = match source::open(uri, &opts) {
        Some(r) => r.map_err(failed)?,
        None => {
            return Err(StageError::Source(crate::source::SourceError::Unknown(
                cfg.source.uri.clone(),
            )))
        }
    };
    let stall = Duration::from_millis(cfg.source.stall_timeout_ms);
    let first = first_frame(src.as_mut(), &cfg.source.uri, stall).map_err(failed)?;
    info!(source = %cfg.source.uri, width = first.width, height = first.height, "first frame received");
    let mut size = FrameSize::new(&first.view(), first.data.len());
    shm_budget::enforce(&Need::capture(cfg, size.size, first.data.len()), cfg)?;

    let ctx = StageCtx::new(cfg, "capture")?;
    let n = &ctx.names;
    let frames = ipc::output_slice::<u8, FrameHeader>(
        &ctx.node,
        &n.frames(),
        &open::FRAMES,
        first.data.len(),
    )?;
    // A recording replayed with `camera.pose = "external"` (the default)
    // publishes its own recorded camera poses.
    let replay = matches!(uri, SourceUri::Mcap(_));
    let external = cfg.camera.pose == hde_config::CameraPose::External;
    let poses = (cfg.camera.pose == hde_config::CameraPose::Static || (replay && external))
        .then(|| ipc::output::<CameraPose, ()>(&ctx.node, &n.camera_pose(), &open::CAMERA_POSE))
        .transpose()?;
    // A recording replayed without the detector: its own boxes.
    let boxes = (replay && !cfg.detect_enabled())
        .then(|| ipc::output::<Detections, ()>(&ctx.node, &n.detections(), &open::DETECTIONS))
        .transpose()?;
    let mut stats = StatsReporter::new(&ctx.node, n, Stage::Capture)?;
    let ws = waitset()?;
    let tick = ws.attach_interval(STATS_PERIOD).map_err(ws_err)?;
    super::accept_termination(&ws);
    let start = monotonic_ns();
    let (epoch, mut seq) = first_seq(epoch_ns, start, cfg.source.fps);
    stats.stats.epoch_ns = epoch;
    info!(source = %cfg.source.uri, first_seq = seq, camera_pose = %cfg.camera.pose, "capture running");
    stats.publish(StageState::Running);

    let out = Publisher {
        frames: &frames,
        poses: poses.as_ref(),
        boxes: boxes.as_ref(),
        camera: &cfg.camera,
        source_id: cfg.source.source_id,
        frames_name: n.frames(),
        pose_name: n.camera_pose(),
    };
    out.publish(&first.view(), seq, &mut stats)?;
    seq += 1;
    drop(first);
    let limit = cfg.source.frames;
    let mut last_frame = std::time::Instant::now();
    let mut stalled = false;
    loop {
        if limit > 0 && stats.stats.published >= limit {
            info!(frames = stats.stats.published, "frame limit reached");
            stats.publish(StageState::Finished);
            return Ok(StageExit::SourceFinished);
        }
        // A stop request, and the stats tick, without sleeping.
        if !idle(&ws, &tick, &mut stats, Duration::ZERO)? {
            return Ok(StageExit::Signalled);
        }
        stats.stats.skipped = src.skipped();
        match src.next_frame(Duration::from_millis(100)) {
            Err(e) => {
                error!(source = %cfg.source.uri, error = %e, error_kind = "source_failed", frames = stats.stats.published, "the source failed");
                stats.stats.errors += 1;
                stats.publish(StageState::Stopping);
                return Err(failed(e));
            }
            Ok(Next::End) => {
                info!(frames = stats.stats.published, "end of stream");
                stats.publish(StageState::Finished);
                return Ok(StageExit::SourceFinished);
            }
            Ok(Next::Pending) => {
                if !stalled && last_frame.elapsed() >= stall {
                    stalled = true;
                    stats.stats.errors += 1;
                    warn!(source = %cfg.source.uri, silent_ms = last_frame.elapsed().as_millis() as u64, error_kind = "source_stalled", "the source stalled: no frame; still waiting");
                }
            }
            Ok(Next::Frame(f)) => {
                if stalled {
                    info!(source = %cfg.source.uri, silent_ms = last_frame.elapsed().as_millis() as u64, "the source resumed");
                    stalled = false;
                }
                last_frame = std::time::Instant::now();
                if let Err(e) = size.follow(&f, seq, cfg) {
                    stats.stats.errors += 1;
                    stats.publish(StageState::Stopping);
                    return Err(e.into());
                }
                out.publish(&f, seq, &mut stats)?;
                seq += 1;
            }
        }
    }
}

/// A copy of a source's frame (only the first, which arrives before the
/// ports exist).
struct OwnedFrame {
    width: u32,
    height: u32,
    stride: usize,
    data: Vec<u8>,
    recorded: Option<source::Recorded>,
}

impl From<RawFrame<'_>> for OwnedFrame {
    fn from(f: RawFrame<'_>) -> Self {
        OwnedFrame {
            width: f.width,
            height: f.height,
            stride: f.stride,
            data: f.data.to_vec(),
            recorded: f.recorded.copied(),
        }
    }
}

impl OwnedFrame {
    fn view(&self) -> RawFrame<'_> {
        RawFrame {
            width: self.width,
            height: self.height,
            stride: self.stride,
            data: &self.data,
            recorded: self.recorded.as_ref(),
        }
    }
}

/// The bytes of `f` loaned into shared memory: every row at the source's
/// stride but the last, which ends at its last pixel.
fn loan_len(f: &RawFrame<'_>) -> usize {
    f.stride * (f.height as usize).saturating_sub(1) + 3 * f.width as usize
}

/// A real source's frame size and the chunk its frames segment has now.
struct FrameSize {
    size: (u32, u32),
    chunk: Layout,
}

impl FrameSize {
    /// For the first frame, whose `len` bytes size the segment.
    fn new(f: &RawFrame<'_>, len: usize) -> FrameSize {
        FrameSize {
            size: (f.width, f.height),
            chunk: shm_budget::frames_chunk(len),
        }
    }

    /// Follows a frame size change: a frame that no longer fits the
    /// segment's chunk makes iceoryx2 create a larger segment, which
    /// `/dev/shm` must hold beside the old one (until its samples return).
    fn follow(&mut self, f: &RawFrame<'_>, seq: u64, cfg: &Config) -> Result<(), TooSmall> {
        let to = (f.width, f.height);
        if to == self.size {
            return Ok(());
        }
        let len = loan_len(f);
        if let Some(need) = Need::growth(self.chunk, self.size, to, len) {
            shm_budget::enforce(&need, cfg)?;
            self.chunk = shm_budget::grown_frames_chunk(self.chunk, len).unwrap_or(self.chunk);
        }
        info!(seq, from = %format!("{}x{}", self.size.0, self.size.1), to = %format!("{}x{}", to.0, to.1), "frame size changed; the stages follow");
        self.size = to;
        Ok(())
    }
}

/// The ports a real source's frames go out on.
struct Publisher<'a> {
    frames: &'a ipc::Output<[u8], FrameHeader>,
    poses: Option<&'a ipc::Output<CameraPose, ()>>,
    /// A replayed recording's boxes (`mcap:` with detect off).
    boxes: Option<&'a ipc::Output<Detections, ()>>,
    camera: &'a hde_config::Camera,
    source_id: u32,
    frames_name: String,
    pose_name: String,
}

impl Publisher<'_> {
    /// One copy from the decoder's rows into a loaned sample (the source's
    /// stride is kept), then the static camera pose for the same instant.
    fn publish(
        &self,
        f: &RawFrame<'_>,
        seq: u64,
        stats: &mut StatsReporter,
    ) -> Result<(), StageError> {
        let t0 = monotonic_ns();
        let _span = debug_span!("capture", seq).entered();
        let len = loan_len(f);
        let sample = self
            .frames
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| publish_err(&self.frames_name, e))?;
        let mut sample = sample.write_from_slice(&f.data[..len]);
        let rec = f.recorded;
        let mut meta = FrameMeta {
            seq,
            capture_ns: rec.and_then(|r| r.capture_ns).unwrap_or(t0),
            source_id: self.source_id,
            ..Default::default()
        };
        if let Some(poses) = self.poses {
            // A recording's own camera pose, else `[camera]`'s (static).
            let pose = match rec.and_then(|r| r.camera) {
                Some(p) => Some(CameraPose { meta, ..p }),
                None if self.camera.pose != hde_config::CameraPose::Static => None,
                None => {
                    let (intrinsics, rotation, translation) =
                        self.camera.static_pose(f.width, f.height);
                    Some(CameraPose {
                        meta,
                        intrinsics,
                        rotation,
                        translation,
                    })
                }
            };
            if let Some(pose) = pose {
                poses
                    .publisher
                    .send_copy(pose)
                    .map_err(|e| publish_err(&self.pose_name, e))?;
                poses.notify();
            }
        }
        meta.stamp(Stage::Capture);
        *sample.user_header_mut() = FrameHeader {
            meta,
            width: f.width,
            height: f.height,
            stride: f.stride as u32,
            format: PixelFormat::Rgb8 as u32,
        };
        sample
            .send()
            .map_err(|e| publish_err(&self.frames_name, e))?;
        self.frames.notify();
        if let Some(boxes) = self.boxes {
            let d = rec.and_then(|r| r.detections).unwrap_or_default();
            boxes
                .publisher
                .send_copy(Detections { meta, ..d })
                .map_err(|e| publish_err("detections", e))?;
            boxes.notify();
        }
        stats.stats.published += 1;
        stats.stats.last_seq = seq;
        let done = monotonic_ns();
        stats.record(done - t0, done.saturating_sub(meta.capture_ns));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restarted_capture_continues_the_sequence() {
        assert_eq!(first_seq(None, 5_000, 10.0), (5_000, 0));
        let (epoch, seq) = first_seq(Some(1_000_000_000), 3_000_000_000, 10.0);
        assert_eq!((epoch, seq), (1_000_000_000, 20));
    }
}
