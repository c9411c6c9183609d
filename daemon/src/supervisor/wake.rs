//! What the supervisor listens to, and what can wake it: the `stats`,
//! `actor_pose` and `ground_truth` subscriptions and the tick.

use hde_config::Config;
use hde_shm_types::{open, ActorPose, GroundTruth, ServiceNames, StageStats};
use iceoryx2::prelude::*;

use super::{SupervisorError, TICK};
use crate::ipc::{self, Input, Svc};

/// The supervisor's subscriptions.
pub(super) struct Ports {
    _node: Node<Svc>,
    pub(super) stats: Input<StageStats, ()>,
    pub(super) poses: Input<ActorPose, ()>,
    pub(super) truth: Input<GroundTruth, ()>,
}

impl Ports {
    /// Opens the supervisor's node and subscriptions.
    pub(super) fn open(cfg: &Config) -> Result<Ports, SupervisorError> {
        let node = ipc::node(cfg, "supervisor")?;
        let names = ServiceNames::new(&cfg.instance.prefix)?;
        Ok(Ports {
            stats: ipc::input(&node, &names.stats(), &open::STATS)?,
            poses: ipc::input(&node, &names.actor_pose(), &open::ACTOR_POSE)?,
            truth: ipc::input(&node, &names.ground_truth(), &open::GROUND_TRUTH)?,
            _node: node,
        })
    }
}

/// What can wake the supervisor.
pub(super) struct Wakeups<'ws, 'p> {
    pub(super) stats: WaitSetGuard<'ws, 'p, Svc>,
    pub(super) poses: WaitSetGuard<'ws, 'p, Svc>,
    pub(super) truth: WaitSetGuard<'ws, 'p, Svc>,
    pub(super) tick: WaitSetGuard<'ws, 'static, Svc>,
}

impl<'ws, 'p> Wakeups<'ws, 'p> {
    pub(super) fn attach(ws: &'ws WaitSet<Svc>, ports: &'p Ports) -> Result<Self, SupervisorError> {
        let err = |what| move |source| SupervisorError::WaitSetAttach { what, source };
        Ok(Wakeups {
            stats: ws
                .attach_notification(&ports.stats.listener)
                .map_err(err("the stats listener"))?,
            poses: ws
                .attach_notification(&ports.poses.listener)
                .map_err(err("the actor_pose listener"))?,
            truth: ws
                .attach_notification(&ports.truth.listener)
                .map_err(err("the ground_truth listener"))?,
            tick: ws.attach_interval(TICK).map_err(err("the tick"))?,
        })
    }
}

/// What woke one wait.
#[derive(Default)]
pub(super) struct Woke {
    pub(super) stats: bool,
    pub(super) poses: bool,
    pub(super) truth: bool,
    pub(super) tick: bool,
}
