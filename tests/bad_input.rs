//! Bad input from other processes: an external tracker's boxes that are
//! NaN, infinite, empty, inverted, outside the frame, absurdly large or
//! pointing at the wrong track. Each must be refused with a logged error
//! and counted in the crop stage's stats, no stage may die, and every good
//! box before and after must still become a pose.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Read;
use std::process::Stdio;
use std::time::{Duration, Instant};

use hde_client::PoseSubscriber;
use hde_integration_tests::{signal, wait_with_timeout, Instance};
use hde_shm_types::open;
use hde_shm_types::{
    ActorClass, Detection, Detections, GroundTruth, PixelBox, ServiceNames, Stage, StageStats,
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

#[test]
fn bad_tracker_boxes_are_refused_and_good_ones_around_them_are_not_lost() {
    let inst = Instance::new("badbox", "[synthetic]\npublish_boxes = false\n");
    let log = std::env::temp_dir().join(format!("hde-badbox-{}.log", std::process::id()));
    let mut run = inst
        .hde(&["run", "--quiet"])
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log).expect("log file"))
        .spawn()
        .expect("start hde run");

    // The test is the external tracker: it learns each frame's true box from
    // `ground_truth` and publishes a (good or bad) box set on `detections`.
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
    let wake = open::event(&node, &names.detections(), &open::DETECTIONS)
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap();
    let stats = open::pubsub::<StageStats>(&node, &names.stats(), &open::STATS)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let mut poses = PoseSubscriber::builder()
        .prefix(&inst.prefix)
        .iceoryx2_prefix(&inst.iox_prefix)
        .create()
        .expect("client");

    let rounds = 3;
    let mut sent: BTreeMap<u64, usize> = BTreeMap::new();
    let mut got: BTreeSet<u64> = BTreeSet::new();
    let mut valid: BTreeSet<u64> = BTreeSet::new();
    let mut crop_errors = 0u64;
    let mut restarts = 0u64;
    let t0 = Instant::now();
    let mut next_case = 0usize;
    while next_case < rounds * CASES.len() {
        assert!(t0.elapsed() < Duration::from_secs(60), "pipeline too slow");
        while let Some(t) = truth.receive().unwrap() {
            let t = *t.payload();
            // Start with the first frame the tracker sees, only visible ones.
            if t.visible == 0 || next_case >= rounds * CASES.len() {
                continue;
            }
            let case = next_case % CASES.len();
            next_case += 1;
            let frame = (640.0, 480.0);
            let mut d = (CASES[case].make)(t.rect, frame);
            d.meta = t.meta;
            d.meta.stamp(Stage::Detect);
            dets.send_copy(d).unwrap();
            let _ = wake.notify();
            sent.insert(t.meta.seq, case);
        }
        while let Some(p) = poses.wait_each(Duration::from_millis(5)).unwrap() {
            got.insert(p.meta.seq);
            if p.is_valid() {
                valid.insert(p.meta.seq);
            }
        }
    }
    // Let the last poses arrive, then collect the crop stage's counters.
    let settle = Instant::now();
    while settle.elapsed() < Duration::from_secs(2) {
        if let Some(p) = poses.wait_each(Duration::from_millis(20)).unwrap() {
            got.insert(p.meta.seq);
            if p.is_valid() {
                valid.insert(p.meta.seq);
            }
        }
        while let Some(s) = stats.receive().unwrap() {
            let s = *s.payload();
            if s.stage == Stage::Crop as u32 {
                crop_errors = crop_errors.max(s.errors);
            }
            restarts = restarts.max(u64::from(s.restarts));
        }
    }
    signal(run.id() as i32, Signal::SIGTERM);
    assert!(wait_with_timeout(&mut run, Duration::from_secs(20)).success());
    let mut out = String::new();
    run.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(out.lines().last().unwrap_or_default()).expect("summary JSON");
    let log_text = std::fs::read_to_string(&log).unwrap_or_default();
    let _ = std::fs::remove_file(&log);
    drop((truth, dets, wake, stats, poses, node));

    let mut bad_sent = 0u64;
    for (seq, &case) in &sent {
        let c = &CASES[case];
        if c.good {
            assert!(
                got.contains(seq),
                "frame {seq} ({}) gave no pose: good boxes around bad ones must not be lost",
                c.name
            );
        } else {
            bad_sent += 1;
            assert!(
                !valid.contains(seq),
                "frame {seq} ({}) gave a valid pose from a bad box",
                c.name
            );
        }
    }
    assert_eq!(sent.len(), rounds * CASES.len());
    assert_eq!(
        crop_errors, bad_sent,
        "the crop stage counted {crop_errors} errors for {bad_sent} bad box sets"
    );
    assert_eq!(summary["restarts"], 0, "a stage died: {summary}");
    assert_eq!(restarts, 0);
    for needle in [
        "not finite or has no area",
        "entirely outside",
        "exceeds",
        "another track",
        "past the boxes",
    ] {
        assert!(
            log_text.contains(needle),
            "no logged error containing {needle:?} in:\n{log_text}"
        );
    }
    inst.assert_clean();
}
