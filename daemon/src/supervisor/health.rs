//! Is the pipeline healthy? The verdict of every supervisor tick, what the
//! systemd watchdog is pinged on, and the `STATUS=` line. Pure: it judges
//! what it is told (which stages are up, when they last reported, how old
//! the last pose is, how many frames are unaccounted for), so it is tested
//! without processes.

use std::time::{Duration, Instant};

use hde_shm_types::Stage;
use tracing::{info, warn};

use crate::launch::STATS_STALE;

/// One stage as the health check sees it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StageView {
    pub(crate) stage: Stage,
    /// The process is alive (not down with a restart pending).
    pub(crate) up: bool,
    /// Since its last `stats` sample, or since it was (re)started if it
    /// has not reported since.
    pub(crate) silent_for: Duration,
}

/// What the watchdog and `STATUS=` know between ticks.
#[derive(Debug)]
pub(crate) struct Health {
    /// The first pose arrived (`READY=1` was sent).
    pub(crate) ready: bool,
    /// Poses may pause this long before the pipeline counts as stuck.
    pose_stale: Duration,
    /// Frames that may be unaccounted for without a pose (stats arrive once
    /// a second, so counters of different stages disagree by up to that).
    slack: u64,
    /// Unaccounted frames when the last pose arrived.
    unaccounted_at_pose: u64,
    /// Ping period; `None` when no watchdog is asked for.
    interval: Option<Duration>,
    last_ping: Option<Instant>,
    /// Why the pipeline is unhealthy, if it is.
    problem: Option<String>,
    /// The last error, for `STATUS=`.
    last_error: Option<(String, Instant)>,
}

impl Health {
    /// For a source of `fps` frames a second; `interval` is the watchdog
    /// ping period the service manager asks for.
    pub(crate) fn new(fps: f64, interval: Option<Duration>) -> Health {
        let period = Duration::from_secs_f64(1.0 / fps.max(0.001));
        Health {
            ready: false,
            pose_stale: (period * 10).max(Duration::from_secs(1)),
            slack: (fps * 1.5).ceil() as u64 + 5,
            unaccounted_at_pose: 0,
            interval,
            last_ping: None,
            problem: None,
            last_error: None,
        }
    }

    /// A pose arrived while `unaccounted` frames were unaccounted for.
    pub(crate) fn pose_arrived(&mut self, unaccounted: u64) {
        self.unaccounted_at_pose = unaccounted;
    }

    /// Remembers `e` as the last error (shown in `STATUS=`).
    pub(crate) fn error(&mut self, e: String) {
        self.last_error = Some((e, Instant::now()));
    }

    /// Why the pipeline is not healthy right now, or `None` when it is:
    /// every stage process is alive and reporting, and poses flow, or the
    /// source is legitimately idle (finished, or every frame since the last
    /// pose was deliberately skipped, e.g. no actor in view).
    pub(crate) fn problem(
        &self,
        stages: &[StageView],
        source_finished: bool,
        pose_age: Duration,
        unaccounted: u64,
    ) -> Option<String> {
        if source_finished {
            return None;
        }
        if let Some(s) = stages.iter().find(|s| !s.up) {
            return Some(format!(
                "stage {} is down (restart pending)",
                s.stage.name()
            ));
        }
        if let Some(s) = stages.iter().find(|s| s.silent_for > STATS_STALE) {
            return Some(format!(
                "stage {} sent no stats for {:.1} s (stuck?)",
                s.stage.name(),
                s.silent_for.as_secs_f64()
            ));
        }
        let grown = unaccounted.saturating_sub(self.unaccounted_at_pose);
        if self.ready && pose_age > self.pose_stale && grown > self.slack {
            return Some(format!(
                "no pose for {:.1} s while {grown} captured frames are unaccounted for",
                pose_age.as_secs_f64()
            ));
        }
        None
    }

    /// Records this tick's verdict (logging each change) and returns
    /// whether the watchdog is to be pinged now: only after the first pose,
    /// while healthy, once per interval.
    pub(crate) fn judge(&mut self, problem: Option<String>, now: Instant) -> bool {
        match (&self.problem, &problem) {
            (None, Some(p)) => {
                warn!(problem = %p, error_kind = "unhealthy", "pipeline unhealthy; watchdog pings paused");
                self.error(p.clone());
            }
            (Some(_), None) => info!("pipeline healthy again"),
            _ => {}
        }
        self.problem = problem;
        let (Some(interval), true, None) = (self.interval, self.ready, &self.problem) else {
            return false;
        };
        if self
            .last_ping
            .is_some_and(|t| now.saturating_duration_since(t) < interval)
        {
            return false;
        }
        self.last_ping = Some(now);
        true
    }

    /// The `STATUS=` line.
    pub(crate) fn status_line(&self, fps: f64, p50_us: f64, p99_us: f64, restarts: u64) -> String {
        let mut s = match (&self.problem, self.ready) {
            (Some(p), _) => format!("degraded: {p}"),
            (None, false) => "all stages running; waiting for the first pose".to_owned(),
            (None, true) => format!(
                "running: {fps:.1} fps, latency p50 {:.1} ms p99 {:.1} ms, {restarts} restarts",
                p50_us / 1000.0,
                p99_us / 1000.0
            ),
        };
        if let Some((e, at)) = &self.last_error {
            s.push_str(&format!(
                "; last error {:.0} s ago: {e}",
                at.elapsed().as_secs_f64()
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Duration = Duration::from_secs(1);

    fn up(stage: Stage) -> StageView {
        StageView {
            stage,
            up: true,
            silent_for: Duration::from_millis(500),
        }
    }

    fn all_up() -> Vec<StageView> {
        crate::launch::START_ORDER.iter().map(|&s| up(s)).collect()
    }

    #[test]
    fn a_flowing_pipeline_is_healthy() {
        let mut h = Health::new(30.0, Some(S));
        h.ready = true;
        assert_eq!(
            h.problem(&all_up(), false, Duration::from_millis(40), 3),
            None
        );
    }

    #[test]
    fn a_down_or_silent_stage_is_a_problem() {
        let h = Health::new(30.0, None);
        let mut stages = all_up();
        stages[1].up = false;
        let p = h.problem(&stages, false, Duration::ZERO, 0).unwrap();
        assert!(p.contains("stage infer is down"), "{p}");
        let mut stages = all_up();
        stages[2].silent_for = STATS_STALE + Duration::from_millis(100);
        let p = h.problem(&stages, false, Duration::ZERO, 0).unwrap();
        assert!(p.contains("stage crop sent no stats for 3.1 s"), "{p}");
        // A finished source is idle, not broken.
        assert_eq!(h.problem(&stages, true, 10 * S, 1000), None);
    }

    #[test]
    fn no_pose_is_a_problem_only_while_frames_go_missing() {
        let mut h = Health::new(30.0, None);
        h.ready = true;
        h.pose_arrived(10);
        // 30 fps: poses may pause 1 s; slack is 1.5 s of frames + 5 = 50.
        assert_eq!(
            h.problem(&all_up(), false, 2 * S, 10 + 50),
            None,
            "within the slack"
        );
        let p = h.problem(&all_up(), false, 2 * S, 10 + 51).unwrap();
        assert!(
            p.contains("no pose for 2.0 s while 51 captured frames"),
            "{p}"
        );
        assert_eq!(
            h.problem(&all_up(), false, Duration::from_millis(900), 500),
            None,
            "not stale yet"
        );
        // Before the first pose, start-up may take its time.
        h.ready = false;
        assert_eq!(h.problem(&all_up(), false, 20 * S, 500), None);
    }

    #[test]
    fn the_watchdog_is_pinged_once_per_interval_while_ready_and_healthy() {
        let t0 = Instant::now();
        let mut h = Health::new(30.0, Some(S));
        assert!(!h.judge(None, t0), "not before the first pose");
        h.ready = true;
        assert!(h.judge(None, t0));
        assert!(!h.judge(None, t0 + S / 2), "within the interval");
        assert!(h.judge(None, t0 + S));
        assert!(
            !h.judge(Some("stage crop is down".into()), t0 + 3 * S),
            "paused while unhealthy"
        );
        assert!(h
            .status_line(30.0, 0.0, 0.0, 1)
            .starts_with("degraded: stage crop is down"));
        assert!(h.judge(None, t0 + 3 * S), "resumed once healthy");
        let line = h.status_line(29.5, 2500.0, 4000.0, 1);
        assert!(
            line.starts_with(
                "running: 29.5 fps, latency p50 2.5 ms p99 4.0 ms, 1 restarts; last error"
            ),
            "{line}"
        );
        let mut no_watchdog = Health::new(30.0, None);
        no_watchdog.ready = true;
        assert!(!no_watchdog.judge(None, t0));
    }
}
