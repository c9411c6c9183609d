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

/// `detect.precision`: which conversion of the detector runs when
/// `detect.model` is empty.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DetectPrecision {
    /// The float model as converted from MediaPipe's (`make setup`).
    Fp32,
    /// Its static int8 quantization, calibrated by `make setup` on frames
    /// of the test video (`tools/quantize-detector.sh`).
    Int8,
}

impl std::fmt::Display for DetectPrecision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DetectPrecision::Fp32 => "fp32",
            DetectPrecision::Int8 => "int8",
        })
    }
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
    /// The detector ONNX model; empty = search (see `paths`) for the file
    /// of `precision`.
    pub model: String,
    /// Which conversion of the detector is searched for when `model` is
    /// empty.
    pub precision: DetectPrecision,
    /// ONNX Runtime intra-op threads of the detector.
    pub threads: usize,
    /// Whether the detector's idle intra-op threads spin (ONNX Runtime's
    /// default) rather than sleep; only with `threads` > 1.
    pub spinning: bool,
    /// The detector runs on every `every`-th frame; the tracker's motion
    /// prediction gives the boxes of the frames between (1 = every frame).
    pub every: u32,
    /// A frame's boxes are the tracker's prediction, published as the
    /// frame arrives; its detection then corrects the tracks for the next
    /// frame (the detector leaves the capture → pose path). `false`: the
    /// boxes wait for the frame's own detection.
    pub predict_first: bool,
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
            precision: DetectPrecision::Fp32,
            threads: 1,
            spinning: false,
            every: 1,
            predict_first: true,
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
        check(
            (1..=30).contains(&self.every),
            "detect.every",
            self.every,
            "1 ..= 30 frames (1 = detect on every frame)",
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
