//! `hde stage detect`: the SSD detector and the tracker. For every frame it
//! publishes all tracks and the chosen actor on `detections`.
//!
//! The detector runs on the newest frame waiting. When it is slower than
//! the camera, the frames that arrived meanwhile get the tracks' motion
//! predictions ("coasting") instead of a detection, so the crop stage has
//! boxes for every frame and the pipeline keeps the camera's rate.

use std::path::Path;

use hde_shm_types::open;
use hde_shm_types::{monotonic_ns, Detections, FrameHeader, Stage, StageState};
use tracing::{debug, debug_span, info, warn};

use super::{
    publish_err, receive_err, waitset, ws_err, SeqTracker, StageCtx, StageError, StageExit,
    STATS_PERIOD,
};
use super::{wait_input, Wake};
use crate::ipc::{self, StatsReporter};
use hde_config::Config;
use hde_model::detector::Detector;
use hde_vision::detection::{class_index, DecodeParams};
use hde_vision::tracker::{Observation, Selection, Tracker};

/// Runs the detect stage until a signal. `detector` and `ort_lib` override
/// the config (command-line flags).
pub fn run(
    cfg: &Config,
    detector: Option<&Path>,
    ort_lib: Option<&Path>,
) -> Result<StageExit, StageError> {
    let lib = hde_model::paths::ort_library(ort_lib, &cfg.model.ort_library)?;
    let path = hde_model::paths::detector(detector, &cfg.detect.model)?;
    let d = &cfg.detect;
    let params = DecodeParams {
        classes: d
            .classes
            .iter()
            .filter_map(|c| class_index(c.actor_class()))
            .collect(),
        min_score: d.min_score,
        nms_iou: d.nms_iou,
    };
    let mut detector = Detector::load(&lib, &path, d.threads, params)?;
    info!(model = %path.display(), id = format_args!("{:016x}", detector.id), classes = ?d.classes, "detector loaded");

    let ctx = StageCtx::new(cfg, "detect")?;
    let n = &ctx.names;
    let frames = ipc::input_slice::<u8, FrameHeader>(&ctx.node, &n.frames(), &open::FRAMES)?;
    let out = ipc::output::<Detections, ()>(&ctx.node, &n.detections(), &open::DETECTIONS)?;
    let mut stats = StatsReporter::new(&ctx.node, n, Stage::Detect)?;
    let ws = waitset()?;
    let guard = ws.attach_notification(&frames.listener).map_err(ws_err)?;
    let tick = ws.attach_interval(STATS_PERIOD).map_err(ws_err)?;
    super::accept_termination(&ws);

    let tracker_cfg = cfg.tracker();
    let centred = matches!(tracker_cfg.selection, Selection::Centre(..));
    let mut tracker = Tracker::new(tracker_cfg);
    let mut seqs = SeqTracker::default();
    let mut actor = 0u64;
    info!(select = %d.select, "detect running");
    stats.publish(StageState::Running);
    let publish = |det: Detections, stats: &mut StatsReporter| -> Result<(), StageError> {
        out.publisher
            .send_copy(det)
            .map_err(|e| publish_err(&n.detections(), e))?;
        out.notify();
        stats.stats.published += 1;
        stats.stats.last_seq = det.meta.seq;
        Ok(())
    };
    loop {
        match wait_input(&ws, &[&guard], &tick, &mut stats)? {
            Wake::Stop => break,
            Wake::Idle => continue,
            Wake::Input => {}
        }
        frames.drain_events();
        loop {
            // Everything but the newest frame only gets predictions.
            let Some(frame) = frames
                .sub
                .receive()
                .map_err(|e| receive_err(&n.frames(), e))?
            else {
                break;
            };
            stats.stats.received += 1;
            let h = *frame.user_header();
            stats.stats.dropped += seqs.observe(h.meta.seq);
            if let Err(e) = h.validate(frame.payload().len()) {
                warn!(seq = h.meta.seq, error = %e, error_kind = "bad_frame", "rejecting malformed frame");
                stats.stats.errors += 1;
                continue;
            }
            let t0 = monotonic_ns();
            let newest = !frames.sub.has_samples().unwrap_or(false);
            let _span = debug_span!("detect", seq = h.meta.seq, newest).entered();
            let observations: Vec<Observation> = if newest {
                if centred {
                    tracker.set_selection(Selection::Centre(
                        0.5 * h.width as f32,
                        0.5 * h.height as f32,
                    ));
                }
                match detector.detect(frame.payload(), h.width, h.height, h.stride as usize) {
                    Ok(found) => found.into_iter().map(|(_, o)| o).collect(),
                    Err(e) => {
                        warn!(seq = h.meta.seq, error = %e, error_kind = "detector", "detection failed; coasting");
                        stats.stats.errors += 1;
                        Vec::new()
                    }
                }
            } else {
                stats.stats.skipped += 1;
                Vec::new()
            };
            drop(frame);
            let mut det = tracker.update(&observations);
            if det.actor_track_id != actor {
                debug!(
                    seq = h.meta.seq,
                    from = actor,
                    to = det.actor_track_id,
                    "actor track changed"
                );
                actor = det.actor_track_id;
            }
            det.meta = h.meta;
            det.meta.stamp(Stage::Detect);
            publish(det, &mut stats)?;
            let done = monotonic_ns();
            stats.record(done - t0, done.saturating_sub(h.meta.capture_ns));
        }
    }
    stats.publish(StageState::Stopping);
    Ok(StageExit::Signalled)
}
