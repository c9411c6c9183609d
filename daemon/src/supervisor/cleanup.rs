//! Cleaning an instance's iceoryx2 resources: what dead nodes left behind,
//! and which services of a prefix still exist after a shutdown.

use hde_config::Config;
use hde_shm_types::ServiceNames;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use super::SupervisorError;
use crate::ipc::{self, Svc};

/// Removes the iceoryx2 resources of dead nodes in the instance's iceoryx2
/// domain; returns how many were cleaned. Every dead node is cleaned, not
/// only this instance's: a node whose process died (possibly while itself
/// cleaning, which leaves it without details) is the survivors' to remove.
/// Fails if a live supervisor owns the prefix (when `check_supervisor`).
pub fn clean_dead_nodes(cfg: &Config, check_supervisor: bool) -> Result<usize, SupervisorError> {
    let iox = ipc::iceoryx2_config(&cfg.instance.iceoryx2_prefix)?;
    let names = ServiceNames::new(&cfg.instance.prefix)?;
    // First look, touch nothing: a live supervisor owns the domain's
    // clean-up (a node still being created can look dead from outside).
    if check_supervisor {
        if let Some(pid) = live_supervisor(&iox, &names.node("supervisor")) {
            return Err(SupervisorError::AlreadyRunning {
                pid,
                prefix: cfg.instance.prefix.clone(),
            });
        }
    }
    let mut cleaned = 0;
    let _ = Node::<Svc>::list(&iox, |state| {
        if let NodeState::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                cleaned += 1;
            }
        }
        CallbackProgression::Continue
    });
    Ok(cleaned)
}

/// The pid of another live process whose node is named `supervisor_name`.
fn live_supervisor(iox: &iceoryx2::config::Config, supervisor_name: &str) -> Option<i32> {
    let me = std::process::id() as i32;
    let mut alive = None;
    let _ = Node::<Svc>::list(iox, |state| {
        if let NodeState::Alive(view) = &state {
            if let Some(d) = view.details() {
                let pid = d.process_id().value();
                if d.name().as_str() == supervisor_name && pid != me {
                    alive = Some(pid);
                    return CallbackProgression::Stop;
                }
            }
        }
        CallbackProgression::Continue
    });
    alive
}

/// Names of the services of this instance that still exist.
pub fn remaining_services(cfg: &Config) -> Vec<String> {
    let Ok(iox) = ipc::iceoryx2_config(&cfg.instance.iceoryx2_prefix) else {
        return Vec::new();
    };
    let Ok(names) = ServiceNames::new(&cfg.instance.prefix) else {
        return Vec::new();
    };
    let mut left = Vec::new();
    let _ = <Svc as iceoryx2::service::Service>::list(&iox, |s| {
        let n = s.static_details.name().to_string();
        if names.owns(&n) {
            left.push(n);
        }
        CallbackProgression::Continue
    });
    left
}
