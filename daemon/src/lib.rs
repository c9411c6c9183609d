//! The hde perception daemon as a library: configuration, capture sources,
//! the crop kernel, ray-casting geometry, the heading model, the stage
//! processes and the supervisor. The `hde` binary is a thin CLI over it.
//!
//! Data flow (each box its own process, each arrow an iceoryx2 service):
//!
//! ```text
//! capture ──frames──► crop ──crops──► infer ──headings──► raycast ──actor_pose──► planner
//!    ├──detections──────┘                                   ▲
//!    └──camera_pose─────────────────────────────────────────┘
//! ```
//!
//! The kernels are plain functions and can be used without any process:
//!
//! ```
//! use hde_daemon::crop::{crop_to_vec, BoxLimits, FrameView};
//! use hde_shm_types::PixelBox;
//!
//! let rgb = vec![128u8; 64 * 48 * 3];
//! let frame = FrameView { data: &rgb, width: 64, height: 48, stride: 64 * 3 };
//! let b = PixelBox { x0: 10.0, y0: 5.0, x1: 30.0, y1: 45.0 };
//! let (tensor, square) = crop_to_vec(&frame, &b, &BoxLimits::default()).unwrap();
//! assert_eq!(tensor.len(), 3 * 192 * 192);
//! assert_eq!(square.side, 40.0);
//! ```

pub mod annotate;
pub mod config;
pub mod crop;
pub mod detector;
pub mod geometry;
pub mod ipc;
pub mod model;
pub mod notify;
pub mod paths;
pub mod procfs;
pub mod source;
pub mod stages;
pub mod status;
pub mod summary;
pub mod supervisor;
pub mod tracker;
