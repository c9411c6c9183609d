//! Why a service cannot be shared, in one line: what differs between the
//! service someone else created and what hde needs, which processes hold
//! it, and in which other iceoryx2 domains (file prefixes) a service of
//! the same name lives (a client with the wrong `iceoryx2_prefix`).

use iceoryx2::config::Config;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::*;
use iceoryx2::service::{Service, ServiceDetails};

use crate::open::ServiceSpec;

/// "`key` N where hde needs M" for every setting of the existing
/// publish-subscribe service that is smaller than (or other than) `spec`.
pub(crate) fn pubsub_differences(
    c: &iceoryx2::service::static_config::publish_subscribe::StaticConfig,
    spec: &ServiceSpec,
) -> Vec<String> {
    let mut d = Vec::new();
    let mut at_least = |key: &str, theirs: usize, ours: usize| {
        if theirs < ours {
            d.push(format!("{key} {theirs} where hde needs {ours}"));
        }
    };
    at_least("max_publishers", c.max_publishers(), spec.max_publishers);
    at_least("max_subscribers", c.max_subscribers(), spec.max_subscribers);
    at_least("history_size", c.history_size(), spec.history);
    at_least(
        "subscriber_max_buffer_size",
        c.subscriber_max_buffer_size(),
        spec.buffer,
    );
    at_least(
        "subscriber_max_borrowed_samples",
        c.subscriber_max_borrowed_samples(),
        spec.borrowed,
    );
    if !c.has_safe_overflow() {
        d.push("safe_overflow off where hde needs it on".into());
    }
    d
}

/// The same for the companion event service.
pub(crate) fn event_differences(
    c: &iceoryx2::service::static_config::event::StaticConfig,
    spec: &ServiceSpec,
) -> Vec<String> {
    let mut d = Vec::new();
    if c.max_notifiers() < spec.event_notifiers() {
        d.push(format!(
            "max_notifiers {} where hde needs {}",
            c.max_notifiers(),
            spec.event_notifiers()
        ));
    }
    if c.max_listeners() < spec.event_listeners() {
        d.push(format!(
            "max_listeners {} where hde needs {}",
            c.max_listeners(),
            spec.event_listeners()
        ));
    }
    d
}

/// The processes registered at a service: "pid 42 (python3, node \"x\")",
/// and how many registered processes are dead.
pub fn holders<S: Service>(details: &ServiceDetails<S>) -> String {
    let mut alive = Vec::new();
    let mut dead = 0;
    for n in details.dynamic_details.iter().flat_map(|d| d.nodes.iter()) {
        match n {
            NodeState::Alive(v) => alive.push(match v.details() {
                Some(d) => {
                    let pid = d.process_id().value();
                    let comm = std::fs::read_to_string(format!("/proc/{pid}/comm"))
                        .map(|c| c.trim().to_owned())
                        .unwrap_or_else(|_| "?".into());
                    format!("pid {pid} ({comm}, node {:?})", d.name().to_string())
                }
                None => format!("node {}", v.id().value()),
            }),
            NodeState::Dead(_) => dead += 1,
            _ => {}
        }
    }
    match (alive.is_empty(), dead) {
        (true, 0) => "no process holds it".into(),
        (true, n) => format!(
            "only {n} dead process(es) hold it (stale: `hde run` cleans dead nodes at start)"
        ),
        (false, 0) => format!("held by {}", alive.join(", ")),
        (false, n) => format!("held by {} and {n} dead process(es)", alive.join(", ")),
    }
}

/// Whether a live node publishes on the publish-subscribe service `name`
/// of the domain `cfg`, and its holders.
fn published_in(cfg: &Config, name: &ServiceName) -> Option<String> {
    let details = ipc::Service::details(name, cfg, MessagingPattern::PublishSubscribe).ok()??;
    let alive = details
        .dynamic_details
        .iter()
        .flat_map(|d| d.nodes.iter())
        .any(|n| matches!(n, NodeState::Alive(_)));
    alive.then(|| holders(&details))
}

/// Other iceoryx2 domains (file prefixes) on this machine in which a live
/// process holds the publish-subscribe service `name`: `(prefix, holders)`.
/// Domains are found by the service files in iceoryx2's service folder
/// (`<prefix><40 hex digits>.service`).
pub fn other_domains_with(cfg: &Config, name: &str) -> Vec<(String, String)> {
    let Ok(sn) = ServiceName::new(name) else {
        return Vec::new();
    };
    let ours = cfg.global.prefix.to_string();
    let suffix = cfg.global.service.static_config_storage_suffix.to_string();
    let dir = cfg.global.service_dir().to_string();
    let mut prefixes: Vec<String> = std::fs::read_dir(&dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let f = e.file_name().into_string().ok()?;
            let stem = f.strip_suffix(&suffix)?;
            let cut = stem.len().checked_sub(40)?;
            let (prefix, hash) = stem.split_at(cut);
            hash.bytes()
                .all(|b| b.is_ascii_hexdigit())
                .then(|| prefix.to_owned())
        })
        .filter(|p| *p != ours)
        .collect();
    prefixes.sort();
    prefixes.dedup();
    prefixes
        .into_iter()
        .filter_map(|p| {
            let mut other = cfg.clone();
            other.global.prefix = FileName::new(p.as_bytes()).ok()?;
            published_in(&other, &sn).map(|h| (p, h))
        })
        .collect()
}
