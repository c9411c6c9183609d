//! The shared-memory budget (`docs/architecture.md`, "The shared-memory
//! budget"): how many bytes of `/dev/shm` the pipeline's iceoryx2 segments
//! take for a frame size and a config, and ([`space`]) whether the file
//! systems behind `/dev/shm` and iceoryx2's root path can hold them.
//!
//! A tmpfs hands out its pages when they are first written, not when a
//! segment is created: a segment larger than what is free is created
//! without complaint and the process that later touches the missing page
//! dies of SIGBUS. So `hde run` checks the whole pipeline before it starts a
//! stage, and capture checks again before its frames segment is created or
//! grows (a source that changes its frame size mid-stream).
//!
//! Every publisher owns one data segment, a file in `/dev/shm` holding
//! `samples` chunks, `samples = max_subscribers × (buffer + borrowed) +
//! history + max_loaned` ([`ServiceSpec`]); a chunk is iceoryx2's sample
//! header, the user header and the payload, aligned. Subscribers own no data
//! segment: the annotator and the recorder cost only their connections.

pub mod space;

use std::alloc::Layout;

use hde_config::{CameraPose as PoseSource, Config, SourceUri};
use hde_shm_types::open::{self, ServiceSpec};
use hde_shm_types::{
    ActorPose, CameraPose, CropHeader, Detections, FrameHeader, GroundTruth, Heading, StageStats,
    CROP_TENSOR_LEN,
};
use iceoryx2::service::header::publish_subscribe::Header;

pub use space::{enforce, judge, mib, Place, Space, SpaceError, TooSmall, SHM_DIR};

/// Bytes of a data-segment file besides its chunks and their index: the
/// shared-memory file's own header and the pool allocator's fixed part.
/// Measured on iceoryx2 0.10: every data segment of the pipeline is
/// `requested + 4 × samples + 143` bytes (see the tests).
const FILE_OVERHEAD: u64 = 143;

/// The pool allocator's free-list index, per chunk.
const INDEX_PER_CHUNK: u64 = 4;

/// The management file beside a resizable (slice) segment.
const RESIZABLE_MGMT: u64 = 148;

/// Everything in `/dev/shm` but the data segments: the services' dynamic
/// configs, the event services and the publisher–subscriber connections.
/// Measured 0.11 MB for the synthetic pipeline, 0.17 MB with the recorder
/// and the annotator, 0.19 MB for a real source through the detector with
/// both; the rest is room for planners' pose subscriptions.
pub const CONTROL_BYTES: u64 = 1 << 20;

/// iceoryx2's node and static service files under its root path
/// (`/tmp/iceoryx2`): measured 24–31 KB.
pub const ROOT_BYTES: u64 = 256 << 10;

/// Chunks in one publisher's data segment (iceoryx2's
/// `required_amount_of_samples_per_data_segment`).
pub const fn samples(spec: &ServiceSpec) -> usize {
    spec.max_subscribers * (spec.buffer + spec.borrowed) + spec.history + spec.max_loaned
}

const fn align_up(n: usize, align: usize) -> usize {
    n.div_ceil(align) * align
}

/// iceoryx2's chunk of `elems` elements `elem` behind the user header
/// `user`: its sample header, the user header, the payload, aligned to the
/// largest alignment (`MessageTypeDetails::chunk_layout`).
pub fn chunk(user: Layout, elem: Layout, elems: usize) -> Layout {
    let header = Layout::new::<Header>();
    let align = header.align().max(user.align()).max(elem.align());
    let headers = align_up(
        align_up(header.size(), user.align()) + user.size(),
        elem.align(),
    );
    let size = align_up(headers + align_up(elem.size(), elem.align()) * elems, align);
    // Frames are at most 8192 × 8192 × 3 bytes (`[synthetic]`'s limits, any
    // camera's), far below isize::MAX: the fallback is never taken.
    Layout::from_size_align(size, align).unwrap_or(header)
}

/// A frame's chunk: `len` bytes of pixels behind a [`FrameHeader`].
pub fn frames_chunk(len: usize) -> Layout {
    chunk(Layout::new::<FrameHeader>(), Layout::new::<u8>(), len)
}

/// The frames chunk after a frame of `len` bytes: `None` while it fits in
/// `current`, else iceoryx2's power-of-two growth (`AllocationStrategy::
/// PowerOfTwo`): the larger size rounded up to a power of two. The old
/// segment stays until every sample in it is returned.
pub fn grown_frames_chunk(current: Layout, len: usize) -> Option<Layout> {
    let wanted = frames_chunk(len);
    if wanted.size() <= current.size() {
        return None;
    }
    let align = wanted.align().max(current.align()).next_power_of_two();
    let size = align_up(wanted.size().max(current.size()).next_power_of_two(), align);
    Layout::from_size_align(size, align).ok()
}

/// A data segment whose payload is a fixed-size type (created with
/// `chunk × samples + align − 1` bytes).
pub fn fixed_segment(spec: &ServiceSpec, chunk: Layout) -> u64 {
    let n = samples(spec) as u64;
    n * chunk.size() as u64 + chunk.align() as u64 - 1 + INDEX_PER_CHUNK * n + FILE_OVERHEAD
}

/// A resizable data segment (a slice payload: frames, crops) of `chunk`
/// chunks, with its management file.
pub fn resizable_segment(spec: &ServiceSpec, chunk: Layout) -> u64 {
    let n = samples(spec) as u64;
    n * (chunk.size() as u64 + INDEX_PER_CHUNK) + FILE_OVERHEAD + RESIZABLE_MGMT
}

/// The frames segment of frames of `len` bytes.
pub fn frames_segment(len: usize) -> u64 {
    resizable_segment(&open::FRAMES, frames_chunk(len))
}

fn of<P>(spec: &ServiceSpec) -> u64 {
    fixed_segment(spec, chunk(Layout::new::<()>(), Layout::new::<P>(), 1))
}

/// One publisher's data segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    /// The service (`stats` once per stage).
    pub service: &'static str,
    /// Its size in bytes.
    pub bytes: u64,
}

fn seg(service: &'static str, bytes: u64) -> Segment {
    Segment { service, bytes }
}

/// The bytes of one synthetic frame of `cfg` (RGB8, no padding), or `None`
/// for a real source, whose frame size is known at its first frame.
pub fn synthetic_frame_len(cfg: &Config) -> Option<usize> {
    let real = SourceUri::parse(&cfg.source.uri).is_ok_and(|u| u.is_real());
    (!real).then(|| cfg.synthetic.width as usize * cfg.synthetic.height as usize * 3)
}

/// Capture's data segments besides frames: for the synthetic scene the true
/// boxes, camera poses and ground truth (as configured), for a real source
/// the static camera pose; and its stats.
pub fn capture_others(cfg: &Config) -> Vec<Segment> {
    let mut v = Vec::new();
    if synthetic_frame_len(cfg).is_some() {
        if cfg.synthetic.publish_boxes {
            v.push(seg("detections", of::<Detections>(&open::DETECTIONS)));
        }
        if cfg.synthetic.publish_camera_pose {
            v.push(seg("camera_pose", of::<CameraPose>(&open::CAMERA_POSE)));
        }
        v.push(seg("ground_truth", of::<GroundTruth>(&open::GROUND_TRUTH)));
    } else if cfg.camera.pose == PoseSource::Static {
        v.push(seg("camera_pose", of::<CameraPose>(&open::CAMERA_POSE)));
    }
    v.push(seg("stats", of::<StageStats>(&open::STATS)));
    v
}

/// Every data segment of the pipeline `cfg` runs but frames: capture's
/// others, detect (if enabled), crop, infer, raycast, and the MAVLink
/// bridge's camera poses (if enabled).
pub fn pipeline_others(cfg: &Config) -> Vec<Segment> {
    let stats = seg("stats", of::<StageStats>(&open::STATS));
    let mut v = capture_others(cfg);
    if cfg.detect_enabled() {
        v.extend([
            seg("detections", of::<Detections>(&open::DETECTIONS)),
            stats,
        ]);
    }
    let crops = Layout::new::<f32>();
    let crops = resizable_segment(
        &open::CROPS,
        chunk(Layout::new::<CropHeader>(), crops, CROP_TENSOR_LEN),
    );
    v.extend([
        seg("crops", crops),
        stats,
        seg("headings", of::<Heading>(&open::HEADINGS)),
        stats,
        seg("actor_pose", of::<ActorPose>(&open::ACTOR_POSE)),
        stats,
    ]);
    if cfg.mavlink_enabled() {
        v.push(seg("camera_pose", of::<CameraPose>(&open::CAMERA_POSE)));
    }
    v
}

/// What a check asks of `/dev/shm`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Need {
    /// Who needs it, for the message ("the pipeline at 1920x1080").
    pub what: String,
    /// The frames segment's part, when frames are part of the need.
    pub frames: Option<Frames>,
    /// Every other data segment's part, plus [`CONTROL_BYTES`] when the
    /// check is for the whole pipeline.
    pub others: u64,
    /// Bytes in iceoryx2's root path ([`ROOT_BYTES`] for the whole
    /// pipeline, 0 for capture: its files exist by then).
    pub root: u64,
}

/// The frames segment of a need: at a size, or grown from a chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frames {
    /// Frame width and height.
    pub size: (u32, u32),
    /// Bytes of one frame as loaned (with the source's row padding).
    pub len: usize,
    /// The chunk the segment has now, for a segment that grows (the new
    /// one is a power of two); `None` for a new segment.
    pub grows_from: Option<Layout>,
}

impl Frames {
    /// The new frames segment's bytes for frames of `len` bytes.
    pub fn bytes_for(&self, len: usize) -> u64 {
        match self.grows_from {
            None => frames_segment(len),
            Some(cur) => {
                grown_frames_chunk(cur, len).map_or(0, |c| resizable_segment(&open::FRAMES, c))
            }
        }
    }
}

impl Need {
    /// The whole pipeline of `cfg` before any stage starts: with frames for
    /// the synthetic scene, without them for a real source (capture checks
    /// its frames at the first one).
    pub fn pipeline(cfg: &Config) -> Need {
        let others = total(&pipeline_others(cfg)) + CONTROL_BYTES;
        match synthetic_frame_len(cfg) {
            Some(len) => {
                let size = (cfg.synthetic.width, cfg.synthetic.height);
                Need {
                    what: format!("the pipeline at {}x{}", size.0, size.1),
                    frames: Some(Frames {
                        size,
                        len,
                        grows_from: None,
                    }),
                    others,
                    root: ROOT_BYTES,
                }
            }
            None => Need {
                what: "the stages (before the first frame)".into(),
                frames: None,
                others,
                root: ROOT_BYTES,
            },
        }
    }

    /// Capture's own segments, before it creates them: frames of `len`
    /// bytes at `size` and the others of `cfg`.
    pub fn capture(cfg: &Config, size: (u32, u32), len: usize) -> Need {
        Need {
            what: format!("capture at {}x{}", size.0, size.1),
            frames: Some(Frames {
                size,
                len,
                grows_from: None,
            }),
            others: total(&capture_others(cfg)),
            root: 0,
        }
    }

    /// The new frames segment when a frame of `len` bytes at `size` no
    /// longer fits in the chunk `current` (the frames were `was` before);
    /// `None` when it fits.
    pub fn growth(current: Layout, was: (u32, u32), size: (u32, u32), len: usize) -> Option<Need> {
        grown_frames_chunk(current, len)?;
        Some(Need {
            what: format!(
                "capture at {}x{} (the source's new frame size, was {}x{})",
                size.0, size.1, was.0, was.1
            ),
            frames: Some(Frames {
                size,
                len,
                grows_from: Some(current),
            }),
            others: 0,
            root: 0,
        })
    }

    /// The bytes this need asks for.
    pub fn bytes(&self) -> u64 {
        self.others + self.frames.map_or(0, |f| f.bytes_for(f.len))
    }
}

/// The sum of `segments`.
pub fn total(segments: &[Segment]) -> u64 {
    segments.iter().map(|s| s.bytes).sum()
}

#[cfg(test)]
mod tests;
