//! What the stages report (`stats`, summed over restarts) and the frame
//! accounting built on it: every captured frame becomes a pose sample, is
//! deliberately not forwarded, or is unaccounted for (in flight or lost).

use std::collections::HashMap;
use std::time::Instant;

use hde_shm_types::{Stage, StageState, StageStats};

use crate::summary::Recorder;

/// The latest `stats` sample of every stage process (by pid), so counters
/// survive restarts, and when each stage last reported.
#[derive(Default)]
pub(crate) struct StatsBook {
    latest: HashMap<u32, StageStats>,
    /// When each stage (by discriminant) last reported.
    seen_at: HashMap<u32, Instant>,
}

impl StatsBook {
    pub(crate) fn add(&mut self, s: StageStats, now: Instant) {
        self.seen_at.insert(s.stage, now);
        self.latest.insert(s.pid, s);
    }

    /// `f` summed over every process `stage` ever had.
    pub(crate) fn sum(&self, stage: Stage, f: impl Fn(&StageStats) -> u64) -> u64 {
        self.latest
            .values()
            .filter(|s| s.stage == stage as u32)
            .map(f)
            .sum()
    }

    /// The last state the process `pid` reported.
    pub(crate) fn state_of(&self, pid: u32) -> Option<StageState> {
        self.latest
            .get(&pid)
            .and_then(|s| StageState::from_u32(s.state))
    }

    /// When `stage` last reported.
    pub(crate) fn seen_at(&self, stage: Stage) -> Option<Instant> {
        self.seen_at.get(&(stage as u32)).copied()
    }

    /// Frames the stages deliberately did not turn into a pose sample (no
    /// actor, a rejected box, a failed inference): not drops.
    pub(crate) fn not_forwarded(&self) -> u64 {
        self.sum(Stage::Crop, |s| s.skipped + s.errors) + self.sum(Stage::Infer, |s| s.errors)
    }

    /// Frames captured: capture's count, or the ground truth seen if more.
    pub(crate) fn frames_captured(&self, rec: &Recorder) -> u64 {
        self.sum(Stage::Capture, |s| s.published)
            .max(rec.truth_count)
    }

    /// Captured frames that are neither a pose sample nor deliberately
    /// skipped yet (in flight, or lost).
    pub(crate) fn unaccounted(&self, rec: &Recorder) -> u64 {
        self.frames_captured(rec)
            .saturating_sub(rec.pose_samples + self.not_forwarded())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(stage: Stage, pid: u32, published: u64, skipped: u64, errors: u64) -> StageStats {
        StageStats {
            stage: stage as u32,
            pid,
            published,
            skipped,
            errors,
            state: StageState::Running as u32,
            ..Default::default()
        }
    }

    #[test]
    fn counters_are_summed_over_restarts_and_replaced_per_process() {
        let mut b = StatsBook::default();
        let now = Instant::now();
        b.add(stats(Stage::Capture, 10, 5, 0, 0), now);
        b.add(stats(Stage::Capture, 10, 8, 0, 0), now); // newer sample, same process
        b.add(stats(Stage::Capture, 11, 3, 0, 0), now); // restarted capture
        assert_eq!(b.sum(Stage::Capture, |s| s.published), 11);
        assert_eq!(b.state_of(11), Some(StageState::Running));
        assert_eq!(b.state_of(12), None);
        assert_eq!(b.seen_at(Stage::Capture), Some(now));
        assert_eq!(b.seen_at(Stage::Crop), None);
    }

    #[test]
    fn frames_are_poses_skips_or_unaccounted() {
        let mut b = StatsBook::default();
        let now = Instant::now();
        b.add(stats(Stage::Capture, 1, 100, 0, 0), now);
        b.add(stats(Stage::Crop, 2, 90, 6, 1), now);
        b.add(stats(Stage::Infer, 3, 88, 0, 2), now);
        let mut rec = Recorder::default();
        rec.pose_samples = 80;
        // 100 captured = 80 poses + (6 + 1 + 2) not forwarded + 11 unaccounted.
        assert_eq!(b.not_forwarded(), 9);
        assert_eq!(b.unaccounted(&rec), 11);
        rec.truth_count = 120; // the ground truth saw more frames than stats said yet
        assert_eq!(b.frames_captured(&rec), 120);
        rec.pose_samples = 200;
        assert_eq!(b.unaccounted(&rec), 0, "never negative");
    }
}
