//! Shared-memory contract of the hde pipeline.
//!
//! This is the one crate that every hde process and every client links. It
//! holds the `#[repr(C)]` payloads exchanged over iceoryx2, the service names
//! (with a configurable instance prefix), the queue sizes every opener of a
//! service must agree on, and the [`LAYOUT_VERSION`] that makes a peer built
//! from another version of this crate fail with a clear message instead of
//! misreading memory.
//!
//! ```
//! use hde_shm_types::{ServiceNames, Stage};
//!
//! let names = ServiceNames::new("hde").unwrap();
//! assert_eq!(names.actor_pose(), "hde/actor_pose");
//! assert_eq!(Stage::Raycast.name(), "raycast");
//! ```
//!
//! With the `iceoryx2` feature (on by default) the payloads are iceoryx2
//! zero-copy types, and opening a service goes through `open`, which checks
//! the layout version. Crates that only compute on the payloads (the vision
//! kernels, the trainer) use the types without it, and without iceoryx2.

#[cfg(feature = "iceoryx2")]
pub mod contract;
#[cfg(feature = "iceoryx2")]
pub mod diagnose;
pub mod names;
#[cfg(feature = "iceoryx2")]
pub mod open;
mod payloads;
mod stats;

pub use names::{NameError, ServiceNames};
pub use payloads::*;
pub use stats::*;

/// Version of the memory layout of every payload in this crate.
///
/// Bump it with any change to a payload's fields, their order or their types.
/// It is stored as a service attribute and in every type name, so opening a
/// service created by a peer of another version fails with
/// [`open::OpenError::LayoutMismatch`].
pub const LAYOUT_VERSION: u32 = 1;

/// Side of the square crop tensor the model consumes.
pub const CROP_SIZE: usize = 192;

/// Number of `f32` elements of one `[3, 192, 192]` crop tensor.
pub const CROP_TENSOR_LEN: usize = 3 * CROP_SIZE * CROP_SIZE;

/// Most detections one [`Detections`] sample carries.
pub const MAX_DETECTIONS: usize = 32;

/// Current `CLOCK_MONOTONIC` time in nanoseconds, the clock of every
/// timestamp in the payloads (shared by all processes on the machine).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a pointer to a live,
    // aligned value; CLOCK_MONOTONIC exists on every Linux kernel.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}
