//! `hde status` and `hde top`: a live view of a running pipeline from the
//! outside, read off the `<prefix>/stats` service (every stage reports about
//! once a second), the newest sample of `<prefix>/actor_pose`, and `/proc`
//! for each stage's CPU time and memory.
//!
//! Nothing is created when no pipeline runs: the services are opened only
//! if they exist, so asking never leaves anything behind.

use std::collections::{HashMap, VecDeque};
use std::time::{Duration, Instant};

use hde_shm_types::open;
use hde_shm_types::{monotonic_ns, ActorPose, ServiceNames, Stage, StageState, StageStats};
use iceoryx2::node::NodeView;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde::Serialize;

use crate::ipc::{self, Input, IpcError, Svc};
use crate::launch::{START_ORDER, STATS_STALE};
use crate::procfs;
use hde_config::Config;

/// The pipeline cannot be looked at.
#[derive(Debug, thiserror::Error)]
pub enum StatusError {
    /// No service of the prefix exists.
    #[error(
        "no hde pipeline is running with prefix {prefix:?} (service {service:?} does not exist); \
         start it with `hde run` or `systemctl start hde`, or pass the right --prefix/--config"
    )]
    NotRunning {
        /// The instance prefix.
        prefix: String,
        /// The service looked for.
        service: String,
    },
    /// The prefix is invalid.
    #[error(transparent)]
    Name(#[from] hde_shm_types::NameError),
    /// Opening a port failed (a layout mismatch included).
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// iceoryx2 could not say whether the service exists.
    #[error("cannot look up service {service:?}")]
    Lookup {
        /// The service.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: crate::ipc::Cause,
    },
    /// The monitor's WaitSet failed.
    #[error("the monitor's WaitSet failed")]
    WaitSet(#[source] crate::ipc::Cause),
}

/// Latency percentiles, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
}

/// One stage as `hde status --json` prints it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageView {
    /// `capture`, `crop`, `infer` or `raycast`.
    pub name: &'static str,
    /// Process id of the newest process of the stage (0 when none reported).
    pub pid: u32,
    /// `starting`, `running`, `finished`, `stopping` or `absent`.
    pub state: &'static str,
    /// Samples published per second, from two reports of the same process.
    pub fps: Option<f64>,
    /// Capture → this stage done, over the stage's last window.
    pub latency_us: Percentiles,
    /// This stage's own work per sample.
    pub work_us: Percentiles,
    /// Counters since the process started.
    pub received: u64,
    /// Samples published.
    pub published: u64,
    /// Input samples lost before the stage saw them.
    pub dropped: u64,
    /// Inputs rejected or failed.
    pub errors: u64,
    /// Inputs deliberately not forwarded (no actor, …).
    pub skipped: u64,
    /// Restarts of the stage by the supervisor.
    pub restarts: u32,
    /// CPU use over the last interval, percent of one core.
    pub cpu_percent: Option<f64>,
    /// Resident memory, bytes.
    pub rss_bytes: Option<u64>,
    /// Age of the stage's newest report, milliseconds.
    pub report_age_ms: Option<f64>,
}

/// The whole pipeline as `hde status --json` prints it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StatusView {
    /// Instance prefix.
    pub prefix: String,
    /// Whether the instance's `stats` service exists at all.
    pub running: bool,
    /// Every stage runs and reports, and poses are fresh.
    pub healthy: bool,
    /// What is wrong, one sentence each (empty when healthy).
    pub problems: Vec<String>,
    /// Process id of `hde run`, if one supervises the prefix.
    pub supervisor_pid: Option<u32>,
    /// Poses published per second (the raycast stage's rate).
    pub fps: Option<f64>,
    /// Now − capture time of the newest pose, milliseconds.
    pub pose_age_ms: Option<f64>,
    /// The stages, in data-flow order.
    pub stages: Vec<StageView>,
}

/// CPU time of a process: `(utime + stime)` in clock ticks, and when read.
#[derive(Debug, Clone, Copy)]
struct CpuSample {
    ticks: u64,
    at: Instant,
}

/// The newest reports of one stage's newest process, oldest first.
#[derive(Debug, Clone)]
struct StageBook {
    latest: StageStats,
    latest_at: Instant,
    history: VecDeque<StageStats>,
}

/// Reports kept per stage: rates are measured over up to this many
/// seconds, which smooths the jitter of one-second counts.
const RATE_WINDOW: usize = 6;

impl StageBook {
    fn new(s: StageStats, at: Instant) -> StageBook {
        StageBook {
            latest: s,
            latest_at: at,
            history: VecDeque::from([s]),
        }
    }

    /// Samples published per second between the oldest and newest report.
    fn rate(&self) -> Option<f64> {
        let first = self.history.front()?;
        let dt = self.latest.stamp_ns.saturating_sub(first.stamp_ns) as f64 * 1e-9;
        (dt > 0.05).then(|| self.latest.published.saturating_sub(first.published) as f64 / dt)
    }
}

/// What the reports and poses said so far.
#[derive(Default)]
struct Book {
    stages: HashMap<u32, StageBook>,
    newest_pose: Option<ActorPose>,
    cpu: HashMap<u32, CpuSample>,
}

impl Book {
    /// Every stage of a pipeline, and `detect` once it reported.
    fn expected(&self, stage: Stage) -> bool {
        START_ORDER.contains(&stage) || self.stages.contains_key(&(stage as u32))
    }

    fn complete(&self) -> bool {
        Stage::ALL.iter().filter(|s| self.expected(**s)).all(|s| {
            self.stages
                .get(&(*s as u32))
                .is_some_and(|b| b.history.len() >= 2)
        })
    }

    fn add(&mut self, s: StageStats) {
        let now = Instant::now();
        self.cpu.entry(s.pid).or_insert_with(|| CpuSample {
            ticks: procfs::cpu_ticks(s.pid).unwrap_or(0),
            at: now,
        });
        match self.stages.get_mut(&s.stage) {
            // Another report of the same process.
            Some(b) if b.latest.pid == s.pid => {
                if s.stamp_ns > b.latest.stamp_ns {
                    if b.history.len() == RATE_WINDOW {
                        b.history.pop_front();
                    }
                    b.history.push_back(s);
                    b.latest = s;
                    b.latest_at = now;
                }
            }
            // A late report of a process that was replaced.
            Some(b) if s.stamp_ns <= b.latest.stamp_ns => {}
            // The first report, or one of a restarted process.
            _ => {
                self.stages.insert(s.stage, StageBook::new(s, now));
            }
        }
    }

    fn pose(&mut self, pose: ActorPose) {
        if self
            .newest_pose
            .is_none_or(|n| pose.meta.capture_ns >= n.meta.capture_ns)
        {
            self.newest_pose = Some(pose);
        }
    }
}

/// Subscribed to one instance's `stats` and `actor_pose`.
pub struct Monitor {
    prefix: String,
    iox: iceoryx2::config::Config,
    supervisor_name: String,
    stats: Input<StageStats, ()>,
    poses: Option<Subscriber<Svc, ActorPose, ()>>,
    book: Book,
    cpu_percent: HashMap<u32, f64>,
    ticks_per_s: f64,
    max_pose_age: Duration,
    // Dropped last: ports before the node.
    _node: Node<Svc>,
}

/// Takes every report and pose that arrived, without waiting.
fn poll(
    stats: &Input<StageStats, ()>,
    poses: Option<&Subscriber<Svc, ActorPose, ()>>,
    book: &mut Book,
) {
    stats.drain_events();
    while let Ok(Some(s)) = stats.sub.receive() {
        book.add(*s.payload());
    }
    if let Some(p) = poses {
        while let Ok(Some(s)) = p.receive() {
            book.pose(*s.payload());
        }
    }
}

fn exists(
    iox: &iceoryx2::config::Config,
    name: &str,
    pattern: MessagingPattern,
) -> Result<bool, StatusError> {
    let lookup = |e: crate::ipc::Cause| StatusError::Lookup {
        service: name.to_owned(),
        source: e,
    };
    let sn = ServiceName::new(name).map_err(|e| lookup(Box::new(e)))?;
    <Svc as iceoryx2::service::Service>::does_exist(&sn, iox, pattern)
        .map_err(|e| lookup(Box::new(e)))
}

impl Monitor {
    /// Connects to the instance of `cfg`; fails with
    /// [`StatusError::NotRunning`] when it has no `stats` service.
    /// `max_pose_age`: older poses make the pipeline unhealthy.
    pub fn open(cfg: &Config, max_pose_age: Duration) -> Result<Monitor, StatusError> {
        let names = ServiceNames::new(&cfg.instance.prefix)?;
        let iox = ipc::iceoryx2_config(&cfg.instance.iceoryx2_prefix)?;
        let stats_name = names.stats();
        if !exists(&iox, &stats_name, MessagingPattern::PublishSubscribe)? {
            return Err(StatusError::NotRunning {
                prefix: cfg.instance.prefix.clone(),
                service: stats_name,
            });
        }
        let node = ipc::node(cfg, "monitor")?;
        let stats = ipc::input::<StageStats, ()>(&node, &stats_name, &open::STATS)?;
        let pose_name = names.actor_pose();
        let poses = if exists(&iox, &pose_name, MessagingPattern::PublishSubscribe)? {
            Some(
                open::pubsub::<ActorPose>(&node, &pose_name, &open::ACTOR_POSE)
                    .map_err(IpcError::from)?
                    .subscriber_builder()
                    .create()
                    .map_err(|e| ipc::port_err("subscriber", &pose_name, e))?,
            )
        } else {
            None
        };
        Ok(Monitor {
            prefix: cfg.instance.prefix.clone(),
            iox,
            supervisor_name: names.node("supervisor"),
            stats,
            poses,
            book: Book::default(),
            cpu_percent: HashMap::new(),
            ticks_per_s: procfs::ticks_per_second(),
            max_pose_age,
            _node: node,
        })
    }

    /// Whether every stage has reported twice (so its rate is known).
    pub fn complete(&self) -> bool {
        self.book.complete()
    }

    /// Waits on the `stats` listener, taking reports, for `timeout`, or
    /// until [`complete`](Self::complete) if `until_complete`. Returns
    /// `false` when SIGINT/SIGTERM arrived.
    pub fn collect(
        &mut self,
        timeout: Duration,
        until_complete: bool,
    ) -> Result<bool, StatusError> {
        let ws = WaitSetBuilder::new()
            .create::<Svc>()
            .map_err(|e| StatusError::WaitSet(Box::new(e)))?;
        let _g = ws
            .attach_notification(&self.stats.listener)
            .map_err(|e| StatusError::WaitSet(Box::new(e)))?;
        let t0 = Instant::now();
        poll(&self.stats, self.poses.as_ref(), &mut self.book);
        while !(until_complete && self.book.complete()) {
            let left = timeout.saturating_sub(t0.elapsed());
            if left.is_zero() {
                break;
            }
            if !wait(&ws, left)? {
                return Ok(false);
            }
            poll(&self.stats, self.poses.as_ref(), &mut self.book);
        }
        Ok(true)
    }

    /// Reads each stage's CPU use since the previous call (or since its
    /// first report).
    pub fn sample_cpu(&mut self) {
        let now = Instant::now();
        let pids: Vec<u32> = self.book.stages.values().map(|b| b.latest.pid).collect();
        for pid in pids {
            let Some(ticks) = procfs::cpu_ticks(pid) else {
                self.cpu_percent.remove(&pid);
                continue;
            };
            let prev = self.book.cpu.insert(pid, CpuSample { ticks, at: now });
            if let Some(p) = prev {
                let secs = now.duration_since(p.at).as_secs_f64();
                if secs >= 0.2 {
                    let used = ticks.saturating_sub(p.ticks) as f64 / self.ticks_per_s;
                    self.cpu_percent.insert(pid, round(100.0 * used / secs, 1));
                }
            }
        }
    }

    fn supervisor_pid(&self) -> Option<u32> {
        let mut pid = None;
        let _ = Node::<Svc>::list(&self.iox, |state| {
            if let NodeState::Alive(view) = &state {
                if let Some(d) = view.details() {
                    if d.name().to_string() == self.supervisor_name {
                        pid = u32::try_from(d.process_id().value()).ok();
                        return CallbackProgression::Stop;
                    }
                }
            }
            CallbackProgression::Continue
        });
        pid
    }

    /// The pipeline as it looks now.
    pub fn view(&self) -> StatusView {
        let now_ns = monotonic_ns();
        let mut problems = Vec::new();
        let mut stages = Vec::new();
        for stage in Stage::ALL {
            if !self.book.expected(stage) {
                continue;
            }
            let Some(b) = self.book.stages.get(&(stage as u32)) else {
                problems.push(format!("stage {}: no report (not running?)", stage.name()));
                stages.push(absent(stage));
                continue;
            };
            let s = &b.latest;
            let state = StageState::from_u32(s.state);
            let fps = b.rate().map(|r| round(r, 2));
            let age = b.latest_at.elapsed();
            if state != Some(StageState::Running) {
                problems.push(format!("stage {} is {}", stage.name(), state_name(state)));
            } else if age > STATS_STALE {
                problems.push(format!(
                    "stage {} has not reported for {:.1} s (stuck or dead?)",
                    stage.name(),
                    age.as_secs_f64()
                ));
            } else if !pid_alive(s.pid) {
                problems.push(format!("stage {} (pid {}) is gone", stage.name(), s.pid));
            }
            let us = |ns: u64| round(ns as f64 / 1000.0, 1);
            stages.push(StageView {
                name: stage.name(),
                pid: s.pid,
                state: state_name(state),
                fps,
                latency_us: Percentiles {
                    p50: us(s.latency_p50_ns),
                    p99: us(s.latency_p99_ns),
                },
                work_us: Percentiles {
                    p50: us(s.work_p50_ns),
                    p99: us(s.work_p99_ns),
                },
                received: s.received,
                published: s.published,
                dropped: s.dropped,
                errors: s.errors,
                skipped: s.skipped,
                restarts: s.restarts,
                cpu_percent: self.cpu_percent.get(&s.pid).copied(),
                rss_bytes: procfs::resident(s.pid).map(|r| r.total),
                report_age_ms: Some(round(age.as_secs_f64() * 1000.0, 1)),
            });
        }
        let pose_age = self
            .book
            .newest_pose
            .map(|p| Duration::from_nanos(now_ns.saturating_sub(p.meta.capture_ns)));
        if let Some(r) = self
            .book
            .newest_pose
            .and_then(|p| crate::invalid::Reason::of(p.status))
        {
            problems.push(format!("the newest pose is invalid: {}", r.advice()));
        }
        match pose_age {
            None => problems.push("no pose received".to_owned()),
            Some(a) if a > self.max_pose_age => problems.push(format!(
                "the newest pose is {:.1} s old (limit {:.1} s)",
                a.as_secs_f64(),
                self.max_pose_age.as_secs_f64()
            )),
            Some(_) => {}
        }
        let fps = stages
            .iter()
            .find(|s| s.name == Stage::Raycast.name())
            .and_then(|s| s.fps);
        StatusView {
            prefix: self.prefix.clone(),
            running: true,
            healthy: problems.is_empty(),
            problems,
            supervisor_pid: self.supervisor_pid(),
            fps,
            pose_age_ms: pose_age.map(|a| round(a.as_secs_f64() * 1000.0, 1)),
            stages,
        }
    }
}

/// The view of an instance that does not run: every stage absent.
pub fn not_running(prefix: &str, why: &StatusError) -> StatusView {
    StatusView {
        prefix: prefix.to_owned(),
        running: false,
        healthy: false,
        problems: vec![why.to_string()],
        supervisor_pid: None,
        fps: None,
        pose_age_ms: None,
        stages: Stage::ALL
            .into_iter()
            .filter(|s| START_ORDER.contains(s))
            .map(absent)
            .collect(),
    }
}

/// One wait on `ws`; `Ok(false)` on SIGINT/SIGTERM.
pub fn wait(ws: &WaitSet<Svc>, timeout: Duration) -> Result<bool, StatusError> {
    use iceoryx2::waitset::WaitSetRunResult;
    match ws
        .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
        .map_err(|e| StatusError::WaitSet(Box::new(e)))?
    {
        WaitSetRunResult::TerminationRequest => Ok(false),
        WaitSetRunResult::Interrupt => Ok(!crate::signals::termination_requested(ws)),
        _ => Ok(true),
    }
}

fn pid_alive(pid: u32) -> bool {
    std::path::Path::new(&format!("/proc/{pid}")).exists()
}

fn absent(stage: Stage) -> StageView {
    StageView {
        name: stage.name(),
        pid: 0,
        state: "absent",
        fps: None,
        latency_us: Percentiles::default(),
        work_us: Percentiles::default(),
        received: 0,
        published: 0,
        dropped: 0,
        errors: 0,
        skipped: 0,
        restarts: 0,
        cpu_percent: None,
        rss_bytes: None,
        report_age_ms: None,
    }
}

fn state_name(s: Option<StageState>) -> &'static str {
    match s {
        Some(StageState::Starting) => "starting",
        Some(StageState::Running) => "running",
        Some(StageState::Finished) => "finished",
        Some(StageState::Stopping) => "stopping",
        None => "unknown",
    }
}

fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

/// The view as a table for a terminal (`hde top`, `hde status`).
pub fn render(v: &StatusView) -> String {
    use std::fmt::Write;
    let opt = |v: Option<f64>, digits: usize| {
        v.map_or_else(|| "-".to_owned(), |x| format!("{x:.digits$}"))
    };
    let mut out = String::new();
    let _ = writeln!(
        out,
        "hde {}  {}  supervisor {}  poses {} fps  pose age {} ms",
        v.prefix,
        if v.healthy { "HEALTHY" } else { "UNHEALTHY" },
        v.supervisor_pid
            .map_or_else(|| "-".to_owned(), |p| p.to_string()),
        opt(v.fps, 1),
        opt(v.pose_age_ms, 0),
    );
    let _ = writeln!(
        out,
        "{:<8} {:>7} {:<8} {:>6} {:>9} {:>9} {:>9} {:>9} {:>6} {:>6} {:>4} {:>6} {:>8}",
        "STAGE",
        "PID",
        "STATE",
        "FPS",
        "LAT p50",
        "LAT p99",
        "RECEIVED",
        "PUBLISHED",
        "DROPS",
        "ERRORS",
        "RST",
        "CPU%",
        "RSS MiB"
    );
    for s in &v.stages {
        let _ = writeln!(
            out,
            "{:<8} {:>7} {:<8} {:>6} {:>7.0}us {:>7.0}us {:>9} {:>9} {:>6} {:>6} {:>4} {:>6} {:>8}",
            s.name,
            s.pid,
            s.state,
            opt(s.fps, 1),
            s.latency_us.p50,
            s.latency_us.p99,
            s.received,
            s.published,
            s.dropped,
            s.errors,
            s.restarts,
            opt(s.cpu_percent, 1),
            opt(s.rss_bytes.map(|b| b as f64 / 1048576.0), 1),
        );
    }
    for p in &v.problems {
        let _ = writeln!(out, "! {p}");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_view_renders_every_stage_and_problem() {
        let v = StatusView {
            prefix: "cam1".into(),
            running: true,
            healthy: false,
            problems: vec!["stage crop: no report (not running?)".into()],
            supervisor_pid: Some(42),
            fps: Some(29.97),
            pose_age_ms: Some(12.0),
            stages: START_ORDER.iter().rev().map(|s| absent(*s)).collect(),
        };
        let t = render(&v);
        for s in [
            "capture",
            "crop",
            "infer",
            "raycast",
            "UNHEALTHY",
            "! stage crop",
        ] {
            assert!(t.contains(s), "{s} missing in\n{t}");
        }
        let json = serde_json::to_value(&v).unwrap();
        assert_eq!(json["stages"].as_array().unwrap().len(), 4);
        assert_eq!(json["stages"][0]["state"], "absent");
    }
}
