//! iceoryx2 plumbing shared by the stages: nodes, input and output ports
//! with their companion event services, and the stats reporter.

use core::fmt::Debug;

use hde_shm_types::open::{self, OpenError, ServiceSpec};
use hde_shm_types::{monotonic_ns, ServiceNames, Stage, StageState, StageStats};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use hde_config::Config;

/// The service type every stage uses (ports are not `Send`; each stage is
/// single-threaded).
pub type Svc = ipc::Service;

/// An error of iceoryx2 (or of naming), kept as the cause of ours.
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// A port or node could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// Opening a service failed (includes layout mismatches).
    #[error(transparent)]
    Open(#[from] OpenError),
    /// Creating a port or node failed.
    #[error("cannot create the {what} of {service:?}")]
    Port {
        /// "publisher", "subscriber", "listener", "notifier" or "node".
        what: &'static str,
        /// Service or node name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: Cause,
    },
}

/// [`IpcError::Port`] for the `what` port of `service`.
pub fn port_err(
    what: &'static str,
    service: &str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> IpcError {
    IpcError::Port {
        what,
        service: service.to_owned(),
        source: Box::new(e),
    }
}

/// iceoryx2 configuration of an instance (see [`open::iceoryx2_config`]).
pub fn iceoryx2_config(iceoryx2_prefix: &str) -> Result<iceoryx2::config::Config, IpcError> {
    Ok(open::iceoryx2_config(iceoryx2_prefix)?)
}

/// Creates the node of one process of an instance, named `<prefix>/<role>`.
///
/// Stage nodes do not clean dead nodes when they are destroyed: when the
/// supervisor dies, all stages exit at once, and concurrent cleaners can
/// leave a half-removed node behind. The supervisor cleans before every
/// (re)start and at shutdown instead.
pub fn node(cfg: &Config, role: &str) -> Result<Node<Svc>, IpcError> {
    let names = ServiceNames::new(&cfg.instance.prefix)
        .map_err(|e| port_err("node", &cfg.instance.prefix, e))?;
    let node_name = names.node(role);
    let name = NodeName::new(&node_name).map_err(|e| port_err("node", &node_name, e))?;
    let mut iox = iceoryx2_config(&cfg.instance.iceoryx2_prefix)?;
    iox.global.node.cleanup_dead_nodes_on_destruction = false;
    NodeBuilder::new()
        .name(&name)
        .config(&iox)
        .create::<Svc>()
        .map_err(|e| port_err("node", &node_name, e))
}

/// A subscriber plus the listener that wakes a `WaitSet` when its
/// publisher sent something.
pub struct Input<P: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend + 'static> {
    /// The subscriber.
    pub sub: Subscriber<Svc, P, H>,
    /// The companion listener (attach it to the `WaitSet`).
    pub listener: Listener<Svc>,
}

impl<P: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend + 'static> Input<P, H> {
    /// Consumes pending wake-up events so the `WaitSet` sleeps again.
    pub fn drain_events(&self) {
        // A failed try_wait only means no event could be read now; the next
        // wake-up or tick retries.
        let _ = self.listener.try_wait(|_| {});
    }
}

/// A publisher plus the notifier that wakes its subscribers.
pub struct Output<P: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend + 'static> {
    /// The publisher.
    pub publisher: Publisher<Svc, P, H>,
    /// The companion notifier.
    pub notifier: Notifier<Svc>,
}

impl<P: Debug + IceoryxSend + ?Sized + 'static, H: Debug + ZeroCopySend + 'static> Output<P, H> {
    /// Wakes the subscribers after a send.
    pub fn notify(&self) {
        if let Err(e) = self.notifier.notify() {
            tracing::warn!(error = ?e, "notify failed; subscribers wake on their next event");
        }
    }
}

fn listener(node: &Node<Svc>, name: &str, spec: &ServiceSpec) -> Result<Listener<Svc>, IpcError> {
    open::event(node, name, spec)?
        .listener_builder()
        .create()
        .map_err(|e| port_err("listener", name, e))
}

fn notifier(node: &Node<Svc>, name: &str, spec: &ServiceSpec) -> Result<Notifier<Svc>, IpcError> {
    open::event(node, name, spec)?
        .notifier_builder()
        .create()
        .map_err(|e| port_err("notifier", name, e))
}

/// Subscribes to a fixed-size payload `P` with user header `H`.
pub fn input<P, H>(
    node: &Node<Svc>,
    name: &str,
    spec: &ServiceSpec,
) -> Result<Input<P, H>, IpcError>
where
    P: Debug + ZeroCopySend + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    let sub = open::pubsub_with_header::<Svc, P, H>(node, name, spec)?
        .subscriber_builder()
        .create()
        .map_err(|e| port_err("subscriber", name, e))?;
    Ok(Input {
        sub,
        listener: listener(node, name, spec)?,
    })
}

/// Subscribes to a slice payload `[E]` with user header `H`.
pub fn input_slice<E, H>(
    node: &Node<Svc>,
    name: &str,
    spec: &ServiceSpec,
) -> Result<Input<[E], H>, IpcError>
where
    E: Debug + ZeroCopySend + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    let sub = open::pubsub_slice::<Svc, E, H>(node, name, spec)?
        .subscriber_builder()
        .create()
        .map_err(|e| port_err("subscriber", name, e))?;
    Ok(Input {
        sub,
        listener: listener(node, name, spec)?,
    })
}

/// Publishes a fixed-size payload `P` with user header `H`.
pub fn output<P, H>(
    node: &Node<Svc>,
    name: &str,
    spec: &ServiceSpec,
) -> Result<Output<P, H>, IpcError>
where
    P: Debug + ZeroCopySend + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    let publisher = open::pubsub_with_header::<Svc, P, H>(node, name, spec)?
        .publisher_builder()
        .max_loaned_samples(spec.max_loaned)
        .create()
        .map_err(|e| port_err("publisher", name, e))?;
    Ok(Output {
        publisher,
        notifier: notifier(node, name, spec)?,
    })
}

/// Publishes a slice payload `[E]` of up to `initial_len` elements; larger
/// loans grow the segment (power-of-two reallocation).
pub fn output_slice<E, H>(
    node: &Node<Svc>,
    name: &str,
    spec: &ServiceSpec,
    initial_len: usize,
) -> Result<Output<[E], H>, IpcError>
where
    E: Debug + ZeroCopySend + 'static,
    H: Debug + ZeroCopySend + 'static,
{
    let publisher = open::pubsub_slice::<Svc, E, H>(node, name, spec)?
        .publisher_builder()
        .max_loaned_samples(spec.max_loaned)
        .initial_max_slice_len(initial_len.max(1))
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
        .map_err(|e| port_err("publisher", name, e))?;
    Ok(Output {
        publisher,
        notifier: notifier(node, name, spec)?,
    })
}

/// Publishes a stage's [`StageStats`] about once a second and on state
/// changes.
pub struct StatsReporter {
    out: Output<StageStats, ()>,
    /// The counters; stages update them directly.
    pub stats: StageStats,
    work: crate::quantile::Window,
    latency: crate::quantile::Window,
}

impl StatsReporter {
    /// Opens the stats service for `stage`.
    pub fn new(node: &Node<Svc>, names: &ServiceNames, stage: Stage) -> Result<Self, IpcError> {
        Ok(StatsReporter {
            out: output(node, &names.stats(), &open::STATS)?,
            stats: StageStats {
                stage: stage as u32,
                pid: std::process::id(),
                restarts: crate::launch::restarts_from_env(),
                ..Default::default()
            },
            work: Default::default(),
            latency: Default::default(),
        })
    }

    /// Records one processed sample: the stage's own work time and the
    /// capture → done latency.
    pub fn record(&mut self, work_ns: u64, latency_ns: u64) {
        self.work.push(work_ns);
        self.latency.push(latency_ns);
    }

    /// Publishes the current counters with `state`.
    pub fn publish(&mut self, state: StageState) {
        let s = &mut self.stats;
        s.state = state as u32;
        s.stamp_ns = monotonic_ns();
        s.work_p50_ns = self.work.quantile(0.5);
        s.work_p99_ns = self.work.quantile(0.99);
        s.latency_p50_ns = self.latency.quantile(0.5);
        s.latency_p99_ns = self.latency.quantile(0.99);
        match self.out.publisher.send_copy(*s) {
            Ok(_) => self.out.notify(),
            Err(e) => tracing::warn!(error = ?e, "cannot publish stats"),
        }
    }
}
