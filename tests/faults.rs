//! Crashes and bad configuration: a killed stage is restarted and poses
//! resume; errors are clear; nothing is left behind.

use std::time::{Duration, Instant};

use hde_client::{Health, PoseSubscriber};
use hde_integration_tests::{last_json_line, signal, wait_with_timeout, Instance};
use hde_shm_types::monotonic_ns;
use nix::sys::signal::Signal;

#[test]
fn sigkill_of_each_stage_is_survived_and_poses_resume_within_a_second() {
    // A restart back-off longer than the staleness limit makes the gap
    // visible to the client every time.
    let inst = Instance::new("kill", "[supervisor]\nrestart_backoff_min_ms = 250\n");
    let mut run = inst.spawn_run(&[]);
    let mut client = inst
        .client_builder()
        .stale_after(Duration::from_millis(150))
        .create()
        .expect("client");
    let first = wait_valid(&mut client, Duration::from_secs(30)).expect("first pose");
    let mut last_seq = first.meta.seq;
    let mut worst = Duration::ZERO;
    for stage in ["capture", "crop", "infer", "raycast"] {
        let pid = inst
            .pid_of(stage)
            .unwrap_or_else(|| panic!("{stage} not running"));
        // Poses are flowing before the kill.
        let p = wait_valid(&mut client, Duration::from_secs(5)).expect("poses before kill");
        assert!(p.meta.seq > last_seq);
        let killed_at = monotonic_ns();
        let t0 = Instant::now();
        signal(pid, Signal::SIGKILL);
        let mut saw_stale = false;
        let resumed = loop {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "no pose 10 s after killing {stage}"
            );
            match client.wait_each(Duration::from_millis(20)).expect("client") {
                Some(p) if p.is_valid() && p.meta.capture_ns > killed_at => break p,
                _ => {}
            }
            if matches!(
                client.health(),
                Health::Stale { .. } | Health::PipelineDown { .. }
            ) {
                saw_stale = true;
            }
        };
        let gap = t0.elapsed();
        worst = worst.max(gap);
        assert!(
            gap < Duration::from_secs(1),
            "poses resumed {gap:?} after killing {stage}"
        );
        assert!(
            saw_stale,
            "the client never saw the {stage} gap as staleness"
        );
        assert!(
            resumed.meta.seq > last_seq,
            "seq went backwards after restarting {stage}"
        );
        last_seq = resumed.meta.seq;
        let new_pid = inst.wait_pid(stage, Some(pid), Duration::from_secs(5));
        assert!(new_pid.is_some(), "{stage} was not restarted");
        eprintln!("{stage}: killed pid {pid}, poses resumed after {gap:?}");
    }
    eprintln!("worst resume time {worst:?}");
    drop(client);
    signal(run.id() as i32, Signal::SIGTERM);
    assert!(wait_with_timeout(&mut run, Duration::from_secs(20)).success());
    let s = last_json_line(&mut run);
    assert_eq!(s["restarts"], 4, "{s}");
    inst.assert_clean();
}

fn wait_valid(c: &mut PoseSubscriber, timeout: Duration) -> Option<hde_client::Pose> {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if let Some(p) = c.wait(Duration::from_millis(50)).expect("client") {
            if p.is_valid() {
                return Some(p);
            }
        }
    }
    None
}

#[test]
fn unusable_sources_fail_with_a_clear_message() {
    let inst = Instance::new("src", "[detect]\nmode = \"off\"\n");
    let empty = std::env::temp_dir().join(format!("hde-no-images-{}", std::process::id()));
    std::fs::create_dir_all(&empty).unwrap();
    let empty_src = format!("images:{}", empty.display());
    // A bad setting exits 1; a source that is not there 3 (launch::Fatal).
    for (source, says, code) in [
        ("ftp:x", "unknown source", 1),
        ("file:", "needs an argument", 1),
        ("images:/nonexistent-dir", "cannot read /nonexistent-dir", 3),
        (empty_src.as_str(), "cannot be opened", 3),
    ] {
        let out = inst
            .hde(&["run", "--frames", "10", "--source", source])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{source}: {err}");
        assert!(err.contains(says), "{source}: {err}");
    }
    let _ = std::fs::remove_dir_all(&empty);
    inst.assert_clean();
}

#[test]
fn a_missing_model_is_refused_before_anything_starts() {
    let inst = Instance::new("nomodel", "");
    let out = inst
        .hde(&[
            "run",
            "--frames",
            "10",
            "--model",
            "/nonexistent/model.onnx",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("model not found") && err.contains("/nonexistent/model.onnx"),
        "{err}"
    );
    inst.assert_clean();
}

#[test]
fn broken_models_stop_the_run_at_start_up_naming_the_problem() {
    // (fixture, what the error must say); the fixtures are made by
    // models/standin/make_fixtures.py and checked one by one in
    // model/tests/model_contract.rs; here each goes through `hde run`.
    let cases = [
        ("truncated", "ONNX Runtime cannot load model"),
        ("not_onnx", "ONNX Runtime cannot load model"),
        (
            "wrong_input_name",
            "its input is named `images`; expected `crop`",
        ),
        ("wrong_output_name", "expected `heading`"),
        (
            "wrong_input_shape",
            "does not honour the hde model contract",
        ),
        (
            "wrong_output_shape",
            "does not honour the hde model contract",
        ),
        ("wrong_input_type", "does not honour the hde model contract"),
        (
            "wrong_output_type",
            "does not honour the hde model contract",
        ),
        ("two_inputs", "does not honour the hde model contract"),
    ];
    for (fixture, says) in cases {
        let inst = Instance::new("badmodel", "");
        let model = hde_integration_tests::repo_root()
            .join("model/tests/fixtures")
            .join(format!("{fixture}.onnx"));
        let model = model.to_string_lossy();
        let out = inst
            .hde(&["run", "--frames", "10", "--model", &model])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{fixture}: the run succeeded");
        assert!(
            err.contains(says) && err.contains("failed during start-up"),
            "{fixture}: expected {says:?} in:\n{err}"
        );
        inst.assert_clean();
    }
}

#[test]
fn a_peer_of_another_layout_version_is_refused_by_name_and_version() {
    use iceoryx2::prelude::*;
    use iceoryx2::service::attribute::{AttributeKey, AttributeSpecifier, AttributeValue};
    let inst = Instance::new("layout", "");
    let node = NodeBuilder::new()
        .config(&inst.iox_config())
        .create::<ipc::Service>()
        .expect("node");
    // A client built from a future release already created `actor_pose`.
    let name = format!("{}/actor_pose", inst.prefix);
    let other = node
        .service_builder(&ServiceName::new(&name).unwrap())
        .publish_subscribe::<hde_shm_types::ActorPose>()
        .create_with_attributes(
            &AttributeSpecifier::new()
                .define(
                    &AttributeKey::new(hde_shm_types::open::LAYOUT_ATTRIBUTE.as_bytes()).unwrap(),
                    &AttributeValue::new(b"999").unwrap(),
                )
                .unwrap(),
        )
        .expect("the other peer's service");
    let out = inst.hde(&["run", "--frames", "10"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "the run succeeded against a foreign layout"
    );
    assert!(
        err.contains(&name)
            && err.contains("layout version 999")
            && err.contains(&format!("version {}", hde_shm_types::LAYOUT_VERSION)),
        "{err}"
    );
    drop(other);
    drop(node);
    inst.assert_clean();
}

#[test]
fn an_invalid_config_is_refused_with_the_same_precise_message_everywhere() {
    // (tag, bad TOML, the bad line, the message after "FILE:LINE:")
    let cases = [
        (
            "type",
            "[source]\nfps = \"fast\"\n",
            "fps = \"fast\"",
            "7: `source.fps` has the wrong type: found string \"fast\", expected a number",
        ),
        (
            "unknown",
            "[raycast]\nmax_range = 100.0\n",
            "max_range = 100.0",
            "1: unknown key `raycast.max_range`; the keys of [raycast] are `ground_z`, \
             `max_range_m`, `pose_tolerance_ms`, `footprint_correction`, `pixel_sigma`, \
             `min_confidence`",
        ),
        (
            "range",
            "[source]\nfps = -1\n",
            "fps = -1",
            "1: `source.fps` = -1 is invalid: expected a rate in (0, 1000] frames per second",
        ),
    ];
    for (tag, bad, line, tail) in cases {
        let inst = Instance::new(&format!("badcfg{tag}"), bad);
        let text = std::fs::read_to_string(&inst.config).unwrap();
        let n = text.lines().position(|l| l == line).expect("bad line") + 1;
        let expected = format!("hde: error: {}:{n}:{tail}", inst.config.display());
        let check = std::process::Command::new(hde_integration_tests::hde())
            .args(["config", "check"])
            .arg(&inst.config)
            .output()
            .unwrap();
        let via_env = std::process::Command::new(hde_integration_tests::hde())
            .args(["stage", "capture"])
            .env("HDE_CONFIG", &inst.config)
            .env_remove("HDE_CONFIG_TOML")
            .output()
            .unwrap();
        let runs = [
            ("hde config check", check),
            (
                "hde run",
                inst.hde(&["run", "--frames", "10"]).output().unwrap(),
            ),
            (
                "hde stage crop",
                inst.hde(&["stage", "crop"]).output().unwrap(),
            ),
            ("HDE_CONFIG= hde stage capture", via_env),
            ("hde status", inst.hde(&["status"]).output().unwrap()),
        ];
        for (what, out) in runs {
            assert!(!out.status.success(), "{what} accepted {bad:?}");
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(
                err.trim_end().lines().last(),
                Some(expected.as_str()),
                "{what}: {err}"
            );
        }
        // Refused before anything was created.
        inst.assert_clean();
    }
}

#[test]
fn a_second_supervisor_on_the_same_prefix_is_refused() {
    let inst = Instance::new("twice", "");
    let mut run = inst.spawn_run(&[]);
    inst.wait_pid("capture", None, Duration::from_secs(20))
        .expect("pipeline up");
    let out = inst.hde(&["run", "--frames", "10"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("already running"), "{err}");
    signal(run.id() as i32, Signal::SIGINT);
    assert!(wait_with_timeout(&mut run, Duration::from_secs(20)).success());
    inst.assert_clean();
}

#[test]
fn a_killed_supervisor_leaves_resources_that_the_next_run_cleans() {
    let inst = Instance::new("orphans", "");
    let mut run = inst.spawn_run(&[]);
    // Kill it as soon as the last stage exists, possibly still starting.
    inst.wait_pid("capture", None, Duration::from_secs(20))
        .expect("pipeline up");
    let stages: Vec<i32> = ["capture", "crop", "infer", "raycast"]
        .iter()
        .map(|s| inst.pid_of(s).expect("stage running"))
        .collect();
    signal(run.id() as i32, Signal::SIGKILL);
    let _ = run.wait();
    // The stages stop with their parent (PR_SET_PDEATHSIG). A stage that
    // exited stays a zombie until whoever inherited it reaps it: that is
    // gone too.
    let alive = |pid: i32| {
        std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|st| {
            st.rsplit_once(')')
                .is_some_and(|(_, rest)| !rest.trim_start().starts_with(['Z', 'X']))
        })
    };
    let t0 = Instant::now();
    for pid in stages {
        while alive(pid) {
            // A stage still starting acts on it once its wait set exists
            // (termination signals are blocked until then): seconds on a
            // loaded machine.
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "stage {pid} outlived the supervisor: {:?}",
                std::fs::read_to_string(format!("/proc/{pid}/stat"))
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    let (s, _) = inst.run_frames(30, &[]);
    assert_eq!(s["frames"], 30, "{s}");
    inst.assert_clean();
}
