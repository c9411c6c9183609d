//! The recording's channels (`docs/architecture.md`, "Recording and live
//! view"): their topics and schemas, and the pure conversion of the
//! pipeline's payloads into Foxglove messages (protobuf, `foxglove::schemas`)
//! or documented JSON. Every message is stamped with its frame's
//! `capture_ns`; its MCAP `sequence` is the frame's `seq`.

use std::collections::VecDeque;

use foxglove::schemas::{
    CameraCalibration, Color, CompressedImage, FrameTransform, ImageAnnotations, LinePrimitive,
    Point2, Point3, PointsAnnotation, Pose, PoseInFrame, Quaternion, RawImage, SceneEntity,
    SceneUpdate, TextAnnotation, Timestamp, Vector3,
};
use foxglove::Encode;
use hde_shm_types::{pose_status, ActorClass, ActorPose, CameraPose, Detections, StageStats};
use serde_json::json;

/// The world frame (`docs/architecture.md`, "Angles").
pub const WORLD: &str = "world";
/// The drone: at the camera's position, axes of the world.
pub const DRONE: &str = "drone";
/// The camera (OpenCV axes: x right, y down, z forward).
pub const CAMERA: &str = "camera";

/// Ground points kept for the path.
pub const TRAIL: usize = 300;

/// One channel of the recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// The frame, `foxglove.CompressedImage` (JPEG) or `foxglove.RawImage` (rgb8).
    Image,
    /// `foxglove.CameraCalibration` with each image.
    Calibration,
    /// `foxglove.ImageAnnotations`: every box with its track id.
    Boxes,
    /// `foxglove.ImageAnnotations`: the actor's heading arrow at the foot point.
    Heading,
    /// `foxglove.FrameTransform`: world → drone → camera.
    Transforms,
    /// `foxglove.PoseInFrame`: the actor's valid ground pose in `world`.
    Pose,
    /// JSON `hde.ActorPose`: every pose with covariance, velocity, status.
    PoseJson,
    /// `foxglove.SceneUpdate`: the actor's path on the ground.
    Path,
    /// JSON `hde.Detections`: every box set exactly (what replay publishes).
    Detections,
    /// JSON `hde.CameraPose`: every camera pose exactly (what replay publishes).
    CameraPose,
    /// JSON `hde.StageStats`: what every stage reports once a second.
    Stats,
}

impl Topic {
    /// Every topic, in channel order.
    pub const ALL: [Topic; 11] = [
        Topic::Image,
        Topic::Calibration,
        Topic::Boxes,
        Topic::Heading,
        Topic::Transforms,
        Topic::Pose,
        Topic::PoseJson,
        Topic::Path,
        Topic::Detections,
        Topic::CameraPose,
        Topic::Stats,
    ];

    /// The topic name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Image => "/hde/image",
            Topic::Calibration => "/hde/camera_calibration",
            Topic::Boxes => "/hde/annotations/boxes",
            Topic::Heading => "/hde/annotations/heading",
            Topic::Transforms => "/tf",
            Topic::Pose => "/hde/actor/pose",
            Topic::PoseJson => "/hde/actor/pose_json",
            Topic::Path => "/hde/actor/path",
            Topic::Detections => "/hde/detections",
            Topic::CameraPose => "/hde/camera_pose",
            Topic::Stats => "/hde/stats",
        }
    }

    /// Index in [`Topic::ALL`].
    pub fn index(self) -> usize {
        Topic::ALL.iter().position(|&t| t == self).unwrap_or(0)
    }
}

/// How frames are recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageFormat {
    /// `foxglove.CompressedImage`, JPEG (lossy: a replay is not bit-equal).
    #[default]
    Jpeg,
    /// `foxglove.RawImage`, rgb8, the frame's bytes (replays bit-equal).
    Raw,
}

/// A channel's schema and message encoding.
#[derive(Debug, Clone)]
pub struct ChannelSpec {
    /// The topic.
    pub topic: Topic,
    /// The schema's name (`foxglove.RawImage`, `hde.ActorPose`).
    pub schema_name: String,
    /// `protobuf` or `jsonschema`.
    pub schema_encoding: String,
    /// The schema (a FileDescriptorSet, or a JSON schema).
    pub schema: Vec<u8>,
    /// `protobuf` or `json`.
    pub message_encoding: &'static str,
}

fn proto<T: Encode>(topic: Topic) -> ChannelSpec {
    let s = T::get_schema();
    ChannelSpec {
        topic,
        schema_name: s.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
        schema_encoding: s
            .as_ref()
            .map(|s| s.encoding.clone())
            .unwrap_or_else(|| "protobuf".into()),
        schema: s.map(|s| s.data.into_owned()).unwrap_or_default(),
        message_encoding: "protobuf",
    }
}

fn json_schema(topic: Topic, name: &str, description: &str) -> ChannelSpec {
    let schema = json!({
        "title": name,
        "description": description,
        "type": "object",
    });
    ChannelSpec {
        topic,
        schema_name: name.into(),
        schema_encoding: "jsonschema".into(),
        schema: schema.to_string().into_bytes(),
        message_encoding: "json",
    }
}

/// Every channel's spec, in [`Topic::ALL`] order.
pub fn specs(images: ImageFormat) -> Vec<ChannelSpec> {
    Topic::ALL
        .iter()
        .map(|&t| match t {
            Topic::Image => match images {
                ImageFormat::Jpeg => proto::<CompressedImage>(t),
                ImageFormat::Raw => proto::<RawImage>(t),
            },
            Topic::Calibration => proto::<CameraCalibration>(t),
            Topic::Boxes | Topic::Heading => proto::<ImageAnnotations>(t),
            Topic::Transforms => proto::<FrameTransform>(t),
            Topic::Pose => proto::<PoseInFrame>(t),
            Topic::Path => proto::<SceneUpdate>(t),
            Topic::PoseJson => json_schema(t, "hde.ActorPose", "the actor_pose sample: ground pose, covariance (row-major 3x3 of x, y, theta), velocity, status bits (docs/architecture.md)"),
            Topic::Detections => json_schema(t, "hde.Detections", "the detections sample: boxes in pixels, class, score, track id, the chosen actor"),
            Topic::CameraPose => json_schema(t, "hde.CameraPose", "the camera_pose sample: intrinsics, distortion [k1,k2,p1,p2,k3], T_world_camera (rotation row-major, translation m)"),
            Topic::Stats => json_schema(t, "hde.StageStats", "a stage's stats report"),
        })
        .collect()
}

/// A message ready for a sink.
#[derive(Debug, Clone)]
pub struct Msg {
    /// Its channel.
    pub topic: Topic,
    /// The frame's `capture_ns` (MCAP log time).
    pub time_ns: u64,
    /// The frame's `seq` (MCAP sequence, truncated to 32 bits).
    pub seq: u64,
    /// The encoded message.
    pub data: Vec<u8>,
}

fn encode<T: Encode>(topic: Topic, time_ns: u64, seq: u64, m: &T) -> Msg {
    let mut data = Vec::with_capacity(m.encoded_len().unwrap_or(256));
    // Encoding into a Vec cannot run out of room.
    let _ = m.encode(&mut data);
    Msg {
        topic,
        time_ns,
        seq,
        data,
    }
}

fn json_msg(topic: Topic, time_ns: u64, seq: u64, v: &serde_json::Value) -> Msg {
    Msg {
        topic,
        time_ns,
        seq,
        data: v.to_string().into_bytes(),
    }
}

/// A timestamp of `capture_ns` (the monotonic clock: seconds since boot).
pub fn stamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// A frame as copied out of shared memory (rows packed).
#[derive(Debug)]
pub struct FrameCopy {
    /// Its `seq`.
    pub seq: u64,
    /// Its `capture_ns`.
    pub capture_ns: u64,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGB8, `width × 3` bytes a row.
    pub rgb: bytes::Bytes,
}

/// The image message of a frame; JPEG at `quality`.
pub fn image(f: &FrameCopy, format: ImageFormat, quality: u8) -> Result<Msg, image::ImageError> {
    let timestamp = Some(stamp(f.capture_ns));
    Ok(match format {
        ImageFormat::Raw => encode(
            Topic::Image,
            f.capture_ns,
            f.seq,
            &RawImage {
                timestamp,
                frame_id: CAMERA.into(),
                width: f.width,
                height: f.height,
                encoding: "rgb8".into(),
                step: f.width * 3,
                data: f.rgb.clone(),
            },
        ),
        ImageFormat::Jpeg => {
            let mut jpeg = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, quality).encode(
                &f.rgb,
                f.width,
                f.height,
                image::ExtendedColorType::Rgb8,
            )?;
            encode(
                Topic::Image,
                f.capture_ns,
                f.seq,
                &CompressedImage {
                    timestamp,
                    frame_id: CAMERA.into(),
                    data: jpeg.into(),
                    format: "jpeg".into(),
                },
            )
        }
    })
}

/// `CameraCalibration` of a camera pose's intrinsics (OpenCV's plumb bob).
pub fn calibration(p: &CameraPose, time_ns: u64, seq: u64) -> Msg {
    let i = &p.intrinsics;
    encode(
        Topic::Calibration,
        time_ns,
        seq,
        &CameraCalibration {
            timestamp: Some(stamp(time_ns)),
            frame_id: CAMERA.into(),
            width: i.width,
            height: i.height,
            distortion_model: "plumb_bob".into(),
            d: i.distortion.to_vec(),
            k: vec![i.fx, 0.0, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![
                i.fx, 0.0, i.cx, 0.0, 0.0, i.fy, i.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        },
    )
}

/// The unit quaternion of a row-major rotation matrix.
pub fn quaternion(r: &[f64; 9]) -> Quaternion {
    let m = nalgebra::Matrix3::from_row_slice(r);
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(
        &nalgebra::Rotation3::from_matrix_unchecked(m),
    );
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn yaw(theta: f64) -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (theta / 2.0).sin(),
        w: (theta / 2.0).cos(),
    }
}

/// world → drone (the camera's position) and drone → camera (its
/// rotation), and the exact camera pose as JSON.
pub fn camera(p: &CameraPose) -> [Msg; 3] {
    let (t, seq) = (p.meta.capture_ns, p.meta.seq);
    let world_drone = FrameTransform {
        timestamp: Some(stamp(t)),
        parent_frame_id: WORLD.into(),
        child_frame_id: DRONE.into(),
        translation: Some(Vector3 {
            x: p.translation[0],
            y: p.translation[1],
            z: p.translation[2],
        }),
        rotation: Some(yaw(0.0)),
    };
    let drone_camera = FrameTransform {
        timestamp: Some(stamp(t)),
        parent_frame_id: DRONE.into(),
        child_frame_id: CAMERA.into(),
        translation: Some(Vector3::default()),
        rotation: Some(quaternion(&p.rotation)),
    };
    let i = &p.intrinsics;
    let exact = json!({
        "seq": seq, "capture_ns": t,
        "fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy,
        "distortion": i.distortion, "width": i.width, "height": i.height,
        "rotation": p.rotation, "translation": p.translation,
    });
    [
        encode(Topic::Transforms, t, seq, &world_drone),
        encode(Topic::Transforms, t, seq, &drone_camera),
        json_msg(Topic::CameraPose, t, seq, &exact),
    ]
}

/// A colour per track id (as `annotate`: the actor yellow).
fn colour(track_id: u64, actor: bool) -> Color {
    let c = if actor {
        (255, 230, 0)
    } else {
        let p = crate::annotate::track_colour(track_id);
        (p.0, p.1, p.2)
    };
    Color {
        r: f64::from(c.0) / 255.0,
        g: f64::from(c.1) / 255.0,
        b: f64::from(c.2) / 255.0,
        a: 1.0,
    }
}

const BLACK: Color = Color {
    r: 0.0,
    g: 0.0,
    b: 0.0,
    a: 1.0,
};

/// The boxes with their track ids, and the exact box set as JSON.
pub fn detections(d: &Detections) -> [Msg; 2] {
    let (t, seq) = (d.meta.capture_ns, d.meta.seq);
    let mut ann = ImageAnnotations {
        timestamp: Some(stamp(t)),
        ..Default::default()
    };
    let mut boxes = Vec::new();
    for (i, b) in d.valid().iter().enumerate() {
        boxes.push(json!({
            "x0": f64::from(b.rect.x0), "y0": f64::from(b.rect.y0),
            "x1": f64::from(b.rect.x1), "y1": f64::from(b.rect.y1),
            "class": b.class, "score": f64::from(b.score), "track_id": b.track_id,
        }));
        if !b.rect.is_well_formed() {
            continue;
        }
        let actor = i as i64 == i64::from(d.actor_index);
        let c = colour(b.track_id, actor);
        let (x0, y0, x1, y1) = (
            f64::from(b.rect.x0),
            f64::from(b.rect.y0),
            f64::from(b.rect.x1),
            f64::from(b.rect.y1),
        );
        ann.points.push(PointsAnnotation {
            timestamp: Some(stamp(t)),
            r#type: foxglove::schemas::points_annotation::Type::LineLoop as i32,
            points: vec![
                Point2 { x: x0, y: y0 },
                Point2 { x: x1, y: y0 },
                Point2 { x: x1, y: y1 },
                Point2 { x: x0, y: y1 },
            ],
            outline_color: Some(c),
            thickness: if actor { 3.0 } else { 2.0 },
            ..Default::default()
        });
        ann.texts.push(TextAnnotation {
            timestamp: Some(stamp(t)),
            position: Some(Point2 {
                x: x0,
                y: (y0 - 2.0).max(12.0),
            }),
            text: format!(
                "#{} {} {:.2}",
                b.track_id,
                ActorClass::from_u32(b.class).name(),
                b.score
            ),
            font_size: 12.0,
            text_color: Some(BLACK),
            background_color: Some(c),
            ..Default::default()
        });
    }
    let exact = json!({
        "seq": seq, "capture_ns": t, "actor_index": d.actor_index,
        "actor_track_id": d.actor_track_id, "boxes": boxes,
    });
    [
        encode(Topic::Boxes, t, seq, &ann),
        json_msg(Topic::Detections, t, seq, &exact),
    ]
}

/// The heading arrow at the foot point (θ_image: 0 = image right, +π/2 =
/// image up), the valid pose in `world` at `ground_z`, and every pose as
/// JSON.
pub fn pose(p: &ActorPose, ground_z: f64) -> Vec<Msg> {
    let (t, seq) = (p.meta.capture_ns, p.meta.seq);
    let valid = p.status & pose_status::VALID != 0;
    let mut out = Vec::with_capacity(3);
    if let Some(crate::annotate::Arrow { foot, tip, heads }) = crate::annotate::heading_arrow(p) {
        let pt = |q: (f32, f32)| Point2 {
            x: f64::from(q.0),
            y: f64::from(q.1),
        };
        let yellow = colour(0, true);
        let line = |points: Vec<Point2>| PointsAnnotation {
            timestamp: Some(stamp(t)),
            r#type: foxglove::schemas::points_annotation::Type::LineStrip as i32,
            points,
            outline_color: Some(yellow),
            thickness: 3.0,
            ..Default::default()
        };
        let (foot, tip) = (pt(foot), pt(tip));
        let text = crate::annotate::pose_label(p);
        let ann = ImageAnnotations {
            timestamp: Some(stamp(t)),
            circles: vec![foxglove::schemas::CircleAnnotation {
                timestamp: Some(stamp(t)),
                position: Some(foot),
                diameter: 8.0,
                thickness: 1.0,
                fill_color: Some(yellow),
                outline_color: Some(yellow),
                ..Default::default()
            }],
            points: vec![
                line(vec![foot, tip]),
                line(vec![pt(heads[0]), tip, pt(heads[1])]),
            ],
            texts: vec![TextAnnotation {
                timestamp: Some(stamp(t)),
                position: Some(Point2 { x: 5.0, y: 16.0 }),
                text,
                font_size: 13.0,
                text_color: Some(Color {
                    r: 1.0,
                    g: 1.0,
                    b: 1.0,
                    a: 1.0,
                }),
                background_color: Some(Color { a: 0.6, ..BLACK }),
                ..Default::default()
            }],
            ..Default::default()
        };
        out.push(encode(Topic::Heading, t, seq, &ann));
    }
    if valid {
        out.push(encode(
            Topic::Pose,
            t,
            seq,
            &PoseInFrame {
                timestamp: Some(stamp(t)),
                frame_id: WORLD.into(),
                pose: Some(Pose {
                    position: Some(Vector3 {
                        x: p.x,
                        y: p.y,
                        z: ground_z,
                    }),
                    orientation: Some(yaw(p.theta_world)),
                }),
            },
        ));
    }
    let b = &p.source_box;
    let exact = json!({
        "seq": seq, "capture_ns": t, "track_id": p.track_id, "valid": valid,
        "status": p.status, "x": p.x, "y": p.y, "theta_world": p.theta_world,
        "theta_image": f64::from(p.theta_image), "confidence": f64::from(p.confidence),
        "covariance": p.covariance, "velocity": p.velocity, "range_m": p.range_m,
        "class": p.class,
        "box": [f64::from(b.x0), f64::from(b.y0), f64::from(b.x1), f64::from(b.y1)],
        "latency_ns": p.meta.done_ns[hde_shm_types::Stage::Raycast.index()].saturating_sub(t),
    });
    out.push(json_msg(Topic::PoseJson, t, seq, &exact));
    out
}

/// The actor's path on the ground (in `world`, at `ground_z`).
pub fn path(trail: &VecDeque<(f64, f64)>, ground_z: f64, time_ns: u64, seq: u64) -> Msg {
    let line = LinePrimitive {
        r#type: foxglove::schemas::line_primitive::Type::LineStrip as i32,
        pose: Some(Pose {
            position: Some(Vector3::default()),
            orientation: Some(yaw(0.0)),
        }),
        thickness: 0.1,
        scale_invariant: false,
        points: trail
            .iter()
            .map(|&(x, y)| Point3 { x, y, z: ground_z })
            .collect(),
        color: Some(colour(0, true)),
        ..Default::default()
    };
    encode(
        Topic::Path,
        time_ns,
        seq,
        &SceneUpdate {
            deletions: Vec::new(),
            entities: vec![SceneEntity {
                timestamp: Some(stamp(time_ns)),
                frame_id: WORLD.into(),
                id: "actor_path".into(),
                lines: vec![line],
                ..Default::default()
            }],
        },
    )
}

/// A stage's stats report as JSON.
pub fn stats(s: &StageStats) -> Msg {
    let stage = hde_shm_types::Stage::from_u32(s.stage).map_or("?", |s| s.name());
    let v = json!({
        "stage": stage, "state": s.state, "pid": s.pid, "restarts": s.restarts,
        "stamp_ns": s.stamp_ns, "received": s.received, "published": s.published,
        "dropped": s.dropped, "errors": s.errors, "skipped": s.skipped,
        "last_seq": s.last_seq, "work_p50_ns": s.work_p50_ns, "work_p99_ns": s.work_p99_ns,
        "latency_p50_ns": s.latency_p50_ns, "latency_p99_ns": s.latency_p99_ns,
    });
    json_msg(Topic::Stats, s.stamp_ns, s.last_seq, &v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::Decode;

    #[test]
    fn every_channel_has_a_schema_and_protobuf_messages_decode() {
        for f in [ImageFormat::Jpeg, ImageFormat::Raw] {
            let s = specs(f);
            assert_eq!(s.len(), Topic::ALL.len());
            assert!(s
                .iter()
                .all(|c| !c.schema.is_empty() && !c.schema_name.is_empty()));
        }
        let mut p = ActorPose {
            x: 2.0,
            y: -1.0,
            theta_world: 0.5,
            status: pose_status::VALID,
            ..Default::default()
        };
        p.source_box.x1 = 10.0;
        p.source_box.y1 = 30.0;
        let m = pose(&p, 0.0);
        assert_eq!(m.len(), 3);
        let got = PoseInFrame::decode(m[1].data.as_slice()).unwrap();
        let q = got.pose.unwrap().orientation.unwrap();
        assert!((2.0 * q.z.atan2(q.w) - 0.5).abs() < 1e-12);
        let j: serde_json::Value = serde_json::from_slice(&m[2].data).unwrap();
        assert_eq!(j["x"], 2.0);
    }

    #[test]
    fn the_quaternion_of_a_rotation_turns_like_it() {
        // 90° about z: x → y.
        let q = quaternion(&[0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((q.z - h).abs() < 1e-12 && (q.w - h).abs() < 1e-12, "{q:?}");
    }
}
