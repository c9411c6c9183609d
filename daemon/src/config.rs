//! Configuration: TOML with defaults that run out of the box, validated at
//! load with errors that name the key, the bad value and what is expected.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML is malformed, has an unknown key or a value of the wrong
    /// type: one line, `FILE:LINE:COLUMN: message naming the dotted key`.
    #[error("{origin}{}: {message}", at(*line, *column))]
    Parse {
        /// File name or "inline config".
        origin: String,
        /// 1-based line of the offending text, if known.
        line: Option<usize>,
        /// 1-based column of the offending text, if known.
        column: Option<usize>,
        /// What is wrong, naming the dotted key (`source.fps`).
        message: String,
    },
    /// A value is out of range.
    #[error("{origin}{}: `{key}` = {value} is invalid: expected {expected}", at(*line, *column))]
    Invalid {
        /// File name or "inline config".
        origin: String,
        /// 1-based line of the key in the file, if it is in one.
        line: Option<usize>,
        /// 1-based column of the key.
        column: Option<usize>,
        /// Dotted key, e.g. `source.fps`.
        key: &'static str,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: String,
    },
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Instance naming.
    pub instance: Instance,
    /// Where frames come from.
    pub source: Source,
    /// The synthetic scene.
    pub synthetic: Synthetic,
    /// Intrinsics and placement of a real camera.
    pub camera: Camera,
    /// The person / vehicle detector and tracker.
    pub detect: Detect,
    /// The heading model and ONNX Runtime.
    pub model: Model,
    /// The crop stage.
    pub crop: Crop,
    /// The ray-casting stage.
    pub raycast: Raycast,
    /// The supervisor.
    pub supervisor: Supervisor,
}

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

/// `[source]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Source {
    /// `synthetic`, `file:PATH`, `gst:PIPELINE` or `images:DIR`.
    pub uri: String,
    /// Frame rate of sources that have none of their own.
    pub fps: f64,
    /// Stop after this many frames (0 = run until stopped).
    pub frames: u64,
    /// Id stamped into every frame's `source_id`.
    pub source_id: u32,
    /// `file:` / `images:`: at end of stream start again (`--loop`).
    #[serde(rename = "loop")]
    pub looping: bool,
    /// `file:` / `images:` play at their own frame rate, like a camera;
    /// `false`: as fast as the pipeline takes them.
    pub realtime: bool,
    /// A real source without a frame for this long is reported stalled
    /// (logged, counted in the capture stage's `errors`; it keeps waiting).
    pub stall_timeout_ms: u64,
}

impl Default for Source {
    fn default() -> Self {
        Source {
            uri: "synthetic".into(),
            fps: 30.0,
            frames: 0,
            source_id: 0,
            looping: false,
            realtime: true,
            stall_timeout_ms: 2000,
        }
    }
}

/// `[synthetic]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Synthetic {
    /// Seed of the scene.
    pub seed: u64,
    /// `person` or `car`.
    pub actor: String,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// `[min, max]` camera range, metres.
    pub range_m: [f64; 2],
    /// `[min, max]` camera elevation, degrees.
    pub elevation_deg: [f64; 2],
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Pixel noise standard deviation (0–255).
    pub noise: f64,
    /// Render this many frames once at start-up and replay them in a loop
    /// (0: render every frame live). For benchmarks, so the source is not
    /// the bottleneck; costs `width × height × 3` bytes per frame.
    pub prerender: u32,
    /// Publish the actor's true box on `detections` (as a perfect tracker
    /// would); `false` leaves `detections` to an external tracker.
    pub publish_boxes: bool,
    /// Publish the drone camera's true pose on `camera_pose`; `false` leaves
    /// it to an external source (a flight controller bridge).
    pub publish_camera_pose: bool,
}

impl Default for Synthetic {
    fn default() -> Self {
        let d = hde_scene::SceneConfig::default();
        Synthetic {
            seed: d.seed,
            actor: "person".into(),
            width: d.width,
            height: d.height,
            range_m: [d.range_m.0, d.range_m.1],
            elevation_deg: [d.elevation_deg.0, d.elevation_deg.1],
            hfov_deg: d.hfov_deg,
            noise: d.noise,
            prerender: 0,
            publish_boxes: true,
            publish_camera_pose: true,
        }
    }
}

/// `[camera]`: a real camera's intrinsics and placement. The synthetic
/// source ignores it (its drone camera is part of the scene).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Camera {
    /// `"static"`: capture publishes the pose below with every frame (a
    /// fixed camera); `"external"`: another process (a flight controller
    /// bridge) publishes `camera_pose`.
    pub pose: String,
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
            pose: "external".into(),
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

/// `[detect]`: `hde stage detect`, the SSD detector and the tracker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Detect {
    /// `"auto"` (on for real sources, off for the synthetic scene, which
    /// publishes true boxes), `"on"` or `"off"` (an external tracker
    /// publishes `detections`).
    pub mode: String,
    /// The detector ONNX model; empty = search (see `paths`).
    pub model: String,
    /// ONNX Runtime intra-op threads of the detector.
    pub threads: usize,
    /// Classes kept: any of `"person"`, `"car"`.
    pub classes: Vec<String>,
    /// Smallest detection score kept (0–1).
    pub min_score: f32,
    /// Boxes of one class overlapping more than this IoU are merged (NMS).
    pub nms_iou: f32,
    /// How the filmed actor is chosen: `"largest"`, `"centre"`,
    /// `"class:person"`, `"class:car"` or `"track:ID"`.
    pub select: String,
    /// Smallest IoU of a track's prediction and a detection to associate.
    pub track_iou: f32,
    /// Frames a track coasts without a detection before it ends.
    pub track_max_misses: u32,
}

impl Default for Detect {
    fn default() -> Self {
        Detect {
            mode: "auto".into(),
            model: String::new(),
            threads: 1,
            classes: vec!["person".into(), "car".into()],
            min_score: 0.5,
            nms_iou: 0.45,
            select: "largest".into(),
            track_iou: 0.2,
            track_max_misses: 10,
        }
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

impl Config {
    /// Loads and validates a TOML file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Config::parse(&text, &path.display().to_string())
    }

    /// Parses and validates TOML text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Config, ConfigError> {
        let de = toml::Deserializer::parse(text).map_err(|e| parse_error(text, origin, "", &e))?;
        let cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let path = if path == "." { String::new() } else { path };
            parse_error(text, origin, &path, e.inner())
        })?;
        cfg.validate(origin).map_err(|e| match e {
            ConfigError::Invalid {
                origin,
                key,
                value,
                expected,
                ..
            } => {
                let (line, column) = locate(text, key).unzip();
                ConfigError::Invalid {
                    origin,
                    line,
                    column,
                    key,
                    value,
                    expected,
                }
            }
            e => e,
        })?;
        Ok(cfg)
    }

    /// The configuration as TOML (passed to stage processes).
    pub fn to_toml(&self) -> String {
        // Serialising plain structs of strings and numbers cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks every value; the error names the key and what is expected.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let bad = |key: &'static str, value: String, expected: &str| ConfigError::Invalid {
            origin: origin.to_owned(),
            line: None,
            column: None,
            key,
            value,
            expected: expected.to_owned(),
        };
        hde_shm_types::ServiceNames::new(&self.instance.prefix).map_err(|e| {
            bad(
                "instance.prefix",
                format!("{:?}", self.instance.prefix),
                &e.to_string(),
            )
        })?;
        let p = &self.instance.iceoryx2_prefix;
        if p.len() > 32 || !p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(bad(
                "instance.iceoryx2_prefix",
                format!("{p:?}"),
                "at most 32 letters, digits or '_' (empty = iceoryx2's default)",
            ));
        }
        crate::source::SourceUri::parse(&self.source.uri).map_err(|e| {
            bad(
                "source.uri",
                format!("{:?}", self.source.uri),
                &e.to_string(),
            )
        })?;
        let s = &self.source;
        if !(s.fps.is_finite() && s.fps > 0.0 && s.fps <= 1000.0) {
            return Err(bad(
                "source.fps",
                s.fps.to_string(),
                "a rate in (0, 1000] frames per second",
            ));
        }
        if s.stall_timeout_ms == 0 {
            return Err(bad(
                "source.stall_timeout_ms",
                "0".into(),
                "a timeout > 0 ms",
            ));
        }
        let c = &self.camera;
        if c.pose != "static" && c.pose != "external" {
            return Err(bad(
                "camera.pose",
                format!("{:?}", c.pose),
                "\"static\" (this config's placement) or \"external\" (poses on camera_pose)",
            ));
        }
        for (key, v) in [("camera.fx", c.fx), ("camera.fy", c.fy)] {
            if !(v.is_finite() && (v == 0.0 || (1.0..=1e6).contains(&v))) {
                return Err(bad(key, v.to_string(), "0 (derived) or 1 ..= 1e6 pixels"));
            }
        }
        for (key, v) in [("camera.cx", c.cx), ("camera.cy", c.cy)] {
            if !(v.is_finite() && v < 1e6) {
                return Err(bad(
                    key,
                    v.to_string(),
                    "a pixel position (negative = the image centre)",
                ));
            }
        }
        if !(c.hfov_deg > 1.0 && c.hfov_deg < 179.0) {
            return Err(bad(
                "camera.hfov_deg",
                c.hfov_deg.to_string(),
                "1 < hfov < 179 degrees",
            ));
        }
        if !c
            .distortion
            .iter()
            .all(|d| d.is_finite() && d.abs() < 100.0)
        {
            return Err(bad(
                "camera.distortion",
                format!("{:?}", c.distortion),
                "[k1, k2, p1, p2, k3], finite, each |value| < 100",
            ));
        }
        if (c.width == 0) != (c.height == 0) || c.width > 16384 || c.height > 16384 {
            return Err(bad(
                "camera.width",
                format!("{}x{}", c.width, c.height),
                "both 0 (the frames' size) or both 1 ..= 16384 pixels",
            ));
        }
        if !c.position.iter().all(|v| v.is_finite()) {
            return Err(bad(
                "camera.position",
                format!("{:?}", c.position),
                "finite [x, y, z] metres",
            ));
        }
        for (key, v, lo, hi) in [
            ("camera.yaw_deg", c.yaw_deg, -360.0, 360.0),
            ("camera.pitch_deg", c.pitch_deg, -90.0, 90.0),
            ("camera.roll_deg", c.roll_deg, -180.0, 180.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(bad(key, v.to_string(), &format!("{lo} ..= {hi} degrees")));
            }
        }
        let d = &self.detect;
        if !["auto", "on", "off"].contains(&d.mode.as_str()) {
            return Err(bad(
                "detect.mode",
                format!("{:?}", d.mode),
                "\"auto\", \"on\" or \"off\"",
            ));
        }
        if !(1..=64).contains(&d.threads) {
            return Err(bad(
                "detect.threads",
                d.threads.to_string(),
                "1 ..= 64 threads",
            ));
        }
        let repeated = d
            .classes
            .iter()
            .enumerate()
            .any(|(i, c)| d.classes[..i].contains(c));
        if d.classes.is_empty() || repeated || d.classes.iter().any(|c| c != "person" && c != "car")
        {
            return Err(bad(
                "detect.classes",
                format!("{:?}", d.classes),
                "a non-empty list of \"person\" and \"car\", each at most once",
            ));
        }
        if !(d.min_score.is_finite() && d.min_score > 0.0 && d.min_score < 1.0) {
            return Err(bad(
                "detect.min_score",
                d.min_score.to_string(),
                "0 < score < 1",
            ));
        }
        if !(d.nms_iou.is_finite() && d.nms_iou > 0.0 && d.nms_iou <= 1.0) {
            return Err(bad("detect.nms_iou", d.nms_iou.to_string(), "0 < IoU <= 1"));
        }
        if parse_selection(&d.select).is_none() {
            return Err(bad(
                "detect.select",
                format!("{:?}", d.select),
                "\"largest\", \"centre\", \"class:person\", \"class:car\" or \"track:ID\" (ID >= 1)",
            ));
        }
        if !(d.track_iou.is_finite() && d.track_iou > 0.0 && d.track_iou < 1.0) {
            return Err(bad(
                "detect.track_iou",
                d.track_iou.to_string(),
                "0 < IoU < 1",
            ));
        }
        if d.track_max_misses > 1000 {
            return Err(bad(
                "detect.track_max_misses",
                d.track_max_misses.to_string(),
                "0 ..= 1000 frames",
            ));
        }
        let y = &self.synthetic;
        if hde_scene::ActorKind::from_name(&y.actor).is_none() {
            return Err(bad(
                "synthetic.actor",
                format!("{:?}", y.actor),
                "\"person\" or \"car\"",
            ));
        }
        if !(16..=8192).contains(&y.width) {
            return Err(bad(
                "synthetic.width",
                y.width.to_string(),
                "16 ..= 8192 pixels",
            ));
        }
        if !(16..=8192).contains(&y.height) {
            return Err(bad(
                "synthetic.height",
                y.height.to_string(),
                "16 ..= 8192 pixels",
            ));
        }
        if !(y.range_m[0] >= 2.0 && y.range_m[0] <= y.range_m[1] && y.range_m[1] <= 500.0) {
            return Err(bad(
                "synthetic.range_m",
                format!("{:?}", y.range_m),
                "[min, max] with 2 <= min <= max <= 500 metres",
            ));
        }
        if !(y.elevation_deg[0] >= 1.0
            && y.elevation_deg[0] <= y.elevation_deg[1]
            && y.elevation_deg[1] <= 89.0)
        {
            return Err(bad(
                "synthetic.elevation_deg",
                format!("{:?}", y.elevation_deg),
                "[min, max] with 1 <= min <= max <= 89 degrees",
            ));
        }
        if !(y.hfov_deg >= 5.0 && y.hfov_deg <= 150.0) {
            return Err(bad(
                "synthetic.hfov_deg",
                y.hfov_deg.to_string(),
                "5 ..= 150 degrees",
            ));
        }
        if !(y.noise >= 0.0 && y.noise <= 64.0) {
            return Err(bad("synthetic.noise", y.noise.to_string(), "0 ..= 64"));
        }
        if y.prerender > 3600 {
            return Err(bad(
                "synthetic.prerender",
                y.prerender.to_string(),
                "0 (render live) ..= 3600 frames",
            ));
        }
        if !(1..=64).contains(&self.model.threads) {
            return Err(bad(
                "model.threads",
                self.model.threads.to_string(),
                "1 ..= 64 threads",
            ));
        }
        let c = &self.crop;
        if !(c.min_box_px.is_finite() && c.min_box_px >= 1.0) {
            return Err(bad(
                "crop.min_box_px",
                c.min_box_px.to_string(),
                "a size >= 1 pixel",
            ));
        }
        if !(c.max_box_frames.is_finite() && c.max_box_frames >= 0.1) {
            return Err(bad(
                "crop.max_box_frames",
                c.max_box_frames.to_string(),
                "a factor >= 0.1",
            ));
        }
        let r = &self.raycast;
        if !r.ground_z.is_finite() {
            return Err(bad(
                "raycast.ground_z",
                r.ground_z.to_string(),
                "a finite height in metres",
            ));
        }
        if !(r.max_range_m.is_finite() && r.max_range_m > 0.0) {
            return Err(bad(
                "raycast.max_range_m",
                r.max_range_m.to_string(),
                "a distance > 0 metres",
            ));
        }
        if !(r.pose_tolerance_ms.is_finite() && r.pose_tolerance_ms >= 0.0) {
            return Err(bad(
                "raycast.pose_tolerance_ms",
                r.pose_tolerance_ms.to_string(),
                "a duration >= 0 ms",
            ));
        }
        if !(r.pixel_sigma.is_finite() && r.pixel_sigma > 0.0) {
            return Err(bad(
                "raycast.pixel_sigma",
                r.pixel_sigma.to_string(),
                "a value > 0 pixels",
            ));
        }
        if !(r.min_confidence.is_finite() && (0.0..=1.0).contains(&r.min_confidence)) {
            return Err(bad(
                "raycast.min_confidence",
                r.min_confidence.to_string(),
                "0 ..= 1",
            ));
        }
        let v = &self.supervisor;
        if v.restart_backoff_min_ms == 0 || v.restart_backoff_min_ms > v.restart_backoff_max_ms {
            return Err(bad(
                "supervisor.restart_backoff_min_ms",
                v.restart_backoff_min_ms.to_string(),
                "1 ..= supervisor.restart_backoff_max_ms",
            ));
        }
        if v.stop_timeout_ms == 0 {
            return Err(bad(
                "supervisor.stop_timeout_ms",
                "0".into(),
                "a timeout > 0 ms",
            ));
        }
        if v.start_timeout_ms == 0 {
            return Err(bad(
                "supervisor.start_timeout_ms",
                "0".into(),
                "a timeout > 0 ms",
            ));
        }
        Ok(())
    }

    /// Whether `hde run` starts `hde stage detect` (`detect.mode`).
    pub fn detect_enabled(&self) -> bool {
        match self.detect.mode.as_str() {
            "on" => true,
            "off" => false,
            _ => crate::source::SourceUri::parse(&self.source.uri).is_ok_and(|u| u.is_real()),
        }
    }

    /// The tracker's parameters (`[detect]`); the centre of `Centre` is the
    /// frame's, filled in by the detect stage.
    pub fn tracker(&self) -> crate::tracker::TrackerConfig {
        crate::tracker::TrackerConfig {
            iou_min: self.detect.track_iou,
            max_misses: self.detect.track_max_misses,
            selection: parse_selection(&self.detect.select)
                .unwrap_or(crate::tracker::Selection::Largest),
            ..Default::default()
        }
    }

    /// The crop stage's limits on boxes (`[crop]`).
    pub fn box_limits(&self) -> crate::crop::BoxLimits {
        crate::crop::BoxLimits {
            min_box_px: self.crop.min_box_px,
            max_box_frames: self.crop.max_box_frames,
        }
    }

    /// The scene configuration of the synthetic source.
    pub fn scene(&self) -> hde_scene::SceneConfig {
        let y = &self.synthetic;
        hde_scene::SceneConfig {
            seed: y.seed,
            width: y.width,
            height: y.height,
            fps: self.source.fps,
            // Validated at load: an unknown name never gets here.
            actor: hde_scene::ActorKind::from_name(&y.actor)
                .unwrap_or(hde_scene::ActorKind::Person),
            range_m: (y.range_m[0], y.range_m[1]),
            elevation_deg: (y.elevation_deg[0], y.elevation_deg[1]),
            hfov_deg: y.hfov_deg,
            noise: y.noise,
        }
    }
}

/// `detect.select` → the tracker's selection (`Centre` at the origin: the
/// detect stage moves it to the frame's centre).
pub fn parse_selection(s: &str) -> Option<crate::tracker::Selection> {
    use crate::tracker::Selection;
    use hde_shm_types::ActorClass;
    match s {
        "largest" => Some(Selection::Largest),
        "centre" | "center" => Some(Selection::Centre(0.0, 0.0)),
        "class:person" => Some(Selection::Class(ActorClass::Person)),
        "class:car" => Some(Selection::Class(ActorClass::Car)),
        _ => s
            .strip_prefix("track:")
            .and_then(|id| id.parse::<u64>().ok())
            .filter(|&id| id >= 1)
            .map(Selection::TrackId),
    }
}

/// `:LINE:COLUMN` or nothing.
fn at(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

/// 1-based line and column of byte `offset` of `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset.min(text.len())).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

/// Where the dotted `key` (`raycast.min_confidence`) is written in `text`.
fn locate(text: &str, key: &str) -> Option<(usize, usize)> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut parts = key.split('.').peekable();
    while let Some(part) = parts.next() {
        let (k, v) = table.iter().find(|(k, _)| k.get_ref().as_ref() == part)?;
        if parts.peek().is_none() {
            return Some(line_col(text, k.span().start));
        }
        match v.get_ref() {
            toml::de::DeValue::Table(t) => table = t,
            _ => return None,
        }
    }
    None
}

/// One-line error naming the dotted key `path` (serde's path of the value
/// being read) and where in `text` it is.
fn parse_error(text: &str, origin: &str, path: &str, e: &toml::de::Error) -> ConfigError {
    let (line, column) = e.span().map(|s| line_col(text, s.start)).unzip();
    let raw = e.message().trim();
    let message = if let Some(rest) = raw.strip_prefix("unknown field `") {
        // "unknown field `fsp`, expected one of `uri`, …"; serde's path
        // already ends with the unknown key.
        let (name, tail) = rest.split_once('`').unwrap_or((rest, ""));
        let table = match path.rsplit_once('.') {
            Some((parent, last)) if last == name => parent,
            _ if path == name => "",
            _ => path,
        };
        let key = if table.is_empty() {
            name.to_owned()
        } else {
            format!("{table}.{name}")
        };
        let known = tail.trim_start_matches(',').trim();
        let known = known
            .strip_prefix("expected one of ")
            .or_else(|| known.strip_prefix("expected "))
            .unwrap_or(known);
        let place = if table.is_empty() {
            "top-level tables".to_owned()
        } else {
            format!("keys of [{table}]")
        };
        format!("unknown key `{key}`; the {place} are {known}")
    } else if let Some((what, rest)) = raw
        .strip_prefix("invalid type: ")
        .map(|r| ("the wrong type", r))
        .or_else(|| {
            raw.strip_prefix("invalid value: ")
                .map(|r| ("an invalid value", r))
        })
    {
        // "invalid type: string \"fast\", expected f64"
        let (found, expected) = rest.rsplit_once(", expected ").unwrap_or((rest, "?"));
        format!(
            "`{path}` has {what}: found {found}, expected {}",
            expected_words(expected)
        )
    } else if path.is_empty() {
        raw.to_owned()
    } else {
        format!("`{path}`: {raw}")
    };
    ConfigError::Parse {
        origin: origin.to_owned(),
        line,
        column,
        message,
    }
}

/// serde's name of an expected type in words.
fn expected_words(expected: &str) -> String {
    match expected {
        "f32" | "f64" => "a number".to_owned(),
        "u8" | "u16" | "u32" | "u64" | "usize" => "a whole number >= 0".to_owned(),
        "i8" | "i16" | "i32" | "i64" | "isize" => "a whole number".to_owned(),
        e if e.starts_with("struct ") => "a table".to_owned(),
        e => e.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let c = Config::default();
        c.validate("defaults").unwrap();
        let back = Config::parse(&c.to_toml(), "round trip").unwrap();
        assert_eq!(back, c);
        assert_eq!(Config::parse("", "empty").unwrap(), c);
    }

    #[test]
    fn the_documented_config_is_the_default() {
        let text = include_str!("../../deploy/hde.toml");
        assert_eq!(
            Config::parse(text, "deploy/hde.toml").unwrap(),
            Config::default()
        );
    }

    /// The exact one-line message of `text`.
    fn message(text: &str) -> String {
        Config::parse(text, "t.toml").unwrap_err().to_string()
    }

    #[test]
    fn unknown_keys_get_one_precise_line() {
        assert_eq!(
            message("[source]\nfps = 30.0\nfsp = 30\n"),
            "t.toml:3:1: unknown key `source.fsp`; the keys of [source] are \
             `uri`, `fps`, `frames`, `source_id`, `loop`, `realtime`, `stall_timeout_ms`"
        );
        assert_eq!(
            message("\n[sauce]\n"),
            "t.toml:2:2: unknown key `sauce`; the top-level tables are `instance`, `source`, \
             `synthetic`, `camera`, `detect`, `model`, `crop`, `raycast`, `supervisor`"
        );
    }

    #[test]
    fn wrong_types_get_one_precise_line() {
        assert_eq!(
            message("[source]\nfps = \"fast\"\n"),
            "t.toml:2:7: `source.fps` has the wrong type: found string \"fast\", expected a number"
        );
        assert_eq!(
            message("[raycast]\nfootprint_correction = 1\n"),
            "t.toml:2:24: `raycast.footprint_correction` has the wrong type: found integer `1`, \
             expected a boolean"
        );
        assert_eq!(
            message("[synthetic]\nrange_m = [10.0, \"far\"]\n"),
            "t.toml:2:18: `synthetic.range_m[1]` has the wrong type: found string \"far\", \
             expected a number"
        );
        assert_eq!(
            message("source = 3\n"),
            "t.toml:1:10: `source` has the wrong type: found integer `3`, expected a table"
        );
        assert_eq!(
            message("[model]\nthreads = -2\n"),
            "t.toml:2:11: `model.threads` has an invalid value: found integer `-2`, \
             expected a whole number >= 0"
        );
    }

    #[test]
    fn out_of_range_values_get_one_precise_line() {
        assert_eq!(
            message("[raycast]\nground_z = 0.0\n  min_confidence = 1.5\n"),
            "t.toml:3:3: `raycast.min_confidence` = 1.5 is invalid: expected 0 ..= 1"
        );
        assert_eq!(
            message("[supervisor]\nrestart_backoff_min_ms = 9000\n"),
            "t.toml:2:1: `supervisor.restart_backoff_min_ms` = 9000 is invalid: \
             expected 1 ..= supervisor.restart_backoff_max_ms"
        );
        // Inline tables are located too.
        assert_eq!(
            message("crop = { min_box_px = 0.5 }\n"),
            "t.toml:1:10: `crop.min_box_px` = 0.5 is invalid: expected a size >= 1 pixel"
        );
    }

    #[test]
    fn syntax_errors_get_one_line_with_the_position() {
        assert_eq!(
            message("[source]\nuri = \"synthetic\n"),
            "t.toml:2:17: invalid basic string, expected `\"`"
        );
    }

    #[test]
    fn out_of_range_values_name_key_value_and_expectation() {
        let e = Config::parse("[source]\nfps = -3\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "t.toml:2:1: `source.fps` = -3 is invalid: expected a rate in (0, 1000] frames per second"
        );
        let e = Config::parse("[synthetic]\nactor = \"horse\"\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`synthetic.actor` = \"horse\"") && e.contains("\"person\" or \"car\""));
        let e = Config::parse("[instance]\nprefix = \"a/b\"\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("instance.prefix"), "{e}");
        let e = Config::parse("[source]\nuri = \"ftp:x\"\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("source.uri"), "{e}");
        let e = Config::parse("[synthetic]\nrange_m = [50, 10]\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("synthetic.range_m"), "{e}");
    }

    #[test]
    fn camera_and_detector_keys_are_checked() {
        assert_eq!(
            message("[detect]\nselect = \"tallest\"\n"),
            "t.toml:2:1: `detect.select` = \"tallest\" is invalid: expected \"largest\", \"centre\", \
             \"class:person\", \"class:car\" or \"track:ID\" (ID >= 1)"
        );
        assert_eq!(
            message("[camera]\npose = \"moving\"\n"),
            "t.toml:2:1: `camera.pose` = \"moving\" is invalid: expected \"static\" (this config's \
             placement) or \"external\" (poses on camera_pose)"
        );
        assert!(message("[camera]\npitch_deg = 120\n").contains("`camera.pitch_deg` = 120"));
        assert!(message("[camera]\nwidth = 640\n").contains("both 0 (the frames' size)"));
        assert!(message("[detect]\nclasses = [\"dog\"]\n").contains("`detect.classes`"));
        assert!(message("[detect]\nclasses = [\"car\", \"car\"]\n").contains("each at most once"));
        assert!(message("[detect]\nmin_score = 1.5\n").contains("0 < score < 1"));
        assert!(message("[detect]\nmode = \"maybe\"\n").contains("`detect.mode`"));
        assert!(message("[source]\nstall_timeout_ms = 0\n").contains("`source.stall_timeout_ms`"));
        assert!(message("[detect]\nselect = \"track:0\"\n").contains("ID >= 1"));
        // `loop` is the key's name in the file.
        let c = Config::parse("[source]\nloop = true\n", "t.toml").unwrap();
        assert!(c.source.looping);
        assert_eq!(
            parse_selection("track:7"),
            Some(crate::tracker::Selection::TrackId(7))
        );
    }

    #[test]
    fn the_detector_runs_for_real_sources_unless_told() {
        let mut c = Config::default();
        assert!(!c.detect_enabled());
        c.source.uri = "file:x.avi".into();
        assert!(c.detect_enabled());
        c.detect.mode = "off".into();
        assert!(!c.detect_enabled());
        c.source.uri = "synthetic".into();
        c.detect.mode = "on".into();
        assert!(c.detect_enabled());
    }
}
