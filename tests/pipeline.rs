//! The whole pipeline as separate processes over real iceoryx2 services.

use std::io::{BufRead, BufReader};
use std::process::Stdio;
use std::time::Duration;

use hde_integration_tests::{
    assert_accounted, binary, last_json_line, signal, wait_with_timeout, Instance,
};
use nix::sys::signal::Signal;

#[test]
fn person_run_meets_the_position_accuracy_and_counts_every_frame() {
    let inst = Instance::new("person", "");
    let (s, _) = inst.run_frames(300, &[]);
    assert_accounted(&s, 300, 270);
    let pe = &s["position_error_m"];
    let (median, p95) = (pe["median"].as_f64().unwrap(), pe["p95"].as_f64().unwrap());
    assert!(median <= 0.10, "median position error {median} m: {s}");
    assert!(p95 <= 0.30, "p95 position error {p95} m: {s}");
    // The heading metrics are fractions and degrees, whatever the model.
    for k in ["acc_22_5", "acc_45"] {
        let v = s[k].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&v), "{k} = {v}");
    }
    assert!(s["acc_45"].as_f64() >= s["acc_22_5"].as_f64());
    let lat = &s["latency_us"];
    assert!(lat["p50"].as_f64().unwrap() > 0.0 && lat["p50"].as_f64() <= lat["p99"].as_f64());
    inst.assert_clean();
}

#[test]
fn car_run_reports_its_position_error() {
    let inst = Instance::new("car", "[synthetic]\nactor = \"car\"\nseed = 4\n");
    let (s, _) = inst.run_frames(150, &[]);
    assert_accounted(&s, 150, 135);
    // Without the footprint correction the median is about 2 m (the box's
    // bottom edge is the car's nearest corner); with it, driven by the
    // estimated heading, it is a fraction of that.
    let median = s["position_error_m"]["median"].as_f64().unwrap();
    assert!(median < 1.0, "car median position error {median} m: {s}");
    inst.assert_clean();
}

#[test]
fn supervisor_runs_one_process_per_stage() {
    let inst = Instance::new("ps", "");
    let mut run = inst.spawn_run(&[]);
    let sup = run.id() as i32;
    let mut pids = Vec::new();
    for stage in ["capture", "crop", "infer", "raycast"] {
        let pid = inst
            .wait_pid(stage, None, Duration::from_secs(20))
            .unwrap_or_else(|| panic!("no {stage} process"));
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap();
        let args: Vec<String> = cmdline
            .split(|&b| b == 0)
            .filter(|a| !a.is_empty())
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        assert_eq!(&args[1..3], ["stage", stage], "{args:?}");
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
        let ppid: i32 = stat
            .rsplit(')')
            .next()
            .unwrap()
            .split_whitespace()
            .nth(1)
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(ppid, sup, "{stage} is not a child of the supervisor");
        pids.push(pid);
    }
    pids.sort();
    pids.dedup();
    assert_eq!(pids.len(), 4);
    signal(sup, Signal::SIGINT);
    let status = wait_with_timeout(&mut run, Duration::from_secs(20));
    assert!(status.success(), "{status}");
    let s = last_json_line(&mut run);
    assert_eq!(s["restarts"], 0);
    for pid in pids {
        assert!(
            !std::path::Path::new(&format!("/proc/{pid}")).exists(),
            "stage {pid} outlived the supervisor"
        );
    }
    inst.assert_clean();
}

#[test]
fn example_planner_receives_poses_in_order() {
    let inst = Instance::new("planner", "");
    let mut run = inst.spawn_run(&[]);
    let mut planner = std::process::Command::new(binary("examples/planner"))
        .args([
            "--prefix",
            &inst.prefix,
            "--iceoryx2-prefix",
            &inst.iox_prefix,
            "--count",
            "120",
            "--timeout-s",
            "30",
        ])
        .stdout(Stdio::piped())
        .spawn()
        .expect("start planner");
    let out = BufReader::new(planner.stdout.take().unwrap());
    let seqs: Vec<u64> = out
        .lines()
        .map_while(Result::ok)
        .filter_map(|l| {
            l.strip_prefix("seq=")
                .and_then(|r| r.split_whitespace().next())
                .and_then(|n| n.parse().ok())
        })
        .collect();
    let status = wait_with_timeout(&mut planner, Duration::from_secs(30));
    signal(run.id() as i32, Signal::SIGTERM);
    wait_with_timeout(&mut run, Duration::from_secs(20));
    assert!(status.success(), "planner: {status}");
    assert_eq!(seqs.len(), 120, "{seqs:?}");
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "not strictly increasing: {seqs:?}"
    );
    // In a healthy run no frame is skipped between consecutive poses.
    let gaps = seqs.windows(2).filter(|w| w[1] != w[0] + 1).count();
    assert!(gaps <= 2, "{gaps} gaps in {seqs:?}");
    inst.assert_clean();
}

#[test]
fn sigterm_stops_everything_and_leaves_nothing_behind() {
    let inst = Instance::new("term", "");
    let mut run = inst.spawn_run(&[]);
    inst.wait_pid("capture", None, Duration::from_secs(20))
        .expect("pipeline up");
    // A pose has gone through before the stop (waited for, not slept on).
    let mut client = inst.client();
    let first = client.wait(Duration::from_secs(20)).expect("pose client");
    assert!(first.is_some(), "no pose within 20 s");
    drop(client);
    assert!(!inst.remaining_services().is_empty());
    signal(run.id() as i32, Signal::SIGTERM);
    let status = wait_with_timeout(&mut run, Duration::from_secs(20));
    assert!(status.success(), "{status}");
    let s = last_json_line(&mut run);
    assert!(s["poses"].as_u64().unwrap() > 0, "{s}");
    for role in ["capture", "crop", "infer", "raycast", "supervisor"] {
        assert_eq!(inst.pid_of(role), None, "{role} still alive");
    }
    inst.assert_clean();
}
