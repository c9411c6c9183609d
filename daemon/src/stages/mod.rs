//! The stage processes. Each `run` function is the whole life of one
//! `hde stage <name>` process: open its ports, report `Running` on `stats`,
//! wait on a `WaitSet` for input (no polling), process, publish, and return
//! on SIGINT/SIGTERM or when the source has finished.

pub mod capture;
pub mod crop;
pub mod detect;
pub mod infer;
pub mod raycast;

use std::time::Duration;

use hde_shm_types::{NameError, ServiceNames};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use crate::config::Config;
use crate::ipc::{IpcError, StatsReporter, Svc};
use hde_shm_types::StageState;

/// Exit status of `hde stage capture` whose source failed for good (a
/// missing file, a bad pipeline string, a recording that is corrupt): the
/// supervisor ends the run with an error instead of restarting it.
pub const SOURCE_FAILED_EXIT: u8 = 3;

/// How often each stage publishes its stats.
pub const STATS_PERIOD: Duration = Duration::from_secs(1);

/// Why a stage stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageExit {
    /// SIGINT or SIGTERM.
    Signalled,
    /// The source reached its end (frame limit or end of stream).
    SourceFinished,
}

/// A stage could not run.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// Ports or node.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The instance prefix.
    #[error(transparent)]
    Name(#[from] NameError),
    /// The model.
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    /// ONNX Runtime or the model file could not be found.
    #[error(transparent)]
    NotFound(#[from] crate::paths::NotFound),
    /// The synthetic scene.
    #[error(transparent)]
    Scene(#[from] hde_scene::SceneError),
    /// The `--source` string.
    #[error(transparent)]
    Source(#[from] crate::source::SourceError),
    /// The capture source cannot be opened or failed; `permanent` when a
    /// restart cannot help (see [`SOURCE_FAILED_EXIT`]).
    #[error("{error}")]
    SourceFailed {
        /// What went wrong.
        error: crate::source::OpenError,
        /// A missing file, a bad pipeline, a recording that broke.
        permanent: bool,
    },
    /// The WaitSet failed.
    #[error("waitset: {0}")]
    WaitSet(String),
    /// Sending or loaning a sample failed.
    #[error("cannot publish on {service}: {reason}")]
    Publish {
        /// The service.
        service: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// Receiving failed.
    #[error("cannot receive from {service}: {reason}")]
    Receive {
        /// The service.
        service: String,
        /// iceoryx2's error.
        reason: String,
    },
}

/// The services and node of one stage process.
pub(crate) struct StageCtx {
    pub node: Node<Svc>,
    pub names: ServiceNames,
}

impl StageCtx {
    pub(crate) fn new(cfg: &Config, role: &str) -> Result<StageCtx, StageError> {
        Ok(StageCtx {
            node: crate::ipc::node(cfg, role)?,
            names: ServiceNames::new(&cfg.instance.prefix)?,
        })
    }
}

pub(crate) fn waitset() -> Result<WaitSet<Svc>, StageError> {
    WaitSetBuilder::new()
        .create::<Svc>()
        .map_err(|e| StageError::WaitSet(format!("{e:?}")))
}

pub(crate) fn ws_err(e: impl core::fmt::Debug) -> StageError {
    StageError::WaitSet(format!("{e:?}"))
}

pub(crate) fn publish_err(service: &str, e: impl core::fmt::Debug) -> StageError {
    StageError::Publish {
        service: service.to_owned(),
        reason: format!("{e:?}"),
    }
}

pub(crate) fn receive_err(service: &str, e: impl core::fmt::Debug) -> StageError {
    StageError::Receive {
        service: service.to_owned(),
        reason: format!("{e:?}"),
    }
}

/// Tracks `seq` of an input whose publisher sends every sequence number,
/// counting gaps as drops.
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct SeqTracker {
    last: Option<u64>,
}

impl SeqTracker {
    /// Returns how many samples were lost before `seq` (0 for the first, and
    /// for a restart of the publisher where seq goes back).
    pub(crate) fn observe(&mut self, seq: u64) -> u64 {
        let lost = match self.last {
            Some(l) if seq > l => seq - l - 1,
            _ => 0,
        };
        self.last = Some(seq);
        lost
    }
}

/// What a stage's wait ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Wake {
    /// At least one input has new samples.
    Input,
    /// Only the stats tick (or the timeout) fired.
    Idle,
    /// SIGINT or SIGTERM.
    Stop,
}

/// Waits until one of `inputs` is notified, publishing `stats` on every
/// `tick` meanwhile.
pub(crate) fn wait_input(
    ws: &WaitSet<Svc>,
    inputs: &[&WaitSetGuard<'_, '_, Svc>],
    tick: &WaitSetGuard<'_, '_, Svc>,
    stats: &mut StatsReporter,
) -> Result<Wake, StageError> {
    let mut input = false;
    let go = wait_once(ws, STATS_PERIOD * 2, |id| {
        input |= inputs.iter().any(|g| id.has_event_from(g));
        if id.has_event_from(tick) {
            stats.publish(StageState::Running);
        }
        CallbackProgression::Continue
    })?;
    Ok(match (go, input) {
        (false, _) => Wake::Stop,
        (true, true) => Wake::Input,
        (true, false) => Wake::Idle,
    })
}

/// SIGINT and SIGTERM (also blocked by the supervisor before `exec`).
pub fn termination_signals() -> nix::sys::signal::SigSet {
    let mut set = nix::sys::signal::SigSet::empty();
    set.add(nix::sys::signal::Signal::SIGINT);
    set.add(nix::sys::signal::Signal::SIGTERM);
    set
}

/// Blocks SIGINT and SIGTERM in this thread (and in processes it spawns).
/// A stage starts with them blocked, so a stop request during start-up
/// cannot kill it half-way through creating its node and ports; see
/// [`accept_termination`].
pub fn block_termination() {
    // Failure leaves the default disposition, which is what we had before.
    let _ = nix::sys::signal::pthread_sigmask(
        nix::sys::signal::SigmaskHow::SIG_BLOCK,
        Some(&termination_signals()),
        None,
    );
}

/// Installs iceoryx2's termination handler (by one non-blocking wait) and
/// unblocks SIGINT/SIGTERM: a request that arrived during start-up is
/// delivered now and makes the next wait return, so the stage stops cleanly.
pub(crate) fn accept_termination(ws: &WaitSet<Svc>) {
    let _ =
        ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, Duration::ZERO);
    let _ = nix::sys::signal::pthread_sigmask(
        nix::sys::signal::SigmaskHow::SIG_UNBLOCK,
        Some(&termination_signals()),
        None,
    );
}

/// Runs one wait of a stage's WaitSet; `Ok(false)` when a termination
/// signal arrived.
pub(crate) fn wait_once<F: FnMut(WaitSetAttachmentId<Svc>) -> CallbackProgression>(
    ws: &WaitSet<Svc>,
    timeout: Duration,
    f: F,
) -> Result<bool, StageError> {
    match ws
        .wait_and_process_once_with_timeout(f, timeout)
        .map_err(ws_err)?
    {
        WaitSetRunResult::TerminationRequest => Ok(false),
        WaitSetRunResult::Interrupt => Ok(!termination_requested(ws)),
        WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => Ok(true),
    }
}

/// After a WaitSet reported `Interrupt`: whether it was SIGINT/SIGTERM.
/// iceoryx2 reports every interrupted wait as `Interrupt`, also the one a
/// stop and continue (SIGSTOP, SIGCONT: a debugger, job control, a frozen
/// cgroup) causes; a real termination request is remembered by its signal
/// handler and returned by the next wait before it sleeps.
pub fn termination_requested(ws: &WaitSet<Svc>) -> bool {
    matches!(
        ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, Duration::ZERO),
        Ok(WaitSetRunResult::TerminationRequest) | Err(_)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seq_gaps_count_as_drops() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe(5), 0);
        assert_eq!(t.observe(6), 0);
        assert_eq!(t.observe(9), 2);
        assert_eq!(t.observe(3), 0); // publisher restarted
        assert_eq!(t.observe(4), 0);
    }
}
