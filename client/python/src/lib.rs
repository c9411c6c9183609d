//! The Python package `hde_client`: a planner written in Python reads hde's
//! actor poses through the Rust client (`hde-client`), so health, ages and
//! waiting are the Rust client's, not a re-implementation. Built into an
//! abi3 wheel (CPython ≥ 3.9) by `make python`; see `client/README.md`.
//!
//! ```python
//! import hde_client
//! poses = hde_client.PoseSubscriber(prefix="hde")
//! p = poses.wait(0.1)          # the newest pose, or None after 100 ms
//! if p is not None and p.valid:
//!     print(p.seq, p.x, p.y, p.theta_world, p.age_s)
//! print(poses.health())        # Health(state='fresh', age_s=0.004)
//! ```

use std::time::Duration;

use hde_client::Health as RustHealth;
use hde_shm_types::{monotonic_ns, pose_status, ActorClass, ActorPose, Stage, STAGE_COUNT};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

pyo3::create_exception!(
    hde_client,
    ClientError,
    PyRuntimeError,
    "The client could not connect or read (the message names the service and the cause)."
);

/// The status bits of a pose and their names, as `hde_client.<NAME>` and in
/// `Pose.flags`.
const FLAGS: [(&str, u32); 11] = [
    ("VALID", pose_status::VALID),
    ("RAY_MISSES_GROUND", pose_status::RAY_MISSES_GROUND),
    ("BEYOND_RANGE", pose_status::BEYOND_RANGE),
    ("POSE_INTERPOLATED", pose_status::POSE_INTERPOLATED),
    ("POSE_NEAREST", pose_status::POSE_NEAREST),
    ("NO_CAMERA_POSE", pose_status::NO_CAMERA_POSE),
    ("LOW_CONFIDENCE", pose_status::LOW_CONFIDENCE),
    ("FOOTPRINT_CORRECTED", pose_status::FOOTPRINT_CORRECTED),
    ("VELOCITY_VALID", pose_status::VELOCITY_VALID),
    ("BAD_INPUT", pose_status::BAD_INPUT),
    ("CAMERA_POSE_STALE", pose_status::CAMERA_POSE_STALE),
];

// `Pose.to_bytes` copies the sample's memory: every byte of it must be a
// field's (no padding). The fields' sizes, added up:
const _: () = assert!(
    core::mem::size_of::<ActorPose>() == 64 + 3 * 8 + 9 * 8 + 2 * 8 + 8 + 4 + 4 + 16 + 4 + 4 + 8
);

fn client_err(e: hde_client::ClientError) -> PyErr {
    // One line with every cause, as the Rust client's error chain.
    let mut text = e.to_string();
    let mut source = std::error::Error::source(&e);
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    ClientError::new_err(text)
}

fn seconds(s: f64, what: &str) -> PyResult<Duration> {
    Duration::try_from_secs_f64(s).map_err(|_| {
        PyValueError::new_err(format!(
            "{what} must be a finite number of seconds ≥ 0, not {s}"
        ))
    })
}

/// One actor pose as hde published it (`ActorPose` of `docs/consumers.md`).
///
/// A pose that could not be computed has `valid == False`, NaN numbers and
/// `flags` saying why (e.g. `['NO_CAMERA_POSE']`): never a wrong number.
#[pyclass(frozen, module = "hde_client")]
struct Pose {
    raw: ActorPose,
}

#[pymethods]
impl Pose {
    /// Frame number of the capture source (strictly increasing).
    #[getter]
    fn seq(&self) -> u64 {
        self.raw.meta.seq
    }
    /// `CLOCK_MONOTONIC` at capture, nanoseconds (`time.monotonic_ns()`'s clock).
    #[getter]
    fn capture_ns(&self) -> u64 {
        self.raw.meta.capture_ns
    }
    /// World x of the actor's ground point, metres.
    #[getter]
    fn x(&self) -> f64 {
        self.raw.x
    }
    /// World y of the actor's ground point, metres.
    #[getter]
    fn y(&self) -> f64 {
        self.raw.y
    }
    /// Facing direction on the ground, radians, counter-clockwise from +x.
    #[getter]
    fn theta_world(&self) -> f64 {
        self.raw.theta_world
    }
    /// 3×3 covariance of (x, y, theta_world), row-major, as three rows.
    #[getter]
    fn covariance(&self) -> [[f64; 3]; 3] {
        let c = &self.raw.covariance;
        [[c[0], c[1], c[2]], [c[3], c[4], c[5]], [c[6], c[7], c[8]]]
    }
    /// Ground velocity (vx, vy), m/s; meaningful when `VELOCITY_VALID` is in `flags`.
    #[getter]
    fn velocity(&self) -> (f64, f64) {
        (self.raw.velocity[0], self.raw.velocity[1])
    }
    /// Distance camera → ground point, metres.
    #[getter]
    fn range_m(&self) -> f64 {
        self.raw.range_m
    }
    /// Heading in the image the pose was computed from, radians.
    #[getter]
    fn theta_image(&self) -> f32 {
        self.raw.theta_image
    }
    /// Heading confidence in [0, 1].
    #[getter]
    fn confidence(&self) -> f32 {
        self.raw.confidence
    }
    /// The actor's box in the frame: (x0, y0, x1, y1) pixels.
    #[getter]
    fn source_box(&self) -> (f32, f32, f32, f32) {
        let b = &self.raw.source_box;
        (b.x0, b.y0, b.x1, b.y1)
    }
    /// "person", "car" or "unknown".
    #[getter]
    fn class_name(&self) -> &'static str {
        ActorClass::from_u32(self.raw.class).name()
    }
    /// The class as stored (1 person, 2 car, 0 unknown).
    #[getter]
    fn class_id(&self) -> u32 {
        self.raw.class
    }
    /// Tracker id of the actor.
    #[getter]
    fn track_id(&self) -> u64 {
        self.raw.track_id
    }
    /// Status bits (`hde_client.VALID`, `hde_client.NO_CAMERA_POSE`, …).
    #[getter]
    fn status(&self) -> u32 {
        self.raw.status
    }
    /// Whether x, y and theta_world hold a valid pose.
    #[getter]
    fn valid(&self) -> bool {
        self.raw.is_valid()
    }
    /// Names of the status bits that are set.
    #[getter]
    fn flags(&self) -> Vec<&'static str> {
        FLAGS
            .iter()
            .filter(|(_, bit)| self.raw.status & bit != 0)
            .map(|(name, _)| *name)
            .collect()
    }
    /// `CLOCK_MONOTONIC` when each stage (capture, detect, crop, infer,
    /// raycast) finished this frame, nanoseconds (0: not stamped).
    #[getter]
    fn done_ns(&self) -> [u64; STAGE_COUNT] {
        self.raw.meta.done_ns
    }
    /// Seconds from capture to now (grows while you hold the pose).
    #[getter]
    fn age_s(&self) -> f64 {
        monotonic_ns().saturating_sub(self.raw.meta.capture_ns) as f64 * 1e-9
    }
    /// Seconds from capture to publication by raycast (the pipeline's latency).
    #[getter]
    fn latency_s(&self) -> Option<f64> {
        self.raw
            .meta
            .latency_ns(Stage::Raycast)
            .map(|ns| ns as f64 * 1e-9)
    }
    /// The sample's 224 bytes as they were in shared memory (layout:
    /// `hde contract --json`).
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let p: *const ActorPose = &self.raw;
        // SAFETY: `p` points at a live ActorPose, a #[repr(C)] struct of
        // plain numbers without padding (asserted above), so all
        // size_of::<ActorPose>() bytes are initialised; the slice lives only
        // for this call.
        let bytes = unsafe {
            std::slice::from_raw_parts(p.cast::<u8>(), core::mem::size_of::<ActorPose>())
        };
        PyBytes::new(py, bytes)
    }
    fn __repr__(&self) -> String {
        format!(
            "Pose(seq={}, x={:.3}, y={:.3}, theta_world={:.3}, flags={:?}, age_s={:.3})",
            self.raw.meta.seq,
            self.raw.x,
            self.raw.y,
            self.raw.theta_world,
            self.flags(),
            self.age_s()
        )
    }
}

/// How fresh the pose stream is: `state` is "fresh", "stale" (a pose
/// stream exists but its newest pose is older than `stale_after_s`),
/// "no_pose_yet" (connected, nothing received) or "pipeline_down" (no
/// daemon publishes poses); `age_s` is the newest pose's age, if any.
#[pyclass(frozen, get_all, module = "hde_client")]
struct Health {
    state: &'static str,
    age_s: Option<f64>,
}

#[pymethods]
impl Health {
    /// Whether the newest pose is fresh.
    #[getter]
    fn fresh(&self) -> bool {
        self.state == "fresh"
    }
    fn __repr__(&self) -> String {
        match self.age_s {
            Some(a) => format!("Health(state='{}', age_s={a:.3})", self.state),
            None => format!("Health(state='{}', age_s=None)", self.state),
        }
    }
}

impl From<RustHealth> for Health {
    fn from(h: RustHealth) -> Health {
        let (state, age) = match h {
            RustHealth::Fresh { age } => ("fresh", Some(age)),
            RustHealth::Stale { age } => ("stale", Some(age)),
            RustHealth::NoPoseYet => ("no_pose_yet", None),
            RustHealth::PipelineDown { age } => ("pipeline_down", age),
        };
        Health {
            state,
            age_s: age.map(|a| a.as_secs_f64()),
        }
    }
}

/// Moves a value into `Python::detach`, which runs its closure at once on
/// the calling thread.
struct OnThisThread<T>(T);
// SAFETY: `detach` calls the closure synchronously on the thread that holds
// the value and returns before that thread goes on, so the value (iceoryx2
// ports, bound to their thread) is never used from another thread.
unsafe impl<T> Send for OnThisThread<T> {}

/// A wait is cut into slices this long so that Ctrl-C (a pending Python
/// signal) ends it.
const SLICE: Duration = Duration::from_millis(50);

/// Subscriber to the actor poses of one hde instance.
///
/// `prefix` is the daemon's `[instance] prefix`, `iceoryx2_prefix` its
/// `[instance] iceoryx2_prefix` (empty: iceoryx2's default domain);
/// `stale_after_s` the age beyond which `health()` says "stale". It may be
/// created before the daemon runs; it connects when the daemon's publisher
/// appears. Use it from the thread that created it (iceoryx2 ports are
/// bound to their thread).
#[pyclass(unsendable, module = "hde_client")]
struct PoseSubscriber {
    inner: hde_client::PoseSubscriber,
}

impl PoseSubscriber {
    fn wait_with(
        &mut self,
        py: Python<'_>,
        timeout_s: f64,
        take: fn(
            &mut hde_client::PoseSubscriber,
            Duration,
        ) -> Result<Option<ActorPose>, hde_client::ClientError>,
    ) -> PyResult<Option<Pose>> {
        let timeout = seconds(timeout_s, "timeout_s")?;
        let deadline = monotonic_ns().saturating_add(timeout.as_nanos() as u64);
        loop {
            let left = Duration::from_nanos(deadline.saturating_sub(monotonic_ns()));
            let slice = left.min(SLICE);
            let inner = OnThisThread(&mut self.inner);
            let got = py.detach(move || {
                let inner = inner;
                OnThisThread(take(inner.0, slice))
            });
            if let Some(raw) = got.0.map_err(client_err)? {
                return Ok(Some(Pose { raw }));
            }
            if left <= slice {
                return Ok(None);
            }
            py.check_signals()?;
        }
    }
}

#[pymethods]
impl PoseSubscriber {
    #[new]
    #[pyo3(signature = (prefix = "hde", iceoryx2_prefix = "", stale_after_s = 0.2))]
    fn new(prefix: &str, iceoryx2_prefix: &str, stale_after_s: f64) -> PyResult<Self> {
        let inner = hde_client::PoseSubscriber::builder()
            .prefix(prefix)
            .iceoryx2_prefix(iceoryx2_prefix)
            .stale_after(seconds(stale_after_s, "stale_after_s")?)
            .create()
            .map_err(client_err)?;
        Ok(PoseSubscriber { inner })
    }

    /// The newest pose received so far (valid or flagged), without
    /// waiting; `None` before the first.
    fn latest(&mut self) -> PyResult<Option<Pose>> {
        Ok(self
            .inner
            .latest()
            .map_err(client_err)?
            .map(|raw| Pose { raw }))
    }

    /// Waits up to `timeout_s` seconds for a new pose and returns the
    /// newest that arrived (older ones queued meanwhile are skipped: a
    /// planner wants the present); `None` when nothing came.
    fn wait(&mut self, py: Python<'_>, timeout_s: f64) -> PyResult<Option<Pose>> {
        self.wait_with(py, timeout_s, hde_client::PoseSubscriber::wait)
    }

    /// Waits up to `timeout_s` seconds for the next pose in order (none
    /// skipped while the queue of 16 holds them): for recorders and tests.
    /// `None` when nothing came.
    fn wait_each(&mut self, py: Python<'_>, timeout_s: f64) -> PyResult<Option<Pose>> {
        self.wait_with(py, timeout_s, hde_client::PoseSubscriber::wait_each)
    }

    /// Freshness of the stream right now (a `Health`). The poses that
    /// arrived meanwhile are kept for `wait_each` (at most 64): looking at
    /// the health between reads loses no pose.
    fn health(&mut self) -> Health {
        self.inner.health().into()
    }

    /// Whether a daemon currently publishes poses on this instance.
    fn pipeline_alive(&self) -> bool {
        self.inner.pipeline_alive()
    }

    /// Pose samples taken from the stream so far.
    #[getter]
    fn received(&self) -> u64 {
        self.inner.received()
    }

    /// Frames between consecutive poses that this subscriber never saw
    /// (overwritten because it read too slowly, or no actor in view).
    #[getter]
    fn gaps(&self) -> u64 {
        self.inner.gaps()
    }
}

/// Read hde's actor poses (ground position, heading, covariance, velocity,
/// status) from a Python planner. See `PoseSubscriber`.
#[pymodule(name = "hde_client")]
mod hde_client_module {
    #[pymodule_export]
    use super::{ClientError, Health, Pose, PoseSubscriber};

    #[pymodule_init]
    fn init(m: &pyo3::Bound<'_, pyo3::types::PyModule>) -> pyo3::PyResult<()> {
        use pyo3::types::PyModuleMethods;
        hde_client::quiet_iceoryx2_log();
        for (name, bit) in super::FLAGS {
            m.add(name, bit)?;
        }
        m.add("LAYOUT_VERSION", hde_shm_types::LAYOUT_VERSION)?;
        m.add("__version__", env!("CARGO_PKG_VERSION"))?;
        Ok(())
    }
}
