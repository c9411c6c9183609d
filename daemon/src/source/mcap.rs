//! `mcap:<file>`: a recording of `hde run --record` played back through the
//! pipeline, at its own pace (`source.realtime`, the recorded times) or as
//! fast as the pipeline takes it.
//!
//! Frames come from `/hde/image`: `RawImage` rgb8 exactly as recorded, or
//! `CompressedImage` JPEG decoded (lossy: the poses of a JPEG replay are
//! close to, not equal to, the recorded ones). With each frame go the
//! recording's exact camera pose (`/hde/camera_pose`, published in place
//! of `[camera]`'s static one) and box set (`/hde/detections`, published
//! when `detect` is off, as the recorded tracker had them). At its own pace
//! a frame's `capture_ns` keeps the recorded spacing (anchored at the
//! first frame's publication), so velocities replay too.
//!
//! A first pass reads the camera poses and box sets (small); the frames
//! are then streamed, one decoded at a time.

use std::collections::HashMap;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::Duration;

use foxglove::schemas::{CompressedImage, RawImage};
use foxglove::Decode;
use hde_shm_types::{monotonic_ns, CameraPose, Detection, Detections, Intrinsics, PixelBox};
use serde_json::Value;
use tracing::{info, warn};

use super::{FrameSource, Next, OpenError, RawFrame, Recorded, SourceOptions};

const IMAGE: &str = "/hde/image";
const CAMERA: &str = "/hde/camera_pose";
const DETECTIONS: &str = "/hde/detections";

type Reader = mcap::io::MessageReader<BufReader<File>>;

/// A recording played as a camera.
pub struct McapSource {
    uri: String,
    path: PathBuf,
    reader: Reader,
    realtime: bool,
    looping: bool,
    recorded: HashMap<u64, (Option<CameraPose>, Option<Detections>)>,
    /// The first frame's recorded time.
    first_ns: Option<u64>,
    /// Monotonic time of recorded offset 0: the first frame's hand-over.
    anchor: Option<u64>,
    handed: u64,
    /// A decoded frame not yet due.
    ready: Option<Decoded>,
    current: Option<Decoded>,
    skipped: u64,
}

struct Decoded {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
    rec: Recorded,
}

fn open_reader(path: &Path, uri: &str) -> Result<Reader, OpenError> {
    let f = File::open(path).map_err(|e| OpenError::Missing {
        uri: uri.to_owned(),
        path: path.to_owned(),
        reason: e.to_string(),
    })?;
    Ok(mcap::io::MessageReader::new(BufReader::with_capacity(
        1 << 20,
        f,
    )))
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn f_array<const N: usize>(v: &Value) -> [f64; N] {
    let mut out = [f64::NAN; N];
    if let Some(a) = v.as_array() {
        for (o, x) in out.iter_mut().zip(a) {
            *o = f(x);
        }
    }
    out
}

/// The exact camera pose of `/hde/camera_pose`.
pub fn camera_pose_of(v: &Value) -> CameraPose {
    CameraPose {
        intrinsics: Intrinsics {
            fx: f(&v["fx"]),
            fy: f(&v["fy"]),
            cx: f(&v["cx"]),
            cy: f(&v["cy"]),
            distortion: f_array(&v["distortion"]),
            width: v["width"].as_u64().unwrap_or(0) as u32,
            height: v["height"].as_u64().unwrap_or(0) as u32,
        },
        rotation: f_array(&v["rotation"]),
        translation: f_array(&v["translation"]),
        ..Default::default()
    }
}

/// The exact box set of `/hde/detections`.
pub fn detections_of(v: &Value) -> Detections {
    let mut d = Detections {
        actor_index: v["actor_index"].as_i64().unwrap_or(-1) as i32,
        actor_track_id: v["actor_track_id"].as_u64().unwrap_or(0),
        ..Default::default()
    };
    let boxes = v["boxes"].as_array().map_or(&[][..], |b| b.as_slice());
    for (slot, b) in d.boxes.iter_mut().zip(boxes) {
        *slot = Detection {
            rect: PixelBox {
                x0: f(&b["x0"]) as f32,
                y0: f(&b["y0"]) as f32,
                x1: f(&b["x1"]) as f32,
                y1: f(&b["y1"]) as f32,
            },
            class: b["class"].as_u64().unwrap_or(0) as u32,
            score: f(&b["score"]) as f32,
            track_id: b["track_id"].as_u64().unwrap_or(0),
        };
        d.count += 1;
    }
    d
}

impl McapSource {
    /// Opens the recording and reads its camera poses and box sets; fails
    /// when it cannot be read or holds no frame.
    pub fn open(path: &Path, opts: &SourceOptions) -> Result<McapSource, OpenError> {
        let bad = |reason: String| OpenError::BadFrame {
            uri: opts.uri.clone(),
            reason,
        };
        let mut recorded: HashMap<u64, (Option<CameraPose>, Option<Detections>)> = HashMap::new();
        let mut images = 0u64;
        for m in open_reader(path, &opts.uri)? {
            let m = m.map_err(|e| bad(format!("not a readable MCAP recording: {e}")))?;
            let topic = m.channel.topic.as_str();
            if topic == IMAGE {
                images += 1;
                continue;
            }
            if topic != CAMERA && topic != DETECTIONS {
                continue;
            }
            let Ok(v) = serde_json::from_slice::<Value>(&m.data) else {
                continue;
            };
            let Some(seq) = v["seq"].as_u64() else {
                continue;
            };
            let e = recorded.entry(seq).or_default();
            if topic == CAMERA {
                e.0 = Some(camera_pose_of(&v));
            } else {
                e.1 = Some(detections_of(&v));
            }
        }
        if images == 0 {
            return Err(bad(format!(
                "{} holds no frame on {IMAGE} (record with --record-image-hz > 0)",
                path.display()
            )));
        }
        info!(file = %path.display(), frames = images, with_camera_pose = recorded.values().filter(|r| r.0.is_some()).count(), with_boxes = recorded.values().filter(|r| r.1.is_some()).count(), "replaying a recording");
        Ok(McapSource {
            uri: opts.uri.clone(),
            path: path.to_owned(),
            reader: open_reader(path, &opts.uri)?,
            realtime: opts.realtime,
            looping: opts.looping,
            recorded,
            first_ns: None,
            anchor: None,
            handed: 0,
            ready: None,
            current: None,
            skipped: 0,
        })
    }

    /// The next frame in the file, decoded; `None` at its end.
    fn read(&mut self) -> Result<Option<Decoded>, OpenError> {
        loop {
            let Some(m) = self.reader.next() else {
                if self.looping {
                    self.reader = open_reader(&self.path, &self.uri)?;
                    self.first_ns = None;
                    self.anchor = None;
                    self.handed = 0;
                    continue;
                }
                return Ok(None);
            };
            let m = m.map_err(|e| OpenError::BadFrame {
                uri: self.uri.clone(),
                reason: format!("the recording is damaged: {e}"),
            })?;
            if m.channel.topic != IMAGE {
                continue;
            }
            let seq = u64::from(m.sequence);
            let schema = m.channel.schema.as_ref().map(|s| s.name.as_str());
            let decoded = match schema {
                Some("foxglove.RawImage") => RawImage::decode(&m.data[..])
                    .map_err(|e| e.to_string())
                    .and_then(|r| {
                        if r.encoding != "rgb8" || r.step < r.width * 3 {
                            return Err(format!("a {} image of step {}", r.encoding, r.step));
                        }
                        let (w, h, step) = (r.width as usize, r.height as usize, r.step as usize);
                        let mut rgb = Vec::with_capacity(w * h * 3);
                        for row in 0..h {
                            let line = r.data.get(row * step..row * step + w * 3);
                            rgb.extend_from_slice(line.ok_or("a short image")?);
                        }
                        Ok((r.width, r.height, rgb))
                    }),
                Some("foxglove.CompressedImage") => CompressedImage::decode(&m.data[..])
                    .map_err(|e| e.to_string())
                    .and_then(|c| image::load_from_memory(&c.data).map_err(|e| e.to_string()))
                    .map(|i| {
                        let i = i.into_rgb8();
                        (i.width(), i.height(), i.into_raw())
                    }),
                other => Err(format!("an image of schema {other:?}")),
            };
            match decoded {
                Ok((width, height, rgb)) => {
                    let first = *self.first_ns.get_or_insert(m.log_time);
                    let (camera, detections) =
                        self.recorded.get(&seq).copied().unwrap_or((None, None));
                    return Ok(Some(Decoded {
                        width,
                        height,
                        rgb,
                        rec: Recorded {
                            offset_ns: m.log_time.saturating_sub(first),
                            capture_ns: None,
                            camera,
                            detections,
                        },
                    }));
                }
                Err(reason) => {
                    self.skipped += 1;
                    warn!(
                        seq,
                        reason,
                        error_kind = "bad_image",
                        "skipping a recorded frame that cannot be decoded"
                    );
                }
            }
        }
    }
}

impl FrameSource for McapSource {
    fn next_frame(&mut self, timeout: Duration) -> Result<Next<'_>, OpenError> {
        self.current = None;
        if self.ready.is_none() {
            match self.read()? {
                Some(d) => self.ready = Some(d),
                None => return Ok(Next::End),
            }
        }
        let offset = self.ready.as_ref().map_or(0, |d| d.rec.offset_ns);
        if self.realtime {
            let now = monotonic_ns();
            // The pace starts at the first frame's hand-over; a frame that
            // is due late (the start-up, a loaded machine) keeps its due
            // time as its capture time, so the recorded spacing holds.
            let anchor = *self.anchor.get_or_insert(now);
            let due = anchor + offset;
            if due > now {
                let wait = Duration::from_nanos(due - now);
                if wait > timeout {
                    std::thread::sleep(timeout);
                    return Ok(Next::Pending);
                }
                std::thread::sleep(wait);
            }
        }
        let mut d = self.ready.take();
        if let Some(d) = d.as_mut() {
            d.rec.capture_ns = self.anchor.filter(|_| self.realtime).map(|a| a + offset);
        }
        self.handed += 1;
        let d = self.current.insert(match d {
            Some(d) => d,
            None => return Ok(Next::End),
        });
        Ok(Next::Frame(RawFrame {
            width: d.width,
            height: d.height,
            stride: 3 * d.width as usize,
            data: &d.rgb,
            recorded: Some(&d.rec),
        }))
    }

    fn skipped(&self) -> u64 {
        self.skipped
    }
}
