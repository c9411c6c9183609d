//! hde's configuration: one TOML file whose every key has a default that
//! runs out of the box, validated at load, section by section, with errors
//! that name the file, the line, the dotted key, the value and what is
//! accepted. Closed sets (`camera.pose`, `detect.mode`, `detect.classes`,
//! `detect.select`, `synthetic.actor`) are enums, so a typo is caught where
//! it is read.
//!
//! ```
//! use hde_config::{CameraPose, Config};
//!
//! let cfg = Config::parse("[camera]\npose = \"static\"\n", "inline").unwrap();
//! assert_eq!(cfg.camera.pose, CameraPose::Static);
//! let e = Config::parse("[source]\nfps = -3\n", "hde.toml").unwrap_err();
//! assert_eq!(
//!     e.to_string(),
//!     "hde.toml:2:1: `source.fps` = -3 is invalid: expected a rate in (0, 1000] frames per second"
//! );
//! ```
//!
//! The sections are documented key by key in `deploy/hde.toml`, which a
//! test keeps equal to [`Config::default`].

use std::path::Path;

use serde::{Deserialize, Serialize};

mod camera;
mod detect;
mod error;
mod mavlink;
mod run;
pub mod source;
mod zenoh;

pub use camera::{Camera, CameraPose};
pub use detect::{Detect, DetectClass, DetectMode, DetectPrecision, Select};
pub use error::{ConfigError, Invalid};
pub use mavlink::{MavPosition, MavTime, Mavlink, MAVLINK_SCHEMES};
pub use run::{Crop, Instance, Model, Raycast, Supervisor};
pub use source::{Source, SourceUri, Synthetic, SyntheticActor};
pub use zenoh::{Zenoh, ZenohMode};

use error::parse_error;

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
    /// The flight controller's MAVLink link (`camera.pose = "mavlink"`).
    pub mavlink: Mavlink,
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
    /// The actor's pose as a ROS 2 topic on Zenoh (`hde zenoh`).
    pub zenoh: Zenoh,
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
        cfg.check()
            .map_err(|invalid| invalid.placed(origin, Some(text)))?;
        Ok(cfg)
    }

    /// The configuration as TOML (passed to stage processes).
    pub fn to_toml(&self) -> String {
        // Serialising plain structs of strings, numbers and unit enums
        // cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks every value; the error names the key and what is expected.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        self.check().map_err(|invalid| invalid.placed(origin, None))
    }

    /// Each section's own checks, in the file's order.
    fn check(&self) -> Result<(), Invalid> {
        self.instance.validate()?;
        self.source.validate()?;
        self.synthetic.validate()?;
        self.camera.validate()?;
        self.mavlink.validate()?;
        self.check_pose_publisher()?;
        self.detect.validate()?;
        self.model.validate()?;
        self.crop.validate()?;
        self.raycast.validate()?;
        self.supervisor.validate()?;
        self.zenoh.validate()
    }

    /// One publisher of `camera_pose`: the synthetic drone's own pose and
    /// the flight controller's bridge exclude each other.
    fn check_pose_publisher(&self) -> Result<(), Invalid> {
        let synthetic = !SourceUri::parse(&self.source.uri).is_ok_and(|u| u.is_real());
        if self.camera.pose == CameraPose::Mavlink
            && synthetic
            && self.synthetic.publish_camera_pose
        {
            return Err(Invalid::new(
                "synthetic.publish_camera_pose",
                true,
                "false with camera.pose = \"mavlink\" (the flight controller then publishes the \
                 synthetic drone's camera pose)",
            ));
        }
        Ok(())
    }

    /// Whether `hde run` starts `hde zenoh`, the poses' bridge to ROS 2
    /// (`zenoh.enabled`).
    pub fn zenoh_enabled(&self) -> bool {
        self.zenoh.enabled
    }

    /// Whether `hde run` starts `hde mavlink`, the flight controller's
    /// bridge (`camera.pose = "mavlink"`).
    pub fn mavlink_enabled(&self) -> bool {
        self.camera.pose == CameraPose::Mavlink
    }

    /// Whether `hde run` starts `hde stage detect` (`detect.mode`).
    pub fn detect_enabled(&self) -> bool {
        match self.detect.mode {
            DetectMode::On => true,
            DetectMode::Off => false,
            DetectMode::Auto => SourceUri::parse(&self.source.uri).is_ok_and(|u| u.is_real()),
        }
    }

    /// The tracker's parameters (`[detect]`); the centre of `Centre` is the
    /// frame's, filled in by the detect stage. A track coasts
    /// `track_max_misses` detections it misses: with `every` = N that is N
    /// times as many frames.
    pub fn tracker(&self) -> hde_vision::tracker::TrackerConfig {
        hde_vision::tracker::TrackerConfig {
            iou_min: self.detect.track_iou,
            max_misses: self
                .detect
                .track_max_misses
                .saturating_mul(self.detect.every.max(1)),
            selection: self.detect.select.0,
            ..Default::default()
        }
    }

    /// The crop stage's limits on boxes (`[crop]`).
    pub fn box_limits(&self) -> hde_vision::crop::BoxLimits {
        self.crop.box_limits()
    }

    /// The scene configuration of the synthetic source.
    pub fn scene(&self) -> hde_scene::SceneConfig {
        let y = &self.synthetic;
        hde_scene::SceneConfig {
            seed: y.seed,
            width: y.width,
            height: y.height,
            fps: self.source.fps,
            actor: y.actor.kind(),
            range_m: (y.range_m[0], y.range_m[1]),
            elevation_deg: (y.elevation_deg[0], y.elevation_deg[1]),
            hfov_deg: y.hfov_deg,
            noise: y.noise,
            // The look the bundled models and the daemon's tests were made
            // with; the street look is an option of training sets only.
            look: hde_scene::Look::Blocks,
        }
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
             `synthetic`, `camera`, `mavlink`, `detect`, `model`, `crop`, `raycast`, `supervisor`, `zenoh`"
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
        assert_eq!(
            message("[synthetic]\nactor = \"horse\"\n"),
            "t.toml:2:9: `synthetic.actor` has an invalid value: found \"horse\", \
             expected `person` or `car`"
        );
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
    fn mavlink_keys_are_checked_with_the_fix() {
        let ok = "[camera]\npose = \"mavlink\"\nwidth = 640\nheight = 480\n\
                  [synthetic]\npublish_camera_pose = false\n\
                  [mavlink]\nurl = \"udpin:127.0.0.1:14550\"\ngimbal = true\n\
                  mount_offset_m = [0.1, 0.0, 0.05]\nmount_rotation_deg = [0.0, -30.0, 0.0]\n";
        let c = Config::parse(ok, "t.toml").unwrap();
        assert!(c.mavlink_enabled() && c.mavlink.gimbal);
        assert_eq!(
            message("[mavlink]\nurl = \"serial:/dev/ttyS0\"\n"),
            "t.toml:2:1: `mavlink.url` = \"serial:/dev/ttyS0\" is invalid: expected \
             \"udpin:ADDR:PORT\" (listen, e.g. \"udpin:127.0.0.1:14550\"), \"udpout:ADDR:PORT\" or \
             \"tcpout:ADDR:PORT\" (a serial link goes through mavlink-router)"
        );
        assert!(message("[mavlink]\nmount_rotation_deg = [0, -120, 0]\n")
            .contains("`mavlink.mount_rotation_deg` = [0.0, -120.0, 0.0] is invalid"));
        assert!(
            message("[mavlink]\nmount_offset_m = [0, 0, 50]\n").contains("[forward, right, down]")
        );
        assert!(message("[mavlink]\nposition = \"global\"\n").contains(
            "`mavlink.origin` = [0.0, 0.0, 0.0] is invalid: expected the world's origin"
        ));
        assert!(message("[mavlink]\ntime = \"gps\"\n").contains("`timesync` or `receipt`"));
        assert!(message("[mavlink]\nmax_age_ms = 0\n").contains("`mavlink.max_age_ms`"));
        // The intrinsics go out before a frame says its size.
        assert!(message("[camera]\npose = \"mavlink\"\n")
            .contains("`camera.width` = 0x0 is invalid: expected the calibrated image size"));
        // One publisher of camera_pose.
        assert!(
            message("[camera]\npose = \"mavlink\"\nwidth = 640\nheight = 480\n")
                .contains("`synthetic.publish_camera_pose` = true is invalid: expected false")
        );
        let real = "[source]\nuri = \"file:a.mp4\"\n[camera]\npose = \"mavlink\"\nwidth = 640\nheight = 480\n";
        assert!(Config::parse(real, "t.toml").is_ok());
    }

    #[test]
    fn camera_and_detector_keys_are_checked() {
        assert_eq!(
            message("[detect]\nselect = \"tallest\"\n"),
            "t.toml:2:10: `detect.select` has an invalid value: found string \"tallest\", \
             expected \"largest\", \"centre\", \"class:person\", \"class:car\" or \"track:ID\" (ID >= 1)"
        );
        assert_eq!(
            message("[camera]\npose = \"moving\"\n"),
            "t.toml:2:8: `camera.pose` has an invalid value: found \"moving\", \
             expected `static`, `external`, `mavlink`"
        );
        assert!(message("[camera]\npitch_deg = 120\n").contains("`camera.pitch_deg` = 120"));
        assert!(message("[camera]\nwidth = 640\n").contains("both 0 (the frames' size)"));
        assert!(message("[detect]\nclasses = [\"dog\"]\n").contains("`detect.classes[0]`"));
        assert!(message("[detect]\nclasses = []\n").contains("`detect.classes` = []"));
        assert!(message("[detect]\nclasses = [\"car\", \"car\"]\n").contains("each at most once"));
        assert!(message("[detect]\nmin_score = 1.5\n").contains("0 < score < 1"));
        assert!(message("[detect]\nmode = \"maybe\"\n").contains("`detect.mode`"));
        assert!(message("[source]\nstall_timeout_ms = 0\n").contains("`source.stall_timeout_ms`"));
        assert!(message("[detect]\nselect = \"track:0\"\n").contains("ID >= 1"));
        assert!(message("[detect]\nevery = 0\n").contains("`detect.every` = 0"));
        assert!(message("[detect]\nprecision = \"int4\"\n").contains("`detect.precision`"));
        let c = Config::parse("[detect]\nprecision = \"int8\"\nevery = 3\n", "t").unwrap();
        assert_eq!(c.detect.precision, DetectPrecision::Int8);
        // A track coasts the same number of missed detections at any rate.
        assert_eq!(c.tracker().max_misses, 3 * c.detect.track_max_misses);
        // `loop` is the key's name in the file.
        let c = Config::parse("[source]\nloop = true\n", "t.toml").unwrap();
        assert!(c.source.looping);
        assert_eq!(
            "track:7".parse::<Select>(),
            Ok(Select(hde_vision::tracker::Selection::TrackId(7)))
        );
        // Every selection is written back as it is read.
        for s in ["largest", "centre", "class:person", "class:car", "track:12"] {
            let c = Config::parse(&format!("[detect]\nselect = \"{s}\"\n"), "t").unwrap();
            assert_eq!(c.detect.select.to_string(), s);
            assert_eq!(Config::parse(&c.to_toml(), "back").unwrap(), c);
        }
    }

    #[test]
    fn the_detector_runs_for_real_sources_unless_told() {
        let mut c = Config::default();
        assert!(!c.detect_enabled());
        c.source.uri = "file:x.avi".into();
        assert!(c.detect_enabled());
        c.detect.mode = DetectMode::Off;
        assert!(!c.detect_enabled());
        c.source.uri = "synthetic".into();
        c.detect.mode = DetectMode::On;
        assert!(c.detect_enabled());
    }
}
