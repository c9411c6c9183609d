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

use hde_config::Config;
use hde_shm_types::{NameError, ServiceNames, StageState};
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentId, WaitSetRunResult};

use crate::ipc::{Cause, IpcError, StatsReporter, Svc};

pub use crate::launch::{SHM_TOO_SMALL_EXIT, SOURCE_FAILED_EXIT, STATS_PERIOD};
pub(crate) use crate::signals::{accept_termination, termination_requested};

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
    Model(#[from] hde_model::heading::ModelError),
    /// ONNX Runtime or the model file could not be found.
    #[error(transparent)]
    NotFound(#[from] hde_model::paths::NotFound),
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
    /// `/dev/shm` cannot hold capture's frames (see [`SHM_TOO_SMALL_EXIT`]).
    #[error(transparent)]
    ShmTooSmall(#[from] crate::shm_budget::TooSmall),
    /// The stage's WaitSet failed (creating, attaching or waiting).
    #[error("the stage's WaitSet failed")]
    WaitSet(#[source] Cause),
    /// Sending or loaning a sample failed.
    #[error("cannot publish on {service}")]
    Publish {
        /// The service.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: Cause,
    },
    /// Receiving failed.
    #[error("cannot receive from {service}")]
    Receive {
        /// The service.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: Cause,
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
    WaitSetBuilder::new().create::<Svc>().map_err(ws_err)
}

pub(crate) fn ws_err(e: impl std::error::Error + Send + Sync + 'static) -> StageError {
    StageError::WaitSet(Box::new(e))
}

pub(crate) fn publish_err(
    service: &str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> StageError {
    StageError::Publish {
        service: service.to_owned(),
        source: Box::new(e),
    }
}

pub(crate) fn receive_err(
    service: &str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> StageError {
    StageError::Receive {
        service: service.to_owned(),
        source: Box::new(e),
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
