//! Draws one frame of an `hde run --record` recording as a PNG, from the
//! recording alone: its image (`/hde/image`, JPEG or raw), its boxes
//! (`/hde/detections`), the actor's pose and heading (`/hde/actor/pose_json`)
//! and its path on the ground so far, with `hde annotate`'s drawing (the
//! picture Foxglove's Image panel shows with the annotation topics, where
//! Foxglove itself is not at hand).
//!
//! ```sh
//! cargo run --release -p hde-daemon --example mcap_frame -- run.mcap out.png [SEQ] [SCALE]
//! ```
//!
//! Without SEQ (or with `last`): the last recorded image with a valid pose. SCALE (default
//! 1) shrinks the PNG.

use std::collections::BTreeMap;

use anyhow::{bail, Context, Result};
use foxglove::schemas::{CompressedImage, RawImage};
use foxglove::Decode;
use hde_shm_types::{ActorPose, PixelBox};
use serde_json::Value;

fn pose_of(v: &Value) -> ActorPose {
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    let b = |i: usize| v["box"][i].as_f64().unwrap_or(0.0) as f32;
    ActorPose {
        x: f("x"),
        y: f("y"),
        theta_world: f("theta_world"),
        theta_image: f("theta_image") as f32,
        confidence: f("confidence") as f32,
        status: v["status"].as_u64().unwrap_or(0) as u32,
        track_id: v["track_id"].as_u64().unwrap_or(0),
        source_box: PixelBox {
            x0: b(0),
            y0: b(1),
            x1: b(2),
            y1: b(3),
        },
        ..Default::default()
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, output, rest @ ..] = args.as_slice() else {
        bail!("usage: mcap_frame RUN.mcap OUT.png [SEQ] [SCALE]");
    };
    let want: Option<u64> = rest
        .first()
        .filter(|s| *s != "last")
        .map(|s| s.parse())
        .transpose()?;
    let scale: f64 = rest.get(1).map_or(Ok(1.0), |s| s.parse())?;
    let bytes = std::fs::read(input).with_context(|| format!("cannot read {input}"))?;
    let mut images = BTreeMap::new();
    let mut boxes = BTreeMap::new();
    let mut poses = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes)? {
        let m = m?;
        let seq = u64::from(m.sequence);
        match m.channel.topic.as_str() {
            "/hde/image" => {
                let schema = m.channel.schema.as_ref().map(|s| s.name.clone());
                images.insert(seq, (schema, m.data.into_owned()));
            }
            "/hde/detections" => {
                let v: Value = serde_json::from_slice(&m.data)?;
                boxes.insert(seq, hde_daemon::source::mcap::detections_of(&v));
            }
            "/hde/actor/pose_json" => {
                poses.insert(seq, pose_of(&serde_json::from_slice(&m.data)?));
            }
            _ => {}
        }
    }
    let seq = match want {
        Some(s) => s,
        None => *images
            .keys()
            .rev()
            .find(|s| poses.get(s).is_some_and(|p| p.status & 1 != 0))
            .context("no recorded image has a valid pose")?,
    };
    let (schema, data) = images.get(&seq).context("no image of that seq")?;
    let mut rgb = match schema.as_deref() {
        Some("foxglove.CompressedImage") => {
            image::load_from_memory(&CompressedImage::decode(&data[..])?.data)?.into_rgb8()
        }
        Some("foxglove.RawImage") => {
            let r = RawImage::decode(&data[..])?;
            image::RgbImage::from_raw(r.width, r.height, r.data.to_vec())
                .context("a short raw image")?
        }
        other => bail!("an image of schema {other:?}"),
    };
    let trail: Vec<(f64, f64)> = poses
        .range(..=seq)
        .filter(|(_, p)| p.status & 1 != 0)
        .map(|(_, p)| (p.x, p.y))
        .collect();
    let (w, h) = rgb.dimensions();
    hde_daemon::annotate::draw(&mut rgb, w, h, boxes.get(&seq), poses.get(&seq), &trail)?;
    if scale != 1.0 {
        let (sw, sh) = ((w as f64 * scale) as u32, (h as f64 * scale) as u32);
        rgb = image::imageops::resize(&rgb, sw, sh, image::imageops::FilterType::Triangle);
    }
    rgb.save(output)?;
    println!(
        "{output}: frame {seq} of {input}, {} boxes, path of {} points",
        boxes.get(&seq).map_or(0, |d| d.count),
        trail.len()
    );
    Ok(())
}
