//! An external tracker feeding hde: with `detect.mode = "off"`, boxes on
//! `<prefix>/detections` drive the pipeline instead of hde's own detector.
//!
//! This example subscribes to `frames` (as a real tracker would, to see the
//! pixels), and for each frame publishes one box on `detections` with the
//! frame's `meta` (its `seq` pairs boxes and frame in the crop stage):
//!
//! ```text
//! # the same box on every frame (a fixed region of interest):
//! cargo run --release -p hde-client --example external_tracker -- --box 100,80,160,240
//! # or one line per frame from another program: "x0 y0 x1 y1" or "-" (no actor)
//! my_tracker | cargo run --release -p hde-client --example external_tracker
//! ```
//!
//! Options: `--prefix P`, `--iceoryx2-prefix P`, `--class person|car`,
//! `--count N` (stop after N frames). Start it before or after `hde run`;
//! it waits for the services.

use std::io::BufRead;
use std::process::ExitCode;
use std::time::Duration;

use hde_shm_types::{open, ActorClass, Detection, Detections, FrameHeader, PixelBox, ServiceNames};
use iceoryx2::prelude::*;

fn parse_box(s: &str, sep: char) -> Option<PixelBox> {
    let v: Vec<f32> = s
        .split(sep)
        .filter(|t| !t.is_empty())
        .map(|t| t.trim().parse().ok())
        .collect::<Option<_>>()?;
    match v[..] {
        [x0, y0, x1, y1] => Some(PixelBox { x0, y0, x1, y1 }),
        _ => None,
    }
}

fn main() -> ExitCode {
    let (mut prefix, mut iox) = ("hde".to_owned(), String::new());
    let mut fixed: Option<PixelBox> = None;
    let mut class = ActorClass::Person;
    let mut count = u64::MAX;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_default();
        match a.as_str() {
            "--prefix" => prefix = value(),
            "--iceoryx2-prefix" => iox = value(),
            "--box" => match parse_box(&value(), ',') {
                Some(b) => fixed = Some(b),
                None => {
                    eprintln!("--box takes X0,Y0,X1,Y1 in pixels");
                    return ExitCode::from(64);
                }
            },
            "--class" => {
                class = if value() == "car" {
                    ActorClass::Car
                } else {
                    ActorClass::Person
                }
            }
            "--count" => count = value().parse().unwrap_or(u64::MAX),
            _ => {
                eprintln!("usage: external_tracker [--box X0,Y0,X1,Y1] [--class person|car] [--count N] [--prefix P] [--iceoryx2-prefix P]");
                return ExitCode::from(64);
            }
        }
    }
    match run(&prefix, &iox, fixed, class, count) {
        Ok(n) => {
            eprintln!("external_tracker: published boxes for {n} frames");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("external_tracker: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(
    prefix: &str,
    iox: &str,
    fixed: Option<PixelBox>,
    class: ActorClass,
    count: u64,
) -> Result<u64, Box<dyn std::error::Error>> {
    let names = ServiceNames::new(prefix)?;
    let node = NodeBuilder::new()
        .config(&open::iceoryx2_config(iox)?)
        .create::<ipc::Service>()?;
    // The same queue sizes and layout check as the stages use.
    let frames =
        open::pubsub_slice::<ipc::Service, u8, FrameHeader>(&node, &names.frames(), &open::FRAMES)?
            .subscriber_builder()
            .buffer_size(open::FRAMES.buffer)
            .create()?;
    let frame_events = open::event::<ipc::Service>(&node, &names.frames(), &open::FRAMES)?
        .listener_builder()
        .create()?;
    let dets = open::pubsub::<Detections>(&node, &names.detections(), &open::DETECTIONS)?
        .publisher_builder()
        .create()?;
    let wake = open::event::<ipc::Service>(&node, &names.detections(), &open::DETECTIONS)?
        .notifier_builder()
        .create()?;
    let mut lines = std::io::stdin().lock().lines();
    let mut published = 0;
    while published < count {
        // Sleep until capture notifies a frame (or a second passes, or a
        // signal cuts the sleep short).
        if open::wait_for_events(&frame_events, Duration::from_secs(1))? == 0 {
            continue;
        }
        while let Some(frame) = frames.receive()? {
            let h = *frame.user_header();
            drop(frame);
            let rect = match fixed {
                Some(b) => Some(b),
                None => match lines.next() {
                    Some(line) => parse_box(line?.trim(), ' '),
                    None => return Ok(published), // input ended
                },
            };
            let mut d = Detections {
                meta: h.meta,
                ..Default::default()
            };
            if let Some(rect) = rect {
                d.count = 1;
                d.actor_index = 0;
                d.actor_track_id = 1;
                d.boxes[0] = Detection {
                    rect,
                    class: class as u32,
                    score: 1.0,
                    track_id: 1,
                };
            }
            dets.send_copy(d)?;
            wake.notify()?;
            published += 1;
            if published == count {
                break;
            }
        }
    }
    Ok(published)
}
