//! No silent zero: when every pose is invalid for a reason that stays, the
//! daemon says so once, with the cause and the fix, and the summary counts
//! the invalid poses by reason; `hde status` names it while it lasts.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Stdio;
use std::time::Duration;

use hde_integration_tests::{last_json_line, repo_root, signal, wait_with_timeout, Instance};
use nix::sys::signal::Signal;

const NO_POSE_WARNING: &str = "no camera pose: nothing publishes <prefix>/camera_pose";

/// The WARN lines about invalid poses in a run's log.
fn warnings(stderr: &str) -> Vec<&str> {
    stderr
        .lines()
        .filter(|l| l.contains("WARN") && l.contains("poses invalid for"))
        .collect()
}

#[test]
fn a_missing_camera_pose_is_one_warning_naming_the_fix_and_counted_by_reason() {
    // The synthetic scene without its drone's camera pose: what a real
    // camera without [camera] pose = "static" and without a bridge gets.
    let inst = Instance::new("nocampose", "[synthetic]\npublish_camera_pose = false\n");
    let (summary, out) = inst.run_frames(90, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let w = warnings(&stderr);
    assert_eq!(w.len(), 1, "{stderr}");
    assert!(
        w[0].contains(NO_POSE_WARNING)
            && w[0].contains("[camera] pose = \"static\"")
            && w[0].contains("MAVLink"),
        "{}",
        w[0]
    );
    assert_eq!(summary["poses"], 0, "{summary}");
    assert_eq!(summary["invalid_poses"]["no_camera_pose"], 90, "{summary}");
    inst.assert_clean_within(Duration::from_secs(5));
}

#[test]
fn status_names_the_reason_while_it_lasts() {
    let inst = Instance::new("nocamstatus", "[synthetic]\npublish_camera_pose = false\n");
    let mut run = inst.spawn_run(&[]);
    let mut client = inst.client();
    let t0 = std::time::Instant::now();
    while client
        .wait_each(Duration::from_millis(100))
        .unwrap()
        .is_none()
    {
        assert!(t0.elapsed() < Duration::from_secs(30), "no pose sample");
    }
    let out = inst
        .hde(&["status", "--json"])
        .stdout(Stdio::piped())
        .output()
        .unwrap();
    let view: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let problems = view["problems"].to_string();
    assert!(
        problems.contains("the newest pose is invalid: no camera pose"),
        "{view}"
    );
    assert_eq!(out.status.code(), Some(1), "unhealthy: {view}");
    drop(client);
    signal(run.id() as i32, Signal::SIGTERM);
    assert!(wait_with_timeout(&mut run, Duration::from_secs(20)).success());
    let s = last_json_line(&mut run);
    assert!(
        s["invalid_poses"]["no_camera_pose"].as_u64() > Some(0),
        "{s}"
    );
    inst.assert_clean_within(Duration::from_secs(5));
}

#[test]
fn a_video_without_a_camera_config_warns_about_the_camera_pose() {
    let video = repo_root().join(".deps/media/vtest.avi");
    assert!(
        video.is_file(),
        "{} is missing: run `make setup`",
        video.display()
    );
    let inst = Instance::new("vtestnocam", "");
    let source = format!("file:{}", video.display());
    let (summary, out) = inst.run_frames(40, &["--source", &source]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let w = warnings(&stderr);
    assert_eq!(w.len(), 1, "{stderr}");
    assert!(w[0].contains(NO_POSE_WARNING), "{}", w[0]);
    assert_eq!(summary["poses"], 0, "{summary}");
    assert!(
        summary["invalid_poses"]["no_camera_pose"].as_u64() > Some(0),
        "{summary}"
    );
    inst.assert_clean_within(Duration::from_secs(5));
}
