//! `[source]` and `[synthetic]`: where frames come from. The `source.uri`
//! (`--source`) string is parsed here, with the config, so that a bad
//! source is a config error; the daemon's `source` module opens it.
//!
//! ```
//! use hde_config::source::SourceUri;
//!
//! let uri = SourceUri::parse("file:clip.avi").unwrap();
//! assert_eq!(uri, SourceUri::File("clip.avi".into()));
//! assert!(SourceUri::parse("rtsp").is_err());
//! ```

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::error::{check, Invalid};

/// Where frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceUri {
    /// The built-in synthetic aerial scene (with ground truth).
    Synthetic,
    /// A video file through GStreamer's decodebin.
    File(PathBuf),
    /// Any GStreamer pipeline; hde appends the RGB caps and the appsink.
    Gst(String),
    /// A folder of images in name order.
    Images(PathBuf),
    /// A recording of `hde run --record` (MCAP), replayed.
    Mcap(PathBuf),
}

/// A `--source` that cannot be parsed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SourceError {
    /// Unknown scheme.
    #[error(
        "unknown source {0:?}: use synthetic, file:PATH, gst:PIPELINE, images:DIR or mcap:FILE"
    )]
    Unknown(String),
    /// Scheme without its argument.
    #[error("source {0:?} needs an argument after the colon")]
    Empty(String),
}

impl SourceUri {
    /// Parses `synthetic`, `file:PATH`, `gst:PIPELINE`, `images:DIR` or
    /// `mcap:FILE`.
    pub fn parse(s: &str) -> Result<SourceUri, SourceError> {
        if s == "synthetic" {
            return Ok(SourceUri::Synthetic);
        }
        let (scheme, rest) = s
            .split_once(':')
            .ok_or_else(|| SourceError::Unknown(s.to_owned()))?;
        if rest.is_empty() {
            return Err(SourceError::Empty(s.to_owned()));
        }
        match scheme {
            "file" => Ok(SourceUri::File(rest.into())),
            "gst" => Ok(SourceUri::Gst(rest.to_owned())),
            "images" => Ok(SourceUri::Images(rest.into())),
            "mcap" => Ok(SourceUri::Mcap(rest.into())),
            _ => Err(SourceError::Unknown(s.to_owned())),
        }
    }

    /// Whether the source is a real camera or recording (not the synthetic
    /// scene, which has its own boxes, poses and ground truth).
    pub fn is_real(&self) -> bool {
        !matches!(self, SourceUri::Synthetic)
    }
}

/// `[source]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Source {
    /// `synthetic`, `file:PATH`, `gst:PIPELINE`, `images:DIR` or `mcap:FILE`.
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
    /// `file:` / `images:` / `mcap:` play at their own frame rate (a
    /// recording: its recorded times), like a camera;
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

impl Source {
    /// Checks `[source]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        SourceUri::parse(&self.uri)
            .map_err(|e| Invalid::new("source.uri", format!("{:?}", self.uri), e.to_string()))?;
        check(
            self.fps.is_finite() && self.fps > 0.0 && self.fps <= 1000.0,
            "source.fps",
            self.fps,
            "a rate in (0, 1000] frames per second",
        )?;
        check(
            self.stall_timeout_ms > 0,
            "source.stall_timeout_ms",
            self.stall_timeout_ms,
            "a timeout > 0 ms",
        )
    }
}

/// `synthetic.actor`: what the synthetic scene films.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SyntheticActor {
    /// A walking person.
    Person,
    /// A driving car.
    Car,
}

impl SyntheticActor {
    /// The scene's actor kind.
    pub fn kind(self) -> hde_scene::ActorKind {
        match self {
            SyntheticActor::Person => hde_scene::ActorKind::Person,
            SyntheticActor::Car => hde_scene::ActorKind::Car,
        }
    }
}

impl std::str::FromStr for SyntheticActor {
    type Err = String;

    /// `person` or `car` (the `--actor` flag).
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "person" => Ok(SyntheticActor::Person),
            "car" => Ok(SyntheticActor::Car),
            _ => Err(format!("unknown actor {s:?}: use person or car")),
        }
    }
}

/// `[synthetic]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Synthetic {
    /// Seed of the scene.
    pub seed: u64,
    /// The filmed actor.
    pub actor: SyntheticActor,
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
            actor: SyntheticActor::Person,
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

impl Synthetic {
    /// Checks `[synthetic]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        let (r, e) = (self.range_m, self.elevation_deg);
        check(
            (16..=8192).contains(&self.width),
            "synthetic.width",
            self.width,
            "16 ..= 8192 pixels",
        )?;
        check(
            (16..=8192).contains(&self.height),
            "synthetic.height",
            self.height,
            "16 ..= 8192 pixels",
        )?;
        check(
            r[0] >= 2.0 && r[0] <= r[1] && r[1] <= 500.0,
            "synthetic.range_m",
            format!("{r:?}"),
            "[min, max] with 2 <= min <= max <= 500 metres",
        )?;
        check(
            e[0] >= 1.0 && e[0] <= e[1] && e[1] <= 89.0,
            "synthetic.elevation_deg",
            format!("{e:?}"),
            "[min, max] with 1 <= min <= max <= 89 degrees",
        )?;
        check(
            (5.0..=150.0).contains(&self.hfov_deg),
            "synthetic.hfov_deg",
            self.hfov_deg,
            "5 ..= 150 degrees",
        )?;
        check(
            (0.0..=64.0).contains(&self.noise),
            "synthetic.noise",
            self.noise,
            "0 ..= 64",
        )?;
        check(
            self.prerender <= 3600,
            "synthetic.prerender",
            self.prerender,
            "0 (render live) ..= 3600 frames",
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_scheme() {
        assert_eq!(SourceUri::parse("synthetic"), Ok(SourceUri::Synthetic));
        assert_eq!(
            SourceUri::parse("file:/a/b.avi"),
            Ok(SourceUri::File("/a/b.avi".into()))
        );
        assert_eq!(
            SourceUri::parse("gst:v4l2src device=/dev/video0"),
            Ok(SourceUri::Gst("v4l2src device=/dev/video0".into()))
        );
        assert_eq!(
            SourceUri::parse("images:shots"),
            Ok(SourceUri::Images("shots".into()))
        );
        assert_eq!(
            SourceUri::parse("mcap:run.mcap"),
            Ok(SourceUri::Mcap("run.mcap".into()))
        );
        assert!(matches!(
            SourceUri::parse("file:"),
            Err(SourceError::Empty(_))
        ));
        assert!(matches!(
            SourceUri::parse("rtsp"),
            Err(SourceError::Unknown(_))
        ));
        assert!(!SourceUri::Synthetic.is_real());
        assert!(SourceUri::File("x".into()).is_real());
    }
}
