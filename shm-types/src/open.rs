//! Opening hde services with the agreed queue sizes and a layout check.
//!
//! Every process that opens a service (stages, clients, tools) must request
//! the same [`ServiceSpec`], or iceoryx2 refuses the second opener. The specs
//! live here, next to the payloads, so there is one source of truth.
//!
//! ```no_run
//! use hde_shm_types::{open, ActorPose, ServiceNames};
//! use iceoryx2::prelude::*;
//!
//! let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
//! let names = ServiceNames::new("hde").unwrap();
//! let service = open::pubsub::<ActorPose>(&node, &names.actor_pose(), &open::ACTOR_POSE).unwrap();
//! let subscriber = service.subscriber_builder().create().unwrap();
//! # let _ = subscriber;
//! ```

use core::fmt::Debug;

use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::LAYOUT_VERSION;

/// Attribute key under which every hde service stores its layout version.
pub const LAYOUT_ATTRIBUTE: &str = "hde.layout_version";

/// Queue sizes of one service. Shared memory per publisher is about
/// `(max_subscribers × (buffer + borrowed) + history + max_loaned) × sample`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceSpec {
    /// Publishers at once (the live one plus room for a restarting one).
    pub max_publishers: usize,
    /// Subscribers at once.
    pub max_subscribers: usize,
    /// Samples a late subscriber receives on connect.
    pub history: usize,
    /// Samples queued per subscriber before the oldest is overwritten.
    pub buffer: usize,
    /// Samples one subscriber may hold at once.
    pub borrowed: usize,
    /// Samples one publisher may have loaned at once.
    pub max_loaned: usize,
}

impl ServiceSpec {
    /// Notifiers of the companion event service: one per publisher and
    /// subscriber (a subscriber that sends nothing still may).
    pub const fn event_notifiers(&self) -> usize {
        self.max_publishers + self.max_subscribers
    }

    /// Listeners of the companion event service: one per subscriber, and
    /// one for a monitor.
    pub const fn event_listeners(&self) -> usize {
        self.max_subscribers + 1
    }
}

/// `frames`: large samples; crop holds up to 3 while it waits for boxes.
/// Queue + held = 7 frames: a consumer stalled for 115 ms at 60 fps (a
/// scheduling hiccup of a loaded companion computer) loses nothing.
pub const FRAMES: ServiceSpec = ServiceSpec {
    max_publishers: 2,
    max_subscribers: 4,
    history: 0,
    buffer: 4,
    borrowed: 3,
    max_loaned: 2,
};
/// `detections`.
pub const DETECTIONS: ServiceSpec = ServiceSpec {
    max_publishers: 2,
    max_subscribers: 4,
    history: 0,
    buffer: 8,
    borrowed: 2,
    max_loaned: 2,
};
/// `camera_pose`: the last pose is kept for late joiners (static cameras).
pub const CAMERA_POSE: ServiceSpec = ServiceSpec {
    max_publishers: 2,
    max_subscribers: 4,
    history: 1,
    buffer: 32,
    borrowed: 2,
    max_loaned: 2,
};
/// `crops`: 8 queued (130 ms at 60 fps) so a stalled inference catches up
/// instead of losing crops; 442 KB each.
pub const CROPS: ServiceSpec = ServiceSpec {
    max_publishers: 2,
    max_subscribers: 3,
    history: 0,
    buffer: 8,
    borrowed: 2,
    max_loaned: 2,
};
/// `headings`.
pub const HEADINGS: ServiceSpec = ServiceSpec {
    max_publishers: 2,
    max_subscribers: 4,
    history: 0,
    buffer: 8,
    borrowed: 2,
    max_loaned: 2,
};
/// `actor_pose`: many planner clients; the newest pose is kept as history.
pub const ACTOR_POSE: ServiceSpec = ServiceSpec {
    max_publishers: 2,
    max_subscribers: 16,
    history: 1,
    buffer: 16,
    borrowed: 2,
    max_loaned: 2,
};
/// `stats`: one publisher per stage process.
pub const STATS: ServiceSpec = ServiceSpec {
    max_publishers: 16,
    max_subscribers: 8,
    history: 0,
    buffer: 64,
    borrowed: 2,
    max_loaned: 2,
};
/// `ground_truth`.
pub const GROUND_TRUTH: ServiceSpec = ServiceSpec {
    max_publishers: 2,
    max_subscribers: 4,
    history: 0,
    buffer: 64,
    borrowed: 2,
    max_loaned: 2,
};

/// iceoryx2 configuration of an instance: the global default with the
/// file prefix `iceoryx2_prefix` (empty keeps iceoryx2's default, `iox2_`).
/// A private prefix isolates an instance's files in `/dev/shm` and
/// `/tmp/iceoryx2` (tests use one each); every process and client of the
/// instance must use the same.
pub fn iceoryx2_config(iceoryx2_prefix: &str) -> Result<iceoryx2::config::Config, OpenError> {
    let mut cfg = iceoryx2::config::Config::global_config().clone();
    if !iceoryx2_prefix.is_empty() {
        cfg.global.prefix =
            FileName::new(iceoryx2_prefix.as_bytes()).map_err(|_| OpenError::BadName {
                service: iceoryx2_prefix.to_owned(),
            })?;
    }
    Ok(cfg)
}

/// A service could not be opened.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OpenError {
    /// The name is not a valid iceoryx2 service name.
    #[error("{service:?} is not a valid service name")]
    BadName {
        /// The name.
        service: String,
    },
    /// The service was created by a peer with another payload layout.
    #[error(
        "service {service:?} was created by a peer with payload layout version {theirs}, \
         this build uses version {ours}; stop every hde process and client of this instance \
         and start them from the same release"
    )]
    LayoutMismatch {
        /// The service.
        service: String,
        /// [`LAYOUT_VERSION`] of this build.
        ours: u32,
        /// What the other peer stored, or "unknown".
        theirs: String,
    },
    /// Same layout version but another payload type: another program uses
    /// this service name.
    #[error(
        "service {service:?} carries another payload type than hde's; another program uses this \
         name: choose another instance prefix"
    )]
    TypeMismatch {
        /// The service.
        service: String,
    },
    /// Someone else created the service with settings hde cannot use
    /// (e.g. iceoryx2's `open_or_create` with default queue sizes).
    #[error(
        "{pattern} service {service:?} exists with settings hde cannot use: {differences}; \
         {holders}. Another program created it before hde: stop it, and let it open the \
         service instead of creating it (docs/consumers.md: open, never create)"
    )]
    Incompatible {
        /// The service.
        service: String,
        /// "publish-subscribe" or "event".
        pattern: &'static str,
        /// Each setting that differs, with what hde needs.
        differences: String,
        /// The processes that hold the service (`diagnose::holders`).
        holders: String,
    },
    /// iceoryx2 refused for another reason.
    #[error("cannot open {pattern} service {service:?}: {reason}")]
    Iceoryx {
        /// The service.
        service: String,
        /// "publish-subscribe" or "event".
        pattern: &'static str,
        /// iceoryx2's error.
        reason: String,
    },
}

fn service_name(name: &str) -> Result<ServiceName, OpenError> {
    ServiceName::new(name).map_err(|_| OpenError::BadName {
        service: name.to_owned(),
    })
}

fn layout_verifier(name: &str) -> Result<AttributeVerifier, OpenError> {
    let bad = |_| OpenError::BadName {
        service: name.to_owned(),
    };
    let key = AttributeKey::new(LAYOUT_ATTRIBUTE.as_bytes()).map_err(bad)?;
    let value = AttributeValue::new(LAYOUT_VERSION.to_string().as_bytes()).map_err(bad)?;
    AttributeVerifier::new()
        .require(&key, &value)
        .map_err(|e| OpenError::Iceoryx {
            service: name.to_owned(),
            pattern: "publish-subscribe",
            reason: format!("{e:?}"),
        })
}

use iceoryx2::service::attribute::{AttributeKey, AttributeValue};

/// The layout version stored by whoever created `name`, if readable.
fn stored_layout<S: iceoryx2::service::Service>(
    node: &Node<S>,
    name: &ServiceName,
    pattern: MessagingPattern,
) -> String {
    let Ok(key) = AttributeKey::new(LAYOUT_ATTRIBUTE.as_bytes()) else {
        return "unknown".into();
    };
    match S::details(name, node.config(), pattern) {
        Ok(Some(details)) => details
            .static_details
            .attributes()
            .key_value(&key, 0)
            .map(|v| v.to_string())
            .unwrap_or_else(|| NOT_HDE.into()),
        _ => "unknown".into(),
    }
}

/// What [`stored_layout`] says of a service without hde's attribute.
const NOT_HDE: &str = "none (not an hde service)";

/// [`OpenError::Incompatible`] for a service that lacks the layout attribute:
/// another program created it under hde's name.
fn not_hde<S: iceoryx2::service::Service>(
    node: &Node<S>,
    name: &str,
    sn: &ServiceName,
    pattern: MessagingPattern,
) -> OpenError {
    let holders = match S::details(sn, node.config(), pattern) {
        Ok(Some(d)) => crate::diagnose::holders(&d),
        _ => "its holders are unknown".into(),
    };
    OpenError::Incompatible {
        service: name.to_owned(),
        pattern: if pattern == MessagingPattern::Event {
            "event"
        } else {
            "publish-subscribe"
        },
        differences: format!("no attribute {LAYOUT_ATTRIBUTE}={LAYOUT_VERSION}"),
        holders,
    }
}

/// [`OpenError::Incompatible`] for the existing service `sn`, when its
/// settings can be read and some differ from `spec`.
fn incompatible<S: iceoryx2::service::Service>(
    node: &Node<S>,
    name: &str,
    sn: &ServiceName,
    pattern: MessagingPattern,
    spec: &ServiceSpec,
) -> Option<OpenError> {
    let details = S::details(sn, node.config(), pattern).ok()??;
    let (differences, pattern) = match pattern {
        MessagingPattern::Event => (
            crate::diagnose::event_differences(details.static_details.event(), spec),
            "event",
        ),
        _ => (
            crate::diagnose::pubsub_differences(details.static_details.publish_subscribe(), spec),
            "publish-subscribe",
        ),
    };
    (!differences.is_empty()).then(|| OpenError::Incompatible {
        service: name.to_owned(),
        pattern,
        differences: differences.join(", "),
        holders: crate::diagnose::holders(&details),
    })
}

fn map_pubsub<S: iceoryx2::service::Service, T>(
    node: &Node<S>,
    name: &str,
    sn: &ServiceName,
    spec: &ServiceSpec,
    result: Result<T, PublishSubscribeOpenOrCreateError>,
) -> Result<T, OpenError> {
    use PublishSubscribeOpenError as E;
    match result {
        Ok(f) => Ok(f),
        Err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            e @ (E::DoesNotSupportRequestedMinBufferSize
            | E::DoesNotSupportRequestedMinHistorySize
            | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | E::DoesNotSupportRequestedAmountOfPublishers
            | E::DoesNotSupportRequestedAmountOfSubscribers
            | E::IncompatibleOverflowBehavior),
        )) => Err(
            incompatible(node, name, sn, MessagingPattern::PublishSubscribe, spec).unwrap_or(
                OpenError::Iceoryx {
                    service: name.to_owned(),
                    pattern: "publish-subscribe",
                    reason: format!("{e:?}"),
                },
            ),
        ),
        Err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            e @ (PublishSubscribeOpenError::IncompatibleAttributes
            | PublishSubscribeOpenError::IncompatibleTypes),
        )) => {
            let theirs = stored_layout(node, sn, MessagingPattern::PublishSubscribe);
            if theirs == NOT_HDE {
                return Err(not_hde(node, name, sn, MessagingPattern::PublishSubscribe));
            }
            if e == PublishSubscribeOpenError::IncompatibleTypes
                && theirs == LAYOUT_VERSION.to_string()
            {
                Err(OpenError::TypeMismatch {
                    service: name.to_owned(),
                })
            } else {
                Err(OpenError::LayoutMismatch {
                    service: name.to_owned(),
                    ours: LAYOUT_VERSION,
                    theirs,
                })
            }
        }
        Err(e) => Err(OpenError::Iceoryx {
            service: name.to_owned(),
            pattern: "publish-subscribe",
            reason: format!("{e:?}"),
        }),
    }
}

macro_rules! configure {
    ($builder:expr, $spec:expr) => {
        $builder
            .max_publishers($spec.max_publishers)
            .max_subscribers($spec.max_subscribers)
            .history_size($spec.history)
            .subscriber_max_buffer_size($spec.buffer)
            .subscriber_max_borrowed_samples($spec.borrowed)
            .enable_safe_overflow(true)
    };
}

/// Opens (or creates) the publish-subscribe service `name` for the
/// fixed-size payload `P` with user header `H`, checking the layout version.
pub fn pubsub_with_header<S, P, H>(
    node: &Node<S>,
    name: &str,
    spec: &ServiceSpec,
) -> Result<publish_subscribe::PortFactory<S, P, H>, OpenError>
where
    S: iceoryx2::service::Service,
    P: Debug + ZeroCopySend + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    let sn = service_name(name)?;
    let verifier = layout_verifier(name)?;
    let builder = node
        .service_builder(&sn)
        .publish_subscribe::<P>()
        .user_header::<H>();
    let result = configure!(builder, spec).open_or_create_with_attributes(&verifier);
    map_pubsub(node, name, &sn, spec, result)
}

/// Opens (or creates) the publish-subscribe service `name` whose payload is
/// a slice of `E` (frames: `[u8]`, crops: `[f32]`) with user header `H`,
/// checking the layout version.
pub fn pubsub_slice<S, E, H>(
    node: &Node<S>,
    name: &str,
    spec: &ServiceSpec,
) -> Result<publish_subscribe::PortFactory<S, [E], H>, OpenError>
where
    S: iceoryx2::service::Service,
    E: Debug + ZeroCopySend + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    let sn = service_name(name)?;
    let verifier = layout_verifier(name)?;
    let builder = node
        .service_builder(&sn)
        .publish_subscribe::<[E]>()
        .user_header::<H>();
    let result = configure!(builder, spec).open_or_create_with_attributes(&verifier);
    map_pubsub(node, name, &sn, spec, result)
}

/// Opens (or creates) the publish-subscribe service `name` for a fixed-size
/// payload `P` without user header.
pub fn pubsub<P>(
    node: &Node<ipc::Service>,
    name: &str,
    spec: &ServiceSpec,
) -> Result<publish_subscribe::PortFactory<ipc::Service, P, ()>, OpenError>
where
    P: Debug + ZeroCopySend + 'static,
{
    pubsub_with_header::<ipc::Service, P, ()>(node, name, spec)
}

/// Sleeps on `listener` up to `timeout` for notifications; returns how
/// many arrived (their event ids are not needed here: the data service
/// holds the samples). A sleep that a signal cut short
/// (EINTR: a handler without `SA_RESTART`, or a stop and continue of the
/// process, which on Linux interrupts a timed wait even without a handler)
/// is no error: it returns 0, and the caller looks for samples as after a
/// timeout.
pub fn wait_for_events<S: iceoryx2::service::Service>(
    listener: &iceoryx2::port::listener::Listener<S>,
    timeout: core::time::Duration,
) -> Result<u64, iceoryx2::port::listener::ListenerWaitError> {
    match listener.timed_wait(|_| {}, timeout) {
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(0),
        other => other,
    }
}

/// Opens (or creates) the companion event service of the data service
/// `name` (same name, event pattern); its listeners wake a `WaitSet` when a
/// sample was sent.
pub fn event<S: iceoryx2::service::Service>(
    node: &Node<S>,
    name: &str,
    spec: &ServiceSpec,
) -> Result<event::PortFactory<S>, OpenError> {
    let sn = service_name(name)?;
    let verifier = layout_verifier(name)?;
    node.service_builder(&sn)
        .event()
        .max_notifiers(spec.event_notifiers())
        .max_listeners(spec.event_listeners())
        .open_or_create_with_attributes(&verifier)
        .map_err(|e| match e {
            EventOpenOrCreateError::EventOpenError(EventOpenError::IncompatibleAttributes) => {
                OpenError::LayoutMismatch {
                    service: name.to_owned(),
                    ours: LAYOUT_VERSION,
                    theirs: stored_layout(node, &sn, MessagingPattern::Event),
                }
            }
            e @ EventOpenOrCreateError::EventOpenError(
                EventOpenError::DoesNotSupportRequestedAmountOfNotifiers
                | EventOpenError::DoesNotSupportRequestedAmountOfListeners,
            ) => incompatible(node, name, &sn, MessagingPattern::Event, spec).unwrap_or(
                OpenError::Iceoryx {
                    service: name.to_owned(),
                    pattern: "event",
                    reason: format!("{e:?}"),
                },
            ),
            e => OpenError::Iceoryx {
                service: name.to_owned(),
                pattern: "event",
                reason: format!("{e:?}"),
            },
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ActorPose;

    /// A private iceoryx2 domain for one test; removes its node counter.
    struct Domain(String);
    impl Domain {
        fn new(tag: &str) -> Domain {
            Domain(format!("hdeshm{}{tag}_", std::process::id()))
        }
        fn node(&self) -> Node<ipc::Service> {
            NodeBuilder::new()
                .config(&iceoryx2_config(&self.0).unwrap())
                .create::<ipc::Service>()
                .unwrap()
        }
    }
    impl Drop for Domain {
        fn drop(&mut self) {
            for e in std::fs::read_dir("/dev/shm")
                .into_iter()
                .flatten()
                .flatten()
            {
                let n = e.file_name().to_string_lossy().into_owned();
                if n.starts_with(&self.0) && n.ends_with(".global_mgmt") {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }

    #[test]
    fn a_peer_with_another_layout_version_is_refused_with_both_versions() {
        let d = Domain::new("layout");
        let node = d.node();
        let name = "lt/actor_pose";
        // A "peer" built with layout version 999 created the service.
        let other = node
            .service_builder(&ServiceName::new(name).unwrap())
            .publish_subscribe::<ActorPose>()
            .create_with_attributes(
                &AttributeSpecifier::new()
                    .define(
                        &AttributeKey::new(LAYOUT_ATTRIBUTE.as_bytes()).unwrap(),
                        &AttributeValue::new(b"999").unwrap(),
                    )
                    .unwrap(),
            )
            .unwrap();
        let err = pubsub::<ActorPose>(&node, name, &ACTOR_POSE).unwrap_err();
        assert_eq!(
            err,
            OpenError::LayoutMismatch {
                service: name.into(),
                ours: LAYOUT_VERSION,
                theirs: "999".into()
            }
        );
        let text = err.to_string();
        assert!(
            text.contains("version 999") && text.contains(&format!("version {LAYOUT_VERSION}")),
            "{text}"
        );
        drop(other);
    }

    #[test]
    fn another_payload_type_under_our_name_is_refused() {
        let d = Domain::new("types");
        let node = d.node();
        let name = "ty/actor_pose";
        let other = pubsub::<u64>(&node, name, &ACTOR_POSE).unwrap();
        let err = pubsub::<ActorPose>(&node, name, &ACTOR_POSE).unwrap_err();
        assert_eq!(
            err,
            OpenError::TypeMismatch {
                service: name.into()
            }
        );
        drop(other);
    }

    #[test]
    fn a_service_created_with_default_sizes_is_refused_naming_what_differs_and_who_holds_it() {
        let d = Domain::new("sizes");
        let node = d.node();
        let name = "sz/actor_pose";
        let attrs = AttributeSpecifier::new()
            .define(
                &AttributeKey::new(LAYOUT_ATTRIBUTE.as_bytes()).unwrap(),
                &AttributeValue::new(LAYOUT_VERSION.to_string().as_bytes()).unwrap(),
            )
            .unwrap();
        // What a client using iceoryx2's defaults creates.
        let other = node
            .service_builder(&ServiceName::new(name).unwrap())
            .publish_subscribe::<ActorPose>()
            .create_with_attributes(&attrs)
            .unwrap();
        let err = pubsub::<ActorPose>(&node, name, &ACTOR_POSE).unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, OpenError::Incompatible { .. }), "{err:?}");
        assert!(
            text.contains("max_subscribers") && text.contains("where hde needs 16"),
            "{text}"
        );
        assert!(
            text.contains(&format!("pid {}", std::process::id())),
            "{text}"
        );
        assert!(!text.contains('\n'));
        drop(other);
    }

    #[test]
    fn matching_peers_share_a_service() {
        let d = Domain::new("ok");
        let node = d.node();
        let a = pubsub::<ActorPose>(&node, "ok/actor_pose", &ACTOR_POSE).unwrap();
        let b = pubsub::<ActorPose>(&node, "ok/actor_pose", &ACTOR_POSE).unwrap();
        let publisher = a.publisher_builder().create().unwrap();
        let subscriber = b.subscriber_builder().create().unwrap();
        let pose = ActorPose {
            x: 1.5,
            ..Default::default()
        };
        publisher.send_copy(pose).unwrap();
        assert_eq!(
            subscriber.receive().unwrap().map(|s| s.payload().x),
            Some(1.5)
        );
        let e = event(&node, "ok/actor_pose", &ACTOR_POSE).unwrap();
        drop(e);
    }
}
