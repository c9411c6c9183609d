//! `hde run`: starts every stage as a child process (`hde stage <name>`),
//! downstream first so no frame is published before its consumers exist,
//! restarts a stage that dies (SIGKILL included) with exponential back-off
//! after cleaning the dead node's iceoryx2 resources, and on SIGINT/SIGTERM
//! stops everything and leaves nothing behind for its prefix.

use std::collections::HashMap;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use hde_shm_types::open;
use hde_shm_types::{ActorPose, GroundTruth, ServiceNames, Stage, StageState, StageStats};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use tracing::{error, info, warn};

use crate::config::Config;
use crate::ipc::{self, Svc};
use crate::notify::Notifier;
use crate::summary::{Recorder, Summary};

/// Supervisor tick: reaping, restarts, health, watchdog.
const TICK: Duration = Duration::from_millis(20);

/// The stages every pipeline runs, in start order (downstream first).
pub const START_ORDER: [Stage; 4] = [Stage::Raycast, Stage::Infer, Stage::Crop, Stage::Capture];

/// The stages `cfg` runs, in start order: [`START_ORDER`] with `detect`
/// before `capture` when the detector is enabled (`detect.mode`).
pub fn start_order(cfg: &Config) -> Vec<Stage> {
    let mut order = START_ORDER.to_vec();
    if cfg.detect_enabled() {
        order.insert(3, Stage::Detect);
    }
    order
}

/// Environment variable carrying the effective config (TOML) to stages.
pub const CONFIG_ENV: &str = "HDE_CONFIG_TOML";
/// Environment variable carrying the run's timeline epoch to capture.
pub const EPOCH_ENV: &str = "HDE_EPOCH_NS";
/// Environment variable telling a stage how often it was restarted before
/// (reported in `StageStats::restarts`).
pub const RESTARTS_ENV: &str = "HDE_RESTARTS";

/// A stage whose last `stats` sample is older than this is stuck (stages
/// report every [`crate::stages::STATS_PERIOD`]).
pub const STATS_STALE: Duration = Duration::from_secs(3);

/// The supervisor could not run.
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    /// Ports or node.
    #[error(transparent)]
    Ipc(#[from] ipc::IpcError),
    /// Another supervisor owns the prefix.
    #[error("another `hde run` (pid {pid}) is already running with prefix {prefix:?}; stop it or use another --prefix")]
    AlreadyRunning {
        /// Its pid.
        pid: i32,
        /// The prefix.
        prefix: String,
    },
    /// A stage could not be started.
    #[error("cannot start `hde stage {stage}`: {reason}")]
    Spawn {
        /// The stage.
        stage: &'static str,
        /// Why.
        reason: String,
    },
    /// A stage died or did not report running during start-up.
    #[error("`hde stage {stage}` failed during start-up ({reason}); see its log above")]
    Startup {
        /// The stage.
        stage: &'static str,
        /// Exit status or timeout.
        reason: String,
    },
    /// The WaitSet failed.
    #[error("waitset: {0}")]
    WaitSet(String),
}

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
    /// Print the live line (at most once a second).
    pub live: bool,
}

struct Proc {
    stage: Stage,
    child: Option<Child>,
    started: Instant,
    restarts: u64,
    backoff: Duration,
    restart_at: Option<Instant>,
}

impl Proc {
    fn started(stage: Stage, child: Child, at: Instant, backoff: Duration) -> Proc {
        Proc {
            stage,
            child: Some(child),
            started: at,
            restarts: 0,
            backoff,
            restart_at: None,
        }
    }
}

/// Per-process counters from `stats`, summed over restarts.
#[derive(Default)]
struct StatsBook {
    latest: HashMap<u32, StageStats>,
    /// When each stage (by discriminant) last reported.
    seen_at: HashMap<u32, Instant>,
}

impl StatsBook {
    fn add(&mut self, s: StageStats) {
        self.seen_at.insert(s.stage, Instant::now());
        self.latest.insert(s.pid, s);
    }
    fn sum(&self, stage: Stage, f: impl Fn(&StageStats) -> u64) -> u64 {
        self.latest
            .values()
            .filter(|s| s.stage == stage as u32)
            .map(f)
            .sum()
    }
    fn state_of(&self, pid: u32) -> Option<StageState> {
        self.latest
            .get(&pid)
            .and_then(|s| StageState::from_u32(s.state))
    }
}

/// Removes the iceoryx2 resources of dead nodes in the instance's iceoryx2
/// domain; returns how many were cleaned. Every dead node is cleaned, not
/// only this instance's: a node whose process died (possibly while itself
/// cleaning, which leaves it without details) is the survivors' to remove.
/// Fails if a live supervisor owns the prefix.
pub fn clean_dead_nodes(cfg: &Config, check_supervisor: bool) -> Result<usize, SupervisorError> {
    let iox = ipc::iceoryx2_config(&cfg.instance.iceoryx2_prefix)?;
    let names = ServiceNames::new(&cfg.instance.prefix).map_err(|e| SupervisorError::Spawn {
        stage: "supervisor",
        reason: e.to_string(),
    })?;
    let supervisor_name = names.node("supervisor");
    let me = std::process::id() as i32;
    // First look, touch nothing: a live supervisor owns the domain's
    // clean-up (a node still being created can look dead from outside).
    if check_supervisor {
        let mut alive_supervisor = None;
        let _ = Node::<Svc>::list(&iox, |state| {
            if let NodeState::Alive(view) = &state {
                if let Some(d) = view.details() {
                    let pid = d.process_id().value();
                    if d.name().to_string() == supervisor_name && pid != me {
                        alive_supervisor = Some(pid);
                        return CallbackProgression::Stop;
                    }
                }
            }
            CallbackProgression::Continue
        });
        if let Some(pid) = alive_supervisor {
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
    // All ports are dropped when `supervise` returns, before the clean-up.
    let summary = supervise(opts, &notifier)?;
    clean_dead_nodes(cfg, false)?;
    let left = remaining_services(cfg);
    if !left.is_empty() {
        warn!(services = ?left, "services still exist after shutdown (another client of this prefix is running?)");
    }
    Ok(summary)
}

fn supervise(opts: &RunOptions, notifier: &Notifier) -> Result<Summary, SupervisorError> {
    let cfg = &opts.config;
    let node = ipc::node(cfg, "supervisor")?;
    let names = ServiceNames::new(&cfg.instance.prefix).map_err(|e| SupervisorError::Spawn {
        stage: "supervisor",
        reason: e.to_string(),
    })?;
    let stats_in = ipc::input::<StageStats, ()>(&node, &names.stats(), &open::STATS)?;
    let poses_in = ipc::input::<ActorPose, ()>(&node, &names.actor_pose(), &open::ACTOR_POSE)?;
    let truth_in =
        ipc::input::<GroundTruth, ()>(&node, &names.ground_truth(), &open::GROUND_TRUTH)?;
    let ws = WaitSetBuilder::new()
        .create::<Svc>()
        .map_err(|e| SupervisorError::WaitSet(format!("{e:?}")))?;
    let wse =
        |e: iceoryx2::waitset::WaitSetAttachmentError| SupervisorError::WaitSet(format!("{e:?}"));
    let sg = ws.attach_notification(&stats_in.listener).map_err(wse)?;
    let pg = ws.attach_notification(&poses_in.listener).map_err(wse)?;
    let tg = ws.attach_notification(&truth_in.listener).map_err(wse)?;
    // The tick bounds how late a dead stage is noticed and restarted: it
    // is part of every crash's pose gap, so it is short (a tick costs a
    // few `waitpid`s).
    let tick = ws.attach_interval(TICK).map_err(wse)?;

    let toml = cfg.to_toml();
    // The capture timeline's epoch, once the first capture reported it.
    let epoch = std::cell::Cell::new(None::<u64>);
    let spawn = |stage: Stage, restarts: u64| -> Result<Child, SupervisorError> {
        let mut cmd = Command::new(&opts.exe);
        cmd.arg("stage").arg(stage.name());
        match stage {
            Stage::Infer => {
                cmd.args(&opts.infer_args);
            }
            Stage::Detect => {
                cmd.args(&opts.detect_args);
            }
            _ => {}
        }
        cmd.env(CONFIG_ENV, &toml)
            .env(RESTARTS_ENV, restarts.to_string())
            .env_remove(EPOCH_ENV);
        // Only the main process talks to the service manager.
        for v in crate::notify::ENV_VARS {
            cmd.env_remove(v);
        }
        if let (Stage::Capture, Some(e)) = (stage, epoch.get()) {
            cmd.env(EPOCH_ENV, e.to_string());
        }
        child_of_supervisor(&mut cmd);
        cmd.spawn().map_err(|e| SupervisorError::Spawn {
            stage: stage.name(),
            reason: e.to_string(),
        })
    };
    // The annotator subscribes before the first frame is captured; it is
    // a helper, not a stage: never restarted, stopped last.
    let mut annotator = match &opts.annotate {
        None => None,
        Some(dir) => {
            let mut cmd = Command::new(&opts.exe);
            cmd.arg("annotate").arg(dir).env(CONFIG_ENV, &toml);
            for v in crate::notify::ENV_VARS {
                cmd.env_remove(v);
            }
            child_of_supervisor(&mut cmd);
            let child = cmd.spawn().map_err(|e| SupervisorError::Spawn {
                stage: "annotate",
                reason: e.to_string(),
            })?;
            info!(pid = child.id(), dir = %dir.display(), "annotator started");
            Some(child)
        }
    };

    let mut book = StatsBook::default();
    let mut rec = Recorder::default();
    let mut procs: Vec<Proc> = Vec::new();
    let start_timeout = Duration::from_millis(cfg.supervisor.start_timeout_ms);
    let min_backoff = Duration::from_millis(cfg.supervisor.restart_backoff_min_ms);
    let max_backoff = Duration::from_millis(cfg.supervisor.restart_backoff_max_ms);

    let drain_stats = |book: &mut StatsBook| {
        stats_in.drain_events();
        while let Ok(Some(s)) = stats_in.sub.receive() {
            let s = *s.payload();
            if s.stage == Stage::Capture as u32 && s.epoch_ns != 0 && epoch.get().is_none() {
                epoch.set(Some(s.epoch_ns));
            }
            book.add(s);
        }
    };

    // Start downstream first; each stage must report Running before the
    // next (upstream) one starts.
    let mut interrupted = false;
    for stage in start_order(cfg) {
        notify_status(notifier, &format!("starting stage {}", stage.name()));
        let mut child = spawn(stage, 0)?;
        let pid = child.id();
        let t0 = Instant::now();
        loop {
            let r = ws
                .wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Continue,
                    Duration::from_millis(50),
                )
                .map_err(|e| SupervisorError::WaitSet(format!("{e:?}")))?;
            if stop_requested(&ws, r) {
                interrupted = true;
            }
            drain_stats(&mut book);
            if book.state_of(pid) == Some(StageState::Running) {
                break;
            }
            if let Ok(Some(status)) = child.try_wait() {
                stop_all(&mut procs, cfg);
                let reason = if status.code() == Some(i32::from(crate::stages::SOURCE_FAILED_EXIT))
                {
                    format!("the source {} cannot be opened", cfg.source.uri)
                } else {
                    describe(status)
                };
                return Err(SupervisorError::Startup {
                    stage: stage.name(),
                    reason,
                });
            }
            if interrupted || t0.elapsed() > start_timeout {
                // SIGTERM, not SIGKILL: the stage holds the request until
                // its node and ports are complete, then exits cleanly.
                procs.push(Proc::started(stage, child, t0, min_backoff));
                notify_stopping(notifier, "stopping during start-up");
                stop_all(&mut procs, cfg);
                if interrupted {
                    return Ok(rec.summary(0, 0, 0));
                }
                return Err(SupervisorError::Startup {
                    stage: stage.name(),
                    reason: format!("no `running` report within {start_timeout:?}"),
                });
            }
        }
        info!(stage = stage.name(), pid, "stage running");
        procs.push(Proc::started(stage, child, Instant::now(), min_backoff));
    }
    info!(prefix = %cfg.instance.prefix, "pipeline running");

    let mut last_live = Instant::now();
    let mut live_poses = 0u64;
    let mut live_lat: Vec<u64> = Vec::new();
    let mut finished_at: Option<Instant> = None;
    let mut source_error: Option<String> = None;
    let mut last_pose_at = Instant::now();
    let mut watch = Watch::new(cfg.source.fps, notifier.watchdog_interval());
    notify_status(notifier, "all stages running; waiting for the first pose");
    loop {
        let mut woke_stats = false;
        let mut woke_poses = false;
        let mut woke_truth = false;
        let mut ticked = false;
        let r = ws
            .wait_and_process_once(|id| {
                woke_stats |= id.has_event_from(&sg);
                woke_poses |= id.has_event_from(&pg);
                woke_truth |= id.has_event_from(&tg);
                ticked |= id.has_event_from(&tick);
                CallbackProgression::Continue
            })
            .map_err(|e| SupervisorError::WaitSet(format!("{e:?}")))?;
        if stop_requested(&ws, r) {
            info!("stop requested");
            // Capture first, then let the frames already captured become
            // poses before the other stages stop: a stop loses nothing that
            // was seen. (The termination flag stays set, so this drains by
            // polling briefly instead of waiting on the WaitSet.)
            let stop_timeout = Duration::from_millis(cfg.supervisor.stop_timeout_ms);
            if let Some(p) = procs.iter_mut().find(|p| p.stage == Stage::Capture) {
                if let Some(mut c) = p.child.take() {
                    let _ = kill(Pid::from_raw(c.id() as i32), Signal::SIGTERM);
                    let t0 = Instant::now();
                    while matches!(c.try_wait(), Ok(None)) && t0.elapsed() < stop_timeout {
                        std::thread::sleep(Duration::from_millis(5));
                    }
                    if matches!(c.try_wait(), Ok(None)) {
                        let _ = c.kill();
                        let _ = c.wait();
                    }
                }
            }
            let t0 = Instant::now();
            let mut quiet_since = Instant::now();
            while t0.elapsed() < Duration::from_secs(2) {
                drain_stats(&mut book);
                let mut any = false;
                while let Ok(Some(p)) = poses_in.sub.receive() {
                    rec.pose(p.payload());
                    any = true;
                }
                if any {
                    quiet_since = Instant::now();
                }
                if unaccounted(&book, &rec) == 0
                    || quiet_since.elapsed() > Duration::from_millis(300)
                {
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            break;
        }
        if woke_truth {
            truth_in.drain_events();
            while let Ok(Some(t)) = truth_in.sub.receive() {
                rec.truth(*t.payload());
            }
        }
        if woke_stats {
            drain_stats(&mut book);
        }
        if woke_poses {
            poses_in.drain_events();
            let mut first_seq = None;
            while let Ok(Some(p)) = poses_in.sub.receive() {
                last_pose_at = Instant::now();
                first_seq.get_or_insert(p.meta.seq);
                if let Some(lat) = rec.pose(p.payload()) {
                    live_poses += 1;
                    live_lat.push(lat);
                }
            }
            if let Some(seq) = first_seq {
                watch.pose_arrived(unaccounted(&book, &rec));
                if !watch.ready {
                    watch.ready = true;
                    info!(seq, "pipeline ready: first pose received");
                    if let Err(e) = notifier.ready("running: first pose received") {
                        warn!(error = %e, error_kind = "notify", "cannot notify READY=1");
                    }
                }
            }
        }
        if !ticked {
            continue;
        }
        // Reap and restart.
        for p in procs.iter_mut() {
            let Some(child) = p.child.as_mut() else {
                if p.restart_at.is_some_and(|t| Instant::now() >= t) {
                    let cleaned = clean_dead_nodes(cfg, false).unwrap_or(0);
                    match spawn(p.stage, p.restarts) {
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
                            watch.error(format!("restart of {} failed: {e}", p.stage.name()));
                            p.restart_at = Some(Instant::now() + p.backoff);
                        }
                    }
                }
                continue;
            };
            let Ok(Some(status)) = child.try_wait() else {
                continue;
            };
            p.child = None;
            if p.stage == Stage::Capture && status.success() {
                info!("source finished");
                finished_at = Some(Instant::now());
                continue;
            }
            if p.stage == Stage::Capture
                && status.code() == Some(i32::from(crate::stages::SOURCE_FAILED_EXIT))
            {
                let e = format!(
                    "the source {} failed and cannot be restarted (see the capture log above)",
                    cfg.source.uri
                );
                error!(error_kind = "source_failed", "{e}; ending the run");
                watch.error(e.clone());
                source_error = Some(e);
                finished_at = Some(Instant::now());
                continue;
            }
            // A stage that ran a while has its back-off reset.
            if p.started.elapsed() > Duration::from_secs(10) {
                p.backoff = min_backoff;
            }
            p.restarts += 1;
            let status = describe(status);
            warn!(stage = p.stage.name(), status = %status, error_kind = "stage_died", restart_in_ms = p.backoff.as_millis() as u64, "stage died");
            watch.error(format!("stage {} died ({status})", p.stage.name()));
            p.restart_at = Some(Instant::now() + p.backoff);
            p.backoff = (p.backoff * 2).min(max_backoff);
        }
        let problem = pipeline_problem(
            &procs,
            &book,
            finished_at.is_some(),
            last_pose_at.elapsed(),
            unaccounted(&book, &rec),
            &watch,
        );
        watch.judge(problem, notifier);
        if last_live.elapsed() >= Duration::from_secs(1) {
            let secs = last_live.elapsed().as_secs_f64();
            let fps = live_poses as f64 / secs;
            let p50 = crate::ipc::quantile_of(&mut live_lat, 0.5) as f64 / 1000.0;
            let p99 = crate::ipc::quantile_of(&mut live_lat, 0.99) as f64 / 1000.0;
            let restarts: u64 = procs.iter().map(|p| p.restarts).sum();
            if opts.live {
                use std::io::Write as _;
                // Ignored on a closed stdout: the pipeline keeps running.
                let _ = writeln!(
                    std::io::stdout(),
                    "fps {:5.1}  latency p50 {:7.0} us  p99 {:7.0} us  poses {:6}  restarts {}",
                    fps,
                    p50,
                    p99,
                    rec.poses,
                    restarts
                );
            }
            notify_status(notifier, &watch.status_line(fps, p50, p99, restarts));
            live_poses = 0;
            live_lat.clear();
            last_live = Instant::now();
        }
        if let Some(t) = finished_at {
            // Drain: every frame accounted for, or the pipeline went quiet.
            let accounted = unaccounted(&book, &rec) == 0;
            let quiet = last_pose_at.elapsed() > Duration::from_millis(500)
                && t.elapsed() > Duration::from_millis(500);
            if accounted || quiet || t.elapsed() > Duration::from_secs(5) {
                break;
            }
        }
    }

    notify_stopping(
        notifier,
        if finished_at.is_some() {
            "source finished; stopping"
        } else {
            "stop requested; stopping"
        },
    );
    stop_all(&mut procs, cfg);
    if let Some(mut a) = annotator.take() {
        // It draws what it still holds, then exits.
        let _ = kill(Pid::from_raw(a.id() as i32), Signal::SIGTERM);
        let t0 = Instant::now();
        while matches!(a.try_wait(), Ok(None)) && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(10));
        }
        if matches!(a.try_wait(), Ok(None)) {
            warn!("the annotator did not stop within 10 s; killing it");
            let _ = a.kill();
            let _ = a.wait();
        }
    }
    // Final stats and poses published while stopping.
    drain_stats(&mut book);
    while let Ok(Some(p)) = poses_in.sub.receive() {
        rec.pose(p.payload());
    }
    let frames = frames_captured(&book, &rec);
    let restarts = procs.iter().map(|p| p.restarts).sum();
    let dropped = unaccounted(&book, &rec);
    let mut summary = rec.summary(frames, restarts, dropped);
    summary.source_error = source_error;
    summary.source_skipped = book.sum(Stage::Capture, |s| s.skipped);
    Ok(summary)
}

/// Makes a spawned process a well-behaved child of the supervisor: its own
/// process group (a terminal's Ctrl-C reaches only the supervisor, which
/// stops the stages in order), SIGTERM when the supervisor dies (even by
/// SIGKILL), and SIGINT/SIGTERM blocked until it installed its handler
/// (the mask survives exec).
fn child_of_supervisor(cmd: &mut Command) {
    let mask = crate::stages::termination_signals();
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            nix::unistd::setpgid(Pid::from_raw(0), Pid::from_raw(0))?;
            nix::sys::prctl::set_pdeathsig(Signal::SIGTERM)?;
            nix::sys::signal::sigprocmask(
                nix::sys::signal::SigmaskHow::SIG_BLOCK,
                Some(&mask),
                None,
            )?;
            Ok(())
        });
    }
}

/// Captured frames that are neither a pose sample nor deliberately skipped
/// yet (in flight, or lost).
fn unaccounted(book: &StatsBook, rec: &Recorder) -> u64 {
    frames_captured(book, rec).saturating_sub(rec.pose_samples + not_forwarded(book))
}

/// What the watchdog and `STATUS=` know between ticks.
struct Watch {
    /// `READY=1` was sent (the first pose arrived).
    ready: bool,
    /// Poses may pause this long before the pipeline counts as stuck.
    pose_stale: Duration,
    /// Frames that may be unaccounted for without a pose (stats arrive once
    /// a second, so counters of different stages disagree by up to that).
    slack: u64,
    /// [`unaccounted`] when the last pose arrived.
    unaccounted_at_pose: u64,
    /// Ping period; `None` when no watchdog is asked for.
    interval: Option<Duration>,
    last_ping: Option<Instant>,
    /// Why the pipeline is unhealthy, if it is.
    problem: Option<String>,
    /// The last error, for `STATUS=`.
    last_error: Option<(String, Instant)>,
}

impl Watch {
    fn new(fps: f64, interval: Option<Duration>) -> Watch {
        let period = Duration::from_secs_f64(1.0 / fps.max(0.001));
        Watch {
            ready: false,
            pose_stale: (period * 10).max(Duration::from_secs(1)),
            slack: (fps * 1.5).ceil() as u64 + 5,
            unaccounted_at_pose: 0,
            interval,
            last_ping: None,
            problem: None,
            last_error: None,
        }
    }

    fn pose_arrived(&mut self, unaccounted: u64) {
        self.unaccounted_at_pose = unaccounted;
    }

    fn error(&mut self, e: String) {
        self.last_error = Some((e, Instant::now()));
    }

    /// Records the health verdict of this tick; pings the watchdog while
    /// healthy (after `READY=1`) and logs each change.
    fn judge(&mut self, problem: Option<String>, notifier: &Notifier) {
        match (&self.problem, &problem) {
            (None, Some(p)) => {
                warn!(problem = %p, error_kind = "unhealthy", "pipeline unhealthy; watchdog pings paused");
                self.error(p.clone());
            }
            (Some(_), None) => info!("pipeline healthy again"),
            _ => {}
        }
        self.problem = problem;
        let (Some(interval), true, None) = (self.interval, self.ready, &self.problem) else {
            return;
        };
        if self.last_ping.is_some_and(|t| t.elapsed() < interval) {
            return;
        }
        self.last_ping = Some(Instant::now());
        if let Err(e) = notifier.watchdog() {
            warn!(error = %e, error_kind = "notify", "cannot notify WATCHDOG=1");
        }
    }

    fn status_line(&self, fps: f64, p50_us: f64, p99_us: f64, restarts: u64) -> String {
        let mut s = match (&self.problem, self.ready) {
            (Some(p), _) => format!("degraded: {p}"),
            (None, false) => "all stages running; waiting for the first pose".to_owned(),
            (None, true) => format!(
                "running: {fps:.1} fps, latency p50 {:.1} ms p99 {:.1} ms, {restarts} restarts",
                p50_us / 1000.0,
                p99_us / 1000.0
            ),
        };
        if let Some((e, at)) = &self.last_error {
            s.push_str(&format!(
                "; last error {:.0} s ago: {e}",
                at.elapsed().as_secs_f64()
            ));
        }
        s
    }
}

/// Why the pipeline is not healthy right now, or `None` when it is: every
/// stage process is alive and reporting, and poses flow, or the source is
/// legitimately idle (finished, or every frame since the last pose was
/// deliberately skipped, e.g. no actor in view).
fn pipeline_problem(
    procs: &[Proc],
    book: &StatsBook,
    source_finished: bool,
    pose_age: Duration,
    unaccounted: u64,
    watch: &Watch,
) -> Option<String> {
    if source_finished {
        return None;
    }
    for p in procs {
        if p.child.is_none() {
            return Some(format!(
                "stage {} is down (restart pending)",
                p.stage.name()
            ));
        }
    }
    for p in procs {
        // A restarted stage is judged from its start, not by its
        // predecessor's last report.
        let since = book
            .seen_at
            .get(&(p.stage as u32))
            .map_or(p.started, |&t| t.max(p.started))
            .elapsed();
        if since > STATS_STALE {
            return Some(format!(
                "stage {} sent no stats for {:.1} s (stuck?)",
                p.stage.name(),
                since.as_secs_f64()
            ));
        }
    }
    let grown = unaccounted.saturating_sub(watch.unaccounted_at_pose);
    if watch.ready && pose_age > watch.pose_stale && grown > watch.slack {
        return Some(format!(
            "no pose for {:.1} s while {grown} captured frames are unaccounted for",
            pose_age.as_secs_f64()
        ));
    }
    None
}

/// Whether a wait ended by SIGINT/SIGTERM (not by a stop and continue).
fn stop_requested(ws: &WaitSet<Svc>, r: WaitSetRunResult) -> bool {
    match r {
        WaitSetRunResult::TerminationRequest => true,
        WaitSetRunResult::Interrupt => crate::stages::termination_requested(ws),
        _ => false,
    }
}

fn notify_status(notifier: &Notifier, status: &str) {
    if let Err(e) = notifier.status(status) {
        warn!(error = %e, error_kind = "notify", "cannot notify STATUS=");
    }
}

fn notify_stopping(notifier: &Notifier, status: &str) {
    if let Err(e) = notifier.stopping(status) {
        warn!(error = %e, error_kind = "notify", "cannot notify STOPPING=1");
    }
}

/// Frames the stages deliberately did not turn into a pose sample (no actor,
/// a rejected box, a failed inference): not drops.
fn not_forwarded(book: &StatsBook) -> u64 {
    book.sum(Stage::Crop, |s| s.skipped + s.errors) + book.sum(Stage::Infer, |s| s.errors)
}

fn frames_captured(book: &StatsBook, rec: &Recorder) -> u64 {
    let from_stats = book.sum(Stage::Capture, |s| s.published);
    from_stats.max(rec.truth_count)
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!(
            "killed by {}",
            Signal::try_from(s)
                .map(|s| s.as_str())
                .unwrap_or("unknown signal")
        ),
        _ => "unknown status".into(),
    }
}

/// SIGTERM to every stage (upstream first), SIGKILL after the timeout.
fn stop_all(procs: &mut [Proc], cfg: &Config) {
    let timeout = Duration::from_millis(cfg.supervisor.stop_timeout_ms);
    for p in procs.iter().rev() {
        if let Some(c) = &p.child {
            let _ = kill(Pid::from_raw(c.id() as i32), Signal::SIGTERM);
        }
    }
    let t0 = Instant::now();
    for p in procs.iter_mut().rev() {
        let Some(mut c) = p.child.take() else {
            continue;
        };
        loop {
            match c.try_wait() {
                Ok(Some(_)) => break,
                Ok(None) if t0.elapsed() < timeout => std::thread::sleep(Duration::from_millis(10)),
                _ => {
                    warn!(stage = p.stage.name(), "did not stop in time; killing");
                    let _ = c.kill();
                    let _ = c.wait();
                    break;
                }
            }
        }
    }
}
