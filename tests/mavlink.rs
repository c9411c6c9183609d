//! The camera pose from a flight controller (`[camera] pose = "mavlink"`):
//! PyPI's pymavlink as a simulated autopilot (`tests/mavlink_sim.py`, in
//! the venv `make mavlink-sim` makes) flies the synthetic scene's drone
//! over UDP on loopback — attitude, position and a gimbal in the vehicle
//! frame, on its own boot clock answered by TIMESYNC — while `hde run`
//! renders the scene without its own camera pose. The actor's positions
//! must be as good as with the scene's exact camera, and a link that goes
//! quiet must flag the poses stale within 0.5 s.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hde_integration_tests::{repo_root, subscribe, wait_with_timeout, Instance};
use hde_scene::Scene;
use hde_shm_types::{
    open, pose_status, ActorPose, FrameMeta, Heading, ServiceNames, Stage, StageStats,
};
use hde_vision::geometry::CameraModel;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

const FPS: f64 = 60.0;
const FRAMES: u64 = 150;
/// The autopilot goes quiet after this many frames of flight.
const QUIET_FRAME: u64 = 100;
/// The camera (the gimbal's pivot) ahead of and below the autopilot's
/// position reference, body FRD.
const MOUNT: [f64; 3] = [0.15, 0.0, 0.1];

/// The venv's Python with pymavlink (`make mavlink-sim`).
fn sim_python() -> PathBuf {
    let p = repo_root().join(".deps/mavlink-venv/bin/python");
    assert!(
        p.exists(),
        "{} is missing: run `make mavlink-sim` (make test does) to install pymavlink",
        p.display()
    );
    p
}

fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

fn quat(r: &Rotation3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_rotation_matrix(r);
    [q.w, q.i, q.j, q.k]
}

/// The autopilot's view of the scene's camera, frame by frame, as the
/// sim's CSV: the vehicle heads 0.4 rad right of the camera and wobbles,
/// the gimbal (vehicle frame) holds the camera, the mount offset is
/// taken out of the position. Rates by forward differences.
fn write_path(scene: &mut Scene, rows: u64, path: &Path) {
    let ned_enu = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
    let cv_frd = Matrix3::new(0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0);
    let frame = |i: u64| {
        let cam = scene.state_at(i).camera;
        let cam_frd = Rotation3::from_matrix(&(ned_enu * cam.rotation.matrix() * cv_frd));
        let fwd = cam_frd * Vector3::x();
        let t = i as f64 / FPS;
        let yaw = fwd.y.atan2(fwd.x) + 0.4;
        let body =
            Rotation3::from_euler_angles(0.05 * (2.0 * t).sin(), -0.08 + 0.03 * t.cos(), yaw);
        let gimbal = Rotation3::from_euler_angles(0.0, 0.0, -yaw) * cam_frd;
        let pos = ned_enu * cam.translation - body * Vector3::from(MOUNT);
        (pos, body, gimbal)
    };
    let states: Vec<_> = (0..=rows).map(frame).collect();
    let mut csv = String::new();
    for (i, w) in states.windows(2).enumerate() {
        let ((p0, b0, g0), (p1, b1, g1)) = (w[0], w[1]);
        let vel = (p1 - p0) * FPS;
        let rates = (b0.inverse() * b1).scaled_axis() * FPS;
        let grates = (g1 * g0.inverse()).scaled_axis() * FPS;
        let cols: Vec<f64> = [i as f64]
            .into_iter()
            .chain(p0.iter().copied())
            .chain(vel.iter().copied())
            .chain(quat(&b0))
            .chain(rates.iter().copied())
            .chain(quat(&g0))
            .chain(grates.iter().copied())
            .collect();
        let line: Vec<String> = cols.iter().map(|v| format!("{v:.9}")).collect();
        csv.push_str(&line.join(","));
        csv.push('\n');
    }
    std::fs::write(path, csv).unwrap();
}

fn start_sim(port: u16, path: &Path) -> Child {
    let quiet_after = QUIET_FRAME as f64 / FPS;
    Command::new(sim_python())
        .arg(repo_root().join("tests/mavlink_sim.py"))
        .args(["--url", &format!("udpout:127.0.0.1:{port}")])
        .arg("--path")
        .arg(path)
        .args(["--fps", &FPS.to_string()])
        .args(["--quiet-after-s", &quiet_after.to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

/// The scene's exact camera for frame `seq`: what capture publishes when
/// the synthetic drone publishes its own pose.
fn true_camera(scene: &mut Scene, seq: u64) -> CameraModel {
    let state = scene.state_at(seq);
    CameraModel::from_pose(&hde_daemon::stages::capture::camera_pose(
        &state,
        FrameMeta::default(),
    ))
    .unwrap()
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn flight_controller_poses_match_the_truth_and_go_stale_when_the_link_is_quiet() {
    let port = free_udp_port();
    let extra = format!(
        "[source]\nfps = {FPS:.1}\n\
         [synthetic]\nwidth = 320\nheight = 240\nprerender = {FRAMES}\npublish_camera_pose = false\n\
         [camera]\npose = \"mavlink\"\nhfov_deg = 60.0\nwidth = 320\nheight = 240\n\
         [mavlink]\nurl = \"udpin:127.0.0.1:{port}\"\ngimbal = true\nmount_offset_m = {MOUNT:?}\n"
    );
    let inst = Instance::new("mavlink", &extra);
    let cfg = hde_config::Config::load(&inst.config).unwrap();
    let mut scene = Scene::new(cfg.scene()).unwrap();
    let path = inst.config.with_file_name("path.csv");
    write_path(&mut scene, FRAMES + 30, &path);
    let mut sim = start_sim(port, &path);
    let mut sim_in = sim.stdin.take().unwrap();
    let (quiet_tx, quiet_rx) = std::sync::mpsc::channel();
    let sim_out = sim.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(sim_out).lines().map_while(Result::ok) {
            if let Some(ns) = line.strip_prefix("quiet ") {
                let _ = quiet_tx.send(ns.trim().parse::<u64>().unwrap());
            }
        }
    });

    let names = ServiceNames::new(&inst.prefix).unwrap();
    let node = inst.node();
    let stats = subscribe::<StageStats>(&node, &names.stats(), &open::STATS);
    let poses_in = subscribe::<ActorPose>(&node, &names.actor_pose(), &open::ACTOR_POSE);
    let (mut run, log) = inst.spawn_run_logged(&["--frames", &FRAMES.to_string()]);
    let (mut poses, mut epoch) = (Vec::new(), None);
    let t0 = Instant::now();
    while run.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(60) {
        while let Some(s) = stats.receive().unwrap() {
            if s.stage == Stage::Capture as u32 && s.epoch_ns != 0 && epoch.is_none() {
                epoch = Some(s.epoch_ns);
                writeln!(sim_in, "epoch {}", s.epoch_ns).unwrap();
                sim_in.flush().unwrap();
            }
        }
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
    drop(sim_in);
    assert!(wait_with_timeout(&mut sim, Duration::from_secs(10)).success());
    let quiet_ns = quiet_rx.try_recv().expect("the sim went quiet");
    assert!(epoch.is_some(), "no capture epoch on stats");
    drop((stats, poses_in, node));

    // Accuracy while the link is up: each valid pose against the truth, and
    // against what the scene's exact camera gives for the same heading.
    let params = cfg.raycast.params();
    let (mut mav, mut exact, mut camera_part) = (Vec::new(), Vec::new(), Vec::new());
    let flying: Vec<&ActorPose> = poses.iter().filter(|p| p.meta.seq < QUIET_FRAME).collect();
    let first = flying
        .iter()
        .position(|p| p.is_valid())
        .unwrap_or_else(|| panic!("no valid pose: {summary}\n{log}"));
    for p in &flying[first..] {
        let truth = scene.state_at(p.meta.seq).truth.position;
        let h = Heading {
            meta: p.meta,
            source_box: p.source_box,
            class: p.class,
            raw: [p.theta_image.cos(), p.theta_image.sin()],
            theta_image: p.theta_image,
            confidence: p.confidence,
            track_id: p.track_id,
            model_id: 0,
        };
        let cam = true_camera(&mut scene, p.meta.seq);
        let e = hde_vision::raycast::solve(&h, &cam, &params, 0);
        if !(p.is_valid() && e.is_valid()) {
            continue;
        }
        mav.push((p.x - truth[0]).hypot(p.y - truth[1]));
        exact.push((e.x - truth[0]).hypot(e.y - truth[1]));
        camera_part.push((p.x - e.x).hypot(p.y - e.y));
    }
    let valid_share = mav.len() as f64 / flying[first..].len() as f64;
    let (m50, m95) = (quantile(&mut mav, 0.5), quantile(&mut mav, 0.95));
    let (e50, e95) = (quantile(&mut exact, 0.5), quantile(&mut exact, 0.95));
    let c50 = quantile(&mut camera_part, 0.5);
    let c95 = quantile(&mut camera_part, 0.95);

    // The quiet link: the first stale pose, and every pose 0.5 s after.
    let stale = |p: &ActorPose| p.status & pose_status::CAMERA_POSE_STALE != 0;
    let first_stale = poses.iter().find(|p| stale(p)).expect("stale poses");
    let stale_after_ms = (first_stale.meta.capture_ns as f64 - quiet_ns as f64) / 1e6;
    let late: Vec<&ActorPose> = poses
        .iter()
        .filter(|p| p.meta.capture_ns > quiet_ns + 500_000_000)
        .collect();
    eprintln!(
        "mavlink: {} poses, {:.0} % of {} valid after the first; position error median {m50:.4} m \
         p95 {m95:.4} m, with the exact camera {e50:.4} / {e95:.4} m; MAVLink vs exact camera \
         {c50:.4} / {c95:.4} m; first stale pose {stale_after_ms:.0} ms after the link went quiet; \
         {} poses later than 0.5 s",
        poses.len(),
        100.0 * valid_share,
        flying[first..].len(),
        late.len()
    );
    for line in log.lines().filter(|l| l.contains("mavlink")) {
        eprintln!("{line}");
    }
    assert!(valid_share >= 0.9, "valid share {valid_share}");
    assert!(
        m50 <= 1.5 * e50 && m95 <= 1.5 * e95,
        "{m50} {m95} vs {e50} {e95}"
    );
    assert!(
        stale_after_ms > 0.0 && stale_after_ms <= 500.0,
        "{stale_after_ms} ms"
    );
    assert!(!late.is_empty());
    for p in &late {
        assert!(stale(p) && !p.is_valid(), "{p:?}");
    }
    assert!(log.contains("autopilot clock aligned by TIMESYNC"), "{log}");
    assert!(log.contains("the MAVLink link went quiet"), "{log}");
    assert!(
        summary["invalid_poses"]["camera_pose_stale"].as_u64() > Some(0),
        "{summary}"
    );
    inst.assert_clean_within(Duration::from_secs(5));
}
