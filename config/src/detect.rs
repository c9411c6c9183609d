//! `[detect]`: the detector stage, the classes it keeps and how the tracker
//! chooses the filmed actor.

use hde_shm_types::ActorClass;
use hde_vision::tracker::Selection;
use serde::de::{Error as _, Unexpected};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::{check, Invalid};

/// `detect.mode`: whether `hde run` starts `hde stage detect`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DetectMode {
    /// On for real sources, off for the synthetic scene (which publishes
    /// its true boxes).
    Auto,
    /// Always.
    On,
    /// Never: an external tracker publishes `detections`.
    Off,
}

/// One of `detect.classes`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DetectClass {
    /// Open Images "Person".
    Person,
    /// Open Images "Car" (and "Vehicle").
    Car,
}

impl DetectClass {
    /// The hde actor class.
    pub fn actor_class(self) -> ActorClass {
        match self {
            DetectClass::Person => ActorClass::Person,
            DetectClass::Car => ActorClass::Car,
        }
    }
}

/// `detect.select`: `"largest"`, `"centre"`, `"class:person"`,
/// `"class:car"` or `"track:ID"` (ID >= 1). `Centre` is at the origin here;
/// the detect stage moves it to the frame's centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Select(pub Selection);

/// What `detect.select` accepts, in words.
const SELECT_EXPECTED: &str =
    "\"largest\", \"centre\", \"class:person\", \"class:car\" or \"track:ID\" (ID >= 1)";

impl std::str::FromStr for Select {
    type Err = String;

    fn from_str(s: &str) -> Result<Select, String> {
        let selection = match s {
            "largest" => Some(Selection::Largest),
            "centre" | "center" => Some(Selection::Centre(0.0, 0.0)),
            "class:person" => Some(Selection::Class(ActorClass::Person)),
            "class:car" => Some(Selection::Class(ActorClass::Car)),
            _ => s
                .strip_prefix("track:")
                .and_then(|id| id.parse::<u64>().ok())
                .filter(|&id| id >= 1)
                .map(Selection::TrackId),
        };
        selection
            .map(Select)
            .ok_or_else(|| format!("{s:?} is not a selection; expected {SELECT_EXPECTED}"))
    }
}

impl std::fmt::Display for Select {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Selection::Largest => f.write_str("largest"),
            Selection::Centre(..) => f.write_str("centre"),
            Selection::Class(ActorClass::Car) => f.write_str("class:car"),
            Selection::Class(_) => f.write_str("class:person"),
            Selection::TrackId(id) => write!(f, "track:{id}"),
        }
    }
}

impl Serialize for Select {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Select {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Select, D::Error> {
        let s = String::deserialize(d)?;
        s.parse()
            .map_err(|_| D::Error::invalid_value(Unexpected::Str(&s), &SELECT_EXPECTED))
    }
}

/// `[detect]`: `hde stage detect`, the SSD detector and the tracker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Detect {
    /// Whether `hde stage detect` runs.
    pub mode: DetectMode,
    /// The detector ONNX model; empty = search (see `paths`).
    pub model: String,
    /// ONNX Runtime intra-op threads of the detector.
    pub threads: usize,
    /// Classes kept, each at most once.
    pub classes: Vec<DetectClass>,
    /// Smallest detection score kept (0–1).
    pub min_score: f32,
    /// Boxes of one class overlapping more than this IoU are merged (NMS).
    pub nms_iou: f32,
    /// How the filmed actor is chosen among the tracks.
    pub select: Select,
    /// Smallest IoU of a track's prediction and a detection to associate.
    pub track_iou: f32,
    /// Frames a track coasts without a detection before it ends.
    pub track_max_misses: u32,
}

impl Default for Detect {
    fn default() -> Self {
        Detect {
            mode: DetectMode::Auto,
            model: String::new(),
            threads: 1,
            classes: vec![DetectClass::Person, DetectClass::Car],
            min_score: 0.5,
            nms_iou: 0.45,
            select: Select(Selection::Largest),
            track_iou: 0.2,
            track_max_misses: 10,
        }
    }
}

impl Detect {
    /// Checks `[detect]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        check(
            (1..=64).contains(&self.threads),
            "detect.threads",
            self.threads,
            "1 ..= 64 threads",
        )?;
        let c = &self.classes;
        let repeated = c.iter().enumerate().any(|(i, x)| c[..i].contains(x));
        let names: Vec<_> = c.iter().map(|x| x.actor_class().name()).collect();
        check(
            !c.is_empty() && !repeated,
            "detect.classes",
            format!("{names:?}"),
            "a non-empty list of \"person\" and \"car\", each at most once",
        )?;
        check(
            self.min_score.is_finite() && self.min_score > 0.0 && self.min_score < 1.0,
            "detect.min_score",
            self.min_score,
            "0 < score < 1",
        )?;
        check(
            self.nms_iou.is_finite() && self.nms_iou > 0.0 && self.nms_iou <= 1.0,
            "detect.nms_iou",
            self.nms_iou,
            "0 < IoU <= 1",
        )?;
        check(
            self.track_iou.is_finite() && self.track_iou > 0.0 && self.track_iou < 1.0,
            "detect.track_iou",
            self.track_iou,
            "0 < IoU < 1",
        )?;
        check(
            self.track_max_misses <= 1000,
            "detect.track_max_misses",
            self.track_max_misses,
            "0 ..= 1000 frames",
        )
    }
}
