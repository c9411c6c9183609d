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
use crate::summary::{Recorder, Summary};

/// Stages in start order (downstream first).
pub const START_ORDER: [Stage; 4] = [Stage::Raycast, Stage::Infer, Stage::Crop, Stage::Capture];

/// Environment variable carrying the effective config (TOML) to stages.
pub const CONFIG_ENV: &str = "HDE_CONFIG_TOML";
/// Environment variable carrying the run's timeline epoch to capture.
pub const EPOCH_ENV: &str = "HDE_EPOCH_NS";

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
}

impl StatsBook {
    fn add(&mut self, s: StageStats) {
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
/// the summary.
pub fn run(opts: &RunOptions) -> Result<Summary, SupervisorError> {
    let cfg = &opts.config;
    let cleaned = clean_dead_nodes(cfg, true)?;
    if cleaned > 0 {
        info!(
            cleaned,
            "removed resources of dead nodes from an earlier run"
        );
    }
    // All ports are dropped when `supervise` returns, before the clean-up.
    let summary = supervise(opts)?;
    clean_dead_nodes(cfg, false)?;
    let left = remaining_services(cfg);
    if !left.is_empty() {
        warn!(services = ?left, "services still exist after shutdown (another client of this prefix is running?)");
    }
    Ok(summary)
}

fn supervise(opts: &RunOptions) -> Result<Summary, SupervisorError> {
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
    let tick = ws
        .attach_interval(Duration::from_millis(100))
        .map_err(wse)?;

    let toml = cfg.to_toml();
    // The capture timeline's epoch, once the first capture reported it.
    let epoch = std::cell::Cell::new(None::<u64>);
    let spawn = |stage: Stage| -> Result<Child, SupervisorError> {
        let mut cmd = Command::new(&opts.exe);
        cmd.arg("stage").arg(stage.name());
        if stage == Stage::Infer {
            cmd.args(&opts.infer_args);
        }
        cmd.env(CONFIG_ENV, &toml).env_remove(EPOCH_ENV);
        if let (Stage::Capture, Some(e)) = (stage, epoch.get()) {
            cmd.env(EPOCH_ENV, e.to_string());
        }
        let mask = crate::stages::termination_signals();
        // SAFETY: only async-signal-safe calls between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                // Own process group: a terminal's Ctrl-C reaches only the
                // supervisor, which stops the stages in order.
                nix::unistd::setpgid(Pid::from_raw(0), Pid::from_raw(0))?;
                // Stop with the supervisor, even if it is SIGKILLed.
                nix::sys::prctl::set_pdeathsig(Signal::SIGTERM)?;
                // Start with SIGINT/SIGTERM blocked (the mask survives exec);
                // the stage unblocks them once iceoryx2 handles them.
                nix::sys::signal::sigprocmask(
                    nix::sys::signal::SigmaskHow::SIG_BLOCK,
                    Some(&mask),
                    None,
                )?;
                Ok(())
            });
        }
        cmd.spawn().map_err(|e| SupervisorError::Spawn {
            stage: stage.name(),
            reason: e.to_string(),
        })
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
    for stage in START_ORDER {
        let mut child = spawn(stage)?;
        let pid = child.id();
        let t0 = Instant::now();
        loop {
            let r = ws
                .wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Continue,
                    Duration::from_millis(50),
                )
                .map_err(|e| SupervisorError::WaitSet(format!("{e:?}")))?;
            if matches!(
                r,
                WaitSetRunResult::Interrupt | WaitSetRunResult::TerminationRequest
            ) {
                interrupted = true;
            }
            drain_stats(&mut book);
            if book.state_of(pid) == Some(StageState::Running) {
                break;
            }
            if let Ok(Some(status)) = child.try_wait() {
                stop_all(&mut procs, cfg);
                return Err(SupervisorError::Startup {
                    stage: stage.name(),
                    reason: describe(status),
                });
            }
            if interrupted || t0.elapsed() > start_timeout {
                // SIGTERM, not SIGKILL: the stage holds the request until
                // its node and ports are complete, then exits cleanly.
                procs.push(Proc::started(stage, child, t0, min_backoff));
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
    let mut last_pose_at = Instant::now();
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
        if matches!(
            r,
            WaitSetRunResult::Interrupt | WaitSetRunResult::TerminationRequest
        ) {
            info!("stop requested");
            break;
        }
        if woke_truth {
            truth_in.drain_events();
            while let Ok(Some(t)) = truth_in.sub.receive() {
                rec.truth(*t.payload());
            }
        }
        if woke_poses {
            poses_in.drain_events();
            while let Ok(Some(p)) = poses_in.sub.receive() {
                last_pose_at = Instant::now();
                if let Some(lat) = rec.pose(p.payload()) {
                    live_poses += 1;
                    live_lat.push(lat);
                }
            }
        }
        if woke_stats {
            drain_stats(&mut book);
        }
        if !ticked {
            continue;
        }
        // Reap and restart.
        for p in procs.iter_mut() {
            let Some(child) = p.child.as_mut() else {
                if p.restart_at.is_some_and(|t| Instant::now() >= t) {
                    let cleaned = clean_dead_nodes(cfg, false).unwrap_or(0);
                    match spawn(p.stage) {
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
                            error!(error = %e, "restart failed; retrying");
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
            // A stage that ran a while has its back-off reset.
            if p.started.elapsed() > Duration::from_secs(10) {
                p.backoff = min_backoff;
            }
            p.restarts += 1;
            warn!(stage = p.stage.name(), status = %describe(status), restart_in_ms = p.backoff.as_millis() as u64, "stage died");
            p.restart_at = Some(Instant::now() + p.backoff);
            p.backoff = (p.backoff * 2).min(max_backoff);
        }
        if opts.live && last_live.elapsed() >= Duration::from_secs(1) {
            let secs = last_live.elapsed().as_secs_f64();
            let p50 = crate::ipc::quantile_of(&mut live_lat, 0.5) as f64 / 1000.0;
            let p99 = crate::ipc::quantile_of(&mut live_lat, 0.99) as f64 / 1000.0;
            let restarts: u64 = procs.iter().map(|p| p.restarts).sum();
            println!(
                "fps {:5.1}  latency p50 {:7.0} us  p99 {:7.0} us  poses {:6}  restarts {}",
                live_poses as f64 / secs,
                p50,
                p99,
                rec.poses,
                restarts
            );
            live_poses = 0;
            live_lat.clear();
            last_live = Instant::now();
        }
        if let Some(t) = finished_at {
            // Drain: every frame accounted for, or the pipeline went quiet.
            let accounted = rec.pose_samples + not_forwarded(&book) >= frames_captured(&book, &rec);
            let quiet = last_pose_at.elapsed() > Duration::from_millis(500)
                && t.elapsed() > Duration::from_millis(500);
            if accounted || quiet || t.elapsed() > Duration::from_secs(5) {
                break;
            }
        }
    }

    stop_all(&mut procs, cfg);
    // Final stats and poses published while stopping.
    drain_stats(&mut book);
    while let Ok(Some(p)) = poses_in.sub.receive() {
        rec.pose(p.payload());
    }
    let frames = frames_captured(&book, &rec);
    let restarts = procs.iter().map(|p| p.restarts).sum();
    let dropped = frames.saturating_sub(rec.pose_samples + not_forwarded(&book));
    Ok(rec.summary(frames, restarts, dropped))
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
