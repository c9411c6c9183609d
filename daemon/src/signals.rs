//! SIGINT / SIGTERM in hde's processes: blocked from `fork` until a process
//! has its iceoryx2 node and ports (so a stop during start-up cannot leave
//! them half made), then taken by iceoryx2's handler and seen by WaitSets.

use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetRunError, WaitSetRunResult};

use crate::ipc::Svc;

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
pub fn accept_termination(ws: &WaitSet<Svc>) {
    let _ =
        ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, Duration::ZERO);
    let _ = nix::sys::signal::pthread_sigmask(
        nix::sys::signal::SigmaskHow::SIG_UNBLOCK,
        Some(&termination_signals()),
        None,
    );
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

/// Whether a wait that ended with `r` was ended by SIGINT/SIGTERM (not by a
/// stop and continue).
pub fn stop_requested(ws: &WaitSet<Svc>, r: WaitSetRunResult) -> bool {
    match r {
        WaitSetRunResult::TerminationRequest => true,
        WaitSetRunResult::Interrupt => termination_requested(ws),
        _ => false,
    }
}

/// One wait of a helper process (annotate, record) of up to `timeout` on
/// `ws`, processing nothing (the caller drains its inputs after it);
/// `Ok(false)` once SIGINT/SIGTERM arrived.
pub fn wait_unless_stopped(ws: &WaitSet<Svc>, timeout: Duration) -> Result<bool, WaitSetRunError> {
    match ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)? {
        WaitSetRunResult::TerminationRequest => Ok(false),
        WaitSetRunResult::Interrupt => Ok(!termination_requested(ws)),
        _ => Ok(true),
    }
}
