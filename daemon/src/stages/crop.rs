//! `hde stage crop`: matches each frame with its boxes, crops the chosen
//! actor and writes the normalised tensor straight into a loaned `crops`
//! sample.

use std::collections::VecDeque;

use hde_shm_types::open;
use hde_shm_types::{
    monotonic_ns, CropHeader, Detections, FrameHeader, Stage, StageState, CROP_TENSOR_LEN,
};
use iceoryx2::sample::Sample;
use tracing::{debug_span, info, warn};

use super::{
    publish_err, receive_err, waitset, ws_err, SeqTracker, StageCtx, StageError, StageExit,
    STATS_PERIOD,
};
use super::{wait_input, Wake};
use crate::ipc::{self, Output, StatsReporter, Svc};
use hde_config::Config;
use hde_vision::crop::{crop_into, BoxLimits, FrameView};

type FrameSample = Sample<Svc, [u8], FrameHeader>;

/// Frames held while their boxes are on the way (the `frames` service lets
/// each subscriber borrow up to this many).
const HELD_FRAMES: usize = open::FRAMES.borrowed;
/// Box sets waiting for their frame.
const PENDING_BOXES: usize = 16;

/// Runs the crop stage until a signal.
pub fn run(cfg: &Config) -> Result<StageExit, StageError> {
    let ctx = StageCtx::new(cfg, "crop")?;
    let n = &ctx.names;
    let frames = ipc::input_slice::<u8, FrameHeader>(&ctx.node, &n.frames(), &open::FRAMES)?;
    let dets = ipc::input::<Detections, ()>(&ctx.node, &n.detections(), &open::DETECTIONS)?;
    let crops =
        ipc::output_slice::<f32, CropHeader>(&ctx.node, &n.crops(), &open::CROPS, CROP_TENSOR_LEN)?;
    let mut stats = StatsReporter::new(&ctx.node, n, Stage::Crop)?;
    let ws = waitset()?;
    let frames_guard = ws.attach_notification(&frames.listener).map_err(ws_err)?;
    let dets_guard = ws.attach_notification(&dets.listener).map_err(ws_err)?;
    let tick = ws.attach_interval(STATS_PERIOD).map_err(ws_err)?;
    super::accept_termination(&ws);
    let limits = cfg.box_limits();
    let mut state = CropState {
        held: VecDeque::with_capacity(HELD_FRAMES),
        pending: VecDeque::with_capacity(PENDING_BOXES),
        det_seq: SeqTracker::default(),
    };
    info!("crop running");
    stats.publish(StageState::Running);
    let mut failure = None;
    loop {
        match wait_input(&ws, &[&frames_guard, &dets_guard], &tick, &mut stats)? {
            Wake::Stop => break,
            Wake::Idle => continue,
            Wake::Input => {}
        }
        frames.drain_events();
        dets.drain_events();
        if let Err(e) = state.pump(&frames, &dets, &crops, &limits, &mut stats, &n.crops()) {
            failure = Some(e);
            break;
        }
    }
    stats.publish(StageState::Stopping);
    failure.map_or(Ok(StageExit::Signalled), Err)
}

struct CropState {
    held: VecDeque<FrameSample>,
    pending: VecDeque<Detections>,
    det_seq: SeqTracker,
}

impl CropState {
    fn pump(
        &mut self,
        frames: &ipc::Input<[u8], FrameHeader>,
        dets: &ipc::Input<Detections, ()>,
        crops: &Output<[f32], CropHeader>,
        limits: &BoxLimits,
        stats: &mut StatsReporter,
        crops_name: &str,
    ) -> Result<(), StageError> {
        self.take_frames(frames, stats)?;
        self.take_detections(dets, stats)?;
        let oldest_held = self.held.front().map(|f| f.user_header().meta.seq);
        let held_full = self.held.len() == HELD_FRAMES;
        let mut keep = VecDeque::with_capacity(self.pending.len());
        while let Some(d) = self.pending.pop_front() {
            let actor = match d.chosen() {
                Ok(Some(a)) => *a,
                // No actor chosen (e.g. out of view): not an error.
                Ok(None) => {
                    stats.stats.skipped += 1;
                    continue;
                }
                Err(e) => {
                    warn!(seq = d.meta.seq, error = %e, error_kind = "bad_actor", "skipping frame");
                    stats.stats.errors += 1;
                    continue;
                }
            };
            let Some(frame) = self
                .held
                .iter()
                .find(|f| f.user_header().meta.seq == d.meta.seq)
            else {
                // Frame already evicted (or lost): the boxes cannot be used.
                let gone = oldest_held.is_some_and(|o| d.meta.seq < o) && held_full;
                if gone {
                    stats.stats.dropped += 1;
                } else {
                    keep.push_back(d);
                }
                continue;
            };
            crop_one(frame, &d, &actor, crops, limits, stats, crops_name)?;
        }
        self.pending = keep;
        Ok(())
    }

    /// Holds every frame that arrived (the oldest goes first when the
    /// subscriber would borrow more than `HELD_FRAMES`).
    fn take_frames(
        &mut self,
        frames: &ipc::Input<[u8], FrameHeader>,
        stats: &mut StatsReporter,
    ) -> Result<(), StageError> {
        loop {
            // Make room first: a subscriber may borrow at most HELD_FRAMES.
            if self.held.len() == HELD_FRAMES && frames.sub.has_samples().unwrap_or(false) {
                self.held.pop_front();
            }
            match frames.sub.receive() {
                Ok(Some(f)) => {
                    stats.stats.received += 1;
                    if let Err(e) = f.user_header().validate(f.payload().len()) {
                        warn!(seq = f.user_header().meta.seq, error = %e, error_kind = "bad_frame", "rejecting malformed frame");
                        stats.stats.errors += 1;
                        continue;
                    }
                    self.held.push_back(f);
                }
                Ok(None) => return Ok(()),
                Err(e) => return Err(receive_err("frames", e)),
            }
        }
    }

    /// Queues every box set that arrived (at most `PENDING_BOXES`; the
    /// oldest is dropped and counted).
    fn take_detections(
        &mut self,
        dets: &ipc::Input<Detections, ()>,
        stats: &mut StatsReporter,
    ) -> Result<(), StageError> {
        loop {
            match dets.sub.receive() {
                Ok(Some(d)) => {
                    let d = *d.payload();
                    stats.stats.dropped += self.det_seq.observe(d.meta.seq);
                    if self.pending.len() == PENDING_BOXES {
                        self.pending.pop_front();
                        stats.stats.dropped += 1;
                    }
                    self.pending.push_back(d);
                }
                Ok(None) => return Ok(()),
                Err(e) => return Err(receive_err("detections", e)),
            }
        }
    }
}

/// Crops the chosen actor of `d` out of its frame into a loaned `crops`
/// sample and publishes it; a box the kernel refuses is logged and counted.
fn crop_one(
    frame: &FrameSample,
    d: &Detections,
    actor: &hde_shm_types::Detection,
    crops: &Output<[f32], CropHeader>,
    limits: &BoxLimits,
    stats: &mut StatsReporter,
    crops_name: &str,
) -> Result<(), StageError> {
    let t0 = monotonic_ns();
    let h = *frame.user_header();
    let _span = debug_span!("crop", seq = h.meta.seq).entered();
    let view = FrameView {
        data: frame.payload(),
        width: h.width,
        height: h.height,
        stride: h.stride as usize,
    };
    let mut sample = crops
        .publisher
        .loan_slice_uninit(CROP_TENSOR_LEN)
        .map_err(|e| publish_err(crops_name, e))?;
    let geometry = match crop_into(&view, &actor.rect, limits, sample.payload_mut()) {
        Ok(g) => g,
        Err(e) => {
            warn!(seq = h.meta.seq, error = %e, error_kind = "bad_box", "skipping box");
            stats.stats.errors += 1;
            return Ok(());
        }
    };
    let mut meta = h.meta;
    meta.done_ns[Stage::Detect.index()] = d.meta.done_ns[Stage::Detect.index()];
    meta.stamp(Stage::Crop);
    *sample.user_header_mut() = CropHeader {
        meta,
        source_box: actor.rect,
        square_cx: geometry.cx,
        square_cy: geometry.cy,
        square_side: geometry.side,
        class: actor.class,
        track_id: actor.track_id,
        frame_width: h.width,
        frame_height: h.height,
    };
    // SAFETY: crop_into returned Ok, so it wrote every element.
    let sample = unsafe { sample.assume_init() };
    sample.send().map_err(|e| publish_err(crops_name, e))?;
    crops.notify();
    stats.stats.published += 1;
    stats.stats.last_seq = meta.seq;
    let done = monotonic_ns();
    stats.record(done - t0, done.saturating_sub(meta.capture_ns));
    Ok(())
}
