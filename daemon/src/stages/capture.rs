//! `hde stage capture`: frames into shared memory, plus camera pose, the
//! actor's box (as an external tracker would) and ground truth for the
//! synthetic source.
//!
//! Frame `seq` is the index on the source's timeline, anchored at an epoch:
//! the first capture process starts at seq 0 and reports its epoch on
//! `stats`; the supervisor hands it to a restarted capture (`HDE_EPOCH_NS`),
//! which continues the sequence instead of starting over. `capture_ns` of a
//! synthetic frame is the instant its rendering completed (its "receipt").

use std::time::Duration;

use hde_scene::{ActorKind, FrameState, Scene, Truth};
use hde_shm_types::open;
use hde_shm_types::{
    monotonic_ns, ActorClass, CameraPose, Detection, Detections, FrameHeader, FrameMeta,
    GroundTruth, Intrinsics, PixelBox, PixelFormat, Stage, StageState,
};
use iceoryx2::prelude::*;
use tracing::{debug, debug_span, info};

use super::{
    publish_err, wait_once, waitset, ws_err, StageCtx, StageError, StageExit, STATS_PERIOD,
};
use crate::config::Config;
use crate::ipc::{self, StatsReporter};
use crate::source::SourceUri;

/// Runs the capture stage until a signal or the frame limit.
pub fn run(cfg: &Config, epoch_ns: Option<u64>) -> Result<StageExit, StageError> {
    let uri = SourceUri::parse(&cfg.source.uri)?;
    uri.ensure_supported()?;
    let scene_cfg = cfg.scene();
    let (w, h) = (scene_cfg.width as usize, scene_cfg.height as usize);
    let mut scene = Scene::new(scene_cfg)?;
    let class = actor_class(scene.config().actor);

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
    let start = monotonic_ns();
    let epoch = epoch_ns.filter(|&e| e <= start).unwrap_or(start);
    let mut index = (start - epoch).div_ceil(period_ns);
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
            let keep_going = wait_once(&ws, Duration::from_nanos(due - now), |id| {
                if id.has_event_from(&tick) {
                    stats.publish(StageState::Running);
                }
                CallbackProgression::Continue
            })?;
            if !keep_going {
                stats.publish(StageState::Stopping);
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

        let t = &state.truth;
        let rect = actor_box(t);
        if let Some(detections) = &detections {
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
