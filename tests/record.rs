//! `hde run --record-tracks DIR`: the recorder beside a running pipeline.
//! What it writes is the trainer's dataset layout; its crops are the crops
//! infer received (a subscriber of this test gets the same samples); its
//! counters add up; a size limit or a full disk stops the recording, never
//! the run; nothing of the instance is left behind.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use hde_integration_tests::Instance;
use hde_shm_types::{open, CropHeader, ServiceNames, CROP_SIZE, CROP_TENSOR_LEN};
use iceoryx2::prelude::*;

/// One recording at a time: each runs a whole pipeline, and what is
/// checked (a recorder that keeps up) should not depend on how many run
/// beside it on a small machine.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hde-record-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// One crop as this test's subscriber received it: the header and the
/// tensor quantised as the trainer does, with the worst quantisation error.
struct Seen {
    header: CropHeader,
    rgb: Vec<u8>,
    max_err: f32,
}

/// Subscribes to the instance's `crops` (beside infer and the recorder)
/// until `stop`; returns the crops by frame seq.
fn watch_crops(
    inst: &Instance,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<BTreeMap<u64, Seen>> {
    let iox = inst.iox_config();
    let name = ServiceNames::new(&inst.prefix).unwrap().crops();
    let (ready, is_ready) = mpsc::channel();
    let h = std::thread::spawn(move || {
        let node = NodeBuilder::new()
            .config(&iox)
            .create::<ipc::Service>()
            .unwrap();
        let svc = open::pubsub_slice::<ipc::Service, f32, CropHeader>(&node, &name, &open::CROPS)
            .unwrap();
        let sub = svc.subscriber_builder().create().unwrap();
        ready.send(()).unwrap();
        let mut seen = BTreeMap::new();
        let plane = CROP_SIZE * CROP_SIZE;
        while !stop.load(Ordering::Relaxed) {
            let Some(s) = sub.receive().unwrap() else {
                std::thread::sleep(Duration::from_millis(1));
                continue;
            };
            let t = s.payload();
            assert_eq!(t.len(), CROP_TENSOR_LEN);
            let mut rgb = vec![0u8; plane * 3];
            let mut max_err = 0.0f32;
            for c in 0..3 {
                for i in 0..plane {
                    let v = t[c * plane + i];
                    let q = (v * 127.5 + 127.5).round().clamp(0.0, 255.0) as u8;
                    rgb[i * 3 + c] = q;
                    max_err = max_err.max((q as f32 / 127.5 - 1.0 - v).abs());
                }
            }
            let header = *s.user_header();
            seen.insert(
                header.meta.seq,
                Seen {
                    header,
                    rgb,
                    max_err,
                },
            );
        }
        seen
    });
    is_ready.recv().unwrap();
    h
}

/// A 192×192 (or 256×256) RGB8 PNG's pixels and side.
fn read_png(path: &Path) -> (u32, Vec<u8>) {
    let f = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut r = png::Decoder::new(std::io::BufReader::new(f))
        .read_info()
        .unwrap();
    let mut buf = vec![0u8; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", path.display());
    assert_eq!(info.width, info.height, "{}", path.display());
    buf.truncate(info.buffer_size());
    (info.width, buf)
}

/// One CSV row, by column name.
type Row = HashMap<String, String>;

/// A CSV file as header → value maps (no quoting: hde writes none).
fn csv(path: &Path) -> Vec<Row> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let head: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_owned)
        .collect();
    lines
        .map(|l| {
            let cols: Vec<&str> = l.split(',').collect();
            assert_eq!(cols.len(), head.len(), "{}: {l}", path.display());
            head.iter()
                .cloned()
                .zip(cols.iter().map(|c| c.to_string()))
                .collect()
        })
        .collect()
}

fn num(r: &Row, k: &str) -> f64 {
    r[k].parse().unwrap_or_else(|_| panic!("{k} = {:?}", r[k]))
}

/// The sessions' summaries in `sessions.jsonl`.
fn sessions(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("sessions.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["summary"].clone())
        .collect()
}

/// `recorded + dropped = crops_seen`, and the parts of `dropped`.
fn assert_counters_add_up(s: &serde_json::Value) {
    let n = |k: &str| s[k].as_u64().unwrap_or_else(|| panic!("{k} in {s}"));
    assert_eq!(n("recorded") + n("dropped"), n("crops_seen"), "{s}");
    assert_eq!(
        n("dropped"),
        n("dropped_behind") + n("dropped_after_stop") + n("failed"),
        "{s}"
    );
}

/// The dataset's own consistency: index and tracks agree row by row,
/// each track is one sequence numbered 0, 1, … in increasing frame seq
/// (track ids are the tracker's, per run: a later session may reuse one),
/// every file is there; returns (index rows, tracks rows).
fn check_dataset(dir: &Path) -> (Vec<Row>, Vec<Row>) {
    let index = csv(&dir.join("index.csv"));
    let tracks = csv(&dir.join("tracks.csv"));
    assert_eq!(index.len(), tracks.len());
    let mut last: HashMap<String, (u64, u64, String)> = HashMap::new();
    let mut track_of: HashMap<String, String> = HashMap::new();
    for (i, t) in index.iter().zip(&tracks) {
        for k in ["file", "sequence", "frame", "class"] {
            assert_eq!(i[k], t[k], "{k}");
        }
        assert_eq!(i["theta_image"], "", "unlabelled");
        assert!(["person", "car", "unknown"].contains(&i["class"].as_str()));
        let (seq, frame) = (num(t, "seq") as u64, num(t, "frame") as u64);
        let s = t["sequence"].clone();
        // One sequence per track id, and one track id per sequence.
        let tid = track_of
            .entry(s.clone())
            .or_insert_with(|| t["track_id"].clone());
        assert_eq!(*tid, t["track_id"], "sequence {s}");
        match last.get(&s) {
            Some((f, q, class)) => {
                assert_eq!(frame, f + 1, "sequence {s}: frames are 0, 1, …");
                assert!(seq > *q, "sequence {s}: seq {seq} after {q}");
                assert_eq!(&t["class"], class);
            }
            None => assert_eq!(frame, 0, "sequence {s} starts at frame 0"),
        }
        last.insert(s, (frame, seq, t["class"].clone()));
        assert!(dir.join(&t["file"]).is_file(), "{}", t["file"]);
        if !t["context_file"].is_empty() {
            assert!(dir.join(&t["context_file"]).is_file());
        }
    }
    // No partial file is left.
    for sub in ["crops", "context"] {
        for e in std::fs::read_dir(dir.join(sub)).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            assert!(name.ends_with(".png"), "{sub}/{name}");
        }
    }
    (index, tracks)
}

#[test]
fn every_recorded_crop_is_the_crop_infer_received() {
    let _one = serial();
    let inst = Instance::new("record", "");
    let dir = temp("exact");
    let stop = Arc::new(AtomicBool::new(false));
    let watcher = watch_crops(&inst, stop.clone());
    let (s, out) = inst.run_frames(200, &["--record-tracks", dir.to_str().unwrap()]);
    stop.store(true, Ordering::Relaxed);
    let seen = watcher.join().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert_eq!(s["frames"], 200, "{s}");
    assert!(
        log.contains("recorder started") && log.contains("recording finished"),
        "{log}"
    );

    let (index, tracks) = check_dataset(&dir);
    let sum = sessions(&dir);
    assert_eq!(sum.len(), 1);
    let sum = &sum[0];
    assert_counters_add_up(sum);
    assert_eq!(
        sum["recorded"].as_u64().unwrap(),
        index.len() as u64,
        "{sum}"
    );
    assert_eq!(sum["stopped"], serde_json::Value::Null, "{sum}");
    // The recorder saw what this subscriber saw (both subscribe before the
    // first frame), and kept up at 30 fps.
    let seen_by_recorder = sum["crops_seen"].as_u64().unwrap();
    assert!(
        seen_by_recorder <= seen.len() as u64 && seen_by_recorder >= 190,
        "{sum}, test saw {}",
        seen.len()
    );
    assert!(index.len() >= 190, "only {} recorded: {sum}", index.len());

    let (mut valid_poses, mut no_context) = (0, 0);
    let mut prev: HashMap<u64, (f64, f64, u64)> = HashMap::new();
    for t in &tracks {
        let seq = num(t, "seq") as u64;
        let got = seen
            .get(&seq)
            .unwrap_or_else(|| panic!("seq {seq} was never published on crops"));
        let h = &got.header;
        // The PNG is the tensor infer received, quantised as the trainer
        // stores crops: byte for byte. Read back as v / 127.5 − 1 it is the
        // tensor within half a quantisation step.
        let (side, px) = read_png(&dir.join(&t["file"]));
        assert_eq!(side as usize, CROP_SIZE);
        assert!(
            px == got.rgb,
            "seq {seq}: the recorded crop differs from infer's input"
        );
        assert!(got.max_err <= 0.5 / 127.5 + 1e-6, "{}", got.max_err);
        // The row is the header's.
        assert_eq!(num(t, "track_id") as u64, h.track_id);
        assert_eq!(num(t, "capture_ns") as u64, h.meta.capture_ns);
        assert_eq!(t["class"], "person");
        assert_eq!(h.class, 1);
        for (k, v) in [
            ("box_x0", h.source_box.x0),
            ("box_y1", h.source_box.y1),
            ("square_side", h.square_side),
        ] {
            assert!(
                (num(t, k) - v as f64).abs() <= 0.006,
                "{k}: {} vs {v}",
                t[k]
            );
        }
        // The context square: 1.25 × the box height around its centre
        // (when the recorder still held the frame; counted otherwise).
        if t["context_file"].is_empty() {
            no_context += 1;
        } else {
            let ctx_side = num(t, "context_side");
            assert_eq!(
                ctx_side,
                (1.25 * (h.source_box.y1 - h.source_box.y0) as f64).round()
            );
            let (cside, _) = read_png(&dir.join(&t["context_file"]));
            assert_eq!(cside, 256);
        }
        // The foot point's motion since the previous recorded crop.
        let foot = (
            0.5 * (h.source_box.x0 + h.source_box.x1) as f64,
            h.source_box.y1 as f64,
            h.meta.capture_ns,
        );
        match prev.get(&h.track_id).copied() {
            None => assert_eq!(t["foot_vx_px_s"], ""),
            Some(p) => {
                let dt = (foot.2 - p.2) as f64 * 1e-9;
                let vx = (foot.0 - p.0) / dt;
                assert!(
                    (num(t, "foot_vx_px_s") - vx).abs() <= 0.01 + 1e-4 * vx.abs(),
                    "{} vs {vx}",
                    t["foot_vx_px_s"]
                );
            }
        }
        prev.insert(h.track_id, foot);
        if !t["ground_x"].is_empty() {
            assert!(
                num(t, "pose_status") as u32 & 1 == 1,
                "ground only with a valid pose"
            );
            valid_poses += 1;
        }
    }
    assert_eq!(sum["context_missing"], no_context, "{sum}");
    assert!(
        no_context * 20 <= tracks.len(),
        "{no_context} without context: {sum}"
    );
    // The synthetic drone's camera is calibrated: ground positions.
    assert!(
        valid_poses * 10 >= tracks.len() * 9,
        "{valid_poses} of {}",
        tracks.len()
    );
    std::fs::remove_dir_all(&dir).unwrap();
    inst.assert_clean_within(Duration::from_secs(2));
}

#[test]
fn the_size_limit_stops_the_recording_not_the_run_and_a_second_session_adds_sequences() {
    let _one = serial();
    let inst = Instance::new("recmax", "");
    let dir = temp("max");
    let d = dir.to_str().unwrap();
    let (s, out) = inst.run_frames(120, &["--record-tracks", d, "--record-max-mb", "1"]);
    let log = String::from_utf8_lossy(&out.stderr);
    assert_eq!(s["frames"], 120, "{s}");
    assert!(
        s["poses"].as_u64().unwrap() >= 115,
        "the pipeline went on: {s}"
    );
    assert!(log.contains("--record-max-mb 1 reached in"), "{log}");
    let sum = sessions(&dir)[0].clone();
    assert_counters_add_up(&sum);
    assert_eq!(sum["stopped"], "max_size", "{sum}");
    assert!(sum["bytes"].as_u64().unwrap() <= 1 << 20, "{sum}");
    let first = sum["recorded"].as_u64().unwrap();
    assert!(
        first >= 3 && sum["dropped_after_stop"].as_u64().unwrap() > 0,
        "{sum}"
    );

    // Again into the same folder: a new sequence after the first one.
    let (s, _) = inst.run_frames(30, &["--record-tracks", d, "--record-max-mb", "1"]);
    assert_eq!(s["frames"], 30, "{s}");
    let all = sessions(&dir);
    assert_eq!(all.len(), 2);
    assert_eq!(all[1]["first_sequence"], 1, "{}", all[1]);
    let (index, _) = check_dataset(&dir);
    let second = all[1]["recorded"].as_u64().unwrap();
    assert_eq!(index.len() as u64, first + second);
    let seqs: std::collections::BTreeSet<_> = index.iter().map(|r| r["sequence"].clone()).collect();
    assert_eq!(seqs.into_iter().collect::<Vec<_>>(), ["0", "1"]);
    std::fs::remove_dir_all(&dir).unwrap();
    inst.assert_clean_within(Duration::from_secs(2));
}

// The recording folder is a 1 MiB tmpfs in a private mount namespace: a
// real ENOSPC, with no loop device. Where `unshare -m` is refused the
// build script says so and the test shows as ignored, never as a pass.
#[test]
#[cfg_attr(
    hde_no_private_mounts,
    ignore = "`unshare -m` is refused on this machine (needs CAP_SYS_ADMIN)"
)]
fn a_full_disk_stops_the_recording_not_the_run() {
    let _one = serial();
    let inst = Instance::new("recfull", "");
    let dir = temp("full");
    let copy = PathBuf::from(format!("{}.copy", dir.display()));
    let _ = std::fs::remove_dir_all(&copy);
    std::fs::create_dir_all(&dir).unwrap();
    // Mount, run, keep a copy of what the full disk holds, unmount (with
    // the namespace).
    let script = "mount -t tmpfs -o size=1m hde-record-test \"$0\" || exit 99; \
                  \"$@\"; rc=$?; cp -r \"$0\" \"$0.copy\"; exit $rc";
    let d = dir.to_str().unwrap();
    let out = inst.run_in_mount_namespace(
        script,
        dir.as_os_str(),
        &["--frames", "120", "--record-tracks", d],
    );
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}\n{log}", out.status);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let s: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(s["frames"], 120, "{s}");
    assert!(
        s["poses"].as_u64().unwrap() >= 115,
        "the pipeline went on: {s}"
    );
    // One clear line naming the folder.
    let stop = format!("recording stopped: the disk of {} is full", dir.display());
    let errors = log
        .lines()
        .filter(|l| l.contains("ERROR") && l.contains(&stop));
    assert_eq!(errors.count(), 1, "{log}");
    // The final summary line.
    let line = log
        .lines()
        .find(|l| l.contains("recording finished"))
        .unwrap_or_else(|| panic!("{log}"));
    let sum: serde_json::Value =
        serde_json::from_str(line.split_once("summary=").unwrap().1).unwrap();
    assert_counters_add_up(&sum);
    assert_eq!(sum["stopped"], "disk_full", "{sum}");
    assert!(sum["recorded"].as_u64().unwrap() >= 1, "{sum}");
    // What the full disk holds is a readable dataset of what was recorded.
    let (index, _) = check_dataset(&copy);
    assert_eq!(
        index.len() as u64,
        sum["recorded"].as_u64().unwrap(),
        "{sum}"
    );
    std::fs::remove_dir_all(&copy).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    inst.assert_clean_within(Duration::from_secs(2));
}
