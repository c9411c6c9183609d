//! The drone camera: an undistorted pinhole in OpenCV axes.

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

/// Pinhole camera with pose `T_world_camera`. Pixel coordinates are
/// pixel-index coordinates (pixel centres at integers), as OpenCV.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Rotation of `T_world_camera` (camera axes: x right, y down, z forward).
    pub rotation: Rotation3<f64>,
    /// Camera centre in the world.
    pub translation: Vector3<f64>,
}

impl PinholeCamera {
    /// Camera centre as a point.
    pub fn centre(&self) -> Point3<f64> {
        Point3::from(self.translation)
    }

    /// World point → camera frame.
    pub fn to_camera(&self, p: &Point3<f64>) -> Vector3<f64> {
        self.rotation.inverse() * (p.coords - self.translation)
    }

    /// Projects a world point to pixel-index coordinates; `None` behind the
    /// camera (closer than 1 cm in depth).
    pub fn project(&self, p: &Point3<f64>) -> Option<(f64, f64)> {
        let c = self.to_camera(p);
        (c.z > 0.01).then(|| (self.fx * c.x / c.z + self.cx, self.fy * c.y / c.z + self.cy))
    }

    /// Direction (not normalised) of the ray through pixel-index `(u, v)`,
    /// in world axes.
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        self.rotation * Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Row-major rotation matrix.
    pub fn rotation_row_major(&self) -> [f64; 9] {
        let m: &Matrix3<f64> = self.rotation.matrix();
        [
            m[(0, 0)],
            m[(0, 1)],
            m[(0, 2)],
            m[(1, 0)],
            m[(1, 1)],
            m[(1, 2)],
            m[(2, 0)],
            m[(2, 1)],
            m[(2, 2)],
        ]
    }
}

/// Rotation of a camera at `eye` looking at `target` with world z up and an
/// extra `roll` (radians) about the optical axis. OpenCV axes: x right,
/// y down, z forward.
pub fn look_at(eye: &Point3<f64>, target: &Point3<f64>, roll: f64) -> Rotation3<f64> {
    let z = (target - eye).normalize();
    let up = Vector3::z();
    let mut x = z.cross(&up);
    if x.norm() < 1e-9 {
        x = Vector3::x();
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let (s, c) = roll.sin_cos();
    let xr = x * c + y * s;
    let yr = -x * s + y * c;
    Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[xr, yr, z]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_points_the_optical_axis_at_the_target() {
        let eye = Point3::new(10.0, -5.0, 8.0);
        let target = Point3::new(0.0, 0.0, 0.0);
        let cam = PinholeCamera {
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
            width: 640,
            height: 480,
            rotation: look_at(&eye, &target, 0.0),
            translation: eye.coords,
        };
        let (u, v) = cam.project(&target).unwrap();
        assert!((u - 320.0).abs() < 1e-9 && (v - 240.0).abs() < 1e-9);
        // A point above the target appears above the centre (smaller v).
        let (_, v_up) = cam.project(&Point3::new(0.0, 0.0, 1.0)).unwrap();
        assert!(v_up < 240.0);
        // Rotation is orthonormal and right-handed.
        let m = cam.rotation.matrix();
        assert!((m * m.transpose() - Matrix3::identity()).norm() < 1e-12);
        assert!((m.determinant() - 1.0).abs() < 1e-12);
        // ray() inverts project().
        let p = Point3::new(1.0, 2.0, 0.3);
        let (u, v) = cam.project(&p).unwrap();
        let d = cam.ray(u, v).normalize();
        let expected = (p - eye).normalize();
        assert!((d - expected).norm() < 1e-9);
    }
}
