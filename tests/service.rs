//! `hde run` as a systemd service: the sd_notify protocol spoken through a
//! real datagram socket in `NOTIFY_SOCKET` (READY=1 once the first pose went
//! through, WATCHDOG=1 only while the pipeline is healthy, STATUS=, and
//! STOPPING=1 on SIGTERM).

use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use hde_integration_tests::{last_json_line, signal, stage_child, wait_with_timeout, Instance};
use nix::sys::signal::Signal;

/// A fake service manager: every datagram received, with its arrival time.
struct Manager {
    path: PathBuf,
    rx: mpsc::Receiver<(Instant, String)>,
    log: Vec<(Instant, String)>,
}

impl Manager {
    fn bind(tag: &str) -> Manager {
        let path = std::env::temp_dir().join(format!("hde-{tag}-{}.sock", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let sock = UnixDatagram::bind(&path).expect("bind notify socket");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 4096];
            // Ends when the test drops the receiver.
            while let Ok(n) = sock.recv(&mut buf) {
                let msg = String::from_utf8_lossy(&buf[..n]).into_owned();
                if tx.send((Instant::now(), msg)).is_err() {
                    break;
                }
            }
        });
        Manager {
            path,
            rx,
            log: Vec::new(),
        }
    }

    /// Waits up to `timeout` for a datagram with the line `line`; returns
    /// its arrival time.
    fn wait_for(&mut self, line: &str, timeout: Duration) -> Option<Instant> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let (at, msg) = self.rx.recv_timeout(left).ok()?;
            self.log.push((at, msg.clone()));
            if msg.lines().any(|l| l == line) {
                return Some(at);
            }
        }
    }

    /// Collects datagrams for `d`.
    fn collect(&mut self, d: Duration) -> Vec<(Instant, String)> {
        let deadline = Instant::now() + d;
        let mut got = Vec::new();
        while let Ok(m) = self
            .rx
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
        {
            self.log.push(m.clone());
            got.push(m);
        }
        got
    }

    /// Waits until no `WATCHDOG=1` arrived for `quiet`, for at most
    /// `timeout`; returns when the silence began.
    fn wait_for_silence(&mut self, quiet: Duration, timeout: Duration) -> Option<Instant> {
        let t0 = Instant::now();
        let mut since = Instant::now();
        while t0.elapsed() < timeout {
            match self.rx.recv_timeout(Duration::from_millis(100)) {
                Ok((at, msg)) => {
                    if msg.lines().any(|l| l == "WATCHDOG=1") {
                        since = at;
                    }
                    self.log.push((at, msg));
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => return None,
            }
            if since.elapsed() >= quiet {
                return Some(since);
            }
        }
        None
    }

    fn statuses(&self) -> Vec<&str> {
        self.log
            .iter()
            .flat_map(|(_, m)| m.lines())
            .filter_map(|l| l.strip_prefix("STATUS="))
            .collect()
    }

    fn dump(&self) -> String {
        self.log
            .iter()
            .map(|(_, m)| m.replace('\n', " | "))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

impl Drop for Manager {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The tests of this file each run a whole pipeline; one at a time keeps
/// their timing sane on a 2-core machine.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn pings(msgs: &[(Instant, String)]) -> usize {
    msgs.iter()
        .filter(|(_, m)| m.lines().any(|l| l == "WATCHDOG=1"))
        .count()
}

#[test]
fn ready_watchdog_while_healthy_silence_while_stuck_and_stopping() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let inst = Instance::new("notify", "");
    let mut mgr = Manager::bind("notify");
    // A 2 s watchdog: the supervisor pings every 500 ms while healthy.
    let mut run = inst
        .hde(&["run", "--quiet"])
        .env("NOTIFY_SOCKET", &mgr.path)
        .env("WATCHDOG_USEC", "2000000")
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("start hde run");
    let sup = run.id() as i32;

    // READY=1 once every stage is connected and the first pose arrived.
    let ready = mgr.wait_for("READY=1", Duration::from_secs(60));
    assert!(ready.is_some(), "no READY=1:\n{}", mgr.dump());
    for stage in ["capture", "crop", "infer", "raycast"] {
        assert!(
            stage_child(sup, stage).is_some(),
            "READY=1 before stage {stage} ran"
        );
    }
    assert_eq!(
        pings(&mgr.log),
        0,
        "WATCHDOG=1 before READY=1:\n{}",
        mgr.dump()
    );

    // Healthy: pings keep coming (8 expected in 4 s; a loaded machine may
    // delay some) and STATUS= carries the frame rate.
    let healthy = mgr.collect(Duration::from_secs(4));
    assert!(
        pings(&healthy) >= 3,
        "only {} pings in 4 s while healthy:\n{}",
        pings(&healthy),
        mgr.dump()
    );
    assert!(
        mgr.statuses().iter().any(|s| s.contains("fps")),
        "no STATUS= with fps:\n{}",
        mgr.dump()
    );

    // A stuck stage: infer (a child of the supervisor) is frozen; poses
    // stop, its stats stop, and the pings must stop.
    let infer = stage_child(sup, "infer").expect("infer is a child of the supervisor");
    signal(infer, Signal::SIGSTOP);
    let stopped_at = Instant::now();
    let silence = mgr.wait_for_silence(Duration::from_secs(3), Duration::from_secs(30));
    let Some(silence) = silence else {
        signal(infer, Signal::SIGCONT);
        panic!(
            "WATCHDOG=1 pings went on while infer was stopped:\n{}",
            mgr.dump()
        );
    };
    eprintln!(
        "pings stopped {:?} after SIGSTOP",
        silence.saturating_duration_since(stopped_at)
    );
    assert!(
        mgr.statuses().iter().any(|s| s.starts_with("degraded:")),
        "STATUS= never said degraded:\n{}",
        mgr.dump()
    );

    // Unfrozen, the pipeline is healthy again and the pings resume.
    signal(infer, Signal::SIGCONT);
    let resumed = mgr.wait_for("WATCHDOG=1", Duration::from_secs(30));
    assert!(
        resumed.is_some(),
        "pings did not resume after SIGCONT:\n{}",
        mgr.dump()
    );
    // A stop and continue is not a crash: the same process goes on.
    assert_eq!(stage_child(sup, "infer"), Some(infer), "infer was replaced");

    // SIGTERM: STOPPING=1, then a clean exit that leaves nothing behind.
    signal(sup, Signal::SIGTERM);
    let stopping = mgr.wait_for("STOPPING=1", Duration::from_secs(20));
    assert!(stopping.is_some(), "no STOPPING=1:\n{}", mgr.dump());
    let status = wait_with_timeout(&mut run, Duration::from_secs(30));
    assert!(status.success(), "hde run exited with {status}");
    let summary = last_json_line(&mut run);
    assert_eq!(summary["restarts"], 0, "{summary}");
    assert_eq!(
        stage_child(sup, "infer"),
        None,
        "a stage outlived the supervisor"
    );
    inst.assert_clean();
}

#[test]
fn stages_never_inherit_the_service_variables() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // The supervisor is the only process that notifies: stages must not
    // inherit NOTIFY_SOCKET (systemd would reject or misattribute them).
    let inst = Instance::new("nonotify", "");
    let mgr = Manager::bind("nonotify");
    let mut run = inst
        .hde(&["run", "--quiet"])
        .env("NOTIFY_SOCKET", &mgr.path)
        .env("WATCHDOG_USEC", "5000000")
        .stdout(std::process::Stdio::null())
        .spawn()
        .expect("start hde run");
    let sup = run.id() as i32;
    let t0 = Instant::now();
    let pid = loop {
        if let Some(p) = stage_child(sup, "crop") {
            break p;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "crop never started");
        std::thread::sleep(Duration::from_millis(50));
    };
    let env = std::fs::read(format!("/proc/{pid}/environ")).expect("stage environ");
    let vars: Vec<String> = env
        .split(|&b| b == 0)
        .map(|v| String::from_utf8_lossy(v).into_owned())
        .collect();
    for v in ["NOTIFY_SOCKET=", "WATCHDOG_USEC=", "WATCHDOG_PID="] {
        assert!(
            !vars.iter().any(|e| e.starts_with(v)),
            "stage crop inherited {v}"
        );
    }
    assert!(vars.iter().any(|e| e == "HDE_RESTARTS=0"), "{vars:?}");
    signal(sup, Signal::SIGTERM);
    assert!(wait_with_timeout(&mut run, Duration::from_secs(30)).success());
    inst.assert_clean();
}

/// `hde status --json` of the instance: exit code and the JSON object.
fn status_json(inst: &Instance) -> (i32, serde_json::Value, String) {
    let out = inst
        .hde(&["status", "--json"])
        .output()
        .expect("run hde status");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let v = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("hde status printed no JSON ({e}): {stdout:?}"));
    (
        out.status.code().unwrap_or(-1),
        v,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Polls `hde status --json` until it exits 0 and `accept` holds.
fn wait_healthy(
    inst: &Instance,
    timeout: Duration,
    accept: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let t0 = Instant::now();
    loop {
        let (code, v, err) = status_json(inst);
        if code == 0 && accept(&v) {
            return v;
        }
        assert!(
            t0.elapsed() < timeout,
            "not healthy within {timeout:?}: exit {code}, {err}\n{v}"
        );
        std::thread::sleep(Duration::from_millis(300));
    }
}

#[test]
fn status_json_and_top_report_every_stage_of_a_running_pipeline() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let fps = 20.0;
    let inst = Instance::new("status", &format!("[source]\nfps = {fps}\n"));
    let mut run = inst.spawn_run(&[]);
    let sup = run.id() as i32;
    let v = wait_healthy(&inst, Duration::from_secs(60), |_| true);
    assert_eq!(v["prefix"], inst.prefix.as_str());
    assert_eq!(v["running"], true);
    assert_eq!(v["healthy"], true, "{v}");
    assert_eq!(v["problems"].as_array().map(Vec::len), Some(0), "{v}");
    assert_eq!(v["supervisor_pid"], sup, "{v}");
    // Frame rate near the configured one (generous: a loaded 2-core machine).
    let rate = v["fps"].as_f64().expect("fps");
    assert!(
        (0.5 * fps..=1.5 * fps).contains(&rate),
        "fps {rate} vs {fps}: {v}"
    );
    let age = v["pose_age_ms"].as_f64().expect("pose age");
    assert!((0.0..1000.0).contains(&age), "pose age {age} ms: {v}");
    let stages = v["stages"].as_array().expect("stages");
    let names: Vec<&str> = stages.iter().filter_map(|s| s["name"].as_str()).collect();
    assert_eq!(names, ["capture", "crop", "infer", "raycast"], "{v}");
    for s in stages {
        let name = s["name"].as_str().unwrap();
        assert_eq!(s["state"], "running", "{s}");
        assert_eq!(
            s["pid"].as_i64(),
            stage_child(sup, name).map(i64::from),
            "{name}: pid is not the supervisor's child: {s}"
        );
        let f = s["fps"].as_f64().unwrap_or(0.0);
        assert!((0.5 * fps..=1.5 * fps).contains(&f), "{name}: fps {f}: {s}");
        assert!(s["published"].as_u64().unwrap() > 0, "{s}");
        assert!(s["rss_bytes"].as_u64().unwrap() > 1 << 20, "{s}");
        let cpu = s["cpu_percent"].as_f64().expect("cpu_percent");
        assert!((0.0..=200.0).contains(&cpu), "{name}: cpu {cpu}: {s}");
        assert_eq!(s["restarts"], 0, "{s}");
        assert_eq!(s["errors"], 0, "{s}");
        let p50 = s["latency_us"]["p50"].as_f64().unwrap();
        let p99 = s["latency_us"]["p99"].as_f64().unwrap();
        assert!(p50 <= p99, "{s}");
        if name != "capture" {
            assert!(p50 > 0.0, "{s}");
        }
    }

    // `hde top` draws the same view; two refreshes, then it quits.
    let out = inst.hde(&["top", "-n", "2"]).output().expect("run hde top");
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.matches("STAGE").count(), 2, "{text}");
    for name in ["capture", "crop", "infer", "raycast"] {
        assert!(text.contains(name), "{name} missing:\n{text}");
    }

    // A killed stage is restarted and counted.
    let crop = stage_child(sup, "crop").expect("crop");
    signal(crop, Signal::SIGKILL);
    let v = wait_healthy(&inst, Duration::from_secs(60), |v| {
        v["stages"][1]["restarts"] == 1
    });
    assert_ne!(v["stages"][1]["pid"].as_i64(), Some(i64::from(crop)), "{v}");

    signal(sup, Signal::SIGTERM);
    assert!(wait_with_timeout(&mut run, Duration::from_secs(30)).success());
    // Gone: a clear message and a non-zero exit, nothing created.
    let (code, v, err) = status_json(&inst);
    assert_eq!(code, 2, "{v}");
    assert_eq!(v["running"], false);
    assert!(err.contains("no hde pipeline is running"), "{err}");
    inst.assert_clean();
}

#[test]
fn status_of_a_pipeline_with_a_stuck_stage_is_unhealthy() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let inst = Instance::new("stuck", "");
    let mut run = inst.spawn_run(&[]);
    let sup = run.id() as i32;
    wait_healthy(&inst, Duration::from_secs(60), |_| true);
    let raycast = stage_child(sup, "raycast").expect("raycast");
    signal(raycast, Signal::SIGSTOP);
    let t0 = Instant::now();
    let (code, v) = loop {
        let (code, v, _) = status_json(&inst);
        if code != 0 || t0.elapsed() > Duration::from_secs(30) {
            break (code, v);
        }
    };
    signal(raycast, Signal::SIGCONT);
    assert_eq!(code, 1, "a stopped raycast still looks healthy: {v}");
    assert_eq!(v["healthy"], false);
    let problems = v["problems"].to_string();
    assert!(
        problems.contains("raycast") || problems.contains("pose"),
        "{problems}"
    );
    signal(sup, Signal::SIGTERM);
    assert!(wait_with_timeout(&mut run, Duration::from_secs(30)).success());
    inst.assert_clean();
}

/// Parses journald's native protocol: `KEY=value` lines, or `KEY`, a
/// little-endian u64 length, the value and a newline.
fn journal_fields(mut d: &[u8]) -> Vec<(String, String)> {
    let mut fields = Vec::new();
    while !d.is_empty() {
        let Some(nl) = d.iter().position(|&b| b == b'\n') else {
            break;
        };
        let line = &d[..nl];
        if let Some(eq) = line.iter().position(|&b| b == b'=') {
            fields.push((
                String::from_utf8_lossy(&line[..eq]).into_owned(),
                String::from_utf8_lossy(&line[eq + 1..]).into_owned(),
            ));
            d = &d[nl + 1..];
        } else {
            let key = String::from_utf8_lossy(line).into_owned();
            let rest = &d[nl + 1..];
            let Some(len) = rest.get(..8) else { break };
            let len = u64::from_le_bytes(len.try_into().unwrap()) as usize;
            let Some(value) = rest.get(8..8 + len) else {
                break;
            };
            fields.push((key, String::from_utf8_lossy(value).into_owned()));
            d = rest.get(8 + len + 1..).unwrap_or_default();
        }
    }
    fields
}

// journald's socket is a fixed path: the test gives `hde` its own /run (a
// private mount namespace) holding a socket it reads. Where `unshare -m` is
// refused (no CAP_SYS_ADMIN) the build script says so and the test shows as
// ignored with that reason, never as a pass.
#[test]
#[cfg_attr(
    hde_no_private_mounts,
    ignore = "`unshare -m` is refused on this machine (needs CAP_SYS_ADMIN)"
)]
fn logs_go_to_journald_with_structured_fields_under_systemd() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let inst = Instance::new("journal", "");
    let run_dir = std::env::temp_dir().join(format!("hde-journal-{}", std::process::id()));
    let journal_dir = run_dir.join("systemd/journal");
    std::fs::create_dir_all(&journal_dir).unwrap();
    let sock = UnixDatagram::bind(journal_dir.join("socket")).expect("bind journal socket");
    // Read as it comes: a full datagram queue blocks the senders.
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 1 << 16];
        while let Ok(n) = sock.recv(&mut buf) {
            if tx.send(journal_fields(&buf[..n])).is_err() {
                break;
            }
        }
    });
    let stderr_path = run_dir.join("stderr");
    let journal_run = |args: &[&str]| {
        let stderr = std::fs::File::create(&stderr_path).unwrap();
        let meta = std::os::unix::fs::MetadataExt::dev(&stderr.metadata().unwrap());
        let ino = std::os::unix::fs::MetadataExt::ino(&stderr.metadata().unwrap());
        let mut cmd = std::process::Command::new("unshare");
        cmd.args(["-m", "sh", "-c", "mount --bind \"$0\" /run && exec \"$@\""])
            .arg(&run_dir)
            .arg(hde_integration_tests::hde())
            .args(args)
            .current_dir(hde_integration_tests::repo_root())
            .env("JOURNAL_STREAM", format!("{meta}:{ino}"))
            .env_remove("HDE_CONFIG_TOML")
            .stdout(std::process::Stdio::piped())
            .stderr(stderr);
        cmd.output().expect("run hde under unshare")
    };
    let config = inst.config.to_str().unwrap();
    let out = journal_run(&["run", "--quiet", "--frames", "30", "--config", config]);
    assert!(out.status.success(), "{out:?}");
    let bad = std::env::temp_dir().join(format!("hde-journal-bad-{}.toml", std::process::id()));
    std::fs::write(&bad, "[source]\nfps = 0\n").unwrap();
    let out = journal_run(&["config", "check", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let _ = std::fs::remove_file(&bad);

    let mut entries = Vec::new();
    while let Ok(e) = rx.recv_timeout(Duration::from_millis(500)) {
        entries.push(e);
    }
    let get = |e: &Vec<(String, String)>, k: &str| {
        e.iter().find(|(key, _)| key == k).map(|(_, v)| v.clone())
    };
    let find = |msg: &str, field: &str, value: &str| {
        entries.iter().any(|e| {
            get(e, "MESSAGE").is_some_and(|m| m.contains(msg))
                && get(e, field).as_deref() == Some(value)
                && get(e, "SYSLOG_IDENTIFIER").as_deref() == Some("hde")
        })
    };
    let dump = || format!("{entries:#?}");
    // The supervisor's own events, with the stage as a field.
    assert!(find("stage running", "STAGE", "capture"), "{}", dump());
    // A stage process's events carry its span's STAGE field.
    assert!(find("crop running", "STAGE", "crop"), "{}", dump());
    assert!(find("pipeline ready", "SEQ", "0"), "{}", dump());
    // A fatal error: priority "error" and its kind.
    assert!(
        find("`source.fps` = 0 is invalid", "ERROR_KIND", "config"),
        "{}",
        dump()
    );
    assert!(
        entries
            .iter()
            .any(|e| get(e, "ERROR_KIND").as_deref() == Some("config")
                && get(e, "PRIORITY").as_deref() == Some("3")),
        "{}",
        dump()
    );
    // Nothing of it as text on stderr.
    let text = std::fs::read_to_string(&stderr_path).unwrap_or_default();
    assert!(!text.contains("stage running"), "{text}");
    let _ = std::fs::remove_dir_all(&run_dir);
    inst.assert_clean();
}
