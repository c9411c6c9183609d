//! Ray-casting geometry: a pinhole camera with OpenCV radial-tangential
//! distortion, foot pixel → ground plane, θ_image → θ_world, the class-aware
//! footprint correction and the pose covariance.
//!
//! Pixel coordinates here are pixel-index coordinates (pixel centres at
//! integers), as OpenCV's intrinsics; boxes on the wire are in continuous
//! coordinates, so a box edge `v` is pixel-index `v − 0.5`.

use hde_shm_types::{ActorClass, CameraPose};
use nalgebra::{Matrix2, Matrix3, Point3, Rotation3, UnitQuaternion, Vector2, Vector3};

/// A camera pose or intrinsics that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// A value is NaN or infinite.
    #[error("camera pose has a non-finite {0}")]
    NotFinite(&'static str),
    /// fx or fy is outside any real camera's range.
    #[error("focal lengths must be within 1 ..= 1e6 px (fx = {fx}, fy = {fy})")]
    BadFocal {
        /// fx.
        fx: f64,
        /// fy.
        fy: f64,
    },
    /// The rotation is not orthonormal with determinant +1.
    #[error("rotation is not a proper rotation matrix (|R·Rᵀ − I| = {orthogonality:.2e}, det = {det:.4})")]
    NotARotation {
        /// Frobenius norm of R·Rᵀ − I.
        orthogonality: f64,
        /// Determinant.
        det: f64,
    },
}

/// Why a pixel gives no ground point.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RayMiss {
    /// The ray is parallel to the ground or points away from it.
    #[error("the ray does not meet the ground")]
    NoHit,
    /// The hit is beyond the configured range.
    #[error("the ground hit is {0:.1} m away, beyond the configured range")]
    BeyondRange(f64),
    /// Undistortion did not converge (pixel far outside the calibrated area).
    #[error("undistortion did not converge")]
    Undistort,
}

/// Calibrated camera at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// fx, fy, cx, cy (pixel-index coordinates).
    pub k: [f64; 4],
    /// k1, k2, p1, p2, k3.
    pub dist: [f64; 5],
    /// Rotation of `T_world_camera`.
    pub rotation: Rotation3<f64>,
    /// Camera centre in the world.
    pub centre: Vector3<f64>,
}

impl CameraModel {
    /// Validates a `camera_pose` sample from shared memory.
    pub fn from_pose(p: &CameraPose) -> Result<CameraModel, CameraError> {
        let i = &p.intrinsics;
        if ![i.fx, i.fy, i.cx, i.cy].iter().all(|v| v.is_finite()) {
            return Err(CameraError::NotFinite("intrinsic"));
        }
        if !i.distortion.iter().all(|v| v.is_finite()) {
            return Err(CameraError::NotFinite("distortion coefficient"));
        }
        if !p.rotation.iter().all(|v| v.is_finite()) {
            return Err(CameraError::NotFinite("rotation"));
        }
        if !p.translation.iter().all(|v| v.is_finite()) {
            return Err(CameraError::NotFinite("translation"));
        }
        let plausible = |f: f64| (1.0..=1e6).contains(&f);
        if !(plausible(i.fx) && plausible(i.fy)) {
            return Err(CameraError::BadFocal { fx: i.fx, fy: i.fy });
        }
        let m = Matrix3::from_row_slice(&p.rotation);
        let orthogonality = (m * m.transpose() - Matrix3::identity()).norm();
        let det = m.determinant();
        // Written so that a residual that overflowed to NaN fails too.
        if !(orthogonality <= 1e-6 && (det - 1.0).abs() <= 1e-6) {
            return Err(CameraError::NotARotation { orthogonality, det });
        }
        Ok(CameraModel {
            k: [i.fx, i.fy, i.cx, i.cy],
            dist: i.distortion,
            rotation: Rotation3::from_matrix_unchecked(m),
            centre: Vector3::from_row_slice(&p.translation),
        })
    }

    /// Applies the distortion model to normalised coordinates.
    pub fn distort_normalised(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.dist;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Pixel → undistorted normalised coordinates (Newton iterations on the
    /// distortion model; exact when there is no distortion).
    pub fn undistort(&self, u: f64, v: f64) -> Result<(f64, f64), RayMiss> {
        let [fx, fy, cx, cy] = self.k;
        let (xd, yd) = ((u - cx) / fx, (v - cy) / fy);
        if self.dist.iter().all(|&d| d == 0.0) {
            return Ok((xd, yd));
        }
        let target = Vector2::new(xd, yd);
        let mut p = target;
        for _ in 0..30 {
            let (dx, dy) = self.distort_normalised(p.x, p.y);
            let err = Vector2::new(dx, dy) - target;
            if err.norm() < 1e-12 {
                return Ok((p.x, p.y));
            }
            // Numerical Jacobian of the distortion.
            let h = 1e-7;
            let (ax, ay) = self.distort_normalised(p.x + h, p.y);
            let (bx, by) = self.distort_normalised(p.x, p.y + h);
            let j = Matrix2::new((ax - dx) / h, (bx - dx) / h, (ay - dy) / h, (by - dy) / h);
            let step = j.try_inverse().ok_or(RayMiss::Undistort)? * err;
            p -= step;
            if !p.x.is_finite() || !p.y.is_finite() {
                return Err(RayMiss::Undistort);
            }
        }
        let (dx, dy) = self.distort_normalised(p.x, p.y);
        if (Vector2::new(dx, dy) - target).norm() < 1e-9 {
            Ok((p.x, p.y))
        } else {
            Err(RayMiss::Undistort)
        }
    }

    /// Projects a world point to (distorted) pixel-index coordinates.
    pub fn project(&self, p: &Point3<f64>) -> Option<(f64, f64)> {
        let c = self.rotation.inverse() * (p.coords - self.centre);
        if c.z <= 1e-9 {
            return None;
        }
        let (x, y) = self.distort_normalised(c.x / c.z, c.y / c.z);
        let [fx, fy, cx, cy] = self.k;
        Some((fx * x + cx, fy * y + cy))
    }

    /// World direction of the ray through pixel-index `(u, v)`.
    pub fn ray(&self, u: f64, v: f64) -> Result<Vector3<f64>, RayMiss> {
        let (x, y) = self.undistort(u, v)?;
        Ok(self.rotation * Vector3::new(x, y, 1.0))
    }

    /// Intersects the ray through `(u, v)` with the plane `z = ground_z`.
    pub fn cast(
        &self,
        u: f64,
        v: f64,
        ground_z: f64,
        max_range: f64,
    ) -> Result<Point3<f64>, RayMiss> {
        let d = self.ray(u, v)?;
        let height = self.centre.z - ground_z;
        // The ray must point towards the plane.
        if d.z.abs() < 1e-12 || (height > 0.0) != (d.z < 0.0) || height == 0.0 {
            return Err(RayMiss::NoHit);
        }
        let s = -height / d.z;
        let hit = self.centre + d * s;
        // Extreme (finite) inputs can still overflow; no hit is better than
        // a non-finite one.
        if !hit.iter().all(|v| v.is_finite()) {
            return Err(RayMiss::NoHit);
        }
        let range = (d * s).norm();
        if range > max_range {
            return Err(RayMiss::BeyondRange(range));
        }
        Ok(Point3::from(hit))
    }
}

/// θ_image at pixel-index foot point `(u, v)` → θ_world (`docs/architecture.md`, "Angles"): cast
/// `p` and `p + ε·(cos θ, −sin θ)` and take the direction between the hits.
pub fn theta_world(
    cam: &CameraModel,
    foot: (f64, f64),
    theta_image: f64,
    ground_z: f64,
    max_range: f64,
) -> Result<f64, RayMiss> {
    const EPS: f64 = 1.0;
    let a = cam.cast(foot.0, foot.1, ground_z, max_range)?;
    let b = cam.cast(
        foot.0 + EPS * theta_image.cos(),
        foot.1 - EPS * theta_image.sin(),
        ground_z,
        f64::INFINITY,
    )?;
    let d = b - a;
    Ok(d.y.atan2(d.x))
}

/// Half extents `(along heading, across)` of an actor class's ground
/// footprint, metres. The box's bottom edge images the footprint's point
/// nearest the camera, not its centre.
pub fn footprint(class: ActorClass) -> Option<(f64, f64)> {
    match class {
        ActorClass::Person => Some((0.22, 0.15)),
        ActorClass::Car => Some((2.2, 0.9)),
        ActorClass::Unknown => None,
    }
}

/// Moves the ground point `hit` away from the camera by the footprint's
/// extent towards the camera (its support in that direction), given the
/// actor's heading. Returns the corrected point and the shift applied.
pub fn footprint_corrected(
    hit: &Point3<f64>,
    camera_centre: &Vector3<f64>,
    class: ActorClass,
    theta_world: f64,
) -> Option<(Point3<f64>, f64)> {
    let (along, across) = footprint(class)?;
    let away = Vector2::new(hit.x - camera_centre.x, hit.y - camera_centre.y);
    let n = away.norm();
    if n < 1e-6 {
        return None;
    }
    let dir = away / n;
    let heading = Vector2::new(theta_world.cos(), theta_world.sin());
    let cos_phi = dir.dot(&heading).abs();
    let sin_phi = (1.0 - cos_phi * cos_phi).max(0.0).sqrt();
    let shift = along * cos_phi + across * sin_phi;
    Some((
        Point3::new(hit.x + dir.x * shift, hit.y + dir.y * shift, hit.z),
        shift,
    ))
}

/// Covariance of `(x, y)` from pixel noise on the foot point, propagated
/// through the ground intersection (numerical Jacobian), plus the footprint
/// model's own uncertainty. Row-major 2×2.
pub fn position_covariance(
    cam: &CameraModel,
    foot: (f64, f64),
    ground_z: f64,
    sigma_px: (f64, f64),
    footprint_sigma_m: f64,
) -> Result<Matrix2<f64>, RayMiss> {
    let p = cam.cast(foot.0, foot.1, ground_z, f64::INFINITY)?;
    let pu = cam.cast(foot.0 + 1.0, foot.1, ground_z, f64::INFINITY)?;
    let pv = cam.cast(foot.0, foot.1 + 1.0, ground_z, f64::INFINITY)?;
    let j = Matrix2::new(pu.x - p.x, pv.x - p.x, pu.y - p.y, pv.y - p.y);
    let s = Matrix2::new(sigma_px.0.powi(2), 0.0, 0.0, sigma_px.1.powi(2));
    Ok(j * s * j.transpose() + Matrix2::identity() * footprint_sigma_m.powi(2))
}

/// Linear interpolation of two camera poses (slerp of the rotation) at
/// fraction `t` in [0, 1]; intrinsics are taken from `a`.
pub fn interpolate(a: &CameraModel, b: &CameraModel, t: f64) -> CameraModel {
    let qa = UnitQuaternion::from_rotation_matrix(&a.rotation);
    let qb = UnitQuaternion::from_rotation_matrix(&b.rotation);
    let q = qa.try_slerp(&qb, t, 1e-9).unwrap_or(qa);
    CameraModel {
        k: a.k,
        dist: a.dist,
        rotation: q.to_rotation_matrix(),
        centre: a.centre + (b.centre - a.centre) * t,
    }
}

/// θ_world → θ_image at the ground point `at` (`docs/architecture.md`,
/// "Angles"): the direction, on screen, from the projection of `at` to the
/// projection of `at + ε·(cos θ, sin θ, 0)`. The inverse of [`theta_world`].
pub fn theta_image(cam: &CameraModel, at: &Point3<f64>, theta_world: f64) -> Option<f64> {
    const EPS: f64 = 0.05;
    let ahead = at + Vector3::new(theta_world.cos(), theta_world.sin(), 0.0) * EPS;
    let (u0, v0) = cam.project(at)?;
    let (u1, v1) = cam.project(&ahead)?;
    Some((-(v1 - v0)).atan2(u1 - u0))
}

pub use crate::facing::{facing_from_across, facing_from_crop, GroundFacing};

#[cfg(test)]
mod tests {
    use super::*;
    use hde_shm_types::Intrinsics;
    use proptest::prelude::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// A camera `h` metres above the origin looking straight down, image
    /// right = world +x, image down = world −y.
    fn nadir(h: f64) -> CameraModel {
        let r = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        CameraModel {
            k: [500.0, 500.0, 319.5, 239.5],
            dist: [0.0; 5],
            rotation: Rotation3::from_matrix_unchecked(r),
            centre: Vector3::new(0.0, 0.0, h),
        }
    }

    /// The camera of a rendered synthetic frame as the pipeline sees it.
    fn model_of(c: &hde_scene::PinholeCamera) -> CameraModel {
        CameraModel {
            k: [c.fx, c.fy, c.cx, c.cy],
            dist: [0.0; 5],
            rotation: c.rotation,
            centre: c.translation,
        }
    }

    /// What an ideal pose teacher reports for a world heading: the facing
    /// vector in the frame of a camera looking straight at the crop centre.
    fn seen_in_crop(
        cam: &CameraModel,
        crop_centre: (f64, f64),
        world: Vector3<f64>,
    ) -> Vector3<f64> {
        let (x, y) = cam.undistort(crop_centre.0, crop_centre.1).unwrap();
        let v = Rotation3::rotation_between(&Vector3::z(), &Vector3::new(x, y, 1.0)).unwrap();
        v.inverse() * (cam.rotation.inverse() * world)
    }

    #[test]
    fn a_teachers_facing_gives_the_renderers_ground_truth() {
        // Rendered scenes of both actor kinds, every 7th frame: the facing
        // the actor really has, as an ideal teacher would see it in the crop
        // around its box, comes back as the renderer's own θ_world and
        // θ_image (which the scene computes with its own projection).
        let mut checked = 0;
        for (kind, seed) in [
            (hde_scene::ActorKind::Person, 3),
            (hde_scene::ActorKind::Car, 8),
        ] {
            let mut scene = hde_scene::Scene::new(hde_scene::SceneConfig {
                seed,
                actor: kind,
                ..Default::default()
            })
            .unwrap();
            for f in (0..120).step_by(7) {
                let st = scene.state_at(f);
                let t = &st.truth;
                if !t.visible {
                    continue;
                }
                let cam = model_of(&st.camera);
                let r = &t.rect;
                let centre = (0.5 * (r.x0 + r.x1) - 0.5, 0.5 * (r.y0 + r.y1) - 0.5);
                let foot = cam
                    .project(&Point3::new(t.position[0], t.position[1], 0.0))
                    .unwrap();
                let world = Vector3::new(t.theta_world.cos(), t.theta_world.sin(), 0.0);
                let g = facing_from_crop(
                    &cam,
                    centre,
                    foot,
                    seen_in_crop(&cam, centre, world),
                    0.0,
                    1e4,
                )
                .unwrap();
                let close = |a: f64, b: f64| (a - b).sin().abs() < 1e-6 && (a - b).cos() > 0.0;
                assert!(
                    close(g.theta_world, t.theta_world),
                    "{g:?} vs {}",
                    t.theta_world
                );
                assert!(
                    close(g.theta_image, t.theta_image),
                    "{g:?} vs {}",
                    t.theta_image
                );
                assert!((g.horizontal - 1.0).abs() < 1e-9);
                // The same from the person's left-to-right line (its right
                // is facing × up), as the teacher's shoulders and hips give.
                let across = world.cross(&Vector3::z());
                let a = facing_from_across(
                    &cam,
                    centre,
                    foot,
                    seen_in_crop(&cam, centre, across),
                    0.0,
                    1e4,
                )
                .unwrap();
                assert!(close(a.theta_world, t.theta_world), "{a:?}");
                assert!(close(a.theta_image, t.theta_image), "{a:?}");
                assert!((a.horizontal - 1.0).abs() < 1e-9);
                checked += 1;
            }
        }
        assert!(checked >= 20, "{checked} frames checked");
    }

    #[test]
    fn the_crops_own_camera_matters_off_the_optical_axis() {
        // A camera 10 m up, pitched 30° down; an actor facing along +x far to
        // the image's left: reading the crop's frame as the camera's own
        // would tilt the heading; the virtual camera's rotation removes it.
        let cam = oblique(
            Vector3::new(0.0, -20.0, 10.0),
            Vector3::new(0.0, 0.0, 0.0),
            [0.0; 5],
        );
        let ground = Point3::new(-12.0, 4.0, 0.0);
        let (u, v) = cam.project(&ground).unwrap();
        let centre = (u, v - 40.0);
        let world = Vector3::new(1.0, 0.0, 0.0);
        let seen = seen_in_crop(&cam, centre, world);
        let right = facing_from_crop(&cam, centre, (u, v), seen, 0.0, 1e4).unwrap();
        assert!(right.theta_world.abs() < 1e-9, "{right:?}");
        // The same vector taken as camera axes (no virtual rotation).
        let naive = cam.rotation * seen;
        let naive_theta = naive.y.atan2(naive.x);
        assert!(
            naive_theta.abs() > 0.05,
            "off-axis error only {naive_theta} rad"
        );
    }

    #[test]
    fn theta_image_inverts_theta_world() {
        let cam = oblique(
            Vector3::new(5.0, -30.0, 12.0),
            Vector3::new(0.0, 0.0, 0.0),
            [0.0; 5],
        );
        let at = Point3::new(2.0, 3.0, 0.0);
        let (u, v) = cam.project(&at).unwrap();
        for k in 0..16 {
            let tw = -PI + k as f64 * PI / 8.0 + 0.1;
            let ti = theta_image(&cam, &at, tw).unwrap();
            let back = theta_world(&cam, (u, v), ti, 0.0, 1e4).unwrap();
            assert!(
                (back - tw).sin().abs() < 1e-3 && (back - tw).cos() > 0.0,
                "{tw} -> {ti} -> {back}"
            );
        }
    }

    #[test]
    fn a_vertical_or_empty_facing_has_no_heading() {
        let cam = nadir(10.0);
        let up = facing_from_crop(
            &cam,
            (319.5, 239.5),
            (320.0, 250.0),
            Vector3::new(0.0, 0.0, 1.0),
            0.0,
            1e4,
        )
        .unwrap();
        assert!(up.horizontal < 1e-9, "{up:?}");
        assert!(facing_from_crop(
            &cam,
            (319.5, 239.5),
            (320.0, 250.0),
            Vector3::zeros(),
            0.0,
            1e4
        )
        .is_err());
        let nan = Vector3::new(f64::NAN, 0.0, 1.0);
        assert!(facing_from_crop(&cam, (319.5, 239.5), (320.0, 250.0), nan, 0.0, 1e4).is_err());
    }

    fn oblique(eye: Vector3<f64>, target: Vector3<f64>, dist: [f64; 5]) -> CameraModel {
        let rot = hde_scene::look_at(&Point3::from(eye), &Point3::from(target), 0.0);
        CameraModel {
            k: [600.0, 610.0, 320.0, 240.0],
            dist,
            rotation: rot,
            centre: eye,
        }
    }

    #[test]
    fn nadir_camera_casts_pixels_to_metres_exactly() {
        let cam = nadir(10.0);
        let p = cam.cast(319.5, 239.5, 0.0, 100.0).unwrap();
        assert!(p.coords.norm() < 1e-12);
        // 50 px right at 10 m height and f = 500 → 1 m along +x.
        let p = cam.cast(369.5, 239.5, 0.0, 100.0).unwrap();
        assert!((p.x - 1.0).abs() < 1e-12 && p.y.abs() < 1e-12);
        // 50 px down → 1 m towards −y.
        let p = cam.cast(319.5, 289.5, 0.0, 100.0).unwrap();
        assert!((p.y + 1.0).abs() < 1e-12);
        // A raised ground plane is closer.
        let p = cam.cast(369.5, 239.5, 5.0, 100.0).unwrap();
        assert!((p.x - 0.5).abs() < 1e-12 && (p.z - 5.0).abs() < 1e-12);
    }

    #[test]
    fn theta_conversion_matches_the_convention_from_above() {
        // From straight above, image right = +x and image up = +y, so
        // θ_world = θ_image for this camera.
        let cam = nadir(20.0);
        for k in -7..8 {
            let t = k as f64 * 0.4;
            let w = theta_world(&cam, (300.0, 200.0), t, 0.0, 100.0).unwrap();
            assert!(hde_scene::wrap_angle(w - t).abs() < 1e-9, "{t} → {w}");
        }
        // 0 = image right, +π/2 = image up, −π/2 = image down.
        assert!(
            (theta_world(&cam, (300.0, 200.0), FRAC_PI_2, 0.0, 100.0).unwrap() - FRAC_PI_2).abs()
                < 1e-9
        );
    }

    #[test]
    fn rays_that_miss_the_ground_are_flagged_not_numbers() {
        // Horizontal camera at 10 m: the upper half of the image is sky.
        let cam = oblique(
            Vector3::new(0.0, 0.0, 10.0),
            Vector3::new(100.0, 0.0, 10.0),
            [0.0; 5],
        );
        assert_eq!(cam.cast(320.0, 100.0, 0.0, 1e9), Err(RayMiss::NoHit));
        assert_eq!(cam.cast(320.0, 240.0, 0.0, 1e9), Err(RayMiss::NoHit));
        assert!(
            matches!(cam.cast(320.0, 250.0, 0.0, 100.0), Err(RayMiss::BeyondRange(r)) if r > 100.0)
        );
        assert!(cam.cast(320.0, 470.0, 0.0, 100.0).is_ok());
        // A camera below the ground plane looking down never hits it.
        let under = nadir(-1.0);
        assert_eq!(under.cast(320.0, 240.0, 0.0, 1e9), Err(RayMiss::NoHit));
    }

    #[test]
    fn bad_camera_poses_are_refused() {
        let mut p = CameraPose {
            intrinsics: Intrinsics {
                fx: 500.0,
                fy: 500.0,
                cx: 320.0,
                cy: 240.0,
                ..Default::default()
            },
            rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            ..Default::default()
        };
        assert!(CameraModel::from_pose(&p).is_ok());
        p.rotation[4] = 1.1;
        assert!(matches!(
            CameraModel::from_pose(&p),
            Err(CameraError::NotARotation { .. })
        ));
        p.rotation = [1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0]; // reflection
        assert!(matches!(
            CameraModel::from_pose(&p),
            Err(CameraError::NotARotation { .. })
        ));
        // Finite entries whose products overflow: R·Rᵀ − I is NaN, which
        // once compared as "not above the tolerance" (found by cargo fuzz).
        p.rotation = [
            297.0, 7.7e49, 297.0, -5e187, 7.7e49, 297.0, 1.4e306, 1.4e306, 2e-118,
        ];
        assert!(matches!(
            CameraModel::from_pose(&p),
            Err(CameraError::NotARotation { .. })
        ));
        p.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        p.translation[2] = f64::NAN;
        assert_eq!(
            CameraModel::from_pose(&p),
            Err(CameraError::NotFinite("translation"))
        );
        p.translation[2] = 0.0;
        p.intrinsics.fx = 0.0;
        assert!(matches!(
            CameraModel::from_pose(&p),
            Err(CameraError::BadFocal { .. })
        ));
    }

    #[test]
    fn footprint_correction_moves_away_from_the_camera_by_the_support() {
        let hit = Point3::new(10.0, 0.0, 0.0);
        let cam = Vector3::new(0.0, 0.0, 10.0);
        // Car facing the camera's viewing direction: full half-length.
        let (p, s) = footprint_corrected(&hit, &cam, ActorClass::Car, 0.0).unwrap();
        assert!((s - 2.2).abs() < 1e-12 && (p.x - 12.2).abs() < 1e-12);
        // Side-on: half-width.
        let (_, s) = footprint_corrected(&hit, &cam, ActorClass::Car, FRAC_PI_2).unwrap();
        assert!((s - 0.9).abs() < 1e-12);
        // Facing the camera is the same support as facing away.
        let (_, s2) = footprint_corrected(&hit, &cam, ActorClass::Car, PI).unwrap();
        assert!((s2 - 2.2).abs() < 1e-12);
        assert!(footprint_corrected(&hit, &cam, ActorClass::Unknown, 0.0).is_none());
    }

    #[test]
    fn covariance_grows_with_range() {
        let near = oblique(Vector3::new(-10.0, 0.0, 10.0), Vector3::zeros(), [0.0; 5]);
        let far = oblique(Vector3::new(-30.0, 0.0, 10.0), Vector3::zeros(), [0.0; 5]);
        let cn = position_covariance(&near, (320.0, 240.0), 0.0, (1.0, 1.0), 0.0).unwrap();
        let cf = position_covariance(&far, (320.0, 240.0), 0.0, (1.0, 1.0), 0.0).unwrap();
        assert!(cf.trace() > 4.0 * cn.trace());
        assert!(cn.determinant() > 0.0);
    }

    proptest! {
        #[test]
        fn cast_inverts_project_with_distortion(
            ex in -40.0f64..40.0, ey in -40.0f64..40.0, ez in 2.0f64..60.0,
            tx in -5.0f64..5.0, ty in -5.0f64..5.0,
            gx in -3.0f64..3.0, gy in -3.0f64..3.0,
            k1 in -0.2f64..0.05, k2 in -0.05f64..0.05, p1 in -0.002f64..0.002,
        ) {
            prop_assume!((ex - tx).hypot(ey - ty) > 1.0);
            let cam = oblique(Vector3::new(ex, ey, ez), Vector3::new(tx, ty, 0.0), [k1, k2, p1, -p1, 0.0]);
            let g = Point3::new(tx + gx, ty + gy, 0.0);
            let (u, v) = cam.project(&g).unwrap();
            prop_assume!((-200.0..840.0).contains(&u) && (-200.0..680.0).contains(&v));
            let back = cam.cast(u, v, 0.0, 1e6).unwrap();
            prop_assert!((back - g).norm() < 1e-6 * (1.0 + (g.coords - cam.centre).norm()),
                "{:?} vs {:?}", back, g);
        }

        #[test]
        fn theta_world_inverts_the_projected_heading(
            ex in -40.0f64..40.0, ey in -40.0f64..40.0, ez in 3.0f64..60.0,
            heading in -std::f64::consts::PI..std::f64::consts::PI,
            k1 in -0.1f64..0.05,
        ) {
            prop_assume!(ex.hypot(ey) > 2.0);
            let cam = oblique(Vector3::new(ex, ey, ez), Vector3::zeros(), [k1, 0.0, 0.0, 0.0, 0.0]);
            // Ground truth as the synthetic generator makes it: project the
            // heading vector at the foot point.
            let g = Point3::origin();
            let d = Vector3::new(heading.cos(), heading.sin(), 0.0) * 1e-4;
            let (u0, v0) = cam.project(&g).unwrap();
            let (u1, v1) = cam.project(&(g + d)).unwrap();
            let theta_image = (-(v1 - v0)).atan2(u1 - u0);
            let w = theta_world(&cam, (u0, v0), theta_image, 0.0, 1e6).unwrap();
            prop_assert!(hde_scene::wrap_angle(w - heading).abs() < 1e-3, "{} vs {}", w, heading);
        }
    }
}
