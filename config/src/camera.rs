//! `[camera]`: a real camera's intrinsics and placement, and who publishes
//! its pose.

use hde_shm_types::Intrinsics;
use serde::{Deserialize, Serialize};

use crate::error::{check, Invalid};

/// `camera.pose`: where the camera's pose comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraPose {
    /// Capture publishes this section's placement with every frame (a fixed
    /// camera).
    Static,
    /// Another process (a flight controller bridge) publishes `camera_pose`.
    External,
    /// `hde run` starts `hde mavlink`, which turns the flight controller's
    /// MAVLink attitude, position and gimbal messages (`[mavlink]`) into
    /// `camera_pose` with this section's intrinsics.
    Mavlink,
}

impl std::fmt::Display for CameraPose {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            CameraPose::Static => "static",
            CameraPose::External => "external",
            CameraPose::Mavlink => "mavlink",
        })
    }
}

/// `[camera]`: a real camera's intrinsics and placement. The synthetic
/// source ignores it (its drone camera is part of the scene).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Camera {
    /// Who publishes the camera's pose on `camera_pose`.
    pub pose: CameraPose,
    /// Focal length x, pixels; 0 = from `hfov_deg`.
    pub fx: f64,
    /// Focal length y, pixels; 0 = same as `fx`.
    pub fy: f64,
    /// Principal point x, pixels; negative = the image centre.
    pub cx: f64,
    /// Principal point y, pixels; negative = the image centre.
    pub cy: f64,
    /// Horizontal field of view used when `fx` = 0, degrees.
    pub hfov_deg: f64,
    /// OpenCV distortion `[k1, k2, p1, p2, k3]`.
    pub distortion: [f64; 5],
    /// Image size the intrinsics refer to (0 = the frames' size); frames of
    /// another size get the intrinsics scaled.
    pub width: u32,
    /// See `width`.
    pub height: u32,
    /// Camera centre in the world, metres `[x, y, z]` (z up).
    pub position: [f64; 3],
    /// Viewing direction: compass angle from world +x towards +y, degrees.
    pub yaw_deg: f64,
    /// Viewing direction below the horizontal, degrees (90 = straight down).
    pub pitch_deg: f64,
    /// Rotation about the viewing direction, degrees (positive: the image
    /// turns clockwise).
    pub roll_deg: f64,
}

impl Default for Camera {
    fn default() -> Self {
        Camera {
            pose: CameraPose::External,
            fx: 0.0,
            fy: 0.0,
            cx: -1.0,
            cy: -1.0,
            hfov_deg: 60.0,
            distortion: [0.0; 5],
            width: 0,
            height: 0,
            position: [0.0, 0.0, 10.0],
            yaw_deg: 0.0,
            pitch_deg: 45.0,
            roll_deg: 0.0,
        }
    }
}

impl Camera {
    /// Checks `[camera]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        for (key, v) in [("camera.fx", self.fx), ("camera.fy", self.fy)] {
            check(
                v.is_finite() && (v == 0.0 || (1.0..=1e6).contains(&v)),
                key,
                v,
                "0 (derived) or 1 ..= 1e6 pixels",
            )?;
        }
        for (key, v) in [("camera.cx", self.cx), ("camera.cy", self.cy)] {
            check(
                v.is_finite() && v < 1e6,
                key,
                v,
                "a pixel position (negative = the image centre)",
            )?;
        }
        check(
            self.hfov_deg > 1.0 && self.hfov_deg < 179.0,
            "camera.hfov_deg",
            self.hfov_deg,
            "1 < hfov < 179 degrees",
        )?;
        check(
            self.distortion
                .iter()
                .all(|d| d.is_finite() && d.abs() < 100.0),
            "camera.distortion",
            format!("{:?}", self.distortion),
            "[k1, k2, p1, p2, k3], finite, each |value| < 100",
        )?;
        let (w, h) = (self.width, self.height);
        check(
            (w == 0) == (h == 0) && w <= 16384 && h <= 16384,
            "camera.width",
            format!("{w}x{h}"),
            "both 0 (the frames' size) or both 1 ..= 16384 pixels",
        )?;
        check(
            self.pose != CameraPose::Mavlink || w > 0,
            "camera.width",
            format!("{w}x{h}"),
            "the calibrated image size with camera.pose = \"mavlink\" (the bridge publishes the \
             intrinsics before any frame arrives), e.g. width = 1920 and height = 1080",
        )?;
        check(
            self.position.iter().all(|v| v.is_finite()),
            "camera.position",
            format!("{:?}", self.position),
            "finite [x, y, z] metres",
        )?;
        for (key, v, lo, hi) in [
            ("camera.yaw_deg", self.yaw_deg, -360.0, 360.0),
            ("camera.pitch_deg", self.pitch_deg, -90.0, 90.0),
            ("camera.roll_deg", self.roll_deg, -180.0, 180.0),
        ] {
            check(
                v.is_finite() && (lo..=hi).contains(&v),
                key,
                v,
                &format!("{lo} ..= {hi} degrees"),
            )?;
        }
        Ok(())
    }
}

impl Camera {
    /// The camera of `[camera]` for a `width × height` frame: intrinsics
    /// (scaled when the frame is not the calibrated size), and `T_world_camera`
    /// as row-major rotation and translation (camera axes x right, y down, z
    /// forward).
    pub fn static_pose(&self, width: u32, height: u32) -> (Intrinsics, [f64; 9], [f64; 3]) {
        let c = self;
        let (w, h) = (f64::from(width), f64::from(height));
        let (cw, ch) = if c.width == 0 {
            (w, h)
        } else {
            (f64::from(c.width), f64::from(c.height))
        };
        let fx = if c.fx > 0.0 {
            c.fx
        } else {
            0.5 * cw / (0.5 * c.hfov_deg.to_radians()).tan()
        };
        let fy = if c.fy > 0.0 { c.fy } else { fx };
        let cx = if c.cx >= 0.0 { c.cx } else { 0.5 * cw - 0.5 };
        let cy = if c.cy >= 0.0 { c.cy } else { 0.5 * ch - 0.5 };
        let (sx, sy) = (w / cw, h / ch);
        let intrinsics = Intrinsics {
            fx: fx * sx,
            fy: fy * sy,
            cx: (cx + 0.5) * sx - 0.5,
            cy: (cy + 0.5) * sy - 0.5,
            distortion: c.distortion,
            width,
            height,
        };
        let (yaw, pitch, roll) = (
            c.yaw_deg.to_radians(),
            c.pitch_deg.to_radians(),
            c.roll_deg.to_radians(),
        );
        let fwd = [
            pitch.cos() * yaw.cos(),
            pitch.cos() * yaw.sin(),
            -pitch.sin(),
        ];
        let right0 = [yaw.sin(), -yaw.cos(), 0.0];
        let down0 = cross(fwd, right0);
        let (cr, sr) = (roll.cos(), roll.sin());
        let right: [f64; 3] = std::array::from_fn(|i| cr * right0[i] + sr * down0[i]);
        let down: [f64; 3] = std::array::from_fn(|i| -sr * right0[i] + cr * down0[i]);
        // Columns are the camera axes in world coordinates.
        let rotation = [
            right[0], down[0], fwd[0], //
            right[1], down[1], fwd[1], //
            right[2], down[2], fwd[2],
        ];
        (intrinsics, rotation, c.position)
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axes(r: &[f64; 9]) -> ([f64; 3], [f64; 3], [f64; 3]) {
        ([r[0], r[3], r[6]], [r[1], r[4], r[7]], [r[2], r[5], r[8]])
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn static_camera_axes_follow_yaw_pitch_and_roll() {
        let mut c = Camera {
            pitch_deg: 0.0,
            ..Default::default()
        };
        let (_, r, _) = c.static_pose(640, 480);
        let (x, y, z) = axes(&r);
        assert!(
            close(z, [1.0, 0.0, 0.0]) && close(x, [0.0, -1.0, 0.0]) && close(y, [0.0, 0.0, -1.0])
        );
        c.pitch_deg = 90.0;
        c.yaw_deg = 90.0;
        let (_, r, _) = c.static_pose(640, 480);
        let (x, y, z) = axes(&r);
        // Straight down, image top towards +y.
        assert!(close(z, [0.0, 0.0, -1.0]), "{z:?}");
        assert!(close(x, [1.0, 0.0, 0.0]), "{x:?}");
        assert!(close(y, [0.0, -1.0, 0.0]), "{y:?}");
        // A proper rotation for any angles.
        c.yaw_deg = 33.0;
        c.pitch_deg = 27.0;
        c.roll_deg = -8.0;
        let (_, r, _) = c.static_pose(640, 480);
        let m = nalgebra::Matrix3::from_row_slice(&r);
        assert!((m.transpose() * m - nalgebra::Matrix3::identity()).norm() < 1e-12);
        assert!((m.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn intrinsics_scale_with_the_frame_size() {
        let c = Camera {
            fx: 800.0,
            cx: 383.5,
            cy: 287.5,
            width: 768,
            height: 576,
            ..Default::default()
        };
        let (k, _, _) = c.static_pose(768, 576);
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (800.0, 800.0, 383.5, 287.5));
        let (k, _, _) = c.static_pose(384, 288);
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (400.0, 400.0, 191.5, 143.5));
        // From the field of view: 90° over 640 px is f = 320.
        let c = Camera {
            hfov_deg: 90.0,
            ..Default::default()
        };
        let (k, _, _) = c.static_pose(640, 480);
        assert!((k.fx - 320.0).abs() < 1e-9 && (k.cx - 319.5).abs() < 1e-12);
    }
}
