//! The C API of hde's pose client: a planner in C or C++ reads the actor
//! poses through the Rust client (`hde-client`), so health, ages and
//! waiting are the Rust client's. Built as `libhde_client_c.so` and
//! `libhde_client_c.a`; the header is `include/hde_client.h` (cbindgen);
//! the example is `examples/planner.c`; see `client/README.md`.
//!
//! Every function returns an error as a value (`NULL`, `-1`) and leaves the
//! message, one line naming the service and the cause, for
//! [`hde_last_error`]. A subscriber is used from the thread that created it
//! (iceoryx2 ports are bound to their thread); from another thread every
//! call fails with a message saying so.

use std::cell::RefCell;
use std::ffi::{c_char, c_int, CStr, CString};
use std::thread::ThreadId;
use std::time::Duration;

use hde_client::{ClientError, Health, PoseSubscriber};
use hde_shm_types::{monotonic_ns, pose_status, ActorPose};

/// `status` bit: `x`, `y`, `theta_world` hold a valid pose.
pub const HDE_VALID: u32 = 1;
/// `status` bit: the foot ray is parallel to or points away from the ground.
pub const HDE_RAY_MISSES_GROUND: u32 = 1 << 1;
/// `status` bit: the ground hit is beyond the configured range.
pub const HDE_BEYOND_RANGE: u32 = 1 << 2;
/// `status` bit: the camera pose was interpolated between two samples.
pub const HDE_POSE_INTERPOLATED: u32 = 1 << 3;
/// `status` bit: the camera pose is the nearest one within tolerance.
pub const HDE_POSE_NEAREST: u32 = 1 << 4;
/// `status` bit: no camera pose within tolerance of the frame.
pub const HDE_NO_CAMERA_POSE: u32 = 1 << 5;
/// `status` bit: the heading's confidence is below the configured floor.
pub const HDE_LOW_CONFIDENCE: u32 = 1 << 6;
/// `status` bit: a footprint correction was applied to the foot point.
pub const HDE_FOOTPRINT_CORRECTED: u32 = 1 << 7;
/// `status` bit: `velocity` holds a filtered estimate.
pub const HDE_VELOCITY_VALID: u32 = 1 << 8;
/// `status` bit: the input (box or camera pose) was malformed.
pub const HDE_BAD_INPUT: u32 = 1 << 9;
/// `status` bit: the camera poses stopped (a flight controller's link gone
/// quiet); set with `HDE_NO_CAMERA_POSE`.
pub const HDE_CAMERA_POSE_STALE: u32 = 1 << 10;

// The bits above are the payload's (cbindgen needs literal values).
const _: () = assert!(
    HDE_VALID == pose_status::VALID
        && HDE_RAY_MISSES_GROUND == pose_status::RAY_MISSES_GROUND
        && HDE_BEYOND_RANGE == pose_status::BEYOND_RANGE
        && HDE_POSE_INTERPOLATED == pose_status::POSE_INTERPOLATED
        && HDE_POSE_NEAREST == pose_status::POSE_NEAREST
        && HDE_NO_CAMERA_POSE == pose_status::NO_CAMERA_POSE
        && HDE_LOW_CONFIDENCE == pose_status::LOW_CONFIDENCE
        && HDE_FOOTPRINT_CORRECTED == pose_status::FOOTPRINT_CORRECTED
        && HDE_VELOCITY_VALID == pose_status::VELOCITY_VALID
        && HDE_BAD_INPUT == pose_status::BAD_INPUT
        && HDE_CAMERA_POSE_STALE == pose_status::CAMERA_POSE_STALE
);

/// The payload layout version this library reads (`hde contract`).
pub const HDE_LAYOUT_VERSION: u32 = 1;
const _: () = assert!(HDE_LAYOUT_VERSION == hde_shm_types::LAYOUT_VERSION);

/// Length of `HdeFrameMeta.done_ns`: capture, detect, crop, infer, raycast.
pub const HDE_STAGE_COUNT: usize = 5;
const _: () = assert!(HDE_STAGE_COUNT == hde_shm_types::STAGE_COUNT);

/// How fresh the pose stream is.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HdeHealthState {
    /// The newest pose is younger than the staleness limit (200 ms).
    Fresh = 0,
    /// A pose stream exists but the newest pose is older.
    Stale = 1,
    /// Connected, no pose received yet.
    NoPoseYet = 2,
    /// No daemon publishes poses.
    PipelineDown = 3,
    /// The call failed (see `hde_last_error`).
    Error = 4,
}

/// The stream's health and the newest pose's age.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct HdeHealth {
    /// The verdict.
    pub state: HdeHealthState,
    /// Age of the newest pose in seconds (capture to now); NaN when none.
    pub age_s: f64,
}

/// A subscriber to the poses of one hde instance (opaque).
pub struct HdeSubscriber {
    inner: PoseSubscriber,
    thread: ThreadId,
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_error(text: String) {
    let c = CString::new(text.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

fn client_error(e: &ClientError) {
    let mut text = e.to_string();
    let mut source = std::error::Error::source(e);
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    set_error(text);
}

/// The message of the last failed call on this thread ("" if none). Valid
/// until the next failing call on this thread.
#[no_mangle]
pub extern "C" fn hde_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// Reads a C string argument; `NULL` is `default`.
///
/// # Safety
/// `p` is `NULL` or a NUL-terminated string.
unsafe fn arg(p: *const c_char, what: &str, default: &str) -> Option<String> {
    if p.is_null() {
        return Some(default.to_owned());
    }
    // SAFETY: the caller passes a NUL-terminated string (this function's contract).
    match unsafe { CStr::from_ptr(p) }.to_str() {
        Ok(s) => Some(s.to_owned()),
        Err(_) => {
            set_error(format!("{what} is not UTF-8"));
            None
        }
    }
}

/// Connects to `<prefix>/actor_pose` of the daemon whose `[instance]
/// prefix` is `prefix` (`NULL`: "hde") and `iceoryx2_prefix` its iceoryx2
/// domain (`NULL` or "": iceoryx2's default). Works before the daemon runs.
/// Returns `NULL` on error (`hde_last_error`). Free it with
/// `hde_subscriber_free` on the same thread.
///
/// # Safety
/// `prefix` and `iceoryx2_prefix` are `NULL` or NUL-terminated strings.
#[no_mangle]
pub unsafe extern "C" fn hde_subscriber_new(
    prefix: *const c_char,
    iceoryx2_prefix: *const c_char,
) -> *mut HdeSubscriber {
    hde_client::quiet_iceoryx2_log();
    // SAFETY: both are NULL or NUL-terminated (this function's contract).
    let (Some(prefix), Some(iox)) = (unsafe { arg(prefix, "prefix", "hde") }, unsafe {
        arg(iceoryx2_prefix, "iceoryx2_prefix", "")
    }) else {
        return std::ptr::null_mut();
    };
    match PoseSubscriber::builder()
        .prefix(&prefix)
        .iceoryx2_prefix(&iox)
        .create()
    {
        Ok(inner) => Box::into_raw(Box::new(HdeSubscriber {
            inner,
            thread: std::thread::current().id(),
        })),
        Err(e) => {
            client_error(&e);
            std::ptr::null_mut()
        }
    }
}

/// Closes the subscriber (its ports and node); `NULL` is ignored.
///
/// # Safety
/// `s` is `NULL` or a pointer from `hde_subscriber_new` not freed before,
/// and this is the thread that created it.
#[no_mangle]
pub unsafe extern "C" fn hde_subscriber_free(s: *mut HdeSubscriber) {
    if !s.is_null() {
        // SAFETY: `s` came from Box::into_raw in hde_subscriber_new and is
        // freed once (this function's contract).
        drop(unsafe { Box::from_raw(s) });
    }
}

/// The subscriber behind `s`, if it is usable from this thread.
///
/// # Safety
/// `s` is `NULL` or a live pointer from `hde_subscriber_new`.
unsafe fn get<'a>(s: *mut HdeSubscriber) -> Option<&'a mut HdeSubscriber> {
    // SAFETY: NULL or live and not aliased during the call (the contract).
    let Some(s) = (unsafe { s.as_mut() }) else {
        set_error("the subscriber is NULL".into());
        return None;
    };
    if s.thread != std::thread::current().id() {
        set_error("the subscriber was created on another thread; iceoryx2 ports are bound to their thread".into());
        return None;
    }
    Some(s)
}

type Take = fn(&mut PoseSubscriber, Duration) -> Result<Option<ActorPose>, ClientError>;

/// The shared body of the waits: 1 with `*out` set, 0 on timeout, -1 on error.
///
/// # Safety
/// As for `hde_subscriber_wait`.
unsafe fn wait_with(
    s: *mut HdeSubscriber,
    timeout_s: f64,
    out: *mut ActorPose,
    take: Take,
) -> c_int {
    // SAFETY: forwarded contract.
    let Some(s) = (unsafe { get(s) }) else {
        return -1;
    };
    if out.is_null() {
        set_error("the output pose is NULL".into());
        return -1;
    }
    let Ok(timeout) = Duration::try_from_secs_f64(timeout_s) else {
        set_error(format!(
            "timeout_s must be a finite number of seconds >= 0, not {timeout_s}"
        ));
        return -1;
    };
    match take(&mut s.inner, timeout) {
        Ok(Some(p)) => {
            // SAFETY: `out` is non-null and points at writable memory for
            // one HdeActorPose (the contract).
            unsafe { out.write(p) };
            1
        }
        Ok(None) => 0,
        Err(e) => {
            client_error(&e);
            -1
        }
    }
}

/// Waits up to `timeout_s` seconds for a new pose and writes the newest
/// that arrived to `*out` (older ones queued meanwhile are skipped: a
/// planner wants the present). Returns 1 with a pose, 0 when none came,
/// -1 on error (`hde_last_error`). A signal does not end the wait early.
///
/// # Safety
/// `s` is a live pointer from `hde_subscriber_new`; `out` points at
/// writable memory for one `HdeActorPose`.
#[no_mangle]
pub unsafe extern "C" fn hde_subscriber_wait(
    s: *mut HdeSubscriber,
    timeout_s: f64,
    out: *mut ActorPose,
) -> c_int {
    // SAFETY: forwarded contract.
    unsafe { wait_with(s, timeout_s, out, PoseSubscriber::wait) }
}

/// As `hde_subscriber_wait`, but the next pose in order (none skipped
/// while the queue of 16 holds them): for recorders and tests.
///
/// # Safety
/// As for `hde_subscriber_wait`.
#[no_mangle]
pub unsafe extern "C" fn hde_subscriber_wait_each(
    s: *mut HdeSubscriber,
    timeout_s: f64,
    out: *mut ActorPose,
) -> c_int {
    // SAFETY: forwarded contract.
    unsafe { wait_with(s, timeout_s, out, PoseSubscriber::wait_each) }
}

/// Writes the newest pose received so far to `*out` without waiting:
/// 1 with a pose, 0 before the first, -1 on error.
///
/// # Safety
/// As for `hde_subscriber_wait`.
#[no_mangle]
pub unsafe extern "C" fn hde_subscriber_latest(
    s: *mut HdeSubscriber,
    out: *mut ActorPose,
) -> c_int {
    // SAFETY: forwarded contract.
    unsafe { wait_with(s, 0.0, out, |s, _| s.latest()) }
}

/// Freshness of the stream right now.
///
/// # Safety
/// `s` is a live pointer from `hde_subscriber_new`.
#[no_mangle]
pub unsafe extern "C" fn hde_subscriber_health(s: *mut HdeSubscriber) -> HdeHealth {
    // SAFETY: forwarded contract.
    let Some(s) = (unsafe { get(s) }) else {
        return HdeHealth {
            state: HdeHealthState::Error,
            age_s: f64::NAN,
        };
    };
    let (state, age) = match s.inner.health() {
        Health::Fresh { age } => (HdeHealthState::Fresh, Some(age)),
        Health::Stale { age } => (HdeHealthState::Stale, Some(age)),
        Health::NoPoseYet => (HdeHealthState::NoPoseYet, None),
        Health::PipelineDown { age } => (HdeHealthState::PipelineDown, age),
    };
    HdeHealth {
        state,
        age_s: age.map_or(f64::NAN, |a| a.as_secs_f64()),
    }
}

/// Poses taken from the stream so far; 0 on error.
///
/// # Safety
/// `s` is a live pointer from `hde_subscriber_new`.
#[no_mangle]
pub unsafe extern "C" fn hde_subscriber_received(s: *mut HdeSubscriber) -> u64 {
    // SAFETY: forwarded contract.
    unsafe { get(s) }.map_or(0, |s| s.inner.received())
}

/// Seconds from the pose's capture to now; NaN for `NULL`.
///
/// # Safety
/// `p` is `NULL` or points at an `HdeActorPose`.
#[no_mangle]
pub unsafe extern "C" fn hde_pose_age_s(p: *const ActorPose) -> f64 {
    // SAFETY: NULL or a readable pose (the contract).
    unsafe { p.as_ref() }.map_or(f64::NAN, |p| {
        monotonic_ns().saturating_sub(p.meta.capture_ns) as f64 * 1e-9
    })
}

/// `CLOCK_MONOTONIC` now, nanoseconds: the clock of every timestamp.
#[no_mangle]
pub extern "C" fn hde_monotonic_ns() -> u64 {
    monotonic_ns()
}
