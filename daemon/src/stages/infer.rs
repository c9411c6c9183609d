//! `hde stage infer`: runs the heading model on each crop, reading the
//! tensor in place from shared memory.

use std::path::Path;

use hde_shm_types::open;
use hde_shm_types::{monotonic_ns, CropHeader, Heading, Stage, StageState};
use tracing::{debug_span, info, warn};

use super::{
    publish_err, receive_err, waitset, ws_err, StageCtx, StageError, StageExit, STATS_PERIOD,
};
use super::{wait_input, Wake};
use crate::ipc::{self, StatsReporter};
use hde_config::Config;
use hde_model::heading::HeadingModel;

/// `(cos, sin)` → `(θ_image, confidence)`: the angle and the vector's norm
/// clamped to [0, 1].
pub fn decode(raw: [f32; 2]) -> (f32, f32) {
    (raw[1].atan2(raw[0]), raw[0].hypot(raw[1]).clamp(0.0, 1.0))
}

/// Runs the infer stage until a signal. `model` and `ort_lib` override the
/// config (command-line flags).
pub fn run(
    cfg: &Config,
    model: Option<&Path>,
    ort_lib: Option<&Path>,
) -> Result<StageExit, StageError> {
    let lib = hde_model::paths::ort_library(ort_lib, &cfg.model.ort_library)?;
    let model_path = hde_model::paths::model(model, &cfg.model.path)?;
    let mut model = HeadingModel::load(&lib, &model_path, cfg.model.threads)?;
    info!(model = %model_path.display(), id = format_args!("{:016x}", model.id), runtime = %lib.display(), "model loaded");

    let ctx = StageCtx::new(cfg, "infer")?;
    let n = &ctx.names;
    let crops = ipc::input_slice::<f32, CropHeader>(&ctx.node, &n.crops(), &open::CROPS)?;
    let headings = ipc::output::<Heading, ()>(&ctx.node, &n.headings(), &open::HEADINGS)?;
    let mut stats = StatsReporter::new(&ctx.node, n, Stage::Infer)?;
    let ws = waitset()?;
    let guard = ws.attach_notification(&crops.listener).map_err(ws_err)?;
    let tick = ws.attach_interval(STATS_PERIOD).map_err(ws_err)?;
    super::accept_termination(&ws);
    stats.publish(StageState::Running);
    loop {
        match wait_input(&ws, &[&guard], &tick, &mut stats)? {
            Wake::Stop => break,
            Wake::Idle => continue,
            Wake::Input => {}
        }
        crops.drain_events();
        while let Some(sample) = crops
            .sub
            .receive()
            .map_err(|e| receive_err(&n.crops(), e))?
        {
            stats.stats.received += 1;
            let t0 = monotonic_ns();
            let h = *sample.user_header();
            let _span = debug_span!("infer", seq = h.meta.seq).entered();
            let raw = match model.run(sample.payload()) {
                Ok(r) => r,
                Err(e) => {
                    warn!(seq = h.meta.seq, error = %e, error_kind = "inference", "inference failed");
                    stats.stats.errors += 1;
                    continue;
                }
            };
            drop(sample);
            let (theta_image, confidence) = decode(raw);
            let mut meta = h.meta;
            meta.stamp(Stage::Infer);
            let out = Heading {
                meta,
                source_box: h.source_box,
                class: h.class,
                raw,
                theta_image,
                confidence,
                track_id: h.track_id,
                model_id: model.id,
            };
            headings
                .publisher
                .send_copy(out)
                .map_err(|e| publish_err(&n.headings(), e))?;
            headings.notify();
            stats.stats.published += 1;
            stats.stats.last_seq = meta.seq;
            let done = monotonic_ns();
            stats.record(done - t0, done.saturating_sub(meta.capture_ns));
        }
    }
    stats.publish(StageState::Stopping);
    Ok(StageExit::Signalled)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decode_gives_angle_and_clamped_norm() {
        let (t, c) = decode([0.0, 0.5]);
        assert!((t - std::f32::consts::FRAC_PI_2).abs() < 1e-6 && (c - 0.5).abs() < 1e-6);
        let (t, c) = decode([-3.0, 0.0]);
        assert!((t - std::f32::consts::PI).abs() < 1e-6 && c == 1.0);
    }
}
