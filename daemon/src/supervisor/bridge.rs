//! The flight controller's bridge (`hde mavlink`) under the supervisor:
//! started before the stages when `camera.pose = "mavlink"`, restarted
//! with the stages' back-off when it dies, stopped with the stages. It is
//! no `Stage` (it handles no frame, so it has no `done_ns` slot); its
//! health shows in the poses it feeds (`CAMERA_POSE_STALE`).

use std::process::Child;
use std::time::Instant;

use tracing::{error, info, warn};

use super::children::{describe, Backoff, Launcher};
use super::SupervisorError;

/// The bridge's process over its restarts.
pub(super) struct BridgeProcess {
    pub(super) child: Option<Child>,
    started: Instant,
    backoff: Backoff,
    restart_at: Option<Instant>,
    pub(super) restarts: u64,
}

impl BridgeProcess {
    /// Starts `hde mavlink`.
    pub(super) fn start(launcher: &Launcher, backoff: Backoff) -> Result<Self, SupervisorError> {
        let child = launcher.spawn_helper("mavlink", &[])?;
        info!(pid = child.id(), "mavlink bridge started");
        Ok(BridgeProcess {
            child: Some(child),
            started: Instant::now(),
            backoff,
            restart_at: None,
            restarts: 0,
        })
    }

    /// Reaps a dead bridge and starts it again once its back-off passed;
    /// returns what went wrong for the health line.
    pub(super) fn tick(&mut self, launcher: &Launcher, now: Instant) -> Option<String> {
        if self.child.is_none() && self.restart_at.is_some_and(|t| now >= t) {
            return match launcher.spawn_helper("mavlink", &[]) {
                Ok(c) => {
                    info!(
                        pid = c.id(),
                        restarts = self.restarts,
                        "mavlink bridge restarted"
                    );
                    self.child = Some(c);
                    self.started = now;
                    self.restart_at = None;
                    None
                }
                Err(e) => {
                    error!(error = %e, error_kind = "restart", "restart of the mavlink bridge failed; retrying");
                    self.restart_at = Some(now + self.backoff.peek());
                    Some(format!("restart of the mavlink bridge failed: {e}"))
                }
            };
        }
        let status = self.child.as_mut()?.try_wait().ok()??;
        self.child = None;
        self.restarts += 1;
        let delay = self
            .backoff
            .after_death(now.saturating_duration_since(self.started));
        self.restart_at = Some(now + delay);
        let status = describe(status);
        warn!(status = %status, error_kind = "stage_died", restart_in_ms = delay.as_millis() as u64, "the mavlink bridge died");
        Some(format!("the mavlink bridge died ({status})"))
    }
}
