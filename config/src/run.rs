//! The sections of one running instance: `[instance]` (names),
//! `[model]`, `[crop]`, `[raycast]` (the stages' parameters) and
//! `[supervisor]` (restarts and timeouts).

use serde::{Deserialize, Serialize};

use crate::error::{check, Invalid};

/// `[instance]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Instance {
    /// Prefix of every service name (`<prefix>/frames`, …).
    pub prefix: String,
    /// Prefix of iceoryx2's files in `/dev/shm` and `/tmp/iceoryx2`; empty
    /// keeps iceoryx2's default (`iox2_`). Clients must use the same.
    pub iceoryx2_prefix: String,
}

impl Default for Instance {
    fn default() -> Self {
        Instance {
            prefix: "hde".into(),
            iceoryx2_prefix: String::new(),
        }
    }
}

impl Instance {
    /// Checks `[instance]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        hde_shm_types::ServiceNames::new(&self.prefix).map_err(|e| {
            Invalid::new(
                "instance.prefix",
                format!("{:?}", self.prefix),
                e.to_string(),
            )
        })?;
        let p = &self.iceoryx2_prefix;
        check(
            p.len() <= 32 && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'),
            "instance.iceoryx2_prefix",
            format!("{p:?}"),
            "at most 32 letters, digits or '_' (empty = iceoryx2's default)",
        )
    }
}

/// `[model]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Model {
    /// The ONNX heading model; empty = search (see `paths`).
    pub path: String,
    /// `libonnxruntime.so`; empty = search.
    pub ort_library: String,
    /// ONNX Runtime intra-op threads.
    pub threads: usize,
}

impl Default for Model {
    fn default() -> Self {
        Model {
            path: String::new(),
            ort_library: String::new(),
            threads: 1,
        }
    }
}

impl Model {
    /// Checks `[model]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        check(
            (1..=64).contains(&self.threads),
            "model.threads",
            self.threads,
            "1 ..= 64 threads",
        )
    }
}

/// `[crop]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Crop {
    /// Boxes smaller than this (either side, pixels) are skipped.
    pub min_box_px: f32,
    /// Boxes larger than this multiple of the frame's larger side are skipped.
    pub max_box_frames: f32,
}

impl Default for Crop {
    fn default() -> Self {
        Crop {
            min_box_px: 4.0,
            max_box_frames: 4.0,
        }
    }
}

impl Crop {
    /// Checks `[crop]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        check(
            self.min_box_px.is_finite() && self.min_box_px >= 1.0,
            "crop.min_box_px",
            self.min_box_px,
            "a size >= 1 pixel",
        )?;
        check(
            self.max_box_frames.is_finite() && self.max_box_frames >= 0.1,
            "crop.max_box_frames",
            self.max_box_frames,
            "a factor >= 0.1",
        )
    }

    /// The crop kernel's limits on boxes.
    pub fn box_limits(&self) -> hde_vision::crop::BoxLimits {
        hde_vision::crop::BoxLimits {
            min_box_px: self.min_box_px,
            max_box_frames: self.max_box_frames,
        }
    }
}

/// `[raycast]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Raycast {
    /// Height of the ground plane, metres.
    pub ground_z: f64,
    /// Ground hits farther than this from the camera give no pose.
    pub max_range_m: f64,
    /// Camera poses farther than this from the frame's time are not used.
    pub pose_tolerance_ms: f64,
    /// Shift the foot point by the actor class's footprint (see docs).
    pub footprint_correction: bool,
    /// Standard deviation of the foot pixel, pixels (for the covariance).
    pub pixel_sigma: f64,
    /// Below this heading confidence the pose is flagged LOW_CONFIDENCE.
    pub min_confidence: f32,
}

impl Default for Raycast {
    fn default() -> Self {
        Raycast {
            ground_z: 0.0,
            max_range_m: 300.0,
            pose_tolerance_ms: 50.0,
            footprint_correction: true,
            pixel_sigma: 1.5,
            min_confidence: 0.2,
        }
    }
}

impl Raycast {
    /// What `hde_vision::raycast::solve` takes from this section.
    pub fn params(&self) -> hde_vision::raycast::RaycastParams {
        hde_vision::raycast::RaycastParams {
            ground_z: self.ground_z,
            max_range_m: self.max_range_m,
            footprint_correction: self.footprint_correction,
            pixel_sigma: self.pixel_sigma,
            min_confidence: self.min_confidence,
        }
    }

    /// Checks `[raycast]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        check(
            self.ground_z.is_finite(),
            "raycast.ground_z",
            self.ground_z,
            "a finite height in metres",
        )?;
        check(
            self.max_range_m.is_finite() && self.max_range_m > 0.0,
            "raycast.max_range_m",
            self.max_range_m,
            "a distance > 0 metres",
        )?;
        check(
            self.pose_tolerance_ms.is_finite() && self.pose_tolerance_ms >= 0.0,
            "raycast.pose_tolerance_ms",
            self.pose_tolerance_ms,
            "a duration >= 0 ms",
        )?;
        check(
            self.pixel_sigma.is_finite() && self.pixel_sigma > 0.0,
            "raycast.pixel_sigma",
            self.pixel_sigma,
            "a value > 0 pixels",
        )?;
        check(
            self.min_confidence.is_finite() && (0.0..=1.0).contains(&self.min_confidence),
            "raycast.min_confidence",
            self.min_confidence,
            "0 ..= 1",
        )
    }
}

/// `[supervisor]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Supervisor {
    /// First restart delay, milliseconds; doubles per quick crash.
    pub restart_backoff_min_ms: u64,
    /// Longest restart delay, milliseconds.
    pub restart_backoff_max_ms: u64,
    /// How long a stage gets to exit after SIGTERM before SIGKILL, ms.
    pub stop_timeout_ms: u64,
    /// How long to wait for all stages to report running, ms.
    pub start_timeout_ms: u64,
}

impl Default for Supervisor {
    fn default() -> Self {
        Supervisor {
            restart_backoff_min_ms: 100,
            restart_backoff_max_ms: 5000,
            stop_timeout_ms: 3000,
            start_timeout_ms: 20000,
        }
    }
}

impl Supervisor {
    /// Checks `[supervisor]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        check(
            self.restart_backoff_min_ms >= 1
                && self.restart_backoff_min_ms <= self.restart_backoff_max_ms,
            "supervisor.restart_backoff_min_ms",
            self.restart_backoff_min_ms,
            "1 ..= supervisor.restart_backoff_max_ms",
        )?;
        check(
            self.stop_timeout_ms > 0,
            "supervisor.stop_timeout_ms",
            self.stop_timeout_ms,
            "a timeout > 0 ms",
        )?;
        check(
            self.start_timeout_ms > 0,
            "supervisor.start_timeout_ms",
            self.start_timeout_ms,
            "a timeout > 0 ms",
        )
    }
}
