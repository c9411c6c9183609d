//! `hde zenoh`: the actor's pose as a ROS 2 topic on Zenoh. It reads the
//! poses as any planner does (`hde-client`'s `PoseSubscriber`: the
//! pipeline never waits for it), turns each valid one into a
//! `geometry_msgs/msg/PoseWithCovarianceStamped` in CDR (`hde-ros-zenoh`)
//! and puts it on rmw_zenoh's key for `[zenoh] topic`, with the node's and
//! the publisher's liveliness tokens and rmw_zenoh's attachment, so a ROS 2
//! node on rmw_zenoh sees the topic. At most `max_rate_hz` poses a second
//! go out, with congestion control *drop*: a slow or absent network drops
//! poses here, never in the pipeline. `hde run` starts it when
//! `[zenoh] enabled`; it also runs on its own beside a pipeline. Why a
//! process of its own: `docs/decisions/0013-poses-on-zenoh.md`.
//!
//! The stamp is the frame's capture time on the wall clock: `capture_ns`
//! is `CLOCK_MONOTONIC`, so the bridge adds `CLOCK_REALTIME −
//! CLOCK_MONOTONIC` read when it publishes (the two clocks drift apart
//! only by NTP's slew between capture and publication, microseconds).

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use hde_client::{Pose, PoseSubscriber};
use hde_config::{Config, ZenohMode};
use hde_ros_zenoh::names::{Durability, EntityKind, Reliability};
use hde_ros_zenoh::{Attachment, Node, PoseWithCovarianceStamped, Qos, RateLimit};
use hde_shm_types::monotonic_ns;
use tracing::{debug, info, info_span, warn};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

use crate::stages::{waitset, StageError};

/// The node's id in its session and its publisher's (rmw_zenoh numbers
/// the entities of a context from 0).
const NODE_ID: u64 = 0;
const PUBLISHER_ID: u64 = 1;
/// What the publisher's token states: reliable (Zenoh's default) and
/// volatile, KEEP_LAST 1: the newest pose is what matters, and a
/// KEEP_LAST publisher on rmw_zenoh drops under congestion, as this one does.
const QOS: Qos = Qos {
    reliability: Reliability::Reliable,
    durability: Durability::Volatile,
    depth: 1,
};
/// How long one wait for a pose lasts before a stop request is looked at.
const WAIT: Duration = Duration::from_millis(100);

/// The bridge could not run.
#[derive(Debug, thiserror::Error)]
pub enum ZenohBridgeError {
    /// The pose subscriber.
    #[error(transparent)]
    Client(#[from] hde_client::ClientError),
    /// The WaitSet that sees stop requests.
    #[error(transparent)]
    Stage(#[from] StageError),
    /// The Zenoh session, publisher or a token.
    #[error("zenoh: cannot {what}")]
    Zenoh {
        /// What failed.
        what: String,
        /// Zenoh's error.
        #[source]
        source: zenoh::Error,
    },
    /// A pose could not be encoded.
    #[error(transparent)]
    Encode(#[from] hde_ros_zenoh::msg::EncodeError),
}

fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> ZenohBridgeError {
    let what = what.into();
    move |source| ZenohBridgeError::Zenoh { what, source }
}

/// What one run did, logged when it stops.
#[derive(Debug, Default)]
struct Tally {
    invalid: u64,
    rate_skipped: u64,
    published: u64,
    failed: u64,
    put_ns: Vec<u64>,
}

/// The session's configuration: `[zenoh]`'s mode and endpoints, multicast
/// scouting off (nothing leaves the machine unless configured).
fn session_config(z: &hde_config::Zenoh) -> Result<zenoh::Config, ZenohBridgeError> {
    let mut c = zenoh::Config::default();
    let json = |v: &[String]| {
        let quoted: Vec<String> = v.iter().map(|e| format!("{e:?}")).collect();
        format!("[{}]", quoted.join(","))
    };
    let mode = match z.mode {
        ZenohMode::Peer => "\"peer\"",
        ZenohMode::Client => "\"client\"",
    };
    for (key, value) in [
        ("mode", mode.to_owned()),
        ("listen/endpoints", json(&z.listen)),
        ("connect/endpoints", json(&z.connect)),
        ("scouting/multicast/enabled", "false".to_owned()),
    ] {
        c.insert_json5(key, &value)
            .map_err(zerr(format!("set {key} = {value}")))?;
    }
    Ok(c)
}

/// Nanoseconds to add to a `CLOCK_MONOTONIC` time for the wall clock.
fn wall_offset_ns() -> i128 {
    let wall = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    wall - i128::from(monotonic_ns())
}

/// The ROS message of one pose, stamped with its capture on the wall clock.
pub fn message(pose: &Pose, frame_id: &str, wall_offset_ns: i128) -> PoseWithCovarianceStamped {
    let stamp = (i128::from(pose.meta.capture_ns) + wall_offset_ns).max(0) as u64;
    PoseWithCovarianceStamped::planar(
        pose.x,
        pose.y,
        pose.theta_world,
        &pose.covariance,
        stamp,
        frame_id,
    )
}

/// Runs the bridge until SIGINT/SIGTERM.
pub fn run(cfg: &Config) -> Result<(), ZenohBridgeError> {
    let z = &cfg.zenoh;
    let _span = info_span!("zenoh", topic = %z.topic, domain = z.domain_id).entered();
    let ws = waitset()?;
    // A WaitSet with nothing attached fails its waits; the tick keeps it
    // able to report a stop request.
    let _tick = ws
        .attach_interval(crate::launch::STATS_PERIOD)
        .map_err(crate::stages::ws_err)?;
    let mut poses = PoseSubscriber::builder()
        .prefix(&cfg.instance.prefix)
        .iceoryx2_prefix(&cfg.instance.iceoryx2_prefix)
        .create()?;
    crate::signals::accept_termination(&ws);
    let session = zenoh::open(session_config(z)?)
        .wait()
        .map_err(zerr("open a session"))?;
    let node = Node {
        domain: z.domain_id,
        zid: session.zid().to_string(),
        nid: NODE_ID,
        enclave: "/".into(),
        namespace: z.namespace.clone(),
        name: z.node.clone(),
    };
    let topic = hde_ros_zenoh::pose_topic(&z.topic);
    let key = node.data_key(&topic);
    let publisher = session
        .declare_publisher(key.clone())
        .congestion_control(CongestionControl::Drop)
        .wait()
        .map_err(zerr(format!("declare a publisher on {key}")))?;
    let pub_token = node.endpoint_token(PUBLISHER_ID, EntityKind::Publisher, &topic, &QOS);
    let gid = hde_ros_zenoh::gid(&pub_token);
    let liveliness = session.liveliness();
    let _node_token = liveliness
        .declare_token(node.token())
        .wait()
        .map_err(zerr(format!("declare the token {}", node.token())))?;
    let _pub_token = liveliness
        .declare_token(pub_token.clone())
        .wait()
        .map_err(zerr(format!("declare the token {pub_token}")))?;
    info!(
        zid = %node.zid, key = %key, listen = ?z.listen, connect = ?z.connect,
        max_rate_hz = z.max_rate_hz, "zenoh bridge running"
    );
    let mut limit = RateLimit::new(z.max_rate_hz);
    let mut tally = Tally::default();
    while !crate::signals::termination_requested(&ws) {
        let Some(p) = poses.wait(WAIT)? else {
            continue;
        };
        if !p.is_valid() {
            tally.invalid += 1;
            continue;
        }
        if !limit.admit(monotonic_ns()) {
            tally.rate_skipped += 1;
            continue;
        }
        let offset = wall_offset_ns();
        let body = message(&p, &z.frame_id, offset).to_cdr()?;
        let attachment = Attachment {
            sequence_number: tally.published as i64 + 1,
            source_timestamp: (i128::from(monotonic_ns()) + offset) as i64,
            source_gid: gid,
        };
        let t0 = monotonic_ns();
        match publisher
            .put(body)
            .attachment(attachment.to_bytes().to_vec())
            .wait()
        {
            Ok(()) => tally.published += 1,
            Err(e) => {
                if tally.failed == 0 {
                    warn!(error = %e, error_kind = "zenoh_put", "cannot put a pose on {key}");
                } else {
                    debug!(error = %e, "put failed");
                }
                tally.failed += 1;
            }
        }
        if tally.put_ns.len() < 100_000 {
            tally.put_ns.push(monotonic_ns().saturating_sub(t0));
        }
    }
    summary(&poses, &mut tally);
    Ok(())
}

/// The INFO line at the end: what the bridge did.
fn summary(poses: &PoseSubscriber, tally: &mut Tally) {
    let mut q = |f| crate::quantile::quantile_of(&mut tally.put_ns, f) as f64 / 1e3;
    let (p50, p99) = (q(0.5), q(0.99));
    info!(
        received = poses.received(),
        invalid = tally.invalid,
        rate_skipped = tally.rate_skipped,
        published = tally.published,
        failed = tally.failed,
        put_us_p50 = p50,
        put_us_p99 = p99,
        "zenoh bridge stopped"
    );
}
