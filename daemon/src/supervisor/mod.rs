//! `hde run`: starts every stage as a child process (`hde stage <name>`),
//! downstream first so no frame is published before its consumers exist,
//! restarts a stage that dies (SIGKILL included) with exponential back-off
//! after cleaning the dead node's iceoryx2 resources, and on SIGINT/SIGTERM
//! stops everything and leaves nothing behind for its prefix
//! (`docs/architecture.md`, "Startup and cleanup").
//!
//! * [`Supervisor`]'s methods are the life of a run: `start`, `watch`
//!   (reap, `restart` with back-off, health, the live line), `shutdown`;
//! * `children`: how a stage is launched, the back-off, stopping with a
//!   timeout;
//! * `health`: the verdict of each tick, the watchdog and `STATUS=`;
//! * `book`: what the stages report and the frame accounting;
//! * `cleanup`: dead nodes and leftover services;
//! * `error`: [`SupervisorError`].

mod book;
mod bridge;
mod children;
mod cleanup;
mod error;
mod health;
mod wake;

use std::path::PathBuf;
use std::process::Child;
use std::time::{Duration, Instant};

use hde_config::Config;
use hde_shm_types::{Stage, StageState};
use iceoryx2::prelude::*;
use tracing::{error, info, warn};

use crate::ipc::Svc;
pub use crate::launch::start_order;
use crate::notify::Notifier;
use crate::quantile::quantile_of;
use crate::signals::stop_requested;
use crate::summary::{Recorder, Summary};
use book::StatsBook;
use children::{capture_fatal, describe, terminate_with_timeout, Backoff, Launcher, StageProcess};
pub use cleanup::{clean_dead_nodes, remaining_services};
pub use error::SupervisorError;
use health::{Health, StageView};
use wake::{Ports, Wakeups, Woke};

/// Supervisor tick: reaping, restarts, health, watchdog. It bounds how late
/// a dead stage is noticed and restarted, so it is part of every crash's
/// pose gap; a tick costs a few `waitpid`s.
const TICK: Duration = Duration::from_millis(20);

/// How long a stop may take to turn the frames already captured into poses.
const STOP_DRAIN: Duration = Duration::from_secs(2);

/// How long the helpers get when the run ends: the annotator to draw what
/// it holds, the recorder to write what it queued.
const HELPER_STOP: Duration = Duration::from_secs(10);

/// What `hde run` was asked to do.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The effective configuration.
    pub config: Config,
    /// The `hde` executable to start stages from.
    pub exe: PathBuf,
    /// Extra arguments for `hde stage infer` (model and runtime flags).
    pub infer_args: Vec<String>,
    /// Extra arguments for `hde stage detect` (detector and runtime flags).
    pub detect_args: Vec<String>,
    /// Write annotated frames into this folder (`hde annotate`, a helper
    /// process that is not restarted).
    pub annotate: Option<PathBuf>,
    /// Record tracks (`hde record`, a helper process like the annotator).
    pub record: Option<crate::record::RecordOptions>,
    /// Record an MCAP file and/or serve Foxglove (`hde mcap`, a helper).
    pub mcap: Option<crate::mcap::McapOptions>,
    /// Print the live line (at most once a second).
    pub live: bool,
}

/// Runs the pipeline until a signal or until the source finishes; returns
/// the summary. Under systemd (`$NOTIFY_SOCKET`) it reports `READY=1` once
/// every stage runs and the first pose arrived, `WATCHDOG=1` while the
/// pipeline is healthy, `STATUS=` once a second and `STOPPING=1`.
pub fn run(opts: &RunOptions) -> Result<Summary, SupervisorError> {
    let cfg = &opts.config;
    let notifier = Notifier::from_env().unwrap_or_else(|e| {
        warn!(error = %e, error_kind = "notify", "not notifying the service manager");
        Notifier::disabled()
    });
    let cleaned = clean_dead_nodes(cfg, true)?;
    if cleaned > 0 {
        info!(
            cleaned,
            "removed resources of dead nodes from an earlier run"
        );
    }
    // Before any segment exists, or a stage dies of SIGBUS later.
    crate::shm_budget::enforce(&crate::shm_budget::Need::pipeline(cfg), cfg)?;
    // Every port is dropped with the supervisor, before the clean-up.
    let summary = {
        let ports = Ports::open(cfg)?;
        let ws = WaitSetBuilder::new()
            .create::<Svc>()
            .map_err(SupervisorError::WaitSetCreate)?;
        let wake = Wakeups::attach(&ws, &ports)?;
        // Declared last, dropped first: no child outlives the ports.
        let mut sup = Supervisor::new(opts, &notifier, &ports);
        sup.start_helpers()?;
        match sup.start(&ws)? {
            Started::All => {
                sup.watch(&ws, &wake)?;
                sup.shutdown()
            }
            // `await_running` stopped the stages; `Drop` stops the helpers.
            Started::Interrupted => sup.rec.summary(0, 0, 0),
        }
    };
    clean_dead_nodes(cfg, false)?;
    let left = remaining_services(cfg);
    if !left.is_empty() {
        warn!(services = ?left, "services still exist after shutdown (another client of this prefix is running?)");
    }
    Ok(summary)
}

/// How start-up ended.
enum Started {
    /// Every stage reports `Running`.
    All,
    /// SIGINT/SIGTERM during start-up; what had started is stopped.
    Interrupted,
}

/// Poses and latencies since the last live line.
struct LiveLine {
    since: Instant,
    poses: u64,
    latencies_ns: Vec<u64>,
}

impl LiveLine {
    fn new() -> LiveLine {
        LiveLine {
            since: Instant::now(),
            poses: 0,
            latencies_ns: Vec::new(),
        }
    }
}

/// One run of the pipeline: its children, what they reported and the
/// verdicts so far.
struct Supervisor<'a> {
    opts: &'a RunOptions,
    notifier: &'a Notifier,
    ports: &'a Ports,
    launcher: Launcher,
    /// The helpers (`annotate`, `record`, `zenoh`): started first, never restarted,
    /// stopped last.
    helpers: Vec<(&'static str, Child)>,
    stages: Vec<StageProcess>,
    /// `hde mavlink` when `camera.pose = "mavlink"` (restarted, not a stage).
    bridge: Option<bridge::BridgeProcess>,
    book: StatsBook,
    rec: Recorder,
    health: Health,
    live: LiveLine,
    /// The capture timeline's epoch, once the first capture reported it.
    epoch: Option<u64>,
    finished_at: Option<Instant>,
    source_error: Option<(crate::launch::Fatal, String)>,
    last_pose_at: Instant,
    /// Why poses stay invalid, said once (`crate::invalid`).
    invalid: crate::invalid::Watch,
}

use crate::invalid::say;

impl<'a> Supervisor<'a> {
    fn new(opts: &'a RunOptions, notifier: &'a Notifier, ports: &'a Ports) -> Self {
        let cfg = &opts.config;
        Supervisor {
            opts,
            notifier,
            ports,
            launcher: Launcher::new(
                opts.exe.clone(),
                cfg.to_toml(),
                opts.infer_args.clone(),
                opts.detect_args.clone(),
            ),
            helpers: Vec::new(),
            stages: Vec::new(),
            bridge: None,
            book: StatsBook::default(),
            rec: Recorder::default(),
            health: Health::new(cfg.source.fps, notifier.watchdog_interval()),
            live: LiveLine::new(),
            epoch: None,
            finished_at: None,
            source_error: None,
            last_pose_at: Instant::now(),
            invalid: crate::invalid::Watch::default(),
        }
    }

    fn cfg(&self) -> &Config {
        &self.opts.config
    }

    fn backoff(&self) -> Backoff {
        let s = &self.cfg().supervisor;
        Backoff::new(
            Duration::from_millis(s.restart_backoff_min_ms),
            Duration::from_millis(s.restart_backoff_max_ms),
        )
    }

    fn stop_timeout(&self) -> Duration {
        Duration::from_millis(self.cfg().supervisor.stop_timeout_ms)
    }

    /// The annotator and the recorder subscribe before the first frame is
    /// captured; they are helpers, not stages: never restarted, stopped last.
    fn start_helpers(&mut self) -> Result<(), SupervisorError> {
        // (subcommand, who, arguments)
        let mut wanted: Vec<(&'static str, &str, Vec<std::ffi::OsString>)> = Vec::new();
        if let Some(dir) = &self.opts.annotate {
            wanted.push(("annotate", "annotator", vec![dir.into()]));
        }
        if let Some(r) = &self.opts.record {
            wanted.push(("record", "recorder", r.helper_args()));
        }
        if let Some(m) = &self.opts.mcap {
            wanted.push(("mcap", "MCAP recorder", m.helper_args()));
        }
        if self.cfg().zenoh_enabled() {
            wanted.push(("zenoh", "zenoh bridge", Vec::new()));
        }
        for (name, who, args) in wanted {
            let child = self.launcher.spawn_helper(name, &args)?;
            info!(pid = child.id(), ?args, "{who} started");
            self.helpers.push((name, child));
        }
        Ok(())
    }

    /// Starts the stages downstream first; each must report `Running`
    /// before the next (upstream) one starts.
    fn start(&mut self, ws: &WaitSet<Svc>) -> Result<Started, SupervisorError> {
        if self.cfg().mavlink_enabled() {
            self.bridge = Some(bridge::BridgeProcess::start(
                &self.launcher,
                self.backoff(),
            )?);
        }
        for stage in start_order(self.cfg()) {
            self.notify_status(&format!("starting stage {}", stage.name()));
            let child = self.launcher.spawn_stage(stage, 0, self.epoch)?;
            let pid = child.id();
            let backoff = self.backoff();
            self.stages
                .push(StageProcess::running(stage, child, backoff));
            if let Started::Interrupted = self.await_running(ws, pid)? {
                return Ok(Started::Interrupted);
            }
            info!(stage = stage.name(), pid, "stage running");
        }
        info!(prefix = %self.cfg().instance.prefix, "pipeline running");
        self.notify_status("all stages running; waiting for the first pose");
        Ok(Started::All)
    }

    /// Waits until the newest stage (process `pid`) reports `Running`; a
    /// stage that dies or takes longer than `supervisor.start_timeout_ms`
    /// fails the start, SIGINT/SIGTERM interrupts it.
    fn await_running(&mut self, ws: &WaitSet<Svc>, pid: u32) -> Result<Started, SupervisorError> {
        let timeout = Duration::from_millis(self.cfg().supervisor.start_timeout_ms);
        let t0 = Instant::now();
        loop {
            let r = ws
                .wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Continue,
                    Duration::from_millis(50),
                )
                .map_err(SupervisorError::WaitSetRun)?;
            let interrupted = stop_requested(ws, r);
            self.drain_stats();
            if self.book.state_of(pid) == Some(StageState::Running) {
                return Ok(Started::All);
            }
            let Some(p) = self.stages.last_mut() else {
                return Ok(Started::All);
            };
            let stage = p.stage;
            let exited = p.child.as_mut().and_then(|c| c.try_wait().ok().flatten());
            if let Some(status) = exited {
                p.child = None;
                self.stop_children();
                let fatal = capture_fatal(status, &self.cfg().source.uri, true)
                    .filter(|_| stage == Stage::Capture);
                return Err(SupervisorError::Startup {
                    stage: stage.name(),
                    reason: fatal
                        .as_ref()
                        .map_or_else(|| describe(status), |(_, why)| why.clone()),
                    fatal: fatal.map(|(f, _)| f),
                });
            }
            if interrupted || t0.elapsed() > timeout {
                // SIGTERM, not SIGKILL: the stage holds the request until
                // its node and ports are complete, then exits cleanly.
                self.notify_stopping("stopping during start-up");
                self.stop_children();
                if interrupted {
                    return Ok(Started::Interrupted);
                }
                return Err(SupervisorError::Startup {
                    stage: stage.name(),
                    reason: format!("no `running` report within {timeout:?}"),
                    fatal: None,
                });
            }
        }
    }

    /// Runs until SIGINT/SIGTERM or until the source finished and its
    /// frames are accounted for.
    fn watch(&mut self, ws: &WaitSet<Svc>, wake: &Wakeups) -> Result<(), SupervisorError> {
        loop {
            let mut woke = Woke::default();
            let r = ws
                .wait_and_process_once(|id| {
                    woke.stats |= id.has_event_from(&wake.stats);
                    woke.poses |= id.has_event_from(&wake.poses);
                    woke.truth |= id.has_event_from(&wake.truth);
                    woke.tick |= id.has_event_from(&wake.tick);
                    CallbackProgression::Continue
                })
                .map_err(SupervisorError::WaitSetRun)?;
            if stop_requested(ws, r) {
                info!("stop requested");
                self.drain_on_stop();
                return Ok(());
            }
            if woke.truth {
                self.drain_truth();
            }
            if woke.stats {
                self.drain_stats();
            }
            if woke.poses {
                self.take_poses();
            }
            if woke.tick && self.on_tick() {
                return Ok(());
            }
        }
    }

    /// One tick: reap and restart, judge health, the live line; `true` when
    /// the run is over (the source finished and drained).
    fn on_tick(&mut self) -> bool {
        let now = Instant::now();
        for i in 0..self.stages.len() {
            if self.stages[i].restart_due(now) {
                self.restart(i);
            } else {
                self.reap(i, now);
            }
        }
        if let Some(e) = self
            .bridge
            .as_mut()
            .and_then(|b| b.tick(&self.launcher, now))
        {
            self.health.error(e);
        }
        let views = self.stage_views();
        let unaccounted = self.book.unaccounted(&self.rec);
        let problem = self.health.problem(
            &views,
            self.finished_at.is_some(),
            self.last_pose_at.elapsed(),
            unaccounted,
        );
        if self.health.judge(problem, now) {
            if let Err(e) = self.notifier.watchdog() {
                warn!(error = %e, error_kind = "notify", "cannot notify WATCHDOG=1");
            }
        }
        if self.finished_at.is_none() {
            let frames = self.book.frames_captured(&self.rec);
            let note = self.invalid.tick(frames, self.rec.pose_samples, now);
            say(note);
        }
        self.live_line();
        self.finished_at.is_some_and(|t| {
            // Drain: every frame accounted for, or the pipeline went quiet.
            let quiet = self.last_pose_at.elapsed() > Duration::from_millis(500)
                && t.elapsed() > Duration::from_millis(500);
            unaccounted == 0 || quiet || t.elapsed() > Duration::from_secs(5)
        })
    }

    /// Books a stage process that exited: a finished or failed source ends
    /// the run, anything else is restarted after its back-off.
    fn reap(&mut self, i: usize, now: Instant) {
        let opts = self.opts;
        let p = &mut self.stages[i];
        let Some(Ok(Some(status))) = p.child.as_mut().map(|c| c.try_wait()) else {
            return;
        };
        let fatal = capture_fatal(status, &opts.config.source.uri, false);
        if p.stage == Stage::Capture && (status.success() || fatal.is_some()) {
            p.child = None;
            self.finished_at = Some(now);
            if let Some((kind, e)) = fatal {
                error!(error_kind = kind.error_kind(), "{e}; ending the run");
                self.health.error(e.clone());
                self.source_error = Some((kind, e));
            } else {
                info!("source finished");
            }
            return;
        }
        let delay = p.died(now);
        let (stage, status) = (p.stage.name(), describe(status));
        warn!(stage, status = %status, error_kind = "stage_died", restart_in_ms = delay.as_millis() as u64, "stage died");
        self.health.error(format!("stage {stage} died ({status})"));
    }

    /// Starts stage `i` again, after cleaning what dead nodes left behind.
    fn restart(&mut self, i: usize) {
        let cleaned = clean_dead_nodes(self.cfg(), false).unwrap_or(0);
        let p = &mut self.stages[i];
        match self.launcher.spawn_stage(p.stage, p.restarts, self.epoch) {
            Ok(c) => {
                info!(
                    stage = p.stage.name(),
                    pid = c.id(),
                    restarts = p.restarts,
                    cleaned,
                    "stage restarted"
                );
                p.child = Some(c);
                p.started = Instant::now();
                p.restart_at = None;
            }
            Err(e) => {
                error!(stage = p.stage.name(), error = %e, error_kind = "restart", "restart failed; retrying");
                p.restart_at = Some(Instant::now() + p.backoff.peek());
                let e = format!("restart of {} failed: {e}", p.stage.name());
                self.health.error(e);
            }
        }
    }

    /// The stages as the health check sees them. A restarted stage is
    /// judged from its start, not by its predecessor's last report.
    fn stage_views(&self) -> Vec<StageView> {
        self.stages
            .iter()
            .map(|p| StageView {
                stage: p.stage,
                up: p.child.is_some(),
                silent_for: self
                    .book
                    .seen_at(p.stage)
                    .map_or(p.started, |t| t.max(p.started))
                    .elapsed(),
            })
            .collect()
    }

    /// At most once a second: the live line (`--live`) and `STATUS=`.
    fn live_line(&mut self) {
        let secs = self.live.since.elapsed().as_secs_f64();
        if secs < 1.0 {
            return;
        }
        let fps = self.live.poses as f64 / secs;
        let p50 = quantile_of(&mut self.live.latencies_ns, 0.5) as f64 / 1000.0;
        let p99 = quantile_of(&mut self.live.latencies_ns, 0.99) as f64 / 1000.0;
        let restarts = self.restarts();
        if self.opts.live {
            use std::io::Write as _;
            // Ignored on a closed stdout: the pipeline keeps running.
            let _ = writeln!(
                std::io::stdout(),
                "fps {fps:5.1}  latency p50 {p50:7.0} us  p99 {p99:7.0} us  poses {:6}  restarts {restarts}",
                self.rec.poses,
            );
        }
        self.notify_status(&self.health.status_line(fps, p50, p99, restarts));
        self.live = LiveLine::new();
    }

    fn restarts(&self) -> u64 {
        self.stages.iter().map(|p| p.restarts).sum()
    }

    fn drain_stats(&mut self) {
        self.ports.stats.drain_events();
        while let Ok(Some(s)) = self.ports.stats.sub.receive() {
            let s = *s.payload();
            if s.stage == Stage::Capture as u32 && s.epoch_ns != 0 && self.epoch.is_none() {
                self.epoch = Some(s.epoch_ns);
            }
            self.book.add(s, Instant::now());
        }
    }

    fn drain_truth(&mut self) {
        self.ports.truth.drain_events();
        while let Ok(Some(t)) = self.ports.truth.sub.receive() {
            self.rec.truth(*t.payload());
        }
    }

    /// Books the poses that arrived; the first one makes the run ready.
    fn take_poses(&mut self) {
        self.ports.poses.drain_events();
        let mut first_seq = None;
        while let Ok(Some(p)) = self.ports.poses.sub.receive() {
            self.last_pose_at = Instant::now();
            first_seq.get_or_insert(p.meta.seq);
            say(self.invalid.pose(p.status, self.last_pose_at));
            if let Some(lat) = self.rec.pose(p.payload()) {
                self.live.poses += 1;
                self.live.latencies_ns.push(lat);
            }
        }
        let Some(seq) = first_seq else {
            return;
        };
        self.health.pose_arrived(self.book.unaccounted(&self.rec));
        if !self.health.ready {
            self.health.ready = true;
            info!(seq, "pipeline ready: first pose received");
            if let Err(e) = self.notifier.ready("running: first pose received") {
                warn!(error = %e, error_kind = "notify", "cannot notify READY=1");
            }
        }
    }

    /// Poses still in the pipe, without waiting on the WaitSet; `true` if
    /// any arrived.
    fn poll_poses(&mut self) -> bool {
        let mut any = false;
        while let Ok(Some(p)) = self.ports.poses.sub.receive() {
            self.rec.pose(p.payload());
            any = true;
        }
        any
    }

    /// A stop: capture first, then the frames already captured become poses
    /// before the other stages stop, so a stop loses nothing that was seen.
    /// (The termination flag stays set, so this polls briefly instead of
    /// waiting on the WaitSet.)
    fn drain_on_stop(&mut self) {
        let timeout = self.stop_timeout();
        if let Some(p) = self.stages.iter_mut().find(|p| p.stage == Stage::Capture) {
            if let Some(c) = p.child.take() {
                terminate_with_timeout(vec![("capture", c)], timeout);
            }
        }
        let t0 = Instant::now();
        let mut quiet_since = Instant::now();
        while t0.elapsed() < STOP_DRAIN {
            self.drain_stats();
            if self.poll_poses() {
                quiet_since = Instant::now();
            }
            if self.book.unaccounted(&self.rec) == 0
                || quiet_since.elapsed() > Duration::from_millis(300)
            {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// SIGTERM to every stage (upstream first), SIGKILL after
    /// `supervisor.stop_timeout_ms`.
    fn stop_children(&mut self) {
        let children = self
            .stages
            .iter_mut()
            .rev()
            .filter_map(|p| Some((p.stage.name(), p.child.take()?)))
            .chain(
                self.bridge
                    .as_mut()
                    .and_then(|b| Some(("mavlink", b.child.take()?))),
            )
            .collect();
        terminate_with_timeout(children, self.stop_timeout());
    }

    /// Stops the stages, then the helpers, and sums up the run.
    fn shutdown(&mut self) -> Summary {
        self.notify_stopping(if self.finished_at.is_some() {
            "source finished; stopping"
        } else {
            "stop requested; stopping"
        });
        self.stop_children();
        // They draw or write what they still hold, then exit.
        for name in terminate_with_timeout(std::mem::take(&mut self.helpers), HELPER_STOP) {
            warn!("the {name} helper did not stop within {HELPER_STOP:?} and was killed");
        }
        // Final stats and poses published while stopping.
        self.drain_stats();
        self.poll_poses();
        let frames = self.book.frames_captured(&self.rec);
        let dropped = self.book.unaccounted(&self.rec);
        let mut summary = self.rec.summary(frames, self.restarts(), dropped);
        if let Some((kind, e)) = self.source_error.take() {
            summary.source_error = Some(e);
            summary.source_error_kind = Some(kind);
        }
        summary.source_skipped = self.book.sum(Stage::Capture, |s| s.skipped);
        summary
    }

    fn notify_status(&self, status: &str) {
        if let Err(e) = self.notifier.status(status) {
            warn!(error = %e, error_kind = "notify", "cannot notify STATUS=");
        }
    }

    fn notify_stopping(&self, status: &str) {
        if let Err(e) = self.notifier.stopping(status) {
            warn!(error = %e, error_kind = "notify", "cannot notify STOPPING=1");
        }
    }
}

impl Drop for Supervisor<'_> {
    /// Whatever path ends a run (an error included), no child outlives it.
    fn drop(&mut self) {
        self.stop_children();
        let helpers = std::mem::take(&mut self.helpers);
        if !helpers.is_empty() {
            terminate_with_timeout(helpers, self.stop_timeout());
        }
    }
}
