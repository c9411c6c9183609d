//! The hde perception daemon as a library: capture sources, the stage
//! processes, the supervisor, and the tools around them (status, summary,
//! annotation, track recording, MCAP recording and the Foxglove live view, service-manager notification). The `hde` binary is a thin CLI over it.
//!
//! Data flow (each box its own process, each arrow an iceoryx2 service):
//!
//! ```text
//! capture ──frames──► crop ──crops──► infer ──headings──► raycast ──actor_pose──► planner
//!    ├──detections──────┘                                   ▲
//!    └──camera_pose─────────────────────────────────────────┘
//! ```
//!
//! The pure parts live in crates of their own, which the trainer, the fuzz
//! targets and the benchmarks use without GStreamer or iceoryx2:
//! `hde-vision` (crop, geometry, ray-casting, tracker, detector decoding),
//! `hde-model` (ONNX Runtime sessions, the model contract, paths) and
//! `hde-config` (the TOML). The map is `docs/architecture.md`.

pub mod annotate;
pub mod bridge;
pub mod contract;
pub mod invalid;
pub mod ipc;
pub mod launch;
pub mod mcap;
pub mod notify;
pub mod procfs;
pub mod quantile;
pub mod record;
pub mod shm_budget;
pub mod signals;
pub mod source;
pub mod stages;
pub mod status;
pub mod summary;
pub mod supervisor;
pub mod zenoh_bridge;
