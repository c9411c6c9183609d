//! `hde stage detect`: the SSD detector and the tracker. For every frame it
//! publishes all tracks and the chosen actor on `detections`.
//!
//! The detector runs on the newest frame waiting, and with `detect.every`
//! = N only on every N-th frame of the source's timeline. When it is
//! slower than the camera, the frames that arrived meanwhile, and the
//! frames between with N > 1, get the tracks' motion predictions
//! ("coasting") instead of a detection, so the crop stage has boxes for
//! every frame and the pipeline keeps the camera's rate.

use std::path::{Path, PathBuf};

use hde_shm_types::open;
use hde_shm_types::{monotonic_ns, Detections, FrameHeader, Stage, StageState};
use tracing::{debug, debug_span, info, warn};

use super::{
    publish_err, receive_err, waitset, ws_err, SeqTracker, StageCtx, StageError, StageExit,
    STATS_PERIOD,
};
use super::{wait_input, Wake};
use crate::ipc::{self, StatsReporter};
use hde_config::{Config, Detect, DetectPrecision};
use hde_model::detector::Detector;
use hde_model::heading::{ModelError, SessionOptions};
use hde_model::paths::{NotFound, DETECTOR_MODEL, DETECTOR_MODEL_INT8};
use hde_vision::detection::{class_index, DecodeParams};
use hde_vision::tracker::{Observation, Selection, Tracker};

/// The detector's file: `flag` (`--detector`), `HDE_DETECTOR`,
/// `detect.model`, else the file of `detect.precision` where setup or the
/// installation put it.
pub fn detector_path(d: &Detect, flag: Option<&Path>) -> Result<PathBuf, NotFound> {
    let file = match d.precision {
        DetectPrecision::Fp32 => DETECTOR_MODEL,
        DetectPrecision::Int8 => DETECTOR_MODEL_INT8,
    };
    hde_model::paths::detector_file(flag, &d.model, file)
}

/// Loads the detector at `path` as `[detect]` configures it (threads,
/// spinning, classes, thresholds).
pub fn load_detector(lib: &Path, path: &Path, d: &Detect) -> Result<Detector, ModelError> {
    let params = DecodeParams {
        classes: d
            .classes
            .iter()
            .filter_map(|c| class_index(c.actor_class()))
            .collect(),
        min_score: d.min_score,
        nms_iou: d.nms_iou,
    };
    let opts = SessionOptions {
        spinning: d.spinning,
        ..SessionOptions::threads(d.threads)
    };
    Detector::load_with(lib, path, &opts, params)
}

/// Runs the detect stage until a signal. `detector` and `ort_lib` override
/// the config (command-line flags).
pub fn run(
    cfg: &Config,
    detector: Option<&Path>,
    ort_lib: Option<&Path>,
) -> Result<StageExit, StageError> {
    let lib = hde_model::paths::ort_library(ort_lib, &cfg.model.ort_library)?;
    let d = &cfg.detect;
    let path = detector_path(d, detector)?;
    let detector = load_detector(&lib, &path, d)?;
    info!(model = %path.display(), id = format_args!("{:016x}", detector.id), predict_first = d.predict_first, precision = %d.precision, threads = d.threads, every = d.every, classes = ?d.classes, "detector loaded");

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
    let mut boxes = Boxes {
        centred: matches!(tracker_cfg.selection, Selection::Centre(..)),
        tracker: Tracker::new(tracker_cfg),
        detector,
        every: d.every,
        actor: 0,
        last_detected: None,
    };
    let mut seqs = SeqTracker::default();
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
            let run_detector = boxes.due(h.meta.seq, newest);
            let _span = debug_span!("detect", seq = h.meta.seq, newest, run_detector).entered();
            if !run_detector {
                stats.stats.skipped += 1;
            }
            boxes.centre(&h);
            // predict_first: this frame's boxes are the tracks' prediction,
            // out before its detection, which corrects them for the next.
            let mut published_ns = None;
            if d.predict_first {
                let det = boxes.tracker.predict();
                publish(boxes.stamp(det, &h), &mut stats)?;
                published_ns = Some(monotonic_ns());
            }
            let observations = if run_detector {
                boxes.detect(frame.payload(), &h, &mut stats)
            } else {
                Vec::new()
            };
            drop(frame);
            let det = boxes.tracker.update(&observations);
            if !d.predict_first {
                publish(boxes.stamp(det, &h), &mut stats)?;
            }
            let done = monotonic_ns();
            let published = published_ns.unwrap_or(done);
            stats.record(done - t0, published.saturating_sub(h.meta.capture_ns));
        }
    }
    stats.publish(StageState::Stopping);
    Ok(StageExit::Signalled)
}

/// Whether the detector runs on frame `seq` (see [`Boxes::due`]).
fn due(last_detected: Option<u64>, seq: u64, every: u32, newest: bool) -> bool {
    newest && last_detected.is_none_or(|l| seq.saturating_sub(l) >= u64::from(every))
}

/// The detector and the tracker of one stage, and whom they chose.
struct Boxes {
    detector: Detector,
    tracker: Tracker,
    /// `detect.select = "centre"`: the frame's centre, set per frame.
    centred: bool,
    /// `detect.every`.
    every: u32,
    actor: u64,
    last_detected: Option<u64>,
}

impl Boxes {
    /// Whether the detector runs on frame `seq`: the newest frame waiting,
    /// once `every` frames passed since the last detection (a backlog
    /// delays a detection, never skips a turn).
    fn due(&self, seq: u64, newest: bool) -> bool {
        due(self.last_detected, seq, self.every, newest)
    }

    fn centre(&mut self, h: &FrameHeader) {
        if self.centred {
            self.tracker.set_selection(Selection::Centre(
                0.5 * h.width as f32,
                0.5 * h.height as f32,
            ));
        }
    }

    /// The detector on one frame; a failure is logged and counted, and the
    /// tracks coast.
    fn detect(
        &mut self,
        data: &[u8],
        h: &FrameHeader,
        stats: &mut StatsReporter,
    ) -> Vec<Observation> {
        self.last_detected = Some(h.meta.seq);
        match self
            .detector
            .detect(data, h.width, h.height, h.stride as usize)
        {
            Ok(found) => found.into_iter().map(|(_, o)| o).collect(),
            Err(e) => {
                warn!(seq = h.meta.seq, error = %e, error_kind = "detector", "detection failed; coasting");
                stats.stats.errors += 1;
                Vec::new()
            }
        }
    }

    /// `det` as frame `h`'s sample, noting a change of actor.
    fn stamp(&mut self, mut det: Detections, h: &FrameHeader) -> Detections {
        if det.actor_track_id != self.actor {
            debug!(
                seq = h.meta.seq,
                from = self.actor,
                to = det.actor_track_id,
                "actor track changed"
            );
            self.actor = det.actor_track_id;
        }
        det.meta = h.meta;
        det.meta.stamp(Stage::Detect);
        det
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_detector_runs_on_every_nth_frame_and_a_backlog_delays_it() {
        let run = |every, newest: &dyn Fn(u64) -> bool| {
            let mut last = None;
            (0..8u64)
                .filter(|&s| {
                    let d = due(last, s, every, newest(s));
                    if d {
                        last = Some(s);
                    }
                    d
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(1, &|_| true), [0, 1, 2, 3, 4, 5, 6, 7]);
        assert_eq!(run(2, &|_| true), [0, 2, 4, 6]);
        assert_eq!(run(3, &|_| true), [0, 3, 6]);
        // Frames 2 and 3 arrive together: 3, the newest, is detected, and
        // the next turn counts from it.
        assert_eq!(run(2, &|s| s != 2), [0, 3, 5, 7]);
    }
}
