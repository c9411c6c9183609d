//! Client library for the drone's motion planner: subscribe to the actor
//! poses that hde publishes, with the newest value at hand, blocking waits
//! with a timeout, and staleness (how old the newest pose is, and whether the
//! pipeline is alive at all).
//!
//! ```no_run
//! use std::time::Duration;
//! use hde_client::{Health, PoseSubscriber};
//!
//! let mut poses = PoseSubscriber::builder().prefix("hde").create()?;
//! loop {
//!     match poses.wait(Duration::from_millis(100))? {
//!         Some(p) if p.is_valid() => println!("actor at ({:.2}, {:.2}) facing {:.2} rad", p.x, p.y, p.theta_world),
//!         Some(p) => println!("frame {} gave no pose (status {:#x})", p.meta.seq, p.status),
//!         None => {}
//!     }
//!     if let Health::Stale { age } | Health::PipelineDown { age: Some(age) } = poses.health() {
//!         eprintln!("no fresh pose for {age:?}: hold position");
//!     }
//! }
//! # Ok::<(), hde_client::ClientError>(())
//! ```
//!
//! A [`PoseSubscriber`] owns iceoryx2 ports, which are bound to the thread
//! that created them: create it on the planner thread that reads it.

use std::collections::VecDeque;
use std::time::Duration;

use hde_shm_types::open::{self, OpenError};
use hde_shm_types::{monotonic_ns, ActorPose, ServiceNames};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

pub use hde_shm_types::{pose_status, ActorPose as Pose};

/// Keeps iceoryx2's own log (on stderr) to errors, unless `IOX2_LOG_LEVEL`
/// says otherwise: without it iceoryx2 warns on every start that it found no
/// config file, which a planner need not have. The Python and C bindings
/// call it once; a Rust planner may.
pub fn quiet_iceoryx2_log() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

/// The client could not connect or read.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The instance prefix is invalid.
    #[error(transparent)]
    Name(#[from] hde_shm_types::NameError),
    /// The service could not be opened (includes layout mismatches with the
    /// running daemon).
    #[error(transparent)]
    Open(#[from] OpenError),
    /// iceoryx2 refused to create a node or port.
    #[error("cannot create the {what} of {service:?}")]
    Port {
        /// "node", "subscriber" or "listener".
        what: &'static str,
        /// The service (or, for the node, the iceoryx2 domain's prefix).
        service: String,
        /// iceoryx2's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// Nothing publishes the service in this client's iceoryx2 domain, but
    /// a process does in another: the client's `iceoryx2_prefix` is not
    /// the daemon's.
    #[error(
        "no hde daemon publishes {service:?} in iceoryx2 domain {ours:?}, but one does in {found}: \
         set the client's iceoryx2_prefix to the daemon's [instance] iceoryx2_prefix"
    )]
    WrongDomain {
        /// The service.
        service: String,
        /// This client's domain (file prefix).
        ours: String,
        /// The other domains and who publishes there.
        found: String,
    },
    /// Receiving failed.
    #[error("cannot receive from {service:?}")]
    Receive {
        /// The service.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

impl ClientError {
    fn port(
        what: &'static str,
        service: &str,
        e: impl std::error::Error + Send + Sync + 'static,
    ) -> ClientError {
        ClientError::Port {
            what,
            service: service.to_owned(),
            source: Box::new(e),
        }
    }
}

/// Builder of a [`PoseSubscriber`].
#[derive(Debug, Clone)]
pub struct PoseSubscriberBuilder {
    prefix: String,
    iceoryx2_prefix: String,
    stale_after: Duration,
}

impl Default for PoseSubscriberBuilder {
    fn default() -> Self {
        PoseSubscriberBuilder {
            prefix: "hde".into(),
            iceoryx2_prefix: String::new(),
            stale_after: Duration::from_millis(200),
        }
    }
}

impl PoseSubscriberBuilder {
    /// Instance prefix of the daemon (`[instance] prefix`, default `hde`).
    pub fn prefix(mut self, prefix: &str) -> Self {
        self.prefix = prefix.to_owned();
        self
    }

    /// iceoryx2 file prefix of the daemon (`[instance] iceoryx2_prefix`;
    /// empty = iceoryx2's default).
    pub fn iceoryx2_prefix(mut self, prefix: &str) -> Self {
        self.iceoryx2_prefix = prefix.to_owned();
        self
    }

    /// Age beyond which the newest pose counts as stale (default 200 ms,
    /// six frames at 30 fps).
    pub fn stale_after(mut self, age: Duration) -> Self {
        self.stale_after = age;
        self
    }

    /// Connects to `<prefix>/actor_pose`. Works before the daemon runs: the
    /// subscriber connects when the daemon's publisher appears. When no
    /// daemon publishes it in this client's iceoryx2 domain but one does in
    /// another domain, fails at once with [`ClientError::WrongDomain`].
    pub fn create(self) -> Result<PoseSubscriber, ClientError> {
        let names = ServiceNames::new(&self.prefix)?;
        let iox = open::iceoryx2_config(&self.iceoryx2_prefix)?;
        let node = NodeBuilder::new()
            .config(&iox)
            .create::<ipc::Service>()
            .map_err(|e| ClientError::port("node", &self.iceoryx2_prefix, e))?;
        let name = names.actor_pose();
        let service = open::pubsub::<ActorPose>(&node, &name, &open::ACTOR_POSE)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| ClientError::port("subscriber", &name, e))?;
        let listener = open::event(&node, &name, &open::ACTOR_POSE)?
            .listener_builder()
            .create()
            .map_err(|e| ClientError::port("listener", &name, e))?;
        if service.dynamic_config().number_of_publishers() == 0 {
            let found = hde_shm_types::diagnose::other_domains_with(&iox, &name);
            if !found.is_empty() {
                let found: Vec<String> = found
                    .iter()
                    .map(|(domain, holders)| format!("{domain:?} ({holders})"))
                    .collect();
                return Err(ClientError::WrongDomain {
                    service: name,
                    ours: iox.global.prefix.to_string(),
                    found: found.join(", "),
                });
            }
        }
        Ok(PoseSubscriber {
            subscriber,
            listener,
            service,
            latest: None,
            pending: VecDeque::new(),
            received: 0,
            gaps: 0,
            stale_after: self.stale_after,
            _node: node,
        })
    }
}

/// How fresh the pose stream is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Health {
    /// The newest pose is younger than the staleness limit.
    Fresh {
        /// Its age (capture → now).
        age: Duration,
    },
    /// A pose stream exists but the newest pose is too old (a stage may be
    /// restarting, or the actor left the view).
    Stale {
        /// Its age.
        age: Duration,
    },
    /// Connected, no pose received yet.
    NoPoseYet,
    /// No daemon publishes poses (not running, or its raycast stage died).
    PipelineDown {
        /// Age of the last pose seen, if any.
        age: Option<Duration>,
    },
}

/// Subscriber to the actor poses of one hde instance.
pub struct PoseSubscriber {
    subscriber: Subscriber<ipc::Service, ActorPose, ()>,
    listener: Listener<ipc::Service>,
    service: PubSubFactory<ipc::Service, ActorPose, ()>,
    latest: Option<ActorPose>,
    /// Poses `health` took off the queue that `wait_each` has not given
    /// yet (oldest first, at most [`PENDING`]).
    pending: VecDeque<ActorPose>,
    received: u64,
    gaps: u64,
    stale_after: Duration,
    _node: Node<ipc::Service>,
}

/// Poses kept for `wait_each` after `health` looked (two seconds at 30 fps;
/// a planner that never calls `wait_each` keeps only these).
const PENDING: usize = 64;

impl PoseSubscriber {
    fn receive_err(&self, e: impl std::error::Error + Send + Sync + 'static) -> ClientError {
        ClientError::Receive {
            service: self.service.name().to_string(),
            source: Box::new(e),
        }
    }

    /// A builder with the defaults (prefix `hde`, stale after 200 ms).
    pub fn builder() -> PoseSubscriberBuilder {
        PoseSubscriberBuilder::default()
    }

    /// Takes every pose that arrived (and those kept for `wait_each`);
    /// returns the newest of them.
    fn drain(&mut self) -> Result<Option<ActorPose>, ClientError> {
        let mut newest = self.pending.drain(..).next_back();
        while let Some(p) = self.receive()? {
            newest = Some(p);
        }
        Ok(newest)
    }

    /// Takes every pose that arrived and keeps it for `wait_each`: looking
    /// at the health loses no pose.
    fn collect(&mut self) -> Result<(), ClientError> {
        while let Some(p) = self.receive()? {
            if self.pending.len() == PENDING {
                self.pending.pop_front();
            }
            self.pending.push_back(p);
        }
        Ok(())
    }

    /// The newest pose received so far (valid or flagged), without waiting.
    pub fn latest(&mut self) -> Result<Option<ActorPose>, ClientError> {
        self.drain()?;
        Ok(self.latest)
    }

    /// Takes the next pose in order, if one is queued.
    fn next(&mut self) -> Result<Option<ActorPose>, ClientError> {
        match self.pending.pop_front() {
            Some(p) => Ok(Some(p)),
            None => self.receive(),
        }
    }

    /// Takes the next pose off the service's queue, counting it.
    fn receive(&mut self) -> Result<Option<ActorPose>, ClientError> {
        let Some(s) = self.subscriber.receive().map_err(|e| self.receive_err(e))? else {
            return Ok(None);
        };
        let p = *s.payload();
        self.received += 1;
        if let Some(prev) = self.latest {
            self.gaps += p.meta.seq.saturating_sub(prev.meta.seq + 1);
        }
        self.latest = Some(p);
        Ok(Some(p))
    }

    /// Calls `take` until it yields a pose, sleeping on the listener between
    /// tries, for at most `timeout`.
    fn wait_with(
        &mut self,
        timeout: Duration,
        take: fn(&mut Self) -> Result<Option<ActorPose>, ClientError>,
    ) -> Result<Option<ActorPose>, ClientError> {
        let deadline = monotonic_ns().saturating_add(timeout.as_nanos() as u64);
        loop {
            if let Some(p) = take(self)? {
                return Ok(Some(p));
            }
            let now = monotonic_ns();
            if now >= deadline {
                return Ok(None);
            }
            // A sleep a signal cut short is no error: look again and sleep
            // for what is left.
            open::wait_for_events(&self.listener, Duration::from_nanos(deadline - now))
                .map_err(|e| self.receive_err(e))?;
        }
    }

    /// Waits up to `timeout` for a new pose and returns the newest one that
    /// arrived (older ones queued meanwhile are skipped: a planner wants the
    /// present). `None` on timeout.
    pub fn wait(&mut self, timeout: Duration) -> Result<Option<ActorPose>, ClientError> {
        self.wait_with(timeout, Self::drain)
    }

    /// Waits up to `timeout` for the next pose, returning every pose in
    /// order (none skipped), for recorders and tests.
    pub fn wait_each(&mut self, timeout: Duration) -> Result<Option<ActorPose>, ClientError> {
        self.wait_with(timeout, Self::next)
    }

    /// Age of the newest pose: now − its capture time.
    pub fn age(&self) -> Option<Duration> {
        self.latest
            .map(|p| Duration::from_nanos(monotonic_ns().saturating_sub(p.meta.capture_ns)))
    }

    /// Whether a daemon currently publishes poses on this instance.
    pub fn pipeline_alive(&self) -> bool {
        self.service.dynamic_config().number_of_publishers() > 0
    }

    /// Pose samples taken from the stream so far (including ones
    /// [`wait`](Self::wait) skipped as outdated).
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Frames between consecutive poses taken from the stream that this
    /// subscriber never saw: poses overwritten in its queue because it read
    /// too slowly (the queue holds 16; the pipeline never waits for a
    /// client), plus frames the pipeline made no pose for (no actor in view).
    pub fn gaps(&self) -> u64 {
        self.gaps
    }

    /// Freshness of the stream right now. The poses that arrived are taken
    /// off the queue to see the newest, and kept for [`wait_each`]
    /// (at most 64): looking at the health between `wait_each` calls loses
    /// no pose.
    ///
    /// [`wait_each`]: PoseSubscriber::wait_each
    pub fn health(&mut self) -> Health {
        // A failed receive leaves the last known pose; health still answers.
        let _ = self.collect();
        let age = self.age();
        if !self.pipeline_alive() {
            return Health::PipelineDown { age };
        }
        match age {
            None => Health::NoPoseYet,
            Some(a) if a <= self.stale_after => Health::Fresh { age: a },
            Some(a) => Health::Stale { age: a },
        }
    }
}
