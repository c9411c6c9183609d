//! The supervisor's child processes: how a stage is launched, its restart
//! back-off, and stopping children (SIGTERM, then SIGKILL after a timeout).

use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use hde_shm_types::Stage;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use tracing::warn;

use super::SupervisorError;
use crate::launch::{Fatal, CONFIG_ENV, EPOCH_ENV, RESTARTS_ENV};

/// A stage that ran at least this long before it died restarts after the
/// shortest delay again: it was not crash-looping.
pub(crate) const BACKOFF_RESET_AFTER: Duration = Duration::from_secs(10);

/// Exponential restart back-off: the first restart after `min`, each quick
/// crash after it doubles the delay up to `max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Backoff {
    min: Duration,
    max: Duration,
    next: Duration,
}

impl Backoff {
    pub(crate) fn new(min: Duration, max: Duration) -> Backoff {
        Backoff {
            min,
            max: max.max(min),
            next: min,
        }
    }

    /// The delay the next death would get (a failed restart is retried
    /// after it, without doubling).
    pub(crate) fn peek(&self) -> Duration {
        self.next
    }

    /// The delay before restarting a stage that died after running for
    /// `ran_for`; the delay after it doubles (up to the maximum).
    pub(crate) fn after_death(&mut self, ran_for: Duration) -> Duration {
        if ran_for > BACKOFF_RESET_AFTER {
            self.next = self.min;
        }
        let delay = self.next;
        self.next = (self.next * 2).min(self.max);
        delay
    }
}

/// One stage's process over its restarts.
pub(crate) struct StageProcess {
    pub(crate) stage: Stage,
    /// `None` while it is down (restart pending) or after it finished.
    pub(crate) child: Option<Child>,
    /// When the current process started.
    pub(crate) started: Instant,
    pub(crate) restarts: u64,
    pub(crate) backoff: Backoff,
    /// When to start it again; `None` while it runs or when it finished.
    pub(crate) restart_at: Option<Instant>,
}

impl StageProcess {
    pub(crate) fn running(stage: Stage, child: Child, backoff: Backoff) -> StageProcess {
        StageProcess {
            stage,
            child: Some(child),
            started: Instant::now(),
            restarts: 0,
            backoff,
            restart_at: None,
        }
    }

    /// Books a death: counts the restart and schedules it; returns the delay.
    pub(crate) fn died(&mut self, now: Instant) -> Duration {
        self.child = None;
        self.restarts += 1;
        let delay = self
            .backoff
            .after_death(now.saturating_duration_since(self.started));
        self.restart_at = Some(now + delay);
        delay
    }

    /// Whether a restart is scheduled and due at `now`.
    pub(crate) fn restart_due(&self, now: Instant) -> bool {
        self.child.is_none() && self.restart_at.is_some_and(|t| now >= t)
    }
}

/// Starts `hde stage <name>`, `hde annotate` and `hde record` with the launch contract
/// (`crate::launch`): the config, the restart count and, for a restarted
/// capture, the timeline's epoch.
pub(crate) struct Launcher {
    exe: PathBuf,
    config_toml: String,
    infer_args: Vec<String>,
    detect_args: Vec<String>,
}

impl Launcher {
    pub(crate) fn new(
        exe: PathBuf,
        config_toml: String,
        infer_args: Vec<String>,
        detect_args: Vec<String>,
    ) -> Launcher {
        Launcher {
            exe,
            config_toml,
            infer_args,
            detect_args,
        }
    }

    /// The command line and environment of one stage process.
    pub(crate) fn stage_command(&self, stage: Stage, restarts: u64, epoch: Option<u64>) -> Command {
        let mut cmd = self.command();
        cmd.arg("stage").arg(stage.name());
        match stage {
            Stage::Infer => {
                cmd.args(&self.infer_args);
            }
            Stage::Detect => {
                cmd.args(&self.detect_args);
            }
            _ => {}
        }
        cmd.env(RESTARTS_ENV, restarts.to_string());
        if let (Stage::Capture, Some(e)) = (stage, epoch) {
            cmd.env(EPOCH_ENV, e.to_string());
        }
        cmd
    }

    /// Starts one stage process.
    pub(crate) fn spawn_stage(
        &self,
        stage: Stage,
        restarts: u64,
        epoch: Option<u64>,
    ) -> Result<Child, SupervisorError> {
        self.stage_command(stage, restarts, epoch)
            .spawn()
            .map_err(|source| SupervisorError::Spawn {
                what: format!("hde stage {}", stage.name()),
                source,
            })
    }

    /// Starts a helper process, `hde <name> <args…>` (`annotate DIR`,
    /// `record DIR --max-mb N`).
    pub(crate) fn spawn_helper(
        &self,
        name: &'static str,
        args: &[std::ffi::OsString],
    ) -> Result<Child, SupervisorError> {
        self.helper_command(name, args)
            .spawn()
            .map_err(|source| SupervisorError::Spawn {
                what: format!("hde {name}"),
                source,
            })
    }

    fn helper_command(&self, name: &str, args: &[std::ffi::OsString]) -> Command {
        let mut cmd = self.command();
        cmd.arg(name).args(args);
        cmd
    }

    fn command(&self) -> Command {
        let mut cmd = Command::new(&self.exe);
        cmd.env(CONFIG_ENV, &self.config_toml).env_remove(EPOCH_ENV);
        // Only the main process talks to the service manager.
        for v in crate::notify::ENV_VARS {
            cmd.env_remove(v);
        }
        child_of_supervisor(&mut cmd);
        cmd
    }
}

/// Makes a spawned process a well-behaved child of the supervisor: its own
/// process group (a terminal's Ctrl-C reaches only the supervisor, which
/// stops the stages in order), SIGTERM when the supervisor dies (even by
/// SIGKILL), and SIGINT/SIGTERM blocked until it installed its handler
/// (the mask survives exec).
fn child_of_supervisor(cmd: &mut Command) {
    let mask = crate::signals::termination_signals();
    let supervisor = nix::unistd::getpid();
    // SAFETY: the closure runs between fork and exec in the child, where
    // only async-signal-safe calls are allowed: setpgid, prctl, getppid and
    // sigprocmask are, and it allocates nothing (the mask and the pid are
    // copied in; the error is made from a raw errno).
    unsafe {
        cmd.pre_exec(move || {
            nix::unistd::setpgid(Pid::from_raw(0), Pid::from_raw(0))?;
            nix::sys::prctl::set_pdeathsig(Signal::SIGTERM)?;
            // A supervisor killed between fork and prctl sends no signal:
            // the child is already someone else's and must not start.
            if nix::unistd::getppid() != supervisor {
                return Err(std::io::Error::from_raw_os_error(nix::libc::ESRCH));
            }
            nix::sys::signal::sigprocmask(
                nix::sys::signal::SigmaskHow::SIG_BLOCK,
                Some(&mask),
                None,
            )?;
            Ok(())
        });
    }
}

/// Stops children: SIGTERM to each (in the order given), then waits for all
/// of them until `timeout` has passed since the first SIGTERM, and SIGKILLs
/// (and reaps) whichever is still running. Returns the names of those that
/// had to be killed.
pub(crate) fn terminate_with_timeout(
    children: Vec<(&'static str, Child)>,
    timeout: Duration,
) -> Vec<&'static str> {
    for (_, c) in &children {
        let _ = kill(Pid::from_raw(c.id() as i32), Signal::SIGTERM);
    }
    let t0 = Instant::now();
    let mut killed = Vec::new();
    for (name, mut c) in children {
        loop {
            match c.try_wait() {
                Ok(Some(_)) => break,
                Ok(None) if t0.elapsed() < timeout => std::thread::sleep(Duration::from_millis(5)),
                _ => {
                    warn!(
                        process = name,
                        timeout_ms = timeout.as_millis() as u64,
                        "did not stop in time; killing"
                    );
                    let _ = c.kill();
                    let _ = c.wait();
                    killed.push(name);
                    break;
                }
            }
        }
    }
    killed
}

/// Why a capture that exited with `status` must not be restarted, if it
/// must not: its source `uri` is gone for good ([`SOURCE_FAILED_EXIT`]), or
/// `/dev/shm` cannot hold its frames ([`SHM_TOO_SMALL_EXIT`]; its own error
/// line says what they need and what is free). `starting`: it failed during
/// start-up. Returns which and the reason.
///
/// [`SOURCE_FAILED_EXIT`]: crate::launch::SOURCE_FAILED_EXIT
/// [`SHM_TOO_SMALL_EXIT`]: crate::launch::SHM_TOO_SMALL_EXIT
pub(crate) fn capture_fatal(
    status: ExitStatus,
    uri: &str,
    starting: bool,
) -> Option<(Fatal, String)> {
    let code = status.code()?;
    if code == i32::from(Fatal::SourceFailed.exit_code()) {
        Some((
            Fatal::SourceFailed,
            if starting {
                format!("the source {uri} cannot be opened")
            } else {
                format!(
                    "the source {uri} failed and cannot be restarted (see the capture log above)"
                )
            },
        ))
    } else if code == i32::from(Fatal::ShmTooSmall.exit_code()) {
        Some((
            Fatal::ShmTooSmall,
            "/dev/shm cannot hold the source's frames (capture's error above says what they \
             need and what is free); capture is not restarted"
                .into(),
        ))
    } else {
        None
    }
}

/// An exit status in words: `exit code 2`, `killed by SIGKILL`.
pub(crate) fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!(
            "killed by {}",
            Signal::try_from(s)
                .map(|s| s.as_str())
                .unwrap_or("unknown signal")
        ),
        _ => "unknown status".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn backoff_doubles_on_quick_crashes_up_to_the_maximum() {
        let mut b = Backoff::new(100 * MS, 1000 * MS);
        let delays: Vec<_> = (0..6).map(|_| b.after_death(50 * MS)).collect();
        assert_eq!(
            delays,
            [100, 200, 400, 800, 1000, 1000].map(|m| m * MS).to_vec()
        );
    }

    #[test]
    fn backoff_resets_after_a_long_run() {
        let mut b = Backoff::new(100 * MS, 5000 * MS);
        b.after_death(MS);
        b.after_death(MS);
        assert_eq!(b.after_death(MS), 400 * MS);
        // It ran for longer than the reset time: not a crash loop.
        assert_eq!(b.after_death(BACKOFF_RESET_AFTER + MS), 100 * MS);
        assert_eq!(b.after_death(MS), 200 * MS);
    }

    #[test]
    fn a_maximum_below_the_minimum_is_the_minimum() {
        let mut b = Backoff::new(300 * MS, 100 * MS);
        assert_eq!(b.after_death(MS), 300 * MS);
        assert_eq!(b.after_death(MS), 300 * MS);
    }

    #[test]
    fn stage_commands_follow_the_launch_contract() {
        let l = Launcher::new(
            "/bin/hde".into(),
            "[source]\n".into(),
            vec!["--model".into(), "m.onnx".into()],
            vec!["--detector".into(), "d.onnx".into()],
        );
        let args = |c: &Command| {
            c.get_args()
                .map(|a| a.to_string_lossy().into_owned())
                .collect::<Vec<_>>()
        };
        let env = |c: &Command, k: &str| {
            c.get_envs()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.map(|v| v.to_string_lossy().into_owned()))
        };
        let infer = l.stage_command(Stage::Infer, 2, Some(7));
        assert_eq!(args(&infer), ["stage", "infer", "--model", "m.onnx"]);
        assert_eq!(env(&infer, RESTARTS_ENV), Some(Some("2".into())));
        assert_eq!(env(&infer, CONFIG_ENV), Some(Some("[source]\n".into())));
        // Only capture gets the epoch; everyone else has it removed.
        assert_eq!(env(&infer, EPOCH_ENV), Some(None));
        let capture = l.stage_command(Stage::Capture, 1, Some(7));
        assert_eq!(args(&capture), ["stage", "capture"]);
        assert_eq!(env(&capture, EPOCH_ENV), Some(Some("7".into())));
        let detect = l.stage_command(Stage::Detect, 0, None);
        assert_eq!(args(&detect), ["stage", "detect", "--detector", "d.onnx"]);
        for v in crate::notify::ENV_VARS {
            assert_eq!(env(&capture, v), Some(None), "{v} is removed");
        }
        let mut opts = crate::record::RecordOptions {
            dir: "runs/rec".into(),
            max_bytes: 64 << 20,
            actors: crate::record::RecordActors::Chosen,
        };
        let record = l.helper_command("record", &opts.helper_args());
        assert_eq!(args(&record), ["record", "runs/rec", "--max-mb", "64"]);
        opts.actors = crate::record::RecordActors::All;
        let all = l.helper_command("record", &opts.helper_args());
        assert_eq!(
            args(&all),
            ["record", "runs/rec", "--max-mb", "64", "--actors", "all"]
        );
        assert_eq!(env(&record, CONFIG_ENV), Some(Some("[source]\n".into())));
        assert_eq!(env(&record, EPOCH_ENV), Some(None));
    }

    #[test]
    fn a_death_schedules_the_restart_after_the_backoff() {
        let child = Command::new("true").spawn().unwrap();
        let mut p = StageProcess::running(Stage::Crop, child, Backoff::new(100 * MS, 400 * MS));
        if let Some(mut c) = p.child.take() {
            c.wait().unwrap();
        }
        let now = p.started + 5 * MS;
        assert_eq!(p.died(now), 100 * MS);
        assert_eq!(p.restarts, 1);
        assert!(!p.restart_due(now + 99 * MS));
        assert!(p.restart_due(now + 100 * MS));
    }
}
