//! The `#[repr(C)]` payloads exchanged between stages.
//!
//! Every field is plain data (integers, floats, fixed arrays) so a sample can
//! be read by any process that maps the segment. Type names carry
//! [`LAYOUT_VERSION`](crate::LAYOUT_VERSION) so iceoryx2 itself refuses a
//! peer of another layout.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

use crate::{Stage, MAX_DETECTIONS, STAGE_COUNT};

/// Provenance and timing of one captured frame, carried by every payload
/// derived from it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::FrameMeta@1")
)]
#[repr(C)]
pub struct FrameMeta {
    /// Per capture source, strictly increasing.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` at exposure (or at receipt when the source gives none).
    pub capture_ns: u64,
    /// Which capture source produced the frame.
    pub source_id: u32,
    /// Reserved, zero.
    pub _reserved: u32,
    /// `CLOCK_MONOTONIC` when each [`Stage`] finished its work on this frame;
    /// zero for stages that have not (yet) touched it.
    pub done_ns: [u64; STAGE_COUNT],
}

impl FrameMeta {
    /// Records that `stage` finished now.
    pub fn stamp(&mut self, stage: Stage) {
        self.done_ns[stage.index()] = crate::monotonic_ns();
    }

    /// Nanoseconds from capture to the moment `stage` finished, if stamped.
    pub fn latency_ns(&self, stage: Stage) -> Option<u64> {
        let done = self.done_ns[stage.index()];
        (done != 0).then(|| done.saturating_sub(self.capture_ns))
    }
}

/// Pixel format of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum PixelFormat {
    /// 8-bit R, G, B interleaved.
    Rgb8 = 1,
}

/// User header of a `frames` sample; the payload is the `[u8]` pixel slice.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::FrameHeader@1")
)]
#[repr(C)]
pub struct FrameHeader {
    /// Provenance and timing.
    pub meta: FrameMeta,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Bytes from the start of one row to the next (≥ 3 × width).
    pub stride: u32,
    /// A [`PixelFormat`] discriminant.
    pub format: u32,
}

impl FrameHeader {
    /// Bytes the pixel slice must hold for this header to be consistent.
    pub fn required_len(&self) -> Option<usize> {
        let rows = self.height as usize;
        if rows == 0 {
            return Some(0);
        }
        (self.stride as usize)
            .checked_mul(rows - 1)?
            .checked_add(self.width as usize * 3)
    }

    /// Checks the header against the slice it came with; data from another
    /// process is never trusted.
    pub fn validate(&self, slice_len: usize) -> Result<(), FrameError> {
        if self.format != PixelFormat::Rgb8 as u32 {
            return Err(FrameError::UnknownFormat(self.format));
        }
        if self.width == 0 || self.height == 0 {
            return Err(FrameError::Empty {
                width: self.width,
                height: self.height,
            });
        }
        if (self.stride as usize) < self.width as usize * 3 {
            return Err(FrameError::StrideTooSmall {
                stride: self.stride,
                width: self.width,
            });
        }
        match self.required_len() {
            Some(n) if n <= slice_len => Ok(()),
            _ => Err(FrameError::SliceTooShort {
                needed: self.required_len().unwrap_or(usize::MAX),
                got: slice_len,
            }),
        }
    }
}

/// A frame header that does not describe its pixel slice.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// The format field is not a known [`PixelFormat`].
    #[error("unknown pixel format {0}")]
    UnknownFormat(u32),
    /// Width or height is zero.
    #[error("empty frame {width}x{height}")]
    Empty {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
    /// The stride is smaller than a row of pixels.
    #[error("stride {stride} is smaller than 3 x width {width}")]
    StrideTooSmall {
        /// Bytes per row.
        stride: u32,
        /// Width in pixels.
        width: u32,
    },
    /// The slice is shorter than the header says.
    #[error("pixel slice holds {got} bytes, the header needs {needed}")]
    SliceTooShort {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
}

/// Axis-aligned box in continuous pixel coordinates (pixel k covers [k, k+1)).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::PixelBox@1")
)]
#[repr(C)]
pub struct PixelBox {
    /// Left edge.
    pub x0: f32,
    /// Top edge.
    pub y0: f32,
    /// Right edge.
    pub x1: f32,
    /// Bottom edge.
    pub y1: f32,
}

impl PixelBox {
    /// Width (may be negative for a malformed box).
    pub fn width(&self) -> f32 {
        self.x1 - self.x0
    }
    /// Height (may be negative for a malformed box).
    pub fn height(&self) -> f32 {
        self.y1 - self.y0
    }
    /// Bottom-centre: the actor's foot point.
    pub fn foot(&self) -> (f32, f32) {
        (0.5 * (self.x0 + self.x1), self.y1)
    }
    /// Whether all coordinates are finite and the box has positive area.
    pub fn is_well_formed(&self) -> bool {
        [self.x0, self.y0, self.x1, self.y1]
            .iter()
            .all(|v| v.is_finite())
            && self.x1 > self.x0
            && self.y1 > self.y0
    }
}

/// What kind of actor a box or pose is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ActorClass {
    /// Unknown or other.
    Unknown = 0,
    /// A person.
    Person = 1,
    /// A car or other road vehicle.
    Car = 2,
}

impl ActorClass {
    /// Decodes the `u32` stored in shared memory; unknown values map to
    /// [`ActorClass::Unknown`].
    pub fn from_u32(v: u32) -> ActorClass {
        match v {
            1 => ActorClass::Person,
            2 => ActorClass::Car,
            _ => ActorClass::Unknown,
        }
    }
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            ActorClass::Unknown => "unknown",
            ActorClass::Person => "person",
            ActorClass::Car => "car",
        }
    }
}

/// One detected (or tracked) box.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::Detection@1")
)]
#[repr(C)]
pub struct Detection {
    /// The box.
    pub rect: PixelBox,
    /// An [`ActorClass`] discriminant.
    pub class: u32,
    /// Detector score in [0, 1].
    pub score: f32,
    /// Tracker id, stable across frames; 0 = untracked.
    pub track_id: u64,
}

/// Sample of the `detections` service: all boxes of one frame and the one
/// chosen as the filmed actor.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::Detections@1")
)]
#[repr(C)]
pub struct Detections {
    /// The frame these boxes belong to (`seq` matches the `frames` sample).
    pub meta: FrameMeta,
    /// Number of valid entries in `boxes`.
    pub count: u32,
    /// Index into `boxes` of the filmed actor, or −1 when there is none.
    pub actor_index: i32,
    /// Track id of the filmed actor (0 = none).
    pub actor_track_id: u64,
    /// The boxes; entries at `count..` are zero.
    pub boxes: [Detection; MAX_DETECTIONS],
}

impl Default for Detections {
    fn default() -> Self {
        Detections {
            meta: FrameMeta::default(),
            count: 0,
            actor_index: -1,
            actor_track_id: 0,
            boxes: [Detection::default(); MAX_DETECTIONS],
        }
    }
}

impl Detections {
    /// The valid boxes (`count` is clamped to the array, never trusted).
    pub fn valid(&self) -> &[Detection] {
        &self.boxes[..(self.count as usize).min(MAX_DETECTIONS)]
    }

    /// The chosen actor's box, if `actor_index` points at a valid entry.
    pub fn actor(&self) -> Option<&Detection> {
        self.chosen().ok().flatten()
    }

    /// The chosen actor checked against the rest of the sample: `Ok(None)`
    /// when no actor is chosen (`actor_index` < 0), an error when the index
    /// points past the boxes or the box's track is not `actor_track_id`
    /// (0 = not checked).
    pub fn chosen(&self) -> Result<Option<&Detection>, ActorError> {
        let Ok(i) = usize::try_from(self.actor_index) else {
            return Ok(None);
        };
        let a = self.valid().get(i).ok_or(ActorError::IndexPastBoxes {
            index: self.actor_index,
            count: self.count,
        })?;
        if self.actor_track_id != 0 && a.track_id != self.actor_track_id {
            return Err(ActorError::TrackMismatch {
                actor_track_id: self.actor_track_id,
                box_track_id: a.track_id,
            });
        }
        Ok(Some(a))
    }
}

/// A box set whose chosen actor cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ActorError {
    /// `actor_index` is beyond the valid boxes.
    #[error("actor index {index} points past the boxes (count {count})")]
    IndexPastBoxes {
        /// The index.
        index: i32,
        /// The claimed count.
        count: u32,
    },
    /// The chosen box belongs to another track than `actor_track_id`.
    #[error("the actor's box belongs to another track ({box_track_id}, not {actor_track_id})")]
    TrackMismatch {
        /// The actor's track id in the header.
        actor_track_id: u64,
        /// The chosen box's track id.
        box_track_id: u64,
    },
}

/// Pinhole intrinsics with OpenCV's radial-tangential distortion
/// (k1, k2, p1, p2, k3).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::Intrinsics@1")
)]
#[repr(C)]
pub struct Intrinsics {
    /// Focal length in pixels, x.
    pub fx: f64,
    /// Focal length in pixels, y.
    pub fy: f64,
    /// Principal point x, pixel-index coordinates.
    pub cx: f64,
    /// Principal point y, pixel-index coordinates.
    pub cy: f64,
    /// `[k1, k2, p1, p2, k3]`.
    pub distortion: [f64; 5],
    /// Image width the intrinsics refer to.
    pub width: u32,
    /// Image height the intrinsics refer to.
    pub height: u32,
}

/// Sample of the `camera_pose` service.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::CameraPose@1")
)]
#[repr(C)]
pub struct CameraPose {
    /// `capture_ns` is the instant the pose refers to; `seq` the frame it
    /// was sampled for (or 0 when it comes from a flight stack).
    pub meta: FrameMeta,
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Rotation of `T_world_camera`, row-major 3×3 (camera axes OpenCV:
    /// x right, y down, z forward).
    pub rotation: [f64; 9],
    /// Translation of `T_world_camera`: camera centre in the world, metres.
    pub translation: [f64; 3],
}

/// User header of a `crops` sample; the payload is the `[f32]` tensor
/// `[3, 192, 192]`, RGB, `(v − 127.5) / 127.5`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::CropHeader@1")
)]
#[repr(C)]
pub struct CropHeader {
    /// Provenance and timing.
    pub meta: FrameMeta,
    /// The actor's box in the source frame.
    pub source_box: PixelBox,
    /// The square the crop samples: centre x.
    pub square_cx: f32,
    /// The square the crop samples: centre y.
    pub square_cy: f32,
    /// The square's side in source pixels.
    pub square_side: f32,
    /// An [`ActorClass`] discriminant.
    pub class: u32,
    /// Track id of the actor.
    pub track_id: u64,
    /// Source frame size.
    pub frame_width: u32,
    /// Source frame size.
    pub frame_height: u32,
}

/// Sample of the `headings` service.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::Heading@1")
)]
#[repr(C)]
pub struct Heading {
    /// Provenance and timing.
    pub meta: FrameMeta,
    /// The actor's box in the source frame.
    pub source_box: PixelBox,
    /// An [`ActorClass`] discriminant.
    pub class: u32,
    /// Raw model output `(cos θ, sin θ)`, not necessarily unit length.
    pub raw: [f32; 2],
    /// `atan2(raw[1], raw[0])`, radians (`docs/architecture.md`, "Angles").
    pub theta_image: f32,
    /// Norm of `raw`, clamped to [0, 1].
    pub confidence: f32,
    /// Track id of the actor.
    pub track_id: u64,
    /// First 8 bytes of the model's content hash.
    pub model_id: u64,
}

/// Bit flags of [`ActorPose::status`].
pub mod pose_status {
    /// `x`, `y`, `theta_world` hold a valid pose.
    pub const VALID: u32 = 1 << 0;
    /// The foot ray is parallel to or points away from the ground.
    pub const RAY_MISSES_GROUND: u32 = 1 << 1;
    /// The ground hit is beyond the configured range.
    pub const BEYOND_RANGE: u32 = 1 << 2;
    /// The camera pose was interpolated between two samples.
    pub const POSE_INTERPOLATED: u32 = 1 << 3;
    /// The camera pose is the nearest one within tolerance, not exact.
    pub const POSE_NEAREST: u32 = 1 << 4;
    /// No camera pose within tolerance of the frame.
    pub const NO_CAMERA_POSE: u32 = 1 << 5;
    /// The heading's confidence is below the configured floor.
    pub const LOW_CONFIDENCE: u32 = 1 << 6;
    /// A class-aware footprint correction was applied to the foot point.
    pub const FOOTPRINT_CORRECTED: u32 = 1 << 7;
    /// `velocity` holds a filtered estimate.
    pub const VELOCITY_VALID: u32 = 1 << 8;
    /// The input (box or camera pose) was malformed.
    pub const BAD_INPUT: u32 = 1 << 9;
    /// The camera poses stopped: the newest is older than the frame by more
    /// than the tolerance (a flight controller's link gone quiet, its
    /// bridge down); set together with [`NO_CAMERA_POSE`].
    pub const CAMERA_POSE_STALE: u32 = 1 << 10;
}

/// Sample of the `actor_pose` service: what the planner consumes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::ActorPose@1")
)]
#[repr(C)]
pub struct ActorPose {
    /// Provenance and timing (`done_ns[Raycast]` = publish time).
    pub meta: FrameMeta,
    /// World x, metres.
    pub x: f64,
    /// World y, metres.
    pub y: f64,
    /// Facing direction on the ground, radians, counter-clockwise from +x.
    pub theta_world: f64,
    /// Row-major 3×3 covariance of `(x, y, theta_world)`.
    pub covariance: [f64; 9],
    /// Ground velocity `(vx, vy)` m/s when [`pose_status::VELOCITY_VALID`].
    pub velocity: [f64; 2],
    /// Distance from the camera centre to the ground point, metres.
    pub range_m: f64,
    /// θ_image the pose was computed from.
    pub theta_image: f32,
    /// Heading confidence in [0, 1].
    pub confidence: f32,
    /// The actor's box.
    pub source_box: PixelBox,
    /// An [`ActorClass`] discriminant.
    pub class: u32,
    /// [`pose_status`] bits.
    pub status: u32,
    /// Track id of the actor.
    pub track_id: u64,
}

impl ActorPose {
    /// Whether the pose holds a valid position and heading.
    pub fn is_valid(&self) -> bool {
        self.status & pose_status::VALID != 0
    }
}

/// Sample of the `ground_truth` service (synthetic sources only): the exact
/// state of the filmed actor for evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("hde::GroundTruth@1")
)]
#[repr(C)]
pub struct GroundTruth {
    /// The frame it belongs to.
    pub meta: FrameMeta,
    /// World x of the actor's ground centre, metres.
    pub x: f64,
    /// World y of the actor's ground centre, metres.
    pub y: f64,
    /// Facing direction on the ground, radians.
    pub theta_world: f64,
    /// Facing direction in the image at the foot point (`docs/architecture.md`, "Angles").
    pub theta_image: f64,
    /// Distance camera centre → actor ground centre, metres.
    pub range_m: f64,
    /// Exact box of the actor in the image.
    pub rect: PixelBox,
    /// An [`ActorClass`] discriminant.
    pub class: u32,
    /// 1 when the actor is in view.
    pub visible: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payload_sizes_are_fixed() {
        // The layout is a contract: these change only with LAYOUT_VERSION.
        assert_eq!(core::mem::size_of::<FrameMeta>(), 64);
        assert_eq!(core::mem::size_of::<FrameHeader>(), 80);
        assert_eq!(core::mem::size_of::<Detection>(), 32);
        assert_eq!(core::mem::size_of::<Detections>(), 64 + 16 + 32 * 32);
        assert_eq!(
            core::mem::size_of::<ActorPose>(),
            64 + 8 * 3 + 72 + 16 + 8 + 8 + 16 + 16
        );
        assert_eq!(core::mem::align_of::<ActorPose>(), 8);
    }

    #[test]
    fn frame_header_validation_rejects_lies() {
        let mut h = FrameHeader {
            width: 4,
            height: 2,
            stride: 12,
            format: PixelFormat::Rgb8 as u32,
            ..Default::default()
        };
        assert!(h.validate(24).is_ok());
        assert!(matches!(
            h.validate(23),
            Err(FrameError::SliceTooShort {
                needed: 24,
                got: 23
            })
        ));
        h.stride = 11;
        assert!(matches!(
            h.validate(100),
            Err(FrameError::StrideTooSmall { .. })
        ));
        h.stride = u32::MAX;
        h.height = u32::MAX;
        assert!(h.validate(usize::MAX / 2).is_err());
        h.format = 7;
        assert!(matches!(h.validate(100), Err(FrameError::UnknownFormat(7))));
    }

    #[test]
    fn detections_never_index_past_the_array() {
        let mut d = Detections {
            count: 1000,
            actor_index: 40,
            ..Default::default()
        };
        assert_eq!(d.valid().len(), MAX_DETECTIONS);
        assert!(d.actor().is_none());
        assert_eq!(
            d.chosen(),
            Err(ActorError::IndexPastBoxes {
                index: 40,
                count: 1000
            })
        );
        d.count = 2;
        d.actor_index = 1;
        assert!(d.actor().is_some());
        d.actor_track_id = 9;
        assert_eq!(
            d.chosen(),
            Err(ActorError::TrackMismatch {
                actor_track_id: 9,
                box_track_id: 0
            })
        );
        d.actor_index = -5;
        assert_eq!(d.chosen(), Ok(None));
    }
}
