//! The launch contract between `hde run` (the supervisor) and the processes
//! it starts (`hde stage <name>`, `hde annotate`): the environment a child
//! gets, the exit statuses by which a capture says its source is gone for
//! good or its frames do not fit in `/dev/shm`, the order stages start in and how often they report. Both sides
//! use this module and nothing of each other (`docs/architecture.md`,
//! "Startup and cleanup").

use std::time::Duration;

use hde_config::Config;
use hde_shm_types::Stage;

/// Environment variable carrying the effective config (TOML) to a child.
pub const CONFIG_ENV: &str = "HDE_CONFIG_TOML";

/// Environment variable carrying the run's timeline epoch to a restarted
/// capture (so that its timestamps continue the first one's).
pub const EPOCH_ENV: &str = "HDE_EPOCH_NS";

/// Environment variable telling a stage how often it was restarted before
/// (reported in `StageStats::restarts`).
pub const RESTARTS_ENV: &str = "HDE_RESTARTS";

/// Exit status of `hde stage capture` whose source failed for good (a
/// missing file, a bad pipeline string, a recording that is corrupt): the
/// supervisor ends the run with an error instead of restarting it.
pub const SOURCE_FAILED_EXIT: u8 = 3;

/// Exit status of `hde stage capture` when `/dev/shm` cannot hold its
/// frames (at the first frame, or a frame size that grew mid-stream;
/// `crate::shm_budget`): a restart would meet the same frames, so the
/// supervisor ends the run with an error instead of restarting it.
pub const SHM_TOO_SMALL_EXIT: u8 = 4;

/// Why a run ended that a restart would not mend. `hde stage capture` and
/// `hde run` both exit with [`Fatal::exit_code`], so a service manager can
/// tell them from a crash (`deploy/hde.service`: `RestartPreventExitStatus`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fatal {
    /// The source failed for good ([`SOURCE_FAILED_EXIT`]).
    SourceFailed,
    /// `/dev/shm` cannot hold the frames ([`SHM_TOO_SMALL_EXIT`]).
    ShmTooSmall,
}

impl Fatal {
    /// The process's exit status.
    pub fn exit_code(self) -> u8 {
        match self {
            Fatal::SourceFailed => SOURCE_FAILED_EXIT,
            Fatal::ShmTooSmall => SHM_TOO_SMALL_EXIT,
        }
    }

    /// The log's `error_kind`.
    pub fn error_kind(self) -> &'static str {
        match self {
            Fatal::SourceFailed => "source_failed",
            Fatal::ShmTooSmall => "shm_too_small",
        }
    }
}

/// How often each stage publishes its stats.
pub const STATS_PERIOD: Duration = Duration::from_secs(1);

/// A stage whose last `stats` sample is older than this is stuck (three
/// missed [`STATS_PERIOD`]s).
pub const STATS_STALE: Duration = Duration::from_secs(3);

/// The stages every pipeline runs, in start order (downstream first, so no
/// sample is published before its consumer exists).
pub const START_ORDER: [Stage; 4] = [Stage::Raycast, Stage::Infer, Stage::Crop, Stage::Capture];

/// The stages `cfg` runs, in start order: [`START_ORDER`] with `detect`
/// before `capture` when the detector is enabled (`detect.mode`).
pub fn start_order(cfg: &Config) -> Vec<Stage> {
    let mut order = START_ORDER.to_vec();
    if cfg.detect_enabled() {
        order.insert(3, Stage::Detect);
    }
    order
}

/// How often this stage process was restarted before, as the supervisor
/// says in `HDE_RESTARTS` (0 when absent or malformed).
pub fn restarts_from_env() -> u32 {
    std::env::var(RESTARTS_ENV)
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detect_starts_right_before_capture() {
        let mut cfg = Config::default();
        assert_eq!(start_order(&cfg), START_ORDER.to_vec());
        cfg.source.uri = "file:clip.avi".into();
        let order = start_order(&cfg);
        assert_eq!(order.len(), 5);
        assert_eq!(&order[3..], &[Stage::Detect, Stage::Capture]);
    }
}
