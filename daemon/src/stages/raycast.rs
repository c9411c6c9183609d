//! `hde stage raycast`: foot point → ground, θ_image → θ_world, covariance,
//! velocity; publishes `actor_pose` for the planner.

use hde_shm_types::open;
use hde_shm_types::{monotonic_ns, pose_status, ActorPose, CameraPose, Heading, Stage, StageState};
use hde_vision::geometry::CameraModel;
use hde_vision::raycast::{no_pose, solve, PoseBuffer, VelocityFilter};
use tracing::{debug_span, info, warn};

use super::{
    publish_err, receive_err, waitset, ws_err, StageCtx, StageError, StageExit, STATS_PERIOD,
};
use super::{wait_input, Wake};
use crate::ipc::{self, StatsReporter};
use hde_config::Config;

/// Runs the raycast stage until a signal.
pub fn run(cfg: &Config) -> Result<StageExit, StageError> {
    let ctx = StageCtx::new(cfg, "raycast")?;
    let n = &ctx.names;
    let headings = ipc::input::<Heading, ()>(&ctx.node, &n.headings(), &open::HEADINGS)?;
    let cam_in = ipc::input::<CameraPose, ()>(&ctx.node, &n.camera_pose(), &open::CAMERA_POSE)?;
    let out = ipc::output::<ActorPose, ()>(&ctx.node, &n.actor_pose(), &open::ACTOR_POSE)?;
    let mut stats = StatsReporter::new(&ctx.node, n, Stage::Raycast)?;
    let ws = waitset()?;
    let hg = ws.attach_notification(&headings.listener).map_err(ws_err)?;
    let cg = ws.attach_notification(&cam_in.listener).map_err(ws_err)?;
    let tick = ws.attach_interval(STATS_PERIOD).map_err(ws_err)?;
    super::accept_termination(&ws);
    let tol_ns = (cfg.raycast.pose_tolerance_ms * 1e6) as u64;
    let params = cfg.raycast.params();
    let mut poses = PoseBuffer::default();
    let mut velocity = VelocityFilter::default();
    info!("raycast running");
    stats.publish(StageState::Running);
    loop {
        match wait_input(&ws, &[&hg, &cg], &tick, &mut stats)? {
            Wake::Stop => break,
            Wake::Idle => continue,
            Wake::Input => {}
        }
        cam_in.drain_events();
        headings.drain_events();
        while let Some(s) = cam_in
            .sub
            .receive()
            .map_err(|e| receive_err(&n.camera_pose(), e))?
        {
            let p = s.payload();
            match CameraModel::from_pose(p) {
                Ok(cam) => poses.push(p.meta.capture_ns, cam),
                Err(e) => {
                    warn!(seq = p.meta.seq, error = %e, error_kind = "bad_camera_pose", "rejecting camera pose");
                    stats.stats.errors += 1;
                }
            }
        }
        while let Some(s) = headings
            .sub
            .receive()
            .map_err(|e| receive_err(&n.headings(), e))?
        {
            stats.stats.received += 1;
            let t0 = monotonic_ns();
            let h = *s.payload();
            drop(s);
            let _span = debug_span!("raycast", seq = h.meta.seq).entered();
            let mut pose = match poses.at(h.meta.capture_ns, tol_ns) {
                Some((cam, flag)) => solve(&h, &cam, &params, flag),
                // Poses came but stopped before this frame: stale.
                None if poses.newest_ns().is_some_and(|t| t < h.meta.capture_ns) => no_pose(
                    &h,
                    pose_status::NO_CAMERA_POSE | pose_status::CAMERA_POSE_STALE,
                ),
                None => no_pose(&h, pose_status::NO_CAMERA_POSE),
            };
            if pose.is_valid() {
                if let Some(v) =
                    velocity.update(pose.track_id, pose.meta.capture_ns, pose.x, pose.y)
                {
                    pose.velocity = v;
                    pose.status |= pose_status::VELOCITY_VALID;
                }
            } else {
                stats.stats.skipped += 1;
            }
            pose.meta.stamp(Stage::Raycast);
            out.publisher
                .send_copy(pose)
                .map_err(|e| publish_err(&n.actor_pose(), e))?;
            out.notify();
            stats.stats.published += 1;
            stats.stats.last_seq = pose.meta.seq;
            let done = monotonic_ns();
            stats.record(done - t0, done.saturating_sub(pose.meta.capture_ns));
        }
    }
    stats.publish(StageState::Stopping);
    Ok(StageExit::Signalled)
}
