//! Benchmarks of hde: what the process split over iceoryx2 costs, measured
//! against baselines in the same run.
//!
//! * [`transport`]: one frame hop through iceoryx2 vs a Unix socket vs
//!   `memcpy`;
//! * [`inference`]: the heading models through ONNX Runtime, batch 1;
//! * [`e2e`]: capture → pose through the real multi-process pipeline vs the
//!   same stages as function calls in one process, with a per-stage
//!   breakdown and each process's CPU and memory;
//! * [`realcam`]: the real-camera path, decoded test-video frames through
//!   detect → crop → infer → raycast, in one process (each step, detection
//!   quality against a reference) and through `hde run`;
//! * [`baseline`]: the `image`-crate crop the criterion kernel bench
//!   (`benches/kernels.rs`) compares the hand-written kernel with;
//! * [`report`]: `REPORT.md` and its plots from the results;
//! * [`soak`]: hours at 60 fps, growth of memory, descriptors and shared
//!   memory per hour (`hde-soak`, `make soak`, `SOAK.md`).
//!
//! `make bench` runs the criterion kernels and then `hde-bench all`, which
//! writes `benches/results/*.json` and regenerates `benches/REPORT.md`.

pub mod baseline;
pub mod e2e;
pub mod inference;
pub mod measure;
pub mod pipeline;
pub mod realcam;
pub mod report;
pub mod soak;
pub mod transport;
