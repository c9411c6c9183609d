//! `hde run --record FILE.mcap`, `--source mcap:FILE` and `--foxglove`:
//! a synthetic run and a vtest run recorded and read back with the `mcap`
//! crate (schemas, channel counts, one decoded message of each channel);
//! an existing file refused before any stage starts; the size limit and a
//! full disk stop the recording, not the run; a raw recording replayed
//! gives the recorded poses bit for bit; a viewer that subscribes and
//! stops reading leaves the pipeline's counts as they are without one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::Duration;

use foxglove::schemas::{
    CameraCalibration, CompressedImage, FrameTransform, ImageAnnotations, PoseInFrame, RawImage,
    SceneUpdate,
};
use foxglove::Decode;
use hde_integration_tests::{repo_root, summary_of, Instance};

/// One pipeline at a time: what is checked (every pose recorded) should
/// not depend on how many run beside it on a small machine.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// Every frame recorded raw (`RawImage`, as captured), for replays that
/// must give the recorded poses bit for bit.
const RAW: [&str; 4] = ["--record-images", "raw", "--record-image-hz", "0"];

fn temp(tag: &str) -> PathBuf {
    hde_integration_tests::scratch_dir("mcap", tag)
}

fn ok(out: &Output) -> (serde_json::Value, String) {
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{}\n{log}", out.status);
    (summary_of(out), log)
}

/// The recorder's `summary=` line.
fn recorder_summary(log: &str) -> serde_json::Value {
    let line = log
        .lines()
        .find(|l| l.contains("mcap recorder finished"))
        .unwrap_or_else(|| panic!("no recorder summary in\n{log}"));
    serde_json::from_str(line.split_once("summary=").unwrap().1).unwrap()
}

/// One message: (sequence, log time, data).
type Message = (u32, u64, Vec<u8>);

/// A recording's messages: topic → (schema name, messages).
struct Recording {
    channels: BTreeMap<String, (String, Vec<Message>)>,
}

impl Recording {
    fn read(path: &Path) -> Recording {
        let bytes = std::fs::read(path).unwrap();
        // A complete file: its summary section is there.
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let mut channels = BTreeMap::new();
        for c in summary.channels.values() {
            let schema = c
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default();
            channels.insert(c.topic.clone(), (schema, Vec::new()));
        }
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let e = channels.get_mut(&m.channel.topic).unwrap();
            e.1.push((m.sequence, m.log_time, m.data.into_owned()));
        }
        Recording { channels }
    }

    fn count(&self, topic: &str) -> usize {
        self.channels.get(topic).map_or(0, |c| c.1.len())
    }

    fn first(&self, topic: &str) -> &[u8] {
        let c = &self.channels[topic];
        &c.1.first()
            .unwrap_or_else(|| panic!("no message on {topic}"))
            .2
    }

    fn json(&self, topic: &str) -> Vec<serde_json::Value> {
        self.channels[topic]
            .1
            .iter()
            .map(|m| serde_json::from_slice(&m.2).unwrap())
            .collect()
    }
}

const SCHEMAS: [(&str, &str); 11] = [
    ("/hde/camera_calibration", "foxglove.CameraCalibration"),
    ("/hde/annotations/boxes", "foxglove.ImageAnnotations"),
    ("/hde/annotations/heading", "foxglove.ImageAnnotations"),
    ("/tf", "foxglove.FrameTransform"),
    ("/hde/actor/pose", "foxglove.PoseInFrame"),
    ("/hde/actor/path", "foxglove.SceneUpdate"),
    ("/hde/actor/pose_json", "hde.ActorPose"),
    ("/hde/detections", "hde.Detections"),
    ("/hde/camera_pose", "hde.CameraPose"),
    ("/hde/stats", "hde.StageStats"),
    ("/hde/image", ""),
];

/// Schemas present; one message of every channel decoded.
fn check_channels(r: &Recording, raw: bool) {
    for (topic, schema) in SCHEMAS {
        let got = &r.channels.get(topic).unwrap_or_else(|| panic!("{topic}")).0;
        if topic == "/hde/image" {
            let want = if raw {
                "foxglove.RawImage"
            } else {
                "foxglove.CompressedImage"
            };
            assert_eq!(got, want);
        } else {
            assert_eq!(got, schema, "{topic}");
        }
    }
    let cal = CameraCalibration::decode(r.first("/hde/camera_calibration")).unwrap();
    assert!(
        cal.k[0] > 0.0 && cal.k.len() == 9 && cal.p.len() == 12,
        "{cal:?}"
    );
    assert_eq!(cal.frame_id, "camera");
    let (w, h) = (cal.width, cal.height);
    if raw {
        let img = RawImage::decode(r.first("/hde/image")).unwrap();
        assert_eq!(
            (img.width, img.height, img.encoding.as_str()),
            (w, h, "rgb8")
        );
        assert_eq!(img.data.len(), (w * h * 3) as usize);
    } else {
        let img = CompressedImage::decode(r.first("/hde/image")).unwrap();
        assert_eq!(img.format, "jpeg");
        let d = image::load_from_memory(&img.data).unwrap();
        assert_eq!((d.width(), d.height()), (w, h));
    }
    // The first box set with a box (a real camera's first frame has none).
    let boxes = r.channels["/hde/annotations/boxes"]
        .1
        .iter()
        .map(|m| ImageAnnotations::decode(&m.2[..]).unwrap())
        .find(|a| !a.points.is_empty())
        .expect("a frame with boxes");
    assert!(boxes.texts[0].text.starts_with('#'), "{boxes:?}");
    let heading = ImageAnnotations::decode(r.first("/hde/annotations/heading")).unwrap();
    assert_eq!(heading.points.len(), 2, "the arrow's shaft and head");
    assert_eq!(heading.circles.len(), 1, "the foot point");
    let tf = FrameTransform::decode(r.first("/tf")).unwrap();
    assert_eq!(
        (tf.parent_frame_id.as_str(), tf.child_frame_id.as_str()),
        ("world", "drone")
    );
    let pose = PoseInFrame::decode(r.first("/hde/actor/pose")).unwrap();
    assert_eq!(pose.frame_id, "world");
    let path = SceneUpdate::decode(r.first("/hde/actor/path")).unwrap();
    assert!(!path.entities[0].lines[0].points.is_empty());
    let p = &r.json("/hde/actor/pose_json")[0];
    assert!(p["covariance"].as_array().unwrap().len() == 9 && p["velocity"].is_array());
    assert!(r.json("/hde/detections")[0]["boxes"].is_array());
    assert_eq!(
        r.json("/hde/camera_pose")[0]["rotation"]
            .as_array()
            .unwrap()
            .len(),
        9
    );
    assert!(r.json("/hde/stats")[0]["stage"].is_string());
}

#[test]
fn a_synthetic_run_is_recorded_in_foxglove_schemas_and_reads_back() {
    let _one = serial();
    let inst = Instance::new("mcapsyn", "");
    let dir = temp("syn");
    let file = dir.join("run.mcap");
    let (s, log) = ok(&inst.run_output(&["--frames", "90", "--record", file.to_str().unwrap()]));
    let rec = recorder_summary(&log);
    let r = Recording::read(&file);
    check_channels(&r, false);
    let poses = s["poses"].as_u64().unwrap() as usize;
    assert_eq!(s["frames"], 90);
    // Every pose and box set the pipeline made is recorded, unless the
    // recorder said it dropped some.
    let dropped = rec["dropped_behind"].as_u64().unwrap() as usize;
    for topic in [
        "/hde/actor/pose_json",
        "/hde/detections",
        "/hde/camera_pose",
    ] {
        let n = r.count(topic);
        assert!(
            n <= 90 && n + dropped >= poses.min(90),
            "{topic}: {n}, {rec}"
        );
    }
    if dropped == 0 {
        assert_eq!(r.count("/hde/actor/pose_json"), poses, "{rec}");
    }
    assert_eq!(r.count("/tf"), 2 * r.count("/hde/camera_pose"));
    // 10 images a second of 3 s at 30 fps (one per 3 frames).
    let images = r.count("/hde/image");
    assert!(images <= 31 && images + dropped >= 25, "{images}: {rec}");
    assert_eq!(r.count("/hde/camera_calibration"), images);
    // Time stamps are the frames' capture_ns; sequences their seq.
    let pj = r.json("/hde/actor/pose_json");
    for (m, j) in r.channels["/hde/actor/pose_json"].1.iter().zip(&pj) {
        assert_eq!(u64::from(m.0), j["seq"].as_u64().unwrap());
        assert_eq!(m.1, j["capture_ns"].as_u64().unwrap());
    }
    assert_eq!(
        rec["written"]["/hde/image"].as_u64().unwrap() as usize,
        images
    );
    assert!(rec["stopped"].is_null(), "{rec}");
    let _ = std::fs::remove_dir_all(&dir);
    inst.assert_clean_within(Duration::from_secs(2));
}

#[test]
fn an_existing_file_is_refused_before_any_stage_starts() {
    let inst = Instance::new("mcapexist", "");
    let dir = temp("exist");
    let file = dir.join("run.mcap");
    std::fs::write(&file, b"an earlier recording").unwrap();
    let out = inst.run_output(&["--frames", "30", "--record", file.to_str().unwrap()]);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        log.contains("the file exists; hde never overwrites a recording"),
        "{log}"
    );
    assert!(!log.contains("stage running"), "{log}");
    assert_eq!(std::fs::read(&file).unwrap(), b"an earlier recording");
    // A non-loopback live view needs asking for.
    let out = inst.run_output(&["--frames", "30", "--foxglove", "0.0.0.0:8765"]);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && log.contains("--foxglove-any-address"),
        "{log}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    inst.assert_clean_within(Duration::from_secs(2));
}

#[test]
fn the_size_limit_closes_a_readable_recording_and_the_run_goes_on() {
    let _one = serial();
    let inst = Instance::new("mcapsize", "");
    let dir = temp("size");
    let file = dir.join("run.mcap");
    let f = file.to_str().unwrap();
    let args = [
        &["--frames", "60", "--record", f][..],
        &RAW,
        &["--record-max-mb", "3"],
    ]
    .concat();
    let (s, log) = ok(&inst.run_output(&args));
    assert_eq!(
        (s["frames"].as_u64(), s["poses"].as_u64()),
        (Some(60), Some(60)),
        "{s}"
    );
    let rec = recorder_summary(&log);
    assert_eq!(rec["stopped"], "size_limit", "{rec}");
    assert!(
        log.contains("reached the --record-max-mb limit of 3 MB"),
        "{log}"
    );
    let size = std::fs::metadata(&file).unwrap().len();
    assert!(size <= 3 << 20, "{size}");
    // Closed properly: the summary is there and what it holds decodes.
    let r = Recording::read(&file);
    assert!(r.count("/hde/image") >= 1);
    assert!(r.count("/hde/image") < 60);
    let _ = std::fs::remove_dir_all(&dir);
    inst.assert_clean_within(Duration::from_secs(2));
}

#[test]
fn a_full_disk_stops_the_recording_not_the_run() {
    let _one = serial();
    let inst = Instance::new("mcapfull", "");
    let dir = temp("full");
    let file = dir.join("run.mcap");
    let script = "mount -t tmpfs -o size=1m hde-mcap-test \"$0\" || exit 99; \"$@\"";
    let f = file.to_str().unwrap();
    let out = inst.run_in_mount_namespace(
        script,
        dir.as_os_str(),
        &[&["--frames", "120", "--record", f][..], &RAW].concat(),
    );
    let (s, log) = ok(&out);
    assert_eq!(s["frames"], 120, "{s}");
    assert!(
        s["poses"].as_u64().unwrap() >= 115,
        "the pipeline went on: {s}"
    );
    let stop = format!("recording stopped: the disk of {f} is full");
    let errors = log
        .lines()
        .filter(|l| l.contains("ERROR") && l.contains(&stop));
    assert_eq!(errors.count(), 1, "{log}");
    assert_eq!(recorder_summary(&log)["stopped"], "disk_full", "{log}");
    let _ = std::fs::remove_dir_all(&dir);
    inst.assert_clean_within(Duration::from_secs(2));
}

/// Every pose's numbers as bits (NaN as null), by seq.
fn pose_bits(r: &Recording) -> BTreeMap<u64, Vec<Option<u64>>> {
    let keys = [
        "x",
        "y",
        "theta_world",
        "theta_image",
        "confidence",
        "range_m",
    ];
    r.json("/hde/actor/pose_json")
        .iter()
        .map(|p| {
            let mut v: Vec<Option<u64>> = keys
                .iter()
                .map(|k| p[k].as_f64().map(f64::to_bits))
                .collect();
            for k in ["covariance", "velocity", "box"] {
                v.extend(
                    p[k].as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().map(f64::to_bits)),
                );
            }
            v.push(p["status"].as_u64());
            v.push(p["track_id"].as_u64());
            (p["seq"].as_u64().unwrap(), v)
        })
        .collect()
}

#[test]
fn a_raw_recording_replays_to_the_recorded_poses_bit_for_bit() {
    let _one = serial();
    // Without the detector the replay publishes the recorded boxes (the
    // synthetic run's), as the recorded run had them.
    let inst = Instance::new("mcapreplay", "[detect]\nmode = \"off\"\n");
    let dir = temp("replay");
    let (a, b, c) = (dir.join("a.mcap"), dir.join("b.mcap"), dir.join("c.mcap"));
    let mut args = vec![
        "--frames",
        "45",
        "--fps",
        "15",
        "--record",
        a.to_str().unwrap(),
    ];
    args.extend(RAW);
    let (s1, log1) = ok(&inst.run_output(&args));
    let src = format!("mcap:{}", a.display());
    let mut args = vec!["--source", &src, "--record", b.to_str().unwrap()];
    args.extend(RAW);
    let (s2, log2) = ok(&inst.run_output(&args));
    let (ra, rb) = (Recording::read(&a), Recording::read(&b));
    assert_eq!(s2["frames"], 45, "every recorded frame replayed: {s2}");
    let (pa, pb) = (pose_bits(&ra), pose_bits(&rb));
    assert_eq!(
        pa.len() as u64,
        s1["poses"].as_u64().unwrap(),
        "{}",
        recorder_summary(&log1)
    );
    assert_eq!(
        pb.len() as u64,
        s2["poses"].as_u64().unwrap(),
        "{}",
        recorder_summary(&log2)
    );
    assert_eq!(pa.len(), 45, "{s1}");
    for (seq, want) in &pa {
        assert_eq!(pb.get(seq), Some(want), "pose of frame {seq}");
    }
    // The replayed frames are the recorded ones, byte for byte.
    assert_eq!(
        ra.channels["/hde/image"].1.len(),
        rb.channels["/hde/image"].1.len()
    );
    for (x, y) in ra.channels["/hde/image"]
        .1
        .iter()
        .zip(&rb.channels["/hde/image"].1)
    {
        let (x, y) = (
            RawImage::decode(&x.2[..]).unwrap(),
            RawImage::decode(&y.2[..]).unwrap(),
        );
        assert!(x.data == y.data);
    }
    // A JPEG recording replays too, lossy: every frame a pose, near the
    // recorded ones, not equal.
    let mut args = vec!["--source", &src, "--record", c.to_str().unwrap()];
    args.extend(["--record-image-hz", "0"]);
    let (s3, _) = ok(&inst.run_output(&args));
    assert_eq!(s3["poses"], 45, "{s3}");
    let jpeg_src = format!("mcap:{}", c.display());
    let (s4, _) = ok(&inst.run_output(&["--source", &jpeg_src]));
    assert_eq!(s4["frames"], 45, "{s4}");
    let _ = std::fs::remove_dir_all(&dir);
    inst.assert_clean_within(Duration::from_secs(2));
}

/// A port nobody listens on now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Connects to the live view, subscribes to `/hde/image` and returns the
/// socket, which the caller then never reads.
fn subscribe_and_stall(
    port: u16,
) -> tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<std::net::TcpStream>> {
    use tungstenite::client::IntoClientRequest;
    let mut req = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let t0 = std::time::Instant::now();
    let (mut ws, _) = loop {
        match tungstenite::connect(req.clone()) {
            Ok(c) => break c,
            Err(e) if t0.elapsed() < Duration::from_secs(20) => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => panic!("cannot connect to the live view: {e}"),
        }
    };
    // Read the advertisements until the image channel is seen.
    loop {
        let msg = ws.read().unwrap();
        let tungstenite::Message::Text(t) = msg else {
            continue;
        };
        let v: serde_json::Value = serde_json::from_str(&t).unwrap();
        if v["op"] != "advertise" {
            continue;
        }
        let image = v["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == "/hde/image");
        if let Some(c) = image {
            let sub = serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": c["id"]}]});
            ws.send(tungstenite::Message::Text(sub.to_string().into()))
                .unwrap();
            return ws;
        }
    }
}

#[test]
fn a_viewer_that_stops_reading_costs_the_pipeline_nothing() {
    let _one = serial();
    let inst = Instance::new("mcapview", "");
    let frames = "150";
    // Without a viewer.
    let (base, _) = ok(&inst.run_output(&["--frames", frames]));
    // With one that subscribes to raw frames and never reads them.
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let child = inst
        .hde(
            &[
                &["run", "--quiet", "--frames", frames, "--foxglove", &addr][..],
                &RAW,
            ]
            .concat(),
        )
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stalled = subscribe_and_stall(port);
    let out = child.wait_with_output().unwrap();
    let (viewed, log) = ok(&out);
    drop(stalled);
    let rec = recorder_summary(&log);
    assert!(
        rec["sent_live"]["/hde/image"].as_u64().unwrap() > 10,
        "the viewer was sent frames: {rec}"
    );
    for k in ["frames", "poses", "dropped", "restarts"] {
        assert_eq!(
            viewed[k], base[k],
            "{k}: with a stalled viewer {viewed}, without {base}"
        );
    }
    assert_eq!(viewed["poses"], 150, "{viewed}");
    inst.assert_clean_within(Duration::from_secs(2));
}

#[test]
fn a_vtest_run_is_recorded_with_its_detections_and_replays_with_detect_on() {
    let _one = serial();
    let video = repo_root().join(".deps/media/vtest.avi");
    assert!(
        video.is_file(),
        "{} is missing: run `make setup`",
        video.display()
    );
    let cfg = std::fs::read_to_string(repo_root().join("deploy/vtest.toml")).unwrap();
    let inst = Instance::new("mcapvtest", &cfg);
    let dir = temp("vtest");
    let (file, again) = (dir.join("vtest.mcap"), dir.join("replay.mcap"));
    // vtest.avi frames 350-794 are reserved: 40 of frames 0-349 only.
    let f = file.to_str().unwrap();
    let (s, log) = ok(&inst.run_output(&[&["--frames", "40", "--record", f][..], &RAW].concat()));
    assert_eq!(s["frames"], 40, "{s}");
    let r = Recording::read(&file);
    check_channels(&r, true);
    let rec = recorder_summary(&log);
    let dropped = rec["dropped_behind"].as_u64().unwrap() as usize;
    assert!(r.count("/hde/detections") + dropped >= 40, "{rec}");
    let most = |r: &Recording| {
        r.json("/hde/detections")
            .iter()
            .map(|d| d["boxes"].as_array().unwrap().len())
            .max()
            .unwrap_or(0)
    };
    assert!(most(&r) >= 2, "several people are detected: {}", most(&r));
    assert!(r
        .json("/hde/detections")
        .iter()
        .all(|d| d["seq"].as_u64().unwrap() < 350));
    // The raw recording replays through the detector (detect is on).
    let src = format!("mcap:{}", file.display());
    let (s2, _) = ok(&inst.run_output(&["--source", &src, "--record", again.to_str().unwrap()]));
    assert_eq!(
        s2["frames"].as_u64().unwrap() as usize,
        r.count("/hde/image"),
        "{s2}"
    );
    let r2 = Recording::read(&again);
    assert!(
        most(&r2) >= 2,
        "the detector ran on the replay: {}",
        most(&r2)
    );
    assert!(s2["poses"].as_u64().unwrap() >= 1, "{s2}");
    let _ = std::fs::remove_dir_all(&dir);
    inst.assert_clean_within(Duration::from_secs(2));
}
