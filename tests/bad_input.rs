//! Bad input from other processes. The test plays the external tracker
//! and the flight controller: it publishes boxes on `detections` and camera
//! poses on `camera_pose` (the synthetic source leaves both to it), some of
//! them broken. Each broken one must be refused with a logged error and
//! counted in the receiving stage's stats, no stage may die, and every good
//! input before and after must still become a pose.

use std::collections::BTreeMap;
use std::io::Read;
use std::process::Stdio;
use std::time::{Duration, Instant};

use hde_client::PoseSubscriber;
use hde_integration_tests::{signal, wait_with_timeout, Instance};
use hde_shm_types::open;
use hde_shm_types::{
    pose_status, ActorClass, ActorPose, CameraPose, Detection, Detections, GroundTruth, Intrinsics,
    PixelBox, ServiceNames, Stage, StageStats,
};
use iceoryx2::prelude::*;
use nix::sys::signal::Signal;

/// One entry of the catalogue: a name, whether the crop stage must accept
/// it, and how to turn the true box into the box the tracker sends.
struct Case {
    name: &'static str,
    good: bool,
    make: fn(PixelBox, (f32, f32)) -> Detections,
}

fn one(rect: PixelBox, track_id: u64) -> Detections {
    let mut d = Detections {
        count: 1,
        actor_index: 0,
        actor_track_id: track_id,
        ..Default::default()
    };
    d.boxes[0] = Detection {
        rect,
        class: ActorClass::Person as u32,
        score: 0.9,
        track_id,
    };
    d
}

const CASES: &[Case] = &[
    Case {
        name: "true box",
        good: true,
        make: |r, _| one(r, 7),
    },
    Case {
        name: "NaN coordinate",
        good: false,
        make: |r, _| one(PixelBox { x0: f32::NAN, ..r }, 7),
    },
    Case {
        name: "infinite coordinate",
        good: false,
        make: |r, _| {
            one(
                PixelBox {
                    x1: f32::INFINITY,
                    ..r
                },
                7,
            )
        },
    },
    Case {
        name: "zero size",
        good: false,
        make: |r, _| one(PixelBox { x1: r.x0, ..r }, 7),
    },
    Case {
        name: "negative size",
        good: false,
        make: |r, _| {
            one(
                PixelBox {
                    x0: r.x1,
                    x1: r.x0,
                    ..r
                },
                7,
            )
        },
    },
    Case {
        name: "entirely outside the frame",
        good: false,
        make: |r, (w, _)| {
            one(
                PixelBox {
                    x0: w + 50.0,
                    x1: w + 50.0 + r.width(),
                    ..r
                },
                7,
            )
        },
    },
    Case {
        name: "partly outside the frame (padded, accepted)",
        good: true,
        make: |r, _| {
            one(
                PixelBox {
                    x0: -r.width() * 0.5,
                    x1: r.width() * 0.5,
                    ..r
                },
                7,
            )
        },
    },
    Case {
        name: "absurdly large",
        good: false,
        make: |_, _| {
            one(
                PixelBox {
                    x0: -1e7,
                    y0: -1e7,
                    x1: 1e7,
                    y1: 1e7,
                },
                7,
            )
        },
    },
    Case {
        name: "actor track id not the box's",
        good: false,
        make: |r, _| {
            let mut d = one(r, 7);
            d.actor_track_id = 99;
            d
        },
    },
    Case {
        name: "actor index past the boxes",
        good: false,
        make: |r, _| {
            let mut d = one(r, 7);
            d.actor_index = 5;
            d
        },
    },
];

/// The pipeline under test and the test's own ports into it.
struct Feeds {
    inst: Instance,
    run: std::process::Child,
    log: std::path::PathBuf,
    node: Node<ipc::Service>,
    truth: iceoryx2::port::subscriber::Subscriber<ipc::Service, GroundTruth, ()>,
    dets: iceoryx2::port::publisher::Publisher<ipc::Service, Detections, ()>,
    dets_wake: iceoryx2::port::notifier::Notifier<ipc::Service>,
    cams: Option<(
        iceoryx2::port::publisher::Publisher<ipc::Service, CameraPose, ()>,
        iceoryx2::port::notifier::Notifier<ipc::Service>,
    )>,
    stats: iceoryx2::port::subscriber::Subscriber<ipc::Service, StageStats, ()>,
    poses: PoseSubscriber,
    /// Every pose received, by seq.
    got: BTreeMap<u64, ActorPose>,
    /// Highest `errors` per stage, and highest restart count, from `stats`.
    errors: BTreeMap<u32, u64>,
    restarts: u64,
}

impl Feeds {
    /// Starts `hde run` with `extra` config; the test publishes boxes, and
    /// camera poses too if `cameras`.
    fn start(tag: &str, extra: &str, cameras: bool) -> Feeds {
        let inst = Instance::new(tag, extra);
        let log = std::env::temp_dir().join(format!("hde-{tag}-{}.log", std::process::id()));
        let run = inst
            .hde(&["run", "--quiet"])
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).expect("log file"))
            .spawn()
            .expect("start hde run");
        let names = ServiceNames::new(&inst.prefix).unwrap();
        let node = NodeBuilder::new()
            .config(&inst.iox_config())
            .create::<ipc::Service>()
            .expect("node");
        let truth = open::pubsub::<GroundTruth>(&node, &names.ground_truth(), &open::GROUND_TRUTH)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let dets = open::pubsub::<Detections>(&node, &names.detections(), &open::DETECTIONS)
            .unwrap()
            .publisher_builder()
            .max_loaned_samples(open::DETECTIONS.max_loaned)
            .create()
            .unwrap();
        let dets_wake = open::event(&node, &names.detections(), &open::DETECTIONS)
            .unwrap()
            .notifier_builder()
            .create()
            .unwrap();
        let cams = cameras.then(|| {
            let p = open::pubsub::<CameraPose>(&node, &names.camera_pose(), &open::CAMERA_POSE)
                .unwrap()
                .publisher_builder()
                .max_loaned_samples(open::CAMERA_POSE.max_loaned)
                .create()
                .unwrap();
            let w = open::event(&node, &names.camera_pose(), &open::CAMERA_POSE)
                .unwrap()
                .notifier_builder()
                .create()
                .unwrap();
            (p, w)
        });
        let stats = open::pubsub::<StageStats>(&node, &names.stats(), &open::STATS)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let poses = inst.client();
        Feeds {
            inst,
            run,
            log,
            node,
            truth,
            dets,
            dets_wake,
            cams,
            stats,
            poses,
            got: BTreeMap::new(),
            errors: BTreeMap::new(),
            restarts: 0,
        }
    }

    /// The next visible frame's ground truth, if one arrived.
    fn next_truth(&mut self) -> Option<GroundTruth> {
        while let Some(t) = self.truth.receive().unwrap() {
            let t = *t.payload();
            if t.visible != 0 {
                return Some(t);
            }
        }
        None
    }

    fn send_boxes(&self, meta: hde_shm_types::FrameMeta, mut d: Detections) {
        d.meta = meta;
        d.meta.stamp(Stage::Detect);
        self.dets.send_copy(d).unwrap();
        let _ = self.dets_wake.notify();
    }

    fn send_camera(&self, mut c: CameraPose, meta: hde_shm_types::FrameMeta) {
        let (p, w) = self.cams.as_ref().expect("camera feed");
        c.meta = meta;
        p.send_copy(c).unwrap();
        let _ = w.notify();
    }

    /// Collects poses and stats for `wait`.
    fn collect(&mut self, wait: Duration) {
        let t0 = Instant::now();
        loop {
            while let Some(p) = self.poses.wait_each(Duration::from_millis(5)).unwrap() {
                self.got.insert(p.meta.seq, p);
            }
            while let Some(s) = self.stats.receive().unwrap() {
                let s = *s.payload();
                let e = self.errors.entry(s.stage).or_default();
                *e = (*e).max(s.errors);
                self.restarts = self.restarts.max(u64::from(s.restarts));
            }
            if t0.elapsed() >= wait {
                break;
            }
        }
    }

    /// Stops the pipeline; returns the summary and the log, and checks that
    /// nothing is left behind.
    fn stop(mut self) -> (serde_json::Value, String) {
        self.collect(Duration::from_secs(2));
        signal(self.run.id() as i32, Signal::SIGTERM);
        assert!(wait_with_timeout(&mut self.run, Duration::from_secs(20)).success());
        let mut out = String::new();
        self.run
            .stdout
            .take()
            .unwrap()
            .read_to_string(&mut out)
            .unwrap();
        let summary: serde_json::Value =
            serde_json::from_str(out.lines().last().unwrap_or_default()).expect("summary JSON");
        let log = std::fs::read_to_string(&self.log).unwrap_or_default();
        let _ = std::fs::remove_file(&self.log);
        let Feeds {
            inst,
            node,
            truth,
            dets,
            dets_wake,
            cams,
            stats,
            poses,
            ..
        } = self;
        drop((truth, dets, dets_wake, cams, stats, poses, node));
        inst.assert_clean();
        (summary, log)
    }
}

fn assert_logged(log: &str, needles: &[&str]) {
    for needle in needles {
        assert!(
            log.contains(needle),
            "no logged error containing {needle:?} in:\n{log}"
        );
    }
}

#[test]
fn bad_tracker_boxes_are_refused_and_good_ones_around_them_are_not_lost() {
    let mut f = Feeds::start("badbox", "[synthetic]\npublish_boxes = false\n", false);
    let rounds = 3;
    let total = rounds * CASES.len();
    let mut sent: BTreeMap<u64, usize> = BTreeMap::new();
    let t0 = Instant::now();
    while sent.len() < total {
        assert!(t0.elapsed() < Duration::from_secs(60), "pipeline too slow");
        while let Some(t) = f.next_truth() {
            if sent.len() == total {
                break;
            }
            let case = sent.len() % CASES.len();
            f.send_boxes(t.meta, (CASES[case].make)(t.rect, (640.0, 480.0)));
            sent.insert(t.meta.seq, case);
        }
        f.collect(Duration::ZERO);
    }
    f.collect(Duration::from_secs(1));
    let crop_errors = f.errors.get(&(Stage::Crop as u32)).copied().unwrap_or(0);
    let restarts = f.restarts;
    let got = std::mem::take(&mut f.got);
    let (summary, log) = f.stop();

    let mut bad_sent = 0u64;
    for (seq, &case) in &sent {
        let c = &CASES[case];
        if c.good {
            assert!(
                got.contains_key(seq),
                "frame {seq} ({}) gave no pose: good boxes around bad ones must not be lost",
                c.name
            );
        } else {
            bad_sent += 1;
            assert!(
                !got.get(seq).is_some_and(|p| p.is_valid()),
                "frame {seq} ({}) gave a valid pose from a bad box",
                c.name
            );
        }
    }
    assert_eq!(
        crop_errors, bad_sent,
        "the crop stage counted {crop_errors} errors for {bad_sent} bad box sets"
    );
    assert_eq!(summary["restarts"], 0, "a stage died: {summary}");
    assert_eq!(restarts, 0);
    assert_logged(
        &log,
        &[
            "not finite or has no area",
            "entirely outside",
            "exceeds",
            "another track",
            "past the boxes",
        ],
    );
}

/// A fixed camera 10 m above the world origin, looking along +x and 45°
/// down (OpenCV axes: x right, y down, z forward), 640×480, f = 554 px.
fn camera(pitch_down_deg: f64) -> CameraPose {
    let (s, c) = pitch_down_deg.to_radians().sin_cos();
    // Columns: right (0, −1, 0), down (−s, 0, −c), forward (c, 0, −s).
    let rotation = [0.0, -s, c, -1.0, 0.0, 0.0, 0.0, -c, -s];
    CameraPose {
        intrinsics: Intrinsics {
            fx: 554.0,
            fy: 554.0,
            cx: 319.5,
            cy: 239.5,
            distortion: [0.0; 5],
            width: 640,
            height: 480,
        },
        rotation,
        translation: [0.0, 0.0, 10.0],
        ..Default::default()
    }
}

/// Where the foot point of `b` meets the ground for `camera(45)`, computed
/// here independently of the daemon.
fn expected_ground(b: &PixelBox) -> (f64, f64) {
    let cam = camera(45.0);
    let r = cam.rotation;
    let i = cam.intrinsics;
    let u = f64::from(0.5 * (b.x0 + b.x1)) - 0.5;
    let v = f64::from(b.y1) - 0.5;
    let d = [(u - i.cx) / i.fx, (v - i.cy) / i.fy, 1.0];
    let w = [
        r[0] * d[0] + r[1] * d[1] + r[2] * d[2],
        r[3] * d[0] + r[4] * d[1] + r[5] * d[2],
        r[6] * d[0] + r[7] * d[1] + r[8] * d[2],
    ];
    let t = -cam.translation[2] / w[2];
    (cam.translation[0] + t * w[0], cam.translation[1] + t * w[1])
}

#[test]
fn bad_camera_poses_and_rays_above_the_horizon_give_flagged_poses_not_wrong_ones() {
    let mut f = Feeds::start(
        "badcam",
        "[synthetic]\npublish_boxes = false\npublish_camera_pose = false\n\n\
         [raycast]\nfootprint_correction = false\npose_tolerance_ms = 200.0\n",
        true,
    );
    // One box for every frame, inside the image; the camera is what varies.
    let b = PixelBox {
        x0: 300.0,
        y0: 250.0,
        x1: 340.0,
        y1: 330.0,
    };
    let (ex, ey) = expected_ground(&b);
    #[derive(Clone, Copy, PartialEq, Debug)]
    enum Kind {
        Good,
        NanRotation,
        NotARotation,
        LooksUp,
        Missing,
    }
    use Kind::*;
    // Good frames around each bad pose; then the pose stream stops for 20
    // frames (stale, then missing poses) and comes back.
    let mut plan: Vec<Kind> = Vec::new();
    for _ in 0..2 {
        plan.extend([
            Good,
            Good,
            NanRotation,
            Good,
            NotARotation,
            Good,
            LooksUp,
            Good,
        ]);
    }
    plan.extend([Missing; 20]);
    plan.extend([Good; 4]);
    let mut sent: Vec<(u64, Kind)> = Vec::new();
    let t0 = Instant::now();
    while sent.len() < plan.len() {
        assert!(t0.elapsed() < Duration::from_secs(60), "pipeline too slow");
        while let Some(t) = f.next_truth() {
            let Some(&kind) = plan.get(sent.len()) else {
                break;
            };
            let cam = match kind {
                Good => Some(camera(45.0)),
                NanRotation => Some(CameraPose {
                    rotation: [f64::NAN; 9],
                    ..camera(45.0)
                }),
                NotARotation => {
                    let mut c = camera(45.0);
                    c.rotation.iter_mut().for_each(|v| *v *= 1.1);
                    Some(c)
                }
                LooksUp => Some(camera(-30.0)),
                Missing => None,
            };
            // The pose goes first, as a flight controller's would.
            if let Some(c) = cam {
                f.send_camera(c, t.meta);
            }
            f.send_boxes(t.meta, one(b, 7));
            sent.push((t.meta.seq, kind));
        }
        f.collect(Duration::ZERO);
    }
    f.collect(Duration::from_secs(1));
    let raycast_errors = f.errors.get(&(Stage::Raycast as u32)).copied().unwrap_or(0);
    let restarts = f.restarts;
    let got = std::mem::take(&mut f.got);
    let (summary, log) = f.stop();

    // A frame without its own usable pose may use the last stored one if
    // it is within the tolerance (flagged), and otherwise has no pose:
    // which applies follows from the capture times, not from timing luck.
    let tol_ns = 200_000_000u64;
    let mut last_stored: Option<u64> = None;
    let mut flagged = 0;
    for &(seq, kind) in &sent {
        let p = got
            .get(&seq)
            .unwrap_or_else(|| panic!("frame {seq} ({kind:?}) gave no pose at all"));
        let near = |p: &ActorPose| (p.x - ex).hypot(p.y - ey) < 1e-3;
        let stand_in = pose_status::POSE_INTERPOLATED | pose_status::POSE_NEAREST;
        match kind {
            Good => {
                assert!(
                    p.is_valid() && near(p),
                    "frame {seq}: {p:?}, expected ({ex}, {ey})"
                );
                assert_eq!(p.status & stand_in, 0, "frame {seq} had its own pose");
                last_stored = Some(p.meta.capture_ns);
            }
            LooksUp => {
                assert!(
                    !p.is_valid(),
                    "frame {seq}: a ray above the horizon gave {p:?}"
                );
                assert_ne!(p.status & pose_status::RAY_MISSES_GROUND, 0, "{p:?}");
                assert!(p.x.is_nan() && p.y.is_nan());
                last_stored = Some(p.meta.capture_ns);
            }
            NanRotation | NotARotation | Missing => {
                let age = last_stored.map(|t| p.meta.capture_ns.saturating_sub(t));
                if age.is_some_and(|a| a <= tol_ns) {
                    assert!(p.is_valid() && near(p), "frame {seq} ({kind:?}): {p:?}");
                    assert_ne!(
                        p.status & stand_in,
                        0,
                        "frame {seq} ({kind:?}) must be flagged"
                    );
                } else {
                    assert!(
                        !p.is_valid(),
                        "frame {seq} ({kind:?}) {age:?} ns after a pose: {p:?}"
                    );
                    assert_ne!(p.status & pose_status::NO_CAMERA_POSE, 0, "{p:?}");
                    flagged += 1;
                }
            }
        }
    }
    assert!(
        flagged >= 5,
        "only {flagged} of 20 frames without a camera pose were past the tolerance"
    );
    assert_eq!(
        raycast_errors, 4,
        "two NaN and two non-orthonormal camera poses"
    );
    assert_eq!(summary["restarts"], 0, "a stage died: {summary}");
    assert_eq!(restarts, 0);
    assert_logged(
        &log,
        &[
            "rejecting camera pose",
            "non-finite rotation",
            "not a proper rotation",
        ],
    );
}
