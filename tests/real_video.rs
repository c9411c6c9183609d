//! Real footage through the real pipeline: GStreamer capture, the SSD
//! detector and tracker, crop, infer and raycast as separate processes; and
//! what each source does when it is missing, malformed, changes size,
//! stalls or is corrupt. The test video and the detector come from
//! `make setup`.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use hde_integration_tests::{repo_root, subscribe, summary_of, wait_with_timeout, Instance};

fn vtest() -> PathBuf {
    let p = repo_root().join(".deps/media/vtest.avi");
    assert!(
        p.is_file(),
        "{} is missing: run `make setup` (tools/fetch-vtest.sh)",
        p.display()
    );
    p
}

fn vtest_config() -> String {
    vtest();
    std::fs::read_to_string(repo_root().join("deploy/vtest.toml")).expect("deploy/vtest.toml")
}

fn temp(tag: &str) -> PathBuf {
    hde_integration_tests::scratch_dir("real", tag)
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[1..4], b"PNG", "{} is not a PNG", path.display());
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

#[test]
fn a_short_real_clip_gives_plausible_poses_through_every_stage_process() {
    let inst = Instance::new("vtest", &vtest_config());
    let ann = temp("annotate");
    let mut planner = inst.client();
    let mut child = inst
        .hde(&[
            "run",
            "--quiet",
            "--frames",
            "40",
            "--annotate",
            ann.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start hde run");
    // Stderr is read on a thread so the run never blocks on a full pipe.
    let mut stderr = child.stderr.take().unwrap();
    let log = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    let mut poses = Vec::new();
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(120) {
        if let Some(p) = planner.wait_each(Duration::from_millis(100)).unwrap() {
            poses.push(p);
        }
    }
    let status = wait_with_timeout(&mut child, Duration::from_secs(30));
    let log = log.join().unwrap();
    assert!(status.success(), "hde run failed: {status}\n{log}");
    let s = hde_integration_tests::last_json_line(&mut child);
    assert!(log.contains("detector loaded"), "no detect stage:\n{log}");
    assert_eq!(s["frames"], 40, "{s}");
    assert_eq!(s["restarts"], 0, "{s}");
    assert_eq!(s["dropped"], 0, "{s}");
    // Someone walks in every frame of the clip's first seconds.
    let n = s["poses"].as_u64().unwrap();
    assert!(n >= 36, "only {n} poses of 40 frames: {s}");
    assert!(s["track_switches"].as_u64().unwrap() <= 2, "{s}");
    // The planner saw them too, each on the ground in front of the camera,
    // 14 m (the bottom row) to 60 m (the buildings) away.
    let valid: Vec<_> = poses.iter().filter(|p| p.is_valid()).collect();
    assert!(
        valid.len() as u64 >= n - 2,
        "planner got {} valid poses",
        valid.len()
    );
    for p in &valid {
        let range = p.x.hypot(p.y);
        assert!(
            (14.0..60.0).contains(&range) && p.y > 10.0 && p.x.abs() < 25.0,
            "implausible pose x {:.1} y {:.1} (seq {})",
            p.x,
            p.y,
            p.meta.seq
        );
        assert!(p.theta_world.is_finite() && p.confidence > 0.0);
    }
    // One annotated picture per frame, at the video's size.
    let mut pngs: Vec<PathBuf> = std::fs::read_dir(&ann)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    pngs.sort();
    assert!(pngs.len() >= 38, "{} annotated frames", pngs.len());
    assert_eq!(png_size(&pngs[0]), (768, 576));
    let _ = std::fs::remove_dir_all(&ann);
    drop(planner);
    inst.assert_clean();
}

#[test]
fn a_missing_video_file_ends_the_run_with_a_message_naming_it() {
    let inst = Instance::new("nofile", "");
    let out = inst.run_output(&["--source", "file:no/such/clip.avi", "--frames", "10"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("cannot read no/such/clip.avi"), "{err}");
    // Refused before any stage started.
    assert!(!err.contains("stage running"), "{err}");
    inst.assert_clean();
}

#[test]
fn a_video_file_that_breaks_after_the_start_ends_the_run_with_an_error() {
    // Readable, so it passes the start-up check, but not a video: the
    // capture stage fails and the supervisor does not restart it.
    let dir = temp("notvideo");
    let path = dir.join("clip.avi");
    std::fs::write(&path, b"RIFF but not really a video ".repeat(1000)).unwrap();
    let inst = Instance::new("notvideo", "[detect]\nmode = \"off\"\n");
    let out = inst.run_output(&[
        "--source",
        &format!("file:{}", path.display()),
        "--frames",
        "10",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("cannot be opened"), "{err}");
    assert!(!err.contains("stage restarted"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
    inst.assert_clean();
}

#[test]
fn a_bad_pipeline_string_ends_the_run_with_gstreamers_reason() {
    let inst = Instance::new("badgst", "[detect]\nmode = \"off\"\n");
    let out = inst.run_output(&[
        "--source",
        "gst:nosuchelement42 ! fakesink",
        "--frames",
        "10",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("nosuchelement42"), "{err}");
    inst.assert_clean();
}

#[test]
fn a_frame_size_change_mid_stream_reaches_every_stage_without_loss() {
    // 15 frames at 640x480, then 15 at 320x240, through the detector, at
    // 10 fps: the detector (tens of ms a frame, more while other tests run
    // beside it) takes every frame, so a drop would be the size change's.
    let inst = Instance::new("caps", "[detect]\nmode = \"on\"\n");
    let src = "gst:videotestsrc num-buffers=15 pattern=ball ! video/x-raw,width=640,height=480,framerate=10/1 ! c. \
               videotestsrc num-buffers=15 pattern=ball ! video/x-raw,width=320,height=240,framerate=10/1 ! concat name=c";
    let out = inst.run_output(&["--source", src]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let s = summary_of(&out);
    assert_eq!(s["frames"], 30, "{s}\n{err}");
    // Every frame got its boxes (none: no one in a test pattern) from the
    // detector across the change: nothing unaccounted for.
    assert_eq!(s["dropped"], 0, "{s}\n{err}");
    assert_eq!(s["restarts"], 0, "{s}");
    assert!(err.contains("frame size changed"), "{err}");
    assert!(!err.contains("bad_frame"), "{err}");
    inst.assert_clean();
}

#[test]
fn a_stalling_source_is_reported_and_the_run_goes_on() {
    let inst = Instance::new(
        "stall",
        "[source]\nstall_timeout_ms = 300\n[detect]\nmode = \"off\"\n",
    );
    // A live source at one frame per second: each gap is a stall.
    let src = "gst:videotestsrc is-live=true ! video/x-raw,width=64,height=48,framerate=1/1";
    let out = inst.run_output(&["--source", src, "--frames", "3"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert_eq!(summary_of(&out)["frames"], 3);
    assert!(err.contains("the source stalled"), "{err}");
    assert!(err.contains("the source resumed"), "{err}");
    inst.assert_clean();
}

#[test]
fn a_video_corrupt_in_the_middle_loses_only_the_corrupt_frames() {
    // 300 kB of noise in the middle of the file.
    let dir = temp("corrupt");
    let mut bytes = std::fs::read(vtest()).unwrap();
    let mid = bytes.len() / 2;
    let mut x = 0x9e37_79b9_u32;
    for b in &mut bytes[mid..mid + 300_000] {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        *b = x as u8;
    }
    let path = dir.join("corrupt.avi");
    std::fs::write(&path, &bytes).unwrap();
    let inst = Instance::new(
        "corrupt",
        "[source]\nrealtime = false\n[detect]\nmode = \"off\"\n",
    );
    let uri = format!("file:{}", path.display());
    let out = inst.run_output(&["--source", &uri]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let s = summary_of(&out);
    let (frames, lost) = (
        s["frames"].as_u64().unwrap(),
        s["source_skipped"].as_u64().unwrap(),
    );
    // Every one of the 795 frames is either captured or counted missing.
    assert!(lost > 0 && lost < 100, "{s}");
    assert_eq!(frames + lost, 795, "{s}");
    assert!(err.contains("frames missing from the stream"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
    inst.assert_clean();
}

#[test]
fn an_external_trackers_boxes_drive_the_pipeline_without_the_detector() {
    // client/examples/external_tracker.rs, as documented: the same box on
    // every frame of a test pattern, seen by a fixed camera.
    let inst = Instance::new(
        "external",
        "[detect]\nmode = \"off\"\n[camera]\npose = \"static\"\n",
    );
    let mut tracker =
        std::process::Command::new(hde_integration_tests::binary("examples/external_tracker"))
            .args([
                "--prefix",
                &inst.prefix,
                "--iceoryx2-prefix",
                &inst.iox_prefix,
            ])
            .args(["--box", "100,60,140,200", "--count", "30"])
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the example tracker (built by `cargo test` / `make build`)");
    let src = "gst:videotestsrc num-buffers=30 ! video/x-raw,width=320,height=240,framerate=30/1";
    // The tracker is subscribed to frames once it created `detections`.
    let t0 = Instant::now();
    let has_detections = || {
        inst.remaining_services()
            .iter()
            .any(|s| s.ends_with("/detections"))
    };
    while !has_detections() && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = inst.run_output(&["--source", src]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let s = summary_of(&out);
    hde_integration_tests::assert_accounted(&s, 30, 27);
    assert!(!err.contains("detector loaded"), "the detector ran:\n{err}");
    let status = wait_with_timeout(&mut tracker, Duration::from_secs(10));
    let mut log = String::new();
    let _ = tracker.stderr.take().unwrap().read_to_string(&mut log);
    assert!(
        status.success() && log.contains("published boxes for 30 frames"),
        "{log}"
    );
    inst.assert_clean_within(Duration::from_secs(5));
}

#[test]
fn a_camera_faster_than_the_detector_still_gets_boxes_on_every_frame() {
    use hde_shm_types::{open, Detections, ServiceNames, Stage, StageStats};
    // The test video resampled to 60 fps: the detector (about 20 ms a
    // frame here) cannot detect them all.
    let inst = Instance::new("fast", &vtest_config());
    let names = ServiceNames::new(&inst.prefix).unwrap();
    let node = inst.node();
    let dets = subscribe::<Detections>(&node, &names.detections(), &open::DETECTIONS);
    let stats = subscribe::<StageStats>(&node, &names.stats(), &open::STATS);
    let src = format!(
        "gst:filesrc location={} ! decodebin ! videorate ! video/x-raw,framerate=60/1",
        vtest().display()
    );
    let mut child = inst
        .hde(&["run", "--quiet", "--frames", "240", "--source", &src])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let (mut seqs, mut with_tracks, mut with_actor) = (Vec::new(), 0u64, 0u64);
    // The detect stage's own counts: frames it coasted (predicted rather
    // than detected) and frames lost before it saw them (gaps in `seq`).
    let (mut coasted, mut lost_before_detect, mut work_p50_ns) = (0u64, 0u64, 0u64);
    let mut drain = || {
        while let Some(d) = dets.receive().unwrap() {
            seqs.push(d.meta.seq);
            with_tracks += u64::from(d.count > 0);
            with_actor += u64::from(matches!(d.chosen(), Ok(Some(_))));
        }
        while let Some(s) = stats.receive().unwrap() {
            if s.stage == Stage::Detect as u32 {
                coasted = coasted.max(s.skipped);
                lost_before_detect = lost_before_detect.max(s.dropped);
                work_p50_ns = work_p50_ns.max(s.work_p50_ns);
            }
        }
    };
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(120) {
        drain();
        std::thread::sleep(Duration::from_millis(5));
    }
    drain();
    let status = wait_with_timeout(&mut child, Duration::from_secs(30));
    assert!(status.success());
    let s = hde_integration_tests::last_json_line(&mut child);
    assert_eq!(s["frames"], 240, "{s}");
    eprintln!(
        "60 fps: boxes for {} of 240 frames, {with_tracks} with tracks, {coasted} coasted, \
         {lost_before_detect} lost before detect; {s}",
        seqs.len()
    );
    // Boxes for every frame the detector received, in order, people in
    // nearly all; some of them predicted by the tracker rather than
    // detected. How many frames reach it depends on spare CPU (its `frames`
    // queue holds 4: a detector starved for 4 frame times loses the oldest;
    // with both cores taken by trainings 192 of 240 were lost), so those
    // are counted by the stage, not assumed away: every frame is either
    // boxed or a counted loss, and the boxed ones are enough to show it.
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "out of order");
    let boxed = seqs.len() as u64;
    assert_eq!(
        boxed + lost_before_detect,
        240,
        "boxes for {boxed} of 240 frames, {lost_before_detect} lost before detect: {s}"
    );
    assert!(
        boxed >= 24,
        "boxes for {boxed} of 240 frames, {lost_before_detect} lost before detect: {s}"
    );
    assert!(
        with_tracks as usize >= seqs.len() - 5,
        "{with_tracks} with tracks"
    );
    // Whether the detector had to coast depends on how fast it runs here,
    // so that is judged by its own measured time: frames it coasted are
    // boxed frames, and a detector whose median frame took longer than the
    // camera's period (16.7 ms) cannot have detected every frame.
    assert!(coasted <= boxed, "{coasted} coasted of {boxed} boxed");
    if work_p50_ns > 1_000_000_000 / 60 {
        assert!(
            coasted > 0,
            "a detector at {:.1} ms a frame kept up with 60 fps without coasting?",
            work_p50_ns as f64 / 1e6
        );
    }
    // Downstream, every frame with a chosen actor becomes a pose or, when a
    // loaded machine lets crop and infer fall behind the 60 fps, a counted
    // drop: none is lost silently. Even with both cores taken by another job
    // (seen once: 186 poses, 53 dropped) most frames still become poses.
    let (poses, dropped) = (s["poses"].as_u64().unwrap(), s["dropped"].as_u64().unwrap());
    assert!(
        poses + dropped >= with_actor,
        "{with_actor} frames with an actor: {s}"
    );
    assert!(
        poses * 2 >= with_actor,
        "{with_actor} frames with an actor: {s}"
    );
    drop((dets, stats, node));
    inst.assert_clean();
}

/// The documented recording of the user's own footage on vtest.avi.
const VTEST_RECORDING: &str = "hde run --config deploy/vtest.toml --frames 350 \
    --record-tracks runs/vtest-tracks --record-actors all";

// vtest.avi frames 350–794 are reserved for independent evaluation: never
// recorded for training. The documented command stops at frame 349; this
// runs it and checks the dataset it writes.
#[test]
fn the_documented_vtest_recording_holds_no_reserved_frame() {
    let doc = std::fs::read_to_string(repo_root().join("deploy/README.md")).unwrap();
    assert!(
        doc.contains(VTEST_RECORDING),
        "deploy/README.md documents another command"
    );
    let inst = Instance::new("vtestrec", &vtest_config());
    let dir = temp("vtest-tracks");
    let out = inst.run_output(&[
        "--frames",
        "350",
        "--record-tracks",
        dir.to_str().unwrap(),
        "--record-actors",
        "all",
    ]);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}\n{log}", out.status);
    let s = summary_of(&out);
    assert_eq!(s["frames"], 350, "{s}");
    // No frame missing from the stream: seq is the file's frame index.
    assert_eq!(s["source_skipped"], 0, "{s}");
    let tracks = std::fs::read_to_string(dir.join("tracks.csv")).unwrap();
    let mut lines = tracks.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |k: &str| head.iter().position(|h| *h == k).unwrap();
    let (seq_col, sequence_col) = (col("seq"), col("sequence"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let seqs: Vec<u64> = rows.iter().map(|r| r[seq_col].parse().unwrap()).collect();
    let max = seqs.iter().max().copied().unwrap_or_default();
    assert!(
        max <= 349,
        "frame {max} of the reserved 350–794 was recorded"
    );
    assert!(rows.len() >= 300, "only {} crops recorded", rows.len());
    let sequences: std::collections::BTreeSet<&str> =
        rows.iter().map(|r| r[sequence_col]).collect();
    // Every walker, not only the filmed one (seven people on the campus).
    assert!(sequences.len() >= 5, "{sequences:?}");
    // The trainer's index lists the same crops.
    let index = std::fs::read_to_string(dir.join("index.csv")).unwrap();
    assert_eq!(index.lines().count(), rows.len() + 1);
    std::fs::remove_dir_all(&dir).unwrap();
    inst.assert_clean_within(Duration::from_secs(2));
}
