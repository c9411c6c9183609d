//! `hde mavlink`: the flight controller's bridge. Reads the autopilot's
//! MAVLink stream (`[mavlink] url`), aligns its clock by TIMESYNC, turns
//! attitude, position, gimbal and mount into the camera's pose
//! (`hde_mavlink`) and publishes it on `camera_pose` with `[camera]`'s
//! intrinsics. `hde run` starts it when `camera.pose = "mavlink"` and
//! restarts it like a stage; it can also run on its own (a systemd unit).
//! Why a process of its own: `docs/decisions/0009-mavlink-bridge-process.md`.
//!
//! It says in the log when the clock is aligned (offset and uncertainty),
//! when the link goes quiet (which message is missing; the actor's poses
//! are then flagged `CAMERA_POSE_STALE` by raycast) and when it is back,
//! and at the end what it did (messages, poses, rejected, the time from a
//! message's arrival to its pose being published).

use hde_config::Config;
use hde_mavlink::{Bridge, Link, LinkError, Received};
use hde_shm_types::{monotonic_ns, open, CameraPose, FrameMeta, Intrinsics};
use std::collections::BTreeSet;
use tracing::{debug, info, info_span, warn};

use crate::ipc::{self, IpcError};
use crate::stages::{waitset, StageError};

const MS: u64 = 1_000_000;
/// TIMESYNC requests until the estimate rests on a few round trips, then
/// once a second (enough for a drifting crystal: tens of µs per second).
const SYNC_FAST_NS: u64 = 100 * MS;
const SYNC_SLOW_NS: u64 = 1_000 * MS;
/// Without a pose for this long at start, say what is missing.
const FIRST_POSE_WARN_NS: u64 = 2_000 * MS;

/// The bridge could not run.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// Node or port.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The WaitSet that sees stop requests.
    #[error(transparent)]
    Stage(#[from] StageError),
    /// The MAVLink link.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// Publishing a camera pose failed.
    #[error("cannot publish on {service}")]
    Publish {
        /// The service.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: ipc::Cause,
    },
}

/// What one run did, logged when it stops.
#[derive(Debug, Default)]
struct Tally {
    publish_ns: Vec<u64>,
    warned: BTreeSet<&'static str>,
}

/// Runs the bridge until SIGINT/SIGTERM.
pub fn run(cfg: &Config) -> Result<(), BridgeError> {
    let _span = info_span!("mavlink", url = %cfg.mavlink.url).entered();
    let node = ipc::node(cfg, "mavlink")?;
    let names = hde_shm_types::ServiceNames::new(&cfg.instance.prefix).map_err(StageError::from)?;
    let service = names.camera_pose();
    let out = ipc::output::<CameraPose, ()>(&node, &service, &open::CAMERA_POSE)?;
    let ws = waitset()?;
    // A WaitSet with nothing attached fails its waits; the tick keeps it
    // able to report a stop request.
    let _tick = ws
        .attach_interval(crate::launch::STATS_PERIOD)
        .map_err(crate::stages::ws_err)?;
    crate::signals::accept_termination(&ws);
    let link = Link::open(&cfg.mavlink.url)?;
    let c = &cfg.camera;
    let (intrinsics, _, _) = c.static_pose(c.width, c.height);
    let mut bridge = Bridge::new(&cfg.mavlink);
    info!(gimbal = cfg.mavlink.gimbal, position = ?cfg.mavlink.position, time = ?cfg.mavlink.time, "mavlink bridge running");
    let start = monotonic_ns();
    let (mut next_sync, mut next_beat) = (start, start);
    let mut last_pose: Option<u64> = None;
    let mut quiet = false;
    let mut tally = Tally::default();
    let max_age = (cfg.mavlink.max_age_ms * 1e6) as u64;
    while !crate::signals::termination_requested(&ws) {
        let now = monotonic_ns();
        if now >= next_beat {
            next_beat = now + SYNC_SLOW_NS;
            send(&link, &bridge, &hde_mavlink::link::heartbeat(), &mut tally);
        }
        if now >= next_sync {
            let settled = bridge.aligned() && bridge.counts.messages > 0;
            next_sync = now + if settled { SYNC_SLOW_NS } else { SYNC_FAST_NS };
            if let Some(req) = bridge.timesync_request(now) {
                send(&link, &bridge, &req, &mut tally);
            }
        }
        if let Received::Message(h, m) = link.recv()? {
            let arrival = monotonic_ns();
            let done = bridge.handle(&h, &m, arrival);
            if let Some(reply) = &done.reply {
                send(&link, &bridge, reply, &mut tally);
            }
            if let Some((offset, u)) = done.synced {
                info!(
                    offset_ms = offset as f64 / 1e6,
                    uncertainty_us = u as f64 / 1e3,
                    "autopilot clock aligned by TIMESYNC"
                );
            }
            if done.resynced {
                warn!(
                    error_kind = "mavlink_clock",
                    "the autopilot's clock jumped (rebooted?); measuring it again by TIMESYNC"
                );
            }
            if let Some(why) = done.rejected {
                if tally.warned.insert(why) {
                    warn!(
                        error_kind = "mavlink_rejected",
                        "a MAVLink message was not used: {why}"
                    );
                }
            }
            if let Some(p) = done.pose {
                publish(&out, &service, intrinsics, p)?;
                if tally.publish_ns.len() < 100_000 {
                    tally
                        .publish_ns
                        .push(monotonic_ns().saturating_sub(arrival));
                }
                last_pose = Some(monotonic_ns());
                if quiet {
                    quiet = false;
                    info!("camera poses from the flight controller again");
                }
            }
        }
        let now = monotonic_ns();
        let silent_since = last_pose.unwrap_or(start);
        if !quiet
            && now.saturating_sub(silent_since)
                > max_age.max(FIRST_POSE_WARN_NS * u64::from(last_pose.is_none()))
        {
            quiet = true;
            warn!(
                error_kind = "mavlink_quiet",
                silent_ms = (now - silent_since) / MS,
                "{}",
                quiet_reason(&bridge, &cfg.mavlink)
            );
        }
    }
    summary(&bridge, &mut tally);
    Ok(())
}

/// Why no camera pose comes, in one sentence naming the fix.
fn quiet_reason(bridge: &Bridge, cfg: &hde_config::Mavlink) -> String {
    if bridge.counts.messages == 0 {
        return format!(
            "no MAVLink attitude or position from {}: check [mavlink] url, that the autopilot \
             (or mavlink-router) sends to it, and system_id; the actor's poses are flagged \
             CAMERA_POSE_STALE",
            cfg.url
        );
    }
    if !bridge.aligned() {
        return "the autopilot does not answer TIMESYNC: enable it there, or set [mavlink] \
                time = \"receipt\" with latency_ms"
            .to_owned();
    }
    let now = monotonic_ns();
    let missing = match bridge.fusion().pose_at(now) {
        Err(m) => m,
        Ok(_) => bridge
            .fusion()
            .oldest_part_ns()
            .map_or(hde_mavlink::Missing::Attitude, |(_, m)| m),
    };
    format!(
        "the MAVLink link went quiet: no {} for [mavlink] max_age_ms = {}; the actor's poses are \
         flagged CAMERA_POSE_STALE until it is back (check the link and the autopilot's stream rates)",
        missing.messages(),
        cfg.max_age_ms
    )
}

fn send(
    link: &Link,
    bridge: &Bridge,
    msg: &hde_mavlink::mavlink::dialects::common::MavMessage,
    tally: &mut Tally,
) {
    // Before the autopilot's first message, a udpin link has nowhere to
    // send to; that is expected, not an error.
    if let Err(e) = link.send(bridge.system().unwrap_or(1), msg) {
        if bridge.counts.messages > 0 && tally.warned.insert("send") {
            warn!(error = %e, error_kind = "mavlink_send", "cannot send to the autopilot");
        } else {
            debug!(error = %e, "not sent");
        }
    }
}

fn publish(
    out: &ipc::Output<CameraPose, ()>,
    service: &str,
    intrinsics: Intrinsics,
    p: hde_mavlink::PoseAt,
) -> Result<(), BridgeError> {
    let pose = CameraPose {
        meta: FrameMeta {
            capture_ns: p.t_ns,
            ..Default::default()
        },
        intrinsics,
        rotation: p.rotation,
        translation: p.translation,
    };
    out.publisher
        .send_copy(pose)
        .map_err(|e| BridgeError::Publish {
            service: service.to_owned(),
            source: Box::new(e),
        })?;
    out.notify();
    Ok(())
}

/// The INFO line at the end: what the bridge did.
fn summary(bridge: &Bridge, tally: &mut Tally) {
    let c = bridge.counts;
    let mut q = |f| crate::quantile::quantile_of(&mut tally.publish_ns, f) as f64 / 1e3;
    let (p50, p99) = (q(0.5), q(0.99));
    info!(
        messages = c.messages,
        poses = c.poses,
        rejected = c.rejected,
        publish_us_p50 = p50,
        publish_us_p99 = p99,
        clock_uncertainty_us = bridge.uncertainty_ns().map_or(f64::NAN, |u| u as f64 / 1e3),
        "mavlink bridge stopped"
    );
}
