//! Helpers for the multi-process tests: a private hde instance per test
//! (unique service prefix and iceoryx2 file prefix, so parallel tests never
//! collide), the real `hde` binary, and the check that nothing is left in
//! `/dev/shm` or `/tmp/iceoryx2` afterwards.
//!
//! The binaries are the ones `make test` builds (`cargo build --release
//! --bins --examples`) next to the test executable.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use hde_shm_types::open;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

/// The build's output folder (`target/<profile>`).
pub fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test>-<hash>
    exe.parent()
        .and_then(Path::parent)
        .expect("test executable lives in target/<profile>/deps")
        .to_path_buf()
}

/// Path of a built binary; panics with the command that builds it.
pub fn binary(rel: &str) -> PathBuf {
    let p = target_dir().join(rel);
    assert!(
        p.is_file(),
        "{} is missing: run `make test` (or `cargo build --release --workspace --bins --examples`) first",
        p.display()
    );
    p
}

/// The `hde` binary.
pub fn hde() -> PathBuf {
    binary("hde")
}

/// An empty scratch folder `hde-<kind>-<tag>-<pid>` in the temp dir (what
/// was there from an earlier run removed).
pub fn scratch_dir(kind: &str, tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hde-{kind}-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create a scratch folder");
    d
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ lives in the repository")
        .to_path_buf()
}

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// One private hde instance.
pub struct Instance {
    /// Service-name prefix.
    pub prefix: String,
    /// iceoryx2 file prefix (a private iceoryx2 domain).
    pub iox_prefix: String,
    /// Config file of the instance.
    pub config: PathBuf,
    dir: PathBuf,
}

impl Instance {
    /// A new instance whose config has `extra` TOML appended (sections
    /// other than `[instance]`). Its `[supervisor]` table, if any, replaces
    /// the default one (restart back-off from 50 ms).
    pub fn new(tag: &str, extra: &str) -> Instance {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let prefix = format!("t{pid}_{n}_{tag}");
        let iox_prefix = format!("hdet{pid}x{n}_");
        let dir = std::env::temp_dir().join(format!("hde-test-{pid}-{n}"));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let config = dir.join("hde.toml");
        let supervisor = if extra.contains("[supervisor]") {
            ""
        } else {
            "[supervisor]\nrestart_backoff_min_ms = 50\n\n"
        };
        let text = format!(
            "[instance]\nprefix = \"{prefix}\"\niceoryx2_prefix = \"{iox_prefix}\"\n\n\
             {supervisor}{extra}"
        );
        std::fs::write(&config, text).expect("write config");
        Instance {
            prefix,
            iox_prefix,
            config,
            dir,
        }
    }

    /// `hde <args> --config <this instance's config>` as a command, run from
    /// the repository root (so the model and runtime are found there).
    pub fn hde(&self, args: &[&str]) -> Command {
        let mut c = Command::new(hde());
        c.args(args)
            .arg("--config")
            .arg(&self.config)
            .current_dir(repo_root())
            .env_remove("HDE_CONFIG_TOML")
            .env_remove("HDE_CONFIG");
        c
    }

    /// `hde run --quiet ARGS` of this instance inside a private mount
    /// namespace (`unshare -m`), under the shell `script`, which gets
    /// `arg0` as `$0` and the hde command line as `"$@"`: it mounts what
    /// the test needs (a small tmpfs), runs `"$@"`, and may look at what
    /// is left before the namespace goes. Needs root or CAP_SYS_ADMIN.
    pub fn run_in_mount_namespace(
        &self,
        script: &str,
        arg0: &std::ffi::OsStr,
        args: &[&str],
    ) -> Output {
        Command::new("unshare")
            .args(["-m", "sh", "-c", script])
            .arg(arg0)
            .arg(hde())
            .args(["run", "--quiet"])
            .args(args)
            .arg("--config")
            .arg(&self.config)
            .current_dir(repo_root())
            .env_remove("HDE_CONFIG_TOML")
            .env_remove("HDE_CONFIG")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .output()
            .expect("run hde under unshare")
    }

    /// `hde run --quiet ARGS` of this instance, not started.
    fn run_command(&self, args: &[&str]) -> Command {
        let mut all = vec!["run", "--quiet"];
        all.extend_from_slice(args);
        self.hde(&all)
    }

    /// Runs `hde run --quiet ARGS` to completion, stdout and stderr
    /// captured, whatever its status.
    pub fn run_output(&self, args: &[&str]) -> Output {
        self.run_command(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .output()
            .expect("start hde run")
    }

    /// Runs `hde run --frames N` to completion; it must succeed.
    pub fn run_frames(&self, frames: u64, extra_args: &[&str]) -> (serde_json::Value, Output) {
        let n = frames.to_string();
        let mut args = vec!["--frames", n.as_str()];
        args.extend_from_slice(extra_args);
        let out = self.run_output(&args);
        assert!(
            out.status.success(),
            "hde run failed: {}\nstdout:\n{}\nstderr:\n{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        (summary_of(&out), out)
    }

    /// Starts `hde run` (no frame limit) in the background.
    pub fn spawn_run(&self, extra_args: &[&str]) -> Child {
        self.run_command(extra_args)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start hde run")
    }

    /// Starts `hde run --quiet ARGS` with its stdout piped and its stderr
    /// read to the end by a thread, whose result is the run's log.
    pub fn spawn_run_logged(&self, args: &[&str]) -> (Child, std::thread::JoinHandle<String>) {
        let mut run = self
            .run_command(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start hde run");
        let mut err = run.stderr.take().expect("piped stderr");
        let log = std::thread::spawn(move || {
            let mut s = String::new();
            std::io::Read::read_to_string(&mut err, &mut s).expect("read hde's stderr");
            s
        });
        (run, log)
    }

    /// An iceoryx2 node in this instance's domain, for reading the
    /// pipeline's services beside it.
    pub fn node(&self) -> Node<ipc::Service> {
        NodeBuilder::new()
            .config(&self.iox_config())
            .create::<ipc::Service>()
            .expect("iceoryx2 node")
    }

    /// A planner's pose subscriber on this instance (stale after 200 ms).
    pub fn client(&self) -> hde_client::PoseSubscriber {
        self.client_builder().create().expect("pose client")
    }

    /// The builder of [`client`](Self::client), for other settings.
    pub fn client_builder(&self) -> hde_client::PoseSubscriberBuilder {
        hde_client::PoseSubscriber::builder()
            .prefix(&self.prefix)
            .iceoryx2_prefix(&self.iox_prefix)
    }

    /// The iceoryx2 configuration of this instance's domain.
    pub fn iox_config(&self) -> iceoryx2::config::Config {
        open::iceoryx2_config(&self.iox_prefix).expect("iceoryx2 config")
    }

    /// Pid of the live process whose node is `<prefix>/<role>`.
    pub fn pid_of(&self, role: &str) -> Option<i32> {
        let name = format!("{}/{role}", self.prefix);
        let mut pid = None;
        let _ = Node::<ipc::Service>::list(&self.iox_config(), |s| {
            if let NodeState::Alive(v) = s {
                if let Some(d) = v.details() {
                    if d.name().to_string() == name {
                        pid = Some(d.process_id().value());
                        return CallbackProgression::Stop;
                    }
                }
            }
            CallbackProgression::Continue
        });
        pid
    }

    /// Waits until `role`'s node is alive with a pid other than `not`.
    pub fn wait_pid(&self, role: &str, not: Option<i32>, timeout: Duration) -> Option<i32> {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if let Some(p) = self.pid_of(role).filter(|&p| Some(p) != not) {
                return Some(p);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// Files of this instance's iceoryx2 domain still on disk, other than
    /// iceoryx2's persistent per-domain node counter (`*.global_mgmt`).
    pub fn leftovers(&self) -> Vec<PathBuf> {
        let mut found = Vec::new();
        for dir in [
            "/dev/shm",
            "/tmp/iceoryx2",
            "/tmp/iceoryx2/nodes",
            "/tmp/iceoryx2/services",
        ] {
            let Ok(rd) = std::fs::read_dir(dir) else {
                continue;
            };
            for e in rd.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.contains(&self.iox_prefix) && !name.ends_with(".global_mgmt") {
                    found.push(e.path());
                }
            }
        }
        // Node directories are named by node id: check their contents too.
        if let Ok(rd) = std::fs::read_dir("/tmp/iceoryx2/nodes") {
            for e in rd.flatten() {
                if let Ok(inner) = std::fs::read_dir(e.path()) {
                    for f in inner.flatten() {
                        if f.file_name().to_string_lossy().contains(&self.iox_prefix) {
                            found.push(f.path());
                        }
                    }
                }
            }
        }
        found
    }

    /// Services of this instance that still exist.
    pub fn remaining_services(&self) -> Vec<String> {
        let mut left = Vec::new();
        let _ = <ipc::Service as iceoryx2::service::Service>::list(&self.iox_config(), |s| {
            left.push(s.static_details.name().to_string());
            CallbackProgression::Continue
        });
        left
    }

    /// `(node id, name)` of the live nodes of the domain.
    pub fn node_ids(&self) -> Vec<(String, String)> {
        let mut v = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.iox_config(), |s| {
            if let NodeState::Alive(n) = &s {
                let name = n
                    .details()
                    .as_ref()
                    .map(|d| d.name().to_string())
                    .unwrap_or_default();
                v.push((format!("{}", n.id().value()), name));
            }
            CallbackProgression::Continue
        });
        v
    }

    /// Every node of the domain as `(state, name)`, for failure messages.
    pub fn node_states(&self) -> Vec<(String, String)> {
        let mut v = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.iox_config(), |s| {
            let (k, name) = match &s {
                NodeState::Alive(n) => {
                    ("alive", n.details().as_ref().map(|d| d.name().to_string()))
                }
                NodeState::Dead(n) => ("dead", n.details().as_ref().map(|d| d.name().to_string())),
                NodeState::Inaccessible(_) => ("inaccessible", None),
                NodeState::Undefined(_) => ("undefined", None),
            };
            v.push((k.to_owned(), name.unwrap_or_default()));
            CallbackProgression::Continue
        });
        v
    }

    /// Asserts nothing of the instance is left, then removes the domain's
    /// node counter (no process of this private domain runs any more).
    /// [`Instance::assert_clean`] once the instance's processes had up to
    /// `timeout` to go (a process that exited a moment ago may still be
    /// removing its files): polls, and asserts on what is left at the end.
    pub fn assert_clean_within(&self, timeout: Duration) {
        let t0 = std::time::Instant::now();
        while t0.elapsed() < timeout
            && !(self.remaining_services().is_empty() && self.leftovers().is_empty())
        {
            std::thread::sleep(Duration::from_millis(20));
        }
        self.assert_clean();
    }

    pub fn assert_clean(&self) {
        let services = self.remaining_services();
        assert!(services.is_empty(), "services left behind: {services:?}");
        let files = self.leftovers();
        assert!(
            files.is_empty(),
            "files left behind: {files:?}; nodes: {:?}",
            self.node_states()
        );
    }
}

/// The pids of the processes whose command line names `needle`.
fn processes_naming(needle: &str) -> Vec<i32> {
    let Ok(rd) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let me = std::process::id() as i32;
    rd.flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<i32>().ok())
        .filter(|&pid| pid != me)
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .is_ok_and(|c| String::from_utf8_lossy(&c).contains(needle))
        })
        .collect()
}

impl Drop for Instance {
    fn drop(&mut self) {
        // A test that failed half-way may leave its `hde run` behind: stop
        // it (it stops its stages), so it does not load the tests after it.
        let config = self.config.display().to_string();
        let left = processes_naming(&config);
        for &pid in &left {
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(pid),
                nix::sys::signal::Signal::SIGTERM,
            );
        }
        let t0 = Instant::now();
        while !processes_naming(&config).is_empty() && t0.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(50));
        }
        for pid in processes_naming(&config) {
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(pid),
                nix::sys::signal::Signal::SIGKILL,
            );
        }
        let _ = std::fs::remove_dir_all(&self.dir);
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with(&self.iox_prefix) && name.ends_with(".global_mgmt") {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }
}

/// A subscriber to one of the pipeline's pub-sub services, opened with
/// the service's own settings and buffer.
pub fn subscribe<P>(
    node: &Node<ipc::Service>,
    name: &str,
    spec: &open::ServiceSpec,
) -> iceoryx2::port::subscriber::Subscriber<ipc::Service, P, ()>
where
    P: std::fmt::Debug + ZeroCopySend + 'static,
{
    open::pubsub::<P>(node, name, spec)
        .expect("open the service")
        .subscriber_builder()
        .buffer_size(spec.buffer)
        .create()
        .expect("subscriber")
}

/// Sends `sig` to `pid`.
pub fn signal(pid: i32, sig: nix::sys::signal::Signal) {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), sig).expect("signal");
}

/// Waits for a child with a timeout; kills it on timeout and panics.
pub fn wait_with_timeout(child: &mut Child, timeout: Duration) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("wait") {
            return s;
        }
        if t0.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            panic!("process did not exit within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Asserts that a finished run's summary `s` counted `frames` frames, no
/// restart, and at least `min_poses` poses, each frame a pose or counted:
/// the pipeline keeps up by dropping (and counts what it dropped), so a
/// test asserts the accounting and a share of poses, not the machine's
/// spare CPU.
pub fn assert_accounted(s: &serde_json::Value, frames: u64, min_poses: u64) {
    assert_eq!(s["frames"], frames, "{s}");
    assert_eq!(s["restarts"], 0, "{s}");
    let (poses, dropped) = (
        s["poses"].as_u64().unwrap_or(0),
        s["dropped"].as_u64().unwrap_or(u64::MAX),
    );
    assert!(poses >= min_poses, "{poses} poses of {frames} frames: {s}");
    assert!(
        poses.saturating_add(dropped) <= frames,
        "more poses and drops than frames: {s}"
    );
}

/// The summary JSON of a finished `hde run`: the last line of its stdout.
pub fn summary_of(out: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(last).unwrap_or_else(|e| {
        panic!(
            "last line {last:?} is not JSON: {e}\nstderr:\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// Reads the last line of a finished child's stdout as JSON.
pub fn last_json_line(child: &mut Child) -> serde_json::Value {
    use std::io::Read;
    let mut s = String::new();
    child
        .stdout
        .take()
        .expect("stdout piped")
        .read_to_string(&mut s)
        .expect("read stdout");
    let last = s.lines().last().unwrap_or_default().to_owned();
    serde_json::from_str(&last)
        .unwrap_or_else(|e| panic!("last line {last:?} is not JSON: {e}\n{s}"))
}

/// The children of `parent` as `(pid, argv)`, read from `/proc`.
pub fn children_of(parent: i32) -> Vec<(i32, Vec<String>)> {
    let mut found = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else {
        return found;
    };
    for e in rd.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // "pid (comm) state ppid ...": comm may hold spaces and parentheses.
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<i32>().ok());
        if ppid != Some(parent) {
            continue;
        }
        let argv = std::fs::read(format!("/proc/{pid}/cmdline"))
            .unwrap_or_default()
            .split(|&b| b == 0)
            .filter(|a| !a.is_empty())
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        found.push((pid, argv));
    }
    found
}

/// Pid of the `hde stage <stage>` process that is a child of `supervisor`.
pub fn stage_child(supervisor: i32, stage: &str) -> Option<i32> {
    children_of(supervisor)
        .into_iter()
        .find(|(_, argv)| argv.get(1..3) == Some(&["stage".to_owned(), stage.to_owned()][..]))
        .map(|(pid, _)| pid)
}
