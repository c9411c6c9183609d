//! The shared-memory preflight (`docs/architecture.md`, "The shared-memory
//! budget"), tested the way the SIGBUS loop was found: `hde run` in a
//! private mount namespace whose `/dev/shm` is a small tmpfs (Docker's
//! default 64 MiB, and 16 MiB). A pipeline that does not fit is refused in
//! one line naming what it needs and what is free, before any stage starts;
//! one that fits runs; a source whose frames grow mid-stream beyond what
//! the tmpfs holds (a GStreamer `concat` of 320x240 and 1920x1080
//! `videotestsrc` streams) stops the run with the same kind of line, after
//! the frames already captured went through, and is not restarted.
//!
//! `unshare -m` needs root (or CAP_SYS_ADMIN); where it is refused these
//! tests fail saying so, never pass without having run. CI runs as root.

use std::process::Output;
use std::time::{Duration, Instant};

use hde_daemon::shm_budget::{mib, Need};
use hde_integration_tests::{summary_of, Instance};

/// `hde run --quiet ARGS` of `inst` in a private mount namespace with a
/// `size_mib` tmpfs on `/dev/shm`. What the run left in that `/dev/shm`
/// (but iceoryx2's per-domain node counter) is listed on stderr as
/// `shm-left: NAME` lines.
fn run_in_small_shm(inst: &Instance, size_mib: u32, args: &[&str]) -> (Output, Duration) {
    let script = format!(
        "mount -t tmpfs -o size={size_mib}m hde-shm-test /dev/shm || exit 99; \
         timeout -s INT 120 \"$@\"; rc=$?; \
         ls /dev/shm | grep -v 'global_mgmt$' | sed 's/^/shm-left: /' >&2; exit $rc"
    );
    let t0 = Instant::now();
    let out = inst.run_in_mount_namespace(&script, "sh".as_ref(), args);
    let took = t0.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.code() != Some(99) && !err.contains("unshare failed"),
        "a private mount namespace with a small /dev/shm cannot be made here (`unshare -m` and \
         `mount -t tmpfs` need root or CAP_SYS_ADMIN), so the shared-memory preflight was NOT \
         tested; run this test as root (CI does): {err}"
    );
    (out, took)
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The lines of `log` that refuse for lack of room.
fn refusals(log: &str) -> Vec<&str> {
    log.lines()
        .filter(|l| l.contains("is too small:"))
        .collect()
}

/// No SIGBUS, no restart, nothing left in the private `/dev/shm` nor in
/// `/tmp/iceoryx2`.
fn assert_no_crash_and_clean(inst: &Instance, log: &str) {
    assert!(!log.contains("SIGBUS"), "{log}");
    assert!(!log.contains("stage died"), "{log}");
    assert!(!log.contains("stage restarted"), "{log}");
    assert!(!log.contains("shm-left:"), "{log}");
    inst.assert_clean_within(Duration::from_secs(2));
}

/// The synthetic scene at `w × h`.
fn synthetic(tag: &str, w: u32, h: u32) -> Instance {
    Instance::new(tag, &format!("[synthetic]\nwidth = {w}\nheight = {h}\n"))
}

fn need_of(inst: &Instance) -> u64 {
    let cfg = hde_config::Config::load(&inst.config).expect("the instance's config");
    Need::pipeline(&cfg).bytes()
}

#[test]
fn a_resolution_that_does_not_fit_is_refused_before_any_stage_starts() {
    // The two cases: 1080p in 16 MiB, 4K in Docker's 64 MiB; and
    // 1080p in 64 MiB, the tmpfs the next test runs 640x480 in.
    for (tag, w, h, size) in [
        ("pf1080s", 1920, 1080, 16),
        ("pf4k", 3840, 2160, 64),
        ("pf1080", 1920, 1080, 64),
    ] {
        let inst = synthetic(tag, w, h);
        let need = need_of(&inst);
        let (out, took) = run_in_small_shm(&inst, size, &["--frames", "100"]);
        let log = stderr(&out);
        // The status a restart would not mend (the unit does not restart it).
        assert_eq!(out.status.code(), Some(4), "{log}");
        assert!(took < Duration::from_secs(10), "took {took:?}: {log}");
        let lines = refusals(&log);
        assert_eq!(lines.len(), 1, "one line: {log}");
        let line = lines[0];
        assert!(
            line.starts_with("hde: error: /dev/shm is too small: "),
            "{line}"
        );
        assert!(line.contains(&format!("the pipeline at {w}x{h}")), "{line}");
        assert!(line.contains(&format!("needs {}", mib(need))), "{line}");
        let free = format!("{size}.0 MiB");
        assert!(
            line.contains(&format!("has {free} free (of {free})")),
            "{line}"
        );
        assert!(
            line.contains("smaller resolution") && line.contains("--shm-size="),
            "{line}"
        );
        // Refused before any stage: none started, none died.
        assert!(!log.contains("stage running"), "{log}");
        assert_no_crash_and_clean(&inst, &log);
    }
}

#[test]
fn a_resolution_that_fits_in_the_same_tmpfs_runs_and_produces_poses() {
    let inst = synthetic("pf480", 640, 480);
    let (out, _) = run_in_small_shm(&inst, 64, &["--frames", "60"]);
    let log = stderr(&out);
    assert!(out.status.success(), "{log}");
    let s = summary_of(&out);
    assert_eq!(s["frames"], 60, "{s}");
    assert!(s["poses"].as_u64().unwrap_or(0) >= 55, "{s}");
    assert_eq!(s["restarts"], 0, "{s}");
    assert!(
        log.contains("shared memory: room in /dev/shm for the pipeline at 640x480"),
        "{log}"
    );
    assert!(refusals(&log).is_empty(), "{log}");
    assert_no_crash_and_clean(&inst, &log);
}

/// `n` frames at `w1 × h1`, then `m` at `w2 × h2`, from GStreamer's test
/// source, at 10 fps: the detector takes every frame even beside other
/// tests, so a drop would be the size change's.
fn growing_source(n: u32, (w1, h1): (u32, u32), m: u32, (w2, h2): (u32, u32)) -> String {
    format!(
        "gst:videotestsrc num-buffers={n} pattern=ball ! video/x-raw,width={w1},height={h1},framerate=10/1 ! c. \
         videotestsrc num-buffers={m} pattern=ball ! video/x-raw,width={w2},height={h2},framerate=10/1 ! c. \
         concat name=c"
    )
}

#[test]
fn frames_that_grow_mid_stream_beyond_the_tmpfs_stop_the_run_in_one_line() {
    // Through the detector, so every frame captured before the change is
    // accounted for when the run stops.
    let inst = Instance::new("pfgrow", "[detect]\nmode = \"on\"\n");
    let src = growing_source(15, (320, 240), 30, (1920, 1080));
    let (out, took) = run_in_small_shm(&inst, 64, &["--source", &src]);
    let log = stderr(&out);
    assert_eq!(out.status.code(), Some(4), "{log}");
    assert!(took < Duration::from_secs(60), "took {took:?}: {log}");
    // Capture's one line, naming both numbers and the fixes.
    let lines = refusals(&log);
    assert_eq!(lines.len(), 1, "one line: {log}");
    let line = lines[0];
    assert!(
        line.contains("ERROR") && line.contains("shm_too_small"),
        "{line}"
    );
    assert!(
        line.contains(
            "/dev/shm is too small: capture at 1920x1080 (the source's new frame size, was \
             320x240) needs "
        ),
        "{line}"
    );
    assert!(line.contains("MiB free (of 64.0 MiB)"), "{line}");
    assert!(line.contains("--shm-size="), "{line}");
    // The run stopped: not restarted, what was captured went through.
    let s = summary_of(&out);
    assert_eq!(s["frames"], 15, "{s}\n{log}");
    assert_eq!(s["dropped"], 0, "{s}\n{log}");
    assert_eq!(s["restarts"], 0, "{s}");
    assert_eq!(s["source_error_kind"], "shm_too_small", "{s}");
    let why = s["source_error"].as_str().unwrap_or_default();
    assert!(
        why.contains("/dev/shm cannot hold the source's frames"),
        "{s}"
    );
    assert!(
        log.lines()
            .last()
            .is_some_and(|l| l.starts_with("hde: error: /dev/shm cannot hold")),
        "{log}"
    );
    assert_no_crash_and_clean(&inst, &log);
}

#[test]
fn frames_that_grow_mid_stream_within_the_tmpfs_go_on() {
    // 320x240 → 640x480: a 30 MiB segment beside the old one fits in 64 MiB.
    let inst = Instance::new("pfgrowok", "[detect]\nmode = \"off\"\n");
    let src = growing_source(15, (320, 240), 15, (640, 480));
    let (out, _) = run_in_small_shm(&inst, 64, &["--source", &src]);
    let log = stderr(&out);
    assert!(out.status.success(), "{log}");
    assert_eq!(summary_of(&out)["frames"], 30, "{log}");
    assert!(
        log.contains("frame size changed; the stages follow"),
        "{log}"
    );
    assert!(refusals(&log).is_empty(), "{log}");
    assert_no_crash_and_clean(&inst, &log);
}
