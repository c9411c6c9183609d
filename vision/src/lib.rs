//! hde's vision kernels: pure functions and small state machines from pixels
//! and boxes to ground poses, with no runtime, no shared memory and no
//! process around them, so that the daemon, the trainer, the fuzz targets
//! and the benchmarks share one implementation.
//!
//! * [`crop`]: the box → grey-padded 192 × 192 square → NCHW tensor kernel
//!   (the model contract's input; `docs/architecture.md`, "The crop").
//! * [`context`]: the pose teacher's context crop (1.25 × the box height
//!   with the frame around it, 256 × 256), for labelling recorded tracks.
//! * [`geometry`]: the camera model, ray-casting a pixel onto the ground and
//!   θ_image → θ_world (`docs/architecture.md`, "Angles").
//! * [`raycast`]: a heading and a camera pose → the `ActorPose` the planner
//!   gets, with covariance and velocity.
//! * [`tracker`]: detections → the one filmed actor's box, frame to frame.
//! * [`detection`]: the SSD detector's anchors, box decoding, NMS and input
//!   resize (the session that runs it is `hde_model::detector`).
//!
//! ```
//! use hde_shm_types::PixelBox;
//! use hde_vision::crop::{crop_to_vec, BoxLimits, FrameView};
//!
//! let rgb = vec![128u8; 64 * 48 * 3];
//! let frame = FrameView { data: &rgb, width: 64, height: 48, stride: 64 * 3 };
//! let b = PixelBox { x0: 10.0, y0: 5.0, x1: 30.0, y1: 45.0 };
//! let (tensor, square) = crop_to_vec(&frame, &b, &BoxLimits::default()).unwrap();
//! assert_eq!(tensor.len(), 3 * 192 * 192);
//! assert_eq!(square.side, 40.0);
//! ```

pub mod context;
pub mod crop;
pub mod detection;
pub mod facing;
pub mod geometry;
pub mod raycast;
pub mod tracker;
