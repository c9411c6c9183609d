//! `hde stage raycast`: foot point → ground, θ_image → θ_world, covariance,
//! velocity; publishes `actor_pose` for the planner.

use std::collections::VecDeque;

use hde_shm_types::open;
use hde_shm_types::{
    monotonic_ns, pose_status, ActorClass, ActorPose, CameraPose, Heading, Stage, StageState,
};
use nalgebra::Point3;
use tracing::{debug_span, info, warn};

use super::{
    publish_err, receive_err, waitset, ws_err, StageCtx, StageError, StageExit, STATS_PERIOD,
};
use super::{wait_input, Wake};
use crate::config::{self, Config};
use crate::geometry::{self, CameraModel, RayMiss};
use crate::ipc::{self, StatsReporter};

/// Camera poses kept for matching and interpolation.
const POSE_HISTORY: usize = 64;

/// A validated camera pose at an instant.
#[derive(Debug, Clone, Copy)]
struct TimedPose {
    t_ns: u64,
    cam: CameraModel,
}

/// Recent camera poses, oldest first.
#[derive(Debug, Default)]
pub struct PoseBuffer {
    poses: VecDeque<TimedPose>,
}

impl PoseBuffer {
    /// Adds a validated pose (out-of-order samples are inserted in place).
    pub fn push(&mut self, t_ns: u64, cam: CameraModel) {
        if self.poses.len() == POSE_HISTORY {
            self.poses.pop_front();
        }
        let at = self.poses.partition_point(|p| p.t_ns <= t_ns);
        self.poses.insert(at, TimedPose { t_ns, cam });
    }

    /// The camera at `t_ns`: exact, interpolated between neighbours within
    /// `tol_ns`, or the nearest within `tol_ns`; with the status bit saying
    /// which.
    pub fn at(&self, t_ns: u64, tol_ns: u64) -> Option<(CameraModel, u32)> {
        let i = self.poses.partition_point(|p| p.t_ns < t_ns);
        let after = self.poses.get(i);
        if let Some(p) = after.filter(|p| p.t_ns == t_ns) {
            return Some((p.cam, 0));
        }
        let before = i.checked_sub(1).and_then(|j| self.poses.get(j));
        match (before, after) {
            (Some(a), Some(b)) if t_ns - a.t_ns <= tol_ns && b.t_ns - t_ns <= tol_ns => {
                let f = (t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
                Some((
                    geometry::interpolate(&a.cam, &b.cam, f),
                    pose_status::POSE_INTERPOLATED,
                ))
            }
            _ => {
                let near = [before, after]
                    .into_iter()
                    .flatten()
                    .min_by_key(|p| p.t_ns.abs_diff(t_ns))?;
                (near.t_ns.abs_diff(t_ns) <= tol_ns)
                    .then_some((near.cam, pose_status::POSE_NEAREST))
            }
        }
    }
}

/// α-β filter for the ground velocity of one track.
#[derive(Debug, Default, Clone, Copy)]
pub struct VelocityFilter {
    track: u64,
    t_ns: u64,
    pos: [f64; 2],
    vel: [f64; 2],
    updates: u32,
}

impl VelocityFilter {
    const ALPHA: f64 = 0.5;
    const BETA: f64 = 0.15;
    const MAX_GAP_NS: u64 = 500_000_000;

    /// Feeds a measured position; returns the velocity once it is settled.
    pub fn update(&mut self, track: u64, t_ns: u64, x: f64, y: f64) -> Option<[f64; 2]> {
        let dt_ns = t_ns.saturating_sub(self.t_ns);
        if self.updates == 0 || track != self.track || dt_ns == 0 || dt_ns > Self::MAX_GAP_NS {
            *self = VelocityFilter {
                track,
                t_ns,
                pos: [x, y],
                vel: [0.0; 2],
                updates: 1,
            };
            return None;
        }
        let dt = dt_ns as f64 * 1e-9;
        for (k, m) in [x, y].into_iter().enumerate() {
            let pred = self.pos[k] + self.vel[k] * dt;
            let r = m - pred;
            self.pos[k] = pred + Self::ALPHA * r;
            self.vel[k] += Self::BETA * r / dt;
        }
        self.t_ns = t_ns;
        self.updates += 1;
        (self.updates >= 4).then_some(self.vel)
    }
}

/// Turns one heading into a pose with `cam`; never returns a wrong number:
/// a failed cast yields NaN coordinates without the VALID bit.
pub fn solve(h: &Heading, cam: &CameraModel, cfg: &config::Raycast, mut status: u32) -> ActorPose {
    let mut pose = no_pose(h, status);
    if !h.source_box.is_well_formed() || !h.theta_image.is_finite() {
        pose.status |= pose_status::BAD_INPUT;
        return pose;
    }
    solve_into(&mut pose, h, cam, cfg, &mut status);
    pose
}

/// The pose published when there is none: NaN numbers, `status` bits, no
/// VALID bit.
pub fn no_pose(h: &Heading, status: u32) -> ActorPose {
    ActorPose {
        meta: h.meta,
        x: f64::NAN,
        y: f64::NAN,
        theta_world: f64::NAN,
        covariance: [f64::NAN; 9],
        velocity: [0.0; 2],
        range_m: f64::NAN,
        theta_image: h.theta_image,
        confidence: h.confidence,
        source_box: h.source_box,
        class: h.class,
        status,
        track_id: h.track_id,
    }
}

fn solve_into(
    pose: &mut ActorPose,
    h: &Heading,
    cam: &CameraModel,
    cfg: &config::Raycast,
    status: &mut u32,
) {
    let (fu, fv) = h.source_box.foot();
    // Continuous → pixel-index coordinates.
    let foot = (fu as f64 - 0.5, fv as f64 - 0.5);
    let theta_image = h.theta_image as f64;
    let hit = cam.cast(foot.0, foot.1, cfg.ground_z, cfg.max_range_m);
    let theta = geometry::theta_world(cam, foot, theta_image, cfg.ground_z, cfg.max_range_m);
    let (hit, theta) = match (hit, theta) {
        (Ok(p), Ok(t)) => (p, t),
        (Err(e), _) | (Ok(_), Err(e)) => {
            pose.status |= match e {
                RayMiss::BeyondRange(_) => pose_status::BEYOND_RANGE,
                RayMiss::NoHit | RayMiss::Undistort => pose_status::RAY_MISSES_GROUND,
            };
            return;
        }
    };
    let class = ActorClass::from_u32(h.class);
    let mut ground: Point3<f64> = hit;
    if cfg.footprint_correction {
        if let Some((p, _)) = geometry::footprint_corrected(&hit, &cam.centre, class, theta) {
            ground = p;
            *status |= pose_status::FOOTPRINT_CORRECTED;
        }
    }
    let box_h = h.source_box.height() as f64;
    let footprint_sigma =
        geometry::footprint(class).map_or(0.5, |(a, b)| 0.5 * (a - b).abs() + 0.05);
    let cov_xy = geometry::position_covariance(
        cam,
        foot,
        cfg.ground_z,
        (cfg.pixel_sigma, cfg.pixel_sigma + 0.02 * box_h),
        footprint_sigma,
    );
    let sigma_theta = (0.3 / (h.confidence as f64).max(0.05)).min(std::f64::consts::PI);
    if let Ok(c) = cov_xy {
        pose.covariance = [
            c[(0, 0)],
            c[(0, 1)],
            0.0,
            c[(1, 0)],
            c[(1, 1)],
            0.0,
            0.0,
            0.0,
            sigma_theta * sigma_theta,
        ];
    }
    if h.confidence < cfg.min_confidence {
        *status |= pose_status::LOW_CONFIDENCE;
    }
    pose.x = ground.x;
    pose.y = ground.y;
    pose.theta_world = theta;
    pose.range_m = (ground.coords - cam.centre).norm();
    pose.status = *status | pose_status::VALID;
}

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
                Some((cam, flag)) => solve(&h, &cam, &cfg.raycast, flag),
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
