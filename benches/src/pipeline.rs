//! A real `hde run` started by a harness (the end-to-end benchmark, the
//! soak): its own instance prefix and private iceoryx2 domain, the config in
//! a temporary file, the harness subscribed to `actor_pose` and `stats`
//! before the pipeline starts (so no pose is missed), SIGTERM to the
//! pipeline if the harness dies, and nothing left behind when it is dropped.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};

use hde_config::Config;
use hde_daemon::ipc::{self, Input, Svc};
use hde_shm_types::{open, ActorPose, ServiceNames, StageStats};
use iceoryx2::node::Node;

use crate::measure;

/// Starting, watching or stopping the pipeline failed.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The process or its files.
    #[error("hde run: {0}")]
    Run(String),
    /// The harness's own ports.
    #[error("iceoryx2: {0}")]
    Iceoryx(String),
}

fn run_err(e: impl std::fmt::Display) -> PipelineError {
    PipelineError::Run(e.to_string())
}

fn iox(e: impl std::fmt::Debug) -> PipelineError {
    PipelineError::Iceoryx(format!("{e:?}"))
}

/// The harness's ports into the instance.
pub struct Ports {
    /// Every pose, in order (queue of 16).
    pub poses: Input<ActorPose, ()>,
    /// The stages' stats.
    pub stats: Input<StageStats, ()>,
    _node: Node<Svc>,
}

/// A running `hde run`.
pub struct Pipeline {
    /// The instance's configuration.
    pub cfg: Config,
    // Fields drop in this order after `Drop::drop` stopped the child: the
    // ports first, then the folder and what iceoryx2 keeps per domain.
    ports: Ports,
    child: Child,
    _leftovers: Leftovers,
}

/// Removes the instance's folder and iceoryx2 domain files when dropped
/// (after the ports that use them).
struct Leftovers {
    dir: PathBuf,
    iceoryx2_prefix: String,
}

impl Drop for Leftovers {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
        measure::remove_domain(&self.iceoryx2_prefix);
    }
}

/// The configuration of a harness instance: prefix, a private iceoryx2
/// domain, frame rate and replay set.
pub fn instance_config(prefix: &str, fps: f64, prerender: u32) -> Config {
    let mut cfg = Config::default();
    cfg.instance.prefix = prefix.to_owned();
    cfg.instance.iceoryx2_prefix = format!("{prefix}_");
    cfg.source.fps = fps;
    cfg.synthetic.prerender = prerender;
    cfg
}

impl Pipeline {
    /// Subscribes, then starts `hde run --config <cfg> --quiet <args>` with
    /// `HDE_LOG=log`.
    pub fn start<S: AsRef<OsStr>>(
        hde: &Path,
        cfg: Config,
        args: &[S],
        log: &str,
    ) -> Result<Pipeline, PipelineError> {
        let dir = std::env::temp_dir().join(format!("{}-harness", cfg.instance.prefix));
        std::fs::create_dir_all(&dir).map_err(run_err)?;
        let path = dir.join("hde.toml");
        std::fs::write(&path, cfg.to_toml()).map_err(run_err)?;
        let node = ipc::node(&cfg, "harness").map_err(iox)?;
        let names = ServiceNames::new(&cfg.instance.prefix).map_err(iox)?;
        let ports = Ports {
            poses: ipc::input(&node, &names.actor_pose(), &open::ACTOR_POSE).map_err(iox)?,
            stats: ipc::input(&node, &names.stats(), &open::STATS).map_err(iox)?,
            _node: node,
        };
        let mut cmd = Command::new(hde);
        measure::stop_with_parent(&mut cmd);
        let child = cmd
            .arg("run")
            .arg("--config")
            .arg(&path)
            .arg("--quiet")
            .args(args)
            .env("HDE_LOG", log)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(run_err)?;
        let leftovers = Leftovers {
            dir,
            iceoryx2_prefix: cfg.instance.iceoryx2_prefix.clone(),
        };
        Ok(Pipeline {
            cfg,
            ports,
            child,
            _leftovers: leftovers,
        })
    }

    /// The harness's ports.
    pub fn ports(&self) -> &Ports {
        &self.ports
    }

    /// The supervisor's pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The supervisor and its stage children as (name, pid).
    pub fn processes(&self) -> Vec<(String, u32)> {
        let sup = self.pid();
        let mut v = vec![("supervisor".to_owned(), sup)];
        for (pid, cmd) in measure::children(sup) {
            let name = cmd
                .split_whitespace()
                .skip_while(|a| *a != "stage")
                .nth(1)
                .unwrap_or("child")
                .to_owned();
            v.push((name, pid));
        }
        v
    }

    /// The exit status, if the supervisor has exited.
    pub fn exited(&mut self) -> Result<Option<ExitStatus>, PipelineError> {
        self.child.try_wait().map_err(run_err)
    }

    /// Asks the supervisor to stop (SIGTERM).
    pub fn terminate(&self) -> Result<(), PipelineError> {
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(self.pid() as i32),
            nix::sys::signal::Signal::SIGTERM,
        )
        .map_err(run_err)
    }

    /// Waits for the supervisor to exit and returns the summary JSON it
    /// printed; an unsuccessful exit is an error.
    pub fn finish(&mut self) -> Result<serde_json::Value, PipelineError> {
        let status = self.child.wait().map_err(run_err)?;
        let mut out = String::new();
        if let Some(mut so) = self.child.stdout.take() {
            use std::io::Read;
            let _ = so.read_to_string(&mut out);
        }
        if !status.success() {
            return Err(PipelineError::Run(format!("exited with {status}")));
        }
        out.lines()
            .rev()
            .find_map(|l| serde_json::from_str(l).ok())
            .ok_or_else(|| PipelineError::Run(format!("no summary JSON in its output: {out:?}")))
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        // A pipeline still running here is an error path: stop it.
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        // Then the fields: the ports, then the leftovers.
    }
}
