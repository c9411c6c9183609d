//! From a heading to a ground pose: the foot point ray-cast onto the ground,
//! θ_image turned into θ_world, the position's covariance, the camera pose
//! at the frame's instant and the track's ground velocity. Pure: the
//! `raycast` stage of the daemon runs it on each `Heading`.

use std::collections::VecDeque;

use hde_shm_types::{pose_status, ActorClass, ActorPose, Heading};
use nalgebra::Point3;

use crate::geometry::{self, CameraModel, RayMiss};

/// What [`solve`] needs to know besides the heading and the camera (the
/// daemon's `[raycast]` config section).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RaycastParams {
    /// Height of the ground plane, metres.
    pub ground_z: f64,
    /// Ground hits farther than this from the camera give no pose.
    pub max_range_m: f64,
    /// Shift the foot point by the actor class's footprint.
    pub footprint_correction: bool,
    /// Standard deviation of the foot pixel, pixels (for the covariance).
    pub pixel_sigma: f64,
    /// Below this heading confidence the pose is flagged `LOW_CONFIDENCE`.
    pub min_confidence: f32,
}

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

    /// The instant of the newest pose held.
    pub fn newest_ns(&self) -> Option<u64> {
        self.poses.back().map(|p| p.t_ns)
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
pub fn solve(h: &Heading, cam: &CameraModel, params: &RaycastParams, mut status: u32) -> ActorPose {
    let mut pose = no_pose(h, status);
    if !h.source_box.is_well_formed() || !h.theta_image.is_finite() {
        pose.status |= pose_status::BAD_INPUT;
        return pose;
    }
    solve_into(&mut pose, h, cam, params, &mut status);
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
    params: &RaycastParams,
    status: &mut u32,
) {
    let (fu, fv) = h.source_box.foot();
    // Continuous → pixel-index coordinates.
    let foot = (fu as f64 - 0.5, fv as f64 - 0.5);
    let theta_image = h.theta_image as f64;
    let hit = cam.cast(foot.0, foot.1, params.ground_z, params.max_range_m);
    let theta = geometry::theta_world(cam, foot, theta_image, params.ground_z, params.max_range_m);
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
    if params.footprint_correction {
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
        params.ground_z,
        (params.pixel_sigma, params.pixel_sigma + 0.02 * box_h),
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
    if h.confidence < params.min_confidence {
        *status |= pose_status::LOW_CONFIDENCE;
    }
    pose.x = ground.x;
    pose.y = ground.y;
    pose.theta_world = theta;
    pose.range_m = (ground.coords - cam.centre).norm();
    pose.status = *status | pose_status::VALID;
}
