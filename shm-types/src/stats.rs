//! What the stages say about themselves on `stats`: which stage, its
//! lifecycle state and its counters (`docs/architecture.md`, "Processes and
//! services").

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

/// The stages of the pipeline, in data-flow order. The discriminant indexes
/// [`FrameMeta::done_ns`](crate::FrameMeta::done_ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u32)]
pub enum Stage {
    /// Frame source: camera, file, images or the synthetic scene.
    Capture = 0,
    /// Actor detector and tracker.
    Detect = 1,
    /// Crop, square pad, resize and normalise.
    Crop = 2,
    /// ONNX Runtime heading regressor.
    Infer = 3,
    /// Ground-plane ray-casting into the world frame.
    Raycast = 4,
}

/// Number of [`Stage`]s (the length of [`FrameMeta::done_ns`](crate::FrameMeta::done_ns)).
pub const STAGE_COUNT: usize = 5;

impl Stage {
    /// All stages in data-flow order.
    pub const ALL: [Stage; STAGE_COUNT] = [
        Stage::Capture,
        Stage::Detect,
        Stage::Crop,
        Stage::Infer,
        Stage::Raycast,
    ];

    /// The stage's name as used on the command line (`hde stage <name>`).
    pub fn name(self) -> &'static str {
        match self {
            Stage::Capture => "capture",
            Stage::Detect => "detect",
            Stage::Crop => "crop",
            Stage::Infer => "infer",
            Stage::Raycast => "raycast",
        }
    }

    /// Parses a stage name as printed by [`Stage::name`].
    pub fn from_name(name: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Decodes the `u32` stored in shared memory.
    pub fn from_u32(v: u32) -> Option<Stage> {
        Stage::ALL.get(v as usize).copied()
    }

    /// Index into [`FrameMeta::done_ns`](crate::FrameMeta::done_ns).
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Lifecycle state a stage reports on `stats`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum StageState {
    /// Opening services.
    Starting = 0,
    /// All ports connected; processing.
    Running = 1,
    /// The source has ended (end of stream or frame limit).
    Finished = 2,
    /// Shutting down.
    Stopping = 3,
}

impl StageState {
    /// Decodes the `u32` stored in shared memory.
    pub fn from_u32(v: u32) -> Option<StageState> {
        match v {
            0 => Some(StageState::Starting),
            1 => Some(StageState::Running),
            2 => Some(StageState::Finished),
            3 => Some(StageState::Stopping),
            _ => None,
        }
    }
}

/// Sample of the `stats` service, published by every stage about once a
/// second and on every state change.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::StageStats@1")
)]
#[repr(C)]
pub struct StageStats {
    /// A [`Stage`] discriminant.
    pub stage: u32,
    /// A [`StageState`] discriminant.
    pub state: u32,
    /// OS process id of the stage.
    pub pid: u32,
    /// How often the supervisor restarted this stage before this process
    /// (0 for the first; always 0 without a supervisor). Was a reserved,
    /// zero field: same layout, so older peers read "no restarts".
    pub restarts: u32,
    /// `CLOCK_MONOTONIC` when this sample was written.
    pub stamp_ns: u64,
    /// Samples received since the stage started.
    pub received: u64,
    /// Samples published since the stage started.
    pub published: u64,
    /// Input samples lost before this stage saw them (gaps in `seq`).
    pub dropped: u64,
    /// Inputs rejected as malformed or failed to process.
    pub errors: u64,
    /// Inputs a stage deliberately did not fully process; what that is
    /// depends on the stage (none of it is a loss or an error):
    /// * capture: frames the source itself skipped before capture (gaps in
    ///   a file's timestamps, frames a live camera dropped);
    /// * detect: frames not run through the detector because a newer one
    ///   was waiting (the tracker coasts; the frame still gets its boxes);
    /// * crop: frames without a chosen actor (no crop published);
    /// * infer: always 0;
    /// * raycast: headings that gave no valid pose (published with status
    ///   flags saying why: no camera pose, the ray misses the ground, …).
    pub skipped: u64,
    /// Highest `seq` published.
    pub last_seq: u64,
    /// Capture only: `CLOCK_MONOTONIC` of frame `seq = 0` on the source's
    /// timeline (a restarted capture continues from it); 0 otherwise.
    pub epoch_ns: u64,
    /// Median of this stage's own processing time over the last window, ns.
    pub work_p50_ns: u64,
    /// 99th percentile of the same, ns.
    pub work_p99_ns: u64,
    /// Median capture → done latency over the last window, ns.
    pub latency_p50_ns: u64,
    /// 99th percentile of the same, ns.
    pub latency_p99_ns: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_names_round_trip() {
        for s in Stage::ALL {
            assert_eq!(Stage::from_name(s.name()), Some(s));
            assert_eq!(Stage::from_u32(s as u32), Some(s));
        }
        assert_eq!(Stage::from_u32(99), None);
    }
}
