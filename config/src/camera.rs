//! `[camera]`: a real camera's intrinsics and placement, and who publishes
//! its pose.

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
}

impl std::fmt::Display for CameraPose {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            CameraPose::Static => "static",
            CameraPose::External => "external",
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
