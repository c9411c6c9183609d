//! `hde run` with `[zenoh] enabled`: the bridge (`hde zenoh`) puts every
//! valid pose on rmw_zenoh's key as a `geometry_msgs/msg/PoseWithCovarianceStamped`
//! with the node's and the publisher's liveliness tokens and rmw_zenoh's
//! attachment. A Python peer (PyPI `eclipse-zenoh` 1.10.2, the Rust
//! crate's version; `tests/zenoh_peer.py`, `make zenoh-peer`) connects on
//! loopback, decodes the CDR with PyPI `rosbags` and the attachment with
//! zenoh's own deserializer, and the poses it got are checked against the
//! pipeline's, bit for bit. A bridge whose network is absent changes
//! nothing in the pipeline's own counts (frames, restarts, every frame a
//! pose or a drop; drops within the loaded machine's margin).

use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use hde_integration_tests::{repo_root, subscribe, summary_of, wait_with_timeout, Instance};
use hde_shm_types::{monotonic_ns, open, ActorPose, ServiceNames};

const FRAMES: u64 = 90;
const POSE_TYPE: &str = "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_";

/// The venv's Python with eclipse-zenoh and rosbags (`make zenoh-peer`).
fn peer_python() -> PathBuf {
    let p = repo_root().join(".deps/zenoh-venv/bin/python");
    assert!(
        p.exists(),
        "{} is missing: run `make zenoh-peer` (make test does) to install eclipse-zenoh and rosbags",
        p.display()
    );
    p
}

fn free_tcp_port() -> u16 {
    let s = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

/// Starts the peer and waits for its "ready".
fn start_peer(port: u16, out: &std::path::Path) -> Child {
    let mut c = Command::new(peer_python())
        .arg(repo_root().join("tests/zenoh_peer.py"))
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .args(["--domain", "3", "--timeout", "120"])
        .arg("--out")
        .arg(out)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(c.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert_eq!(line.trim(), "ready", "the peer did not start");
    c
}

/// `key=value` of the bridge's last "zenoh bridge stopped" log line.
fn bridge_count(log: &str, key: &str) -> u64 {
    let line = log
        .lines()
        .rfind(|l| l.contains("zenoh bridge stopped"))
        .unwrap_or_else(|| panic!("no 'zenoh bridge stopped' in the log:\n{log}"));
    let at = line
        .find(&format!("{key}="))
        .unwrap_or_else(|| panic!("no {key} in {line}"));
    line[at + key.len() + 1..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

/// The peer's doubles, sent as their IEEE bits (JSON keeps integers exact).
fn doubles(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|b| f64::from_bits(b.as_u64().unwrap()))
        .collect()
}

fn yaw_of(q: &[f64]) -> f64 {
    2.0 * q[2].atan2(q[3])
}

fn angle_diff(a: f64, b: f64) -> f64 {
    (a - b + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

#[test]
fn a_ros2_peer_on_zenoh_gets_the_pipelines_poses() {
    let port = free_tcp_port();
    let extra = format!(
        "[zenoh]\nenabled = true\nlisten = [\"tcp/127.0.0.1:{port}\"]\nconnect = []\n\
         domain_id = 3\nnamespace = \"/drone1\"\ntopic = \"/hde/actor_pose\"\nframe_id = \"map\"\n\
         max_rate_hz = 1000.0\n"
    );
    let inst = Instance::new("zenoh", &extra);
    let out = inst.config.with_file_name("peer.json");
    let mut peer = start_peer(port, &out);

    let names = ServiceNames::new(&inst.prefix).unwrap();
    let node = inst.node();
    let poses_in = subscribe::<ActorPose>(&node, &names.actor_pose(), &open::ACTOR_POSE);
    let (mut run, log) = inst.spawn_run_logged(&["--frames", &FRAMES.to_string()]);
    let mut poses: Vec<ActorPose> = Vec::new();
    let t0 = Instant::now();
    while run.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(90) {
        while let Some(p) = poses_in.receive().unwrap() {
            poses.push(*p.payload());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    while let Some(p) = poses_in.receive().unwrap() {
        poses.push(*p.payload());
    }
    assert!(wait_with_timeout(&mut run, Duration::from_secs(20)).success());
    let mut stdout = String::new();
    run.stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let log = log.join().unwrap();
    assert!(wait_with_timeout(&mut peer, Duration::from_secs(30)).success());
    drop((poses_in, node));
    // What the wall clock is ahead of CLOCK_MONOTONIC, as the bridge adds it.
    let wall = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i128;
    let offset = wall - i128::from(monotonic_ns());

    let got: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let samples = got["samples"].as_array().unwrap();
    let published = bridge_count(&log, "published");
    let valid: Vec<&ActorPose> = poses.iter().filter(|p| p.is_valid()).collect();
    eprintln!(
        "pipeline: {} poses ({} valid), bridge published {published}, peer got {}; {summary}",
        poses.len(),
        valid.len(),
        samples.len()
    );
    assert_eq!(summary["poses"].as_u64().unwrap(), valid.len() as u64);
    assert!(valid.len() as u64 >= FRAMES / 2, "too few poses: {summary}");
    // The bridge reads as a planner does: it may skip an outdated pose
    // when it falls behind, never more than a few on this small machine.
    assert!(
        published * 10 >= valid.len() as u64 * 8,
        "bridge published {published} of {} valid poses\n{log}",
        valid.len()
    );
    assert_eq!(bridge_count(&log, "failed"), 0);
    // Loopback, reliable: the peer, connected before the first pose, gets
    // what the bridge put.
    assert!(
        samples.len() as u64 * 10 >= published * 9,
        "peer got {} of {published}",
        samples.len()
    );

    // The type hash: what rosbags computes is the key's.
    let hash = got["rihs01"].as_str().unwrap();
    assert!(hash.starts_with("RIHS01_") && hash.len() == 7 + 64);
    let key = format!("3/hde/actor_pose/{POSE_TYPE}/{hash}");

    // The tokens: the node's and the publisher's, as the liveliness
    // subscriber and a liveliness query saw them.
    let live: Vec<&str> = got["liveliness_get"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(live.len(), 2, "{live:?}");
    let nn = live.iter().find(|k| k.contains("/NN/")).unwrap();
    let mp = live.iter().find(|k| k.contains("/MP/")).unwrap();
    let parts: Vec<&str> = nn.split('/').collect();
    assert_eq!(parts.len(), 9, "{nn}");
    let zid = parts[2];
    assert!(
        !zid.is_empty() && zid.chars().all(|c| c.is_ascii_hexdigit()),
        "{nn}"
    );
    assert_eq!(*nn, format!("@ros2_lv/3/{zid}/0/0/NN/%/%drone1/hde"));
    assert_eq!(
        *mp,
        format!(
            "@ros2_lv/3/{zid}/0/1/MP/%/%drone1/hde/%hde%actor_pose/{POSE_TYPE}/{hash}/::,1:,:,:,,"
        )
    );
    let events = got["token_events"].as_array().unwrap();
    for tok in [nn, mp] {
        let ev: Vec<bool> = events
            .iter()
            .filter(|e| e["key"] == *tok)
            .map(|e| e["put"].as_bool().unwrap())
            .collect();
        assert_eq!(
            ev,
            [true, false],
            "{tok}: declared, then gone when the run ended"
        );
    }
    assert!(got["publisher_gone"].as_bool().unwrap());
    let gid = got["publisher_gid_xxh3"][*mp].as_str().unwrap().to_owned();

    // Every sample: the key, the CDR, the attachment, the values of one of
    // the pipeline's poses.
    let mut last_seq = 0;
    for s in samples {
        assert_eq!(s["key"], key.as_str());
        assert_eq!(s["encapsulation"], "00010000");
        assert_eq!(s["frame_id"], "map");
        let pos = doubles(&s["position"]);
        let q = doubles(&s["orientation"]);
        let cov = doubles(&s["covariance"]);
        let p = valid
            .iter()
            .find(|p| p.x == pos[0] && p.y == pos[1])
            .unwrap_or_else(|| panic!("no pipeline pose at {pos:?}"));
        assert_eq!(pos[2], 0.0);
        assert_eq!((q[0], q[1]), (0.0, 0.0));
        assert!(angle_diff(yaw_of(&q), p.theta_world).abs() < 1e-9);
        let axes = [0, 1, 5];
        for i in 0..3 {
            for j in 0..3 {
                assert_eq!(cov[axes[i] * 6 + axes[j]], p.covariance[i * 3 + j]);
            }
        }
        for a in [2, 3, 4] {
            assert_eq!(cov[a * 6 + a], hde_ros_zenoh::msg::UNKNOWN_VARIANCE);
        }
        // The stamp is the capture on the wall clock: the clocks' offset
        // moves only by NTP's slew in the seconds of a run.
        let stamp = s["sec"].as_i64().unwrap() as i128 * 1_000_000_000
            + s["nanosec"].as_i64().unwrap() as i128;
        let expected = i128::from(p.meta.capture_ns) + offset;
        assert!(
            (stamp - expected).abs() < 5_000_000,
            "stamp {stamp} vs capture on the wall clock {expected}"
        );
        let att = &s["attachment"];
        assert_eq!(att["len"], 33);
        assert_eq!(att["source_gid"], gid.as_str(), "XXH3-128 of the MP token");
        let seq = att["sequence_number"].as_i64().unwrap();
        assert!(seq > last_seq && seq <= published as i64, "sequence {seq}");
        last_seq = seq;
        let ts = att["source_timestamp"].as_i64().unwrap() as i128;
        assert!(
            ts >= stamp && ts - stamp < 10_000_000_000,
            "published after the capture"
        );
    }
    inst.assert_clean_within(Duration::from_secs(5));
}

#[test]
fn an_absent_network_changes_nothing_in_the_pipeline() {
    let base = Instance::new("zenoh_off", "");
    let (off, _) = base.run_frames(FRAMES, &[]);
    base.assert_clean_within(Duration::from_secs(5));
    // Nobody listens on the local port; 192.0.2.1 (TEST-NET-1) never answers.
    let refused = free_tcp_port();
    let extra = format!(
        "[zenoh]\nenabled = true\nlisten = []\n\
         connect = [\"tcp/127.0.0.1:{refused}\", \"tcp/192.0.2.1:7447\"]\nmax_rate_hz = 5.0\n"
    );
    let inst = Instance::new("zenoh_down", &extra);
    let t0 = Instant::now();
    let (on, out) = inst.run_frames(FRAMES, &[]);
    let elapsed = t0.elapsed().as_secs_f64();
    let log = String::from_utf8_lossy(&out.stderr);
    eprintln!("without zenoh: {off}\nwith an absent network: {on}");
    let n = |s: &serde_json::Value, k: &str| s[k].as_u64().unwrap();
    for s in [&on, &off] {
        assert_eq!(n(s, "frames"), FRAMES, "{s}");
        assert_eq!(n(s, "restarts"), 0, "{s}");
    }
    // Every frame is a pose or a drop, as without the bridge; drops are the
    // loaded machine's (a frame a stage could not take in time), so the run
    // with the bridge may have a few more, never a thirtieth of the frames.
    assert_eq!(
        n(&on, "poses") + n(&on, "dropped"),
        n(&off, "poses") + n(&off, "dropped"),
        "{on} vs {off}"
    );
    assert!(
        n(&on, "dropped") <= n(&off, "dropped") + FRAMES / 30,
        "{on} vs {off}"
    );
    // The bridge ran, put what the bound let through, and said so.
    let published = bridge_count(&log, "published");
    let skipped = bridge_count(&log, "rate_skipped");
    assert!(published >= 1, "{log}");
    assert!(
        published as f64 <= 5.0 * elapsed + 2.0,
        "{published} poses in {elapsed:.1} s at max_rate_hz = 5"
    );
    assert!(published + skipped <= on["poses"].as_u64().unwrap());
    assert_eq!(summary_of(&out)["poses"], on["poses"]);
    inst.assert_clean_within(Duration::from_secs(5));
}
