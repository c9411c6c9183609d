//! A pose teacher's facing, measured in a crop, turned into a heading on
//! the ground and at the foot point (`docs/architecture.md`, "Angles"):
//! the crop's virtual camera, the camera's rotation, the ground plane.

use nalgebra::{Rotation3, Vector3};

use crate::geometry::{theta_image, CameraModel, RayMiss};

/// A facing direction measured in a crop's own frame, on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundFacing {
    /// Heading on the ground, world frame, radians.
    pub theta_world: f64,
    /// The same at the foot point in the image (the model's target).
    pub theta_image: f64,
    /// Share of the 3-D vector that lies in the ground plane (1: level,
    /// 0: straight up or down, no heading to speak of).
    pub horizontal: f64,
}

/// Turns a 3-D facing vector seen in a crop (a pose teacher's torso forward,
/// in the frame of a camera looking straight at the crop's centre: x right,
/// y down, z away) into a heading on the ground and at the foot point.
///
/// The crop's virtual camera is the real one turned, by the smallest
/// rotation, from its optical axis onto the ray through `crop_centre`
/// (pixel-index coordinates); the vector goes through that rotation and the
/// camera's into the world, where its horizontal part is the heading. The
/// foot point `foot` is cast onto `z = ground_z` for θ_image.
pub fn facing_from_crop(
    cam: &CameraModel,
    crop_centre: (f64, f64),
    foot: (f64, f64),
    forward: Vector3<f64>,
    ground_z: f64,
    max_range: f64,
) -> Result<GroundFacing, RayMiss> {
    let norm = forward.norm();
    if !(norm.is_finite() && norm > 0.0) {
        return Err(RayMiss::NoHit);
    }
    let world = crop_to_world(cam, crop_centre, forward)?;
    let horizontal = world.xy().norm() / norm;
    on_the_ground(cam, foot, world, horizontal, ground_z, max_range)
}

/// Like [`facing_from_crop`], from the person's left-to-right line (a pose
/// teacher's shoulders plus hips) instead of a facing vector: the facing is
/// the world's up × that line, so a camera that looks down at the person
/// (whose crop's "up" is not the world's) costs nothing. `horizontal` is
/// then the share of the line that lies in the ground plane.
pub fn facing_from_across(
    cam: &CameraModel,
    crop_centre: (f64, f64),
    foot: (f64, f64),
    across: Vector3<f64>,
    ground_z: f64,
    max_range: f64,
) -> Result<GroundFacing, RayMiss> {
    let norm = across.norm();
    if !(norm.is_finite() && norm > 0.0) {
        return Err(RayMiss::NoHit);
    }
    let line = crop_to_world(cam, crop_centre, across)?;
    let horizontal = line.xy().norm() / norm;
    let facing = Vector3::z().cross(&line);
    on_the_ground(cam, foot, facing, horizontal, ground_z, max_range)
}

/// A vector in the frame of the crop's virtual camera (the real one turned,
/// by the smallest rotation, onto the ray through `crop_centre`) in world
/// coordinates.
fn crop_to_world(
    cam: &CameraModel,
    crop_centre: (f64, f64),
    v: Vector3<f64>,
) -> Result<Vector3<f64>, RayMiss> {
    let (x, y) = cam.undistort(crop_centre.0, crop_centre.1)?;
    let axis = Vector3::new(x, y, 1.0);
    let virtual_to_camera =
        Rotation3::rotation_between(&Vector3::z(), &axis).unwrap_or_else(Rotation3::identity);
    Ok(cam.rotation * (virtual_to_camera * v))
}

/// The heading of a world vector's horizontal part, on the ground and at
/// the foot point in the image.
fn on_the_ground(
    cam: &CameraModel,
    foot: (f64, f64),
    world: Vector3<f64>,
    horizontal: f64,
    ground_z: f64,
    max_range: f64,
) -> Result<GroundFacing, RayMiss> {
    let theta_world = world.y.atan2(world.x);
    let at = cam.cast(foot.0, foot.1, ground_z, max_range)?;
    let theta_image = theta_image(cam, &at, theta_world).ok_or(RayMiss::NoHit)?;
    Ok(GroundFacing {
        theta_world,
        theta_image,
        horizontal,
    })
}
