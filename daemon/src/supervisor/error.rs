//! Why `hde run` could not run, and which of those a restart would not
//! mend.

use hde_shm_types::NameError;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};

use crate::ipc;

/// The supervisor could not run.
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    /// Ports or node (the cause follows in the error chain).
    #[error("supervisor")]
    Ipc(#[from] ipc::IpcError),
    /// The instance prefix does not make valid service names.
    #[error("instance.prefix")]
    Prefix(#[from] NameError),
    /// `/dev/shm` (or iceoryx2's root path) cannot hold the pipeline.
    #[error(transparent)]
    ShmTooSmall(#[from] crate::shm_budget::TooSmall),
    /// Another supervisor owns the prefix.
    #[error("another `hde run` (pid {pid}) is already running with prefix {prefix:?}; stop it or use another --prefix")]
    AlreadyRunning {
        /// Its pid.
        pid: i32,
        /// The prefix.
        prefix: String,
    },
    /// A child process could not be started.
    #[error("cannot start `{what}`")]
    Spawn {
        /// The command (`hde stage crop`, `hde annotate`).
        what: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A stage died or did not report running during start-up.
    #[error("`hde stage {stage}` failed during start-up ({reason}); see its log above")]
    Startup {
        /// The stage.
        stage: &'static str,
        /// Exit status or timeout.
        reason: String,
        /// Set when a restart would not mend it.
        fatal: Option<crate::launch::Fatal>,
    },
    /// The supervisor's WaitSet could not be created.
    #[error("supervisor: cannot create its WaitSet")]
    WaitSetCreate(#[source] WaitSetCreateError),
    /// A listener or the tick could not be attached to the WaitSet.
    #[error("supervisor: cannot attach {what} to its WaitSet")]
    WaitSetAttach {
        /// The `stats`, `actor_pose` or `ground_truth` listener, or the tick.
        what: &'static str,
        /// iceoryx2's error.
        #[source]
        source: WaitSetAttachmentError,
    },
    /// Waiting on the WaitSet failed.
    #[error("supervisor: waiting on its WaitSet failed")]
    WaitSetRun(#[source] WaitSetRunError),
}

impl SupervisorError {
    /// Set when a restart would not mend this (`hde run` then exits with
    /// its [`Fatal::exit_code`](crate::launch::Fatal::exit_code)).
    pub fn fatal(&self) -> Option<crate::launch::Fatal> {
        match self {
            SupervisorError::ShmTooSmall(_) => Some(crate::launch::Fatal::ShmTooSmall),
            SupervisorError::Startup { fatal, .. } => *fatal,
            _ => None,
        }
    }
}
