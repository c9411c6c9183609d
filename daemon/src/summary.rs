//! What a run measured: the summary JSON of `hde run --frames N` and the
//! live line.
//!
//! The supervisor runs for days under systemd, so nothing here grows with
//! the run: counts, sums and maxima are exact, percentiles come from a
//! fixed-size uniform sample of the run ([`Reservoir`]).

use std::collections::BTreeMap;

use hde_shm_types::{ActorPose, GroundTruth, Stage};
use serde::Serialize;

use crate::quantile::quantile_of;

/// Latency percentiles, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct LatencyUs {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

/// Position error statistics, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PositionError {
    /// Median.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
}

/// Heading error statistics, degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HeadingError {
    /// Median.
    pub median: f64,
    /// Mean.
    pub mean: f64,
}

/// The last line of `hde run --frames N`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Frames captured.
    pub frames: u64,
    /// Valid poses published.
    pub poses: u64,
    /// Poses per second over the run.
    pub fps: f64,
    /// Capture → pose published.
    pub latency_us: LatencyUs,
    /// Stage restarts by the supervisor.
    pub restarts: u64,
    /// Frames lost inside the pipeline (not explained by a skip).
    pub dropped: u64,
    /// Position error against ground truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position_error_m: Option<PositionError>,
    /// Heading error against ground truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub heading_error_deg: Option<HeadingError>,
    /// Share of poses with heading error < 22.5°.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub acc_22_5: Option<f64>,
    /// Share of poses with heading error < 45°.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub acc_45: Option<f64>,
    /// Share of captured frames that got a valid pose.
    pub pose_share: f64,
    /// How often the actor's track id changed between consecutive poses.
    pub track_switches: u64,
    /// Frames the source itself lost or skipped before capture (gaps in a
    /// stream's timestamps, undecodable images).
    pub source_skipped: u64,
    /// Pose samples without a valid pose, by reason (`no_camera_pose`,
    /// `ray_misses_ground`, `beyond_range`, `bad_input`, `other`).
    pub invalid_poses: BTreeMap<&'static str, u64>,
    /// Why the run ended early, when the source failed for good.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_error: Option<String>,
    /// Which kind of failure `source_error` is (`source_failed`,
    /// `shm_too_small`); `hde run` exits with its status (3, 4).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_error_kind: Option<crate::launch::Fatal>,
}

/// Accumulates poses and ground truth during a run.
#[derive(Debug, Default)]
pub struct Recorder {
    truth: BTreeMap<u64, GroundTruth>,
    unmatched: Vec<ActorPose>,
    /// Highest frame seq seen in ground truth.
    pub last_truth_seq: Option<u64>,
    /// Number of ground-truth samples (= frames of a synthetic source).
    pub truth_count: u64,
    /// Valid poses.
    pub poses: u64,
    /// All pose samples, valid or flagged.
    pub pose_samples: u64,
    /// Latest pose seq.
    pub last_pose_seq: Option<u64>,
    latencies_ns: Reservoir<u64>,
    latency_max_ns: u64,
    last_track: Option<u64>,
    track_switches: u64,
    position_err: Reservoir<f64>,
    heading_err_deg: Reservoir<f64>,
    /// Scored poses, the sum of their heading errors, and how many were
    /// within 22.5° and 45°.
    scored: u64,
    heading_err_sum: f64,
    within_22_5: u64,
    within_45: u64,
    first_pose_ns: Option<u64>,
    last_pose_ns: u64,
    invalid: BTreeMap<&'static str, u64>,
}

/// Ground truth kept for matching (poses lag frames by a few at most).
const TRUTH_WINDOW: usize = 4096;

/// Samples kept per percentile (4.5 minutes at 60 fps; nearest-rank
/// quantiles of 16384 uniform samples are within about 1 % in rank).
pub const RESERVOIR: usize = 16_384;

/// A uniform random sample of at most `cap` values of a stream (Vitter's
/// algorithm R with a fixed-seed generator, so runs are reproducible).
#[derive(Debug, Clone)]
pub struct Reservoir<T> {
    values: Vec<T>,
    seen: u64,
    cap: usize,
    rng: u64,
}

impl<T> Default for Reservoir<T> {
    fn default() -> Self {
        Reservoir::with_capacity(RESERVOIR)
    }
}

impl<T> Reservoir<T> {
    /// An empty reservoir of `cap` values.
    pub fn with_capacity(cap: usize) -> Self {
        Reservoir {
            values: Vec::new(),
            seen: 0,
            cap: cap.max(1),
            rng: 0x853C_49E6_748F_EA9B,
        }
    }

    /// Offers one value of the stream.
    pub fn push(&mut self, v: T) {
        self.seen += 1;
        if self.values.len() < self.cap {
            self.values.push(v);
            return;
        }
        // splitmix64
        self.rng = self.rng.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        let j = (z ^ (z >> 31)) % self.seen;
        if let Some(slot) = self.values.get_mut(j as usize) {
            *slot = v;
        }
    }

    /// The sample.
    pub fn values(&self) -> &[T] {
        &self.values
    }

    /// Values offered so far.
    pub fn seen(&self) -> u64 {
        self.seen
    }
}

impl Recorder {
    /// Records a ground-truth sample.
    pub fn truth(&mut self, t: GroundTruth) {
        self.truth_count += 1;
        self.last_truth_seq = Some(t.meta.seq);
        self.truth.insert(t.meta.seq, t);
        while self.truth.len() > TRUTH_WINDOW {
            self.truth.pop_first();
        }
        let pending = std::mem::take(&mut self.unmatched);
        for p in pending {
            self.score(&p);
        }
    }

    /// Records a pose sample; returns its capture → publish latency.
    pub fn pose(&mut self, p: &ActorPose) -> Option<u64> {
        self.pose_samples += 1;
        self.last_pose_seq = Some(p.meta.seq);
        if let Some(r) = crate::invalid::Reason::of(p.status) {
            *self.invalid.entry(r.key()).or_default() += 1;
            return None;
        }
        self.poses += 1;
        if self.last_track.is_some_and(|t| t != p.track_id) {
            self.track_switches += 1;
        }
        self.last_track = Some(p.track_id);
        let lat = p.meta.latency_ns(Stage::Raycast)?;
        self.latencies_ns.push(lat);
        self.latency_max_ns = self.latency_max_ns.max(lat);
        let done = p.meta.done_ns[Stage::Raycast.index()];
        self.first_pose_ns.get_or_insert(done);
        self.last_pose_ns = done;
        if self.truth.contains_key(&p.meta.seq) {
            self.score(p);
        } else if self.unmatched.len() < 64 {
            self.unmatched.push(*p);
        }
        Some(lat)
    }

    fn score(&mut self, p: &ActorPose) {
        let Some(t) = self.truth.get(&p.meta.seq) else {
            return;
        };
        self.position_err.push((p.x - t.x).hypot(p.y - t.y));
        let d = hde_scene::wrap_angle(p.theta_world - t.theta_world)
            .abs()
            .to_degrees();
        self.heading_err_deg.push(d);
        self.scored += 1;
        self.heading_err_sum += d;
        self.within_22_5 += u64::from(d < 22.5);
        self.within_45 += u64::from(d < 45.0);
    }

    /// The summary; `frames`, `restarts` and `dropped` come from the
    /// supervisor's counters.
    pub fn summary(&self, frames: u64, restarts: u64, dropped: u64) -> Summary {
        let mut lat = self.latencies_ns.values().to_vec();
        let us = |v: u64| v as f64 / 1000.0;
        let latency_us = LatencyUs {
            p50: us(quantile_of(&mut lat, 0.5)),
            p99: us(quantile_of(&mut lat, 0.99)),
            max: us(self.latency_max_ns),
        };
        let span_s = self
            .first_pose_ns
            .map(|f| (self.last_pose_ns - f) as f64 * 1e-9)
            .unwrap_or(0.0);
        let fps = if self.poses > 1 && span_s > 0.0 {
            (self.poses - 1) as f64 / span_s
        } else {
            0.0
        };
        let has_truth = self.scored > 0;
        let n = self.scored.max(1) as f64;
        Summary {
            frames,
            poses: self.poses,
            fps: round(fps, 2),
            latency_us: LatencyUs {
                p50: round(latency_us.p50, 1),
                p99: round(latency_us.p99, 1),
                max: round(latency_us.max, 1),
            },
            restarts,
            dropped,
            position_error_m: has_truth.then(|| PositionError {
                median: round(quantile_f(self.position_err.values(), 0.5), 4),
                p95: round(quantile_f(self.position_err.values(), 0.95), 4),
            }),
            heading_error_deg: has_truth.then(|| HeadingError {
                median: round(quantile_f(self.heading_err_deg.values(), 0.5), 2),
                mean: round(self.heading_err_sum / n, 2),
            }),
            acc_22_5: has_truth.then(|| round(self.within_22_5 as f64 / n, 4)),
            acc_45: has_truth.then(|| round(self.within_45 as f64 / n, 4)),
            pose_share: round(self.poses as f64 / frames.max(1) as f64, 4),
            track_switches: self.track_switches,
            source_skipped: 0,
            invalid_poses: self.invalid.clone(),
            source_error: None,
            source_error_kind: None,
        }
    }
}

fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

/// Nearest-rank quantile of floats (NaN-free input).
pub fn quantile_f(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let rank = ((q.clamp(0.0, 1.0) * s.len() as f64).ceil() as usize).clamp(1, s.len());
    s[rank - 1]
}

#[cfg(test)]
mod tests {
    use super::*;
    use hde_shm_types::{pose_status, FrameMeta};

    #[test]
    fn reservoir_is_bounded_and_uniform() {
        let mut r = Reservoir::with_capacity(1000);
        for v in 0..100_000u64 {
            r.push(v);
        }
        assert_eq!((r.values().len(), r.seen()), (1000, 100_000));
        // A uniform sample of 0..100000: its median near 50000, and values
        // from late in the stream present.
        let mut v = r.values().to_vec();
        let median = quantile_of(&mut v, 0.5);
        assert!((45_000..55_000).contains(&median), "median {median}");
        assert!(r.values().iter().any(|&x| x > 90_000));
        assert!(r.values().iter().any(|&x| x < 10_000));
    }

    fn pose(seq: u64, x: f64, theta: f64, lat_us: u64) -> ActorPose {
        let mut meta = FrameMeta {
            seq,
            capture_ns: 1_000_000 + seq * 33_000_000,
            ..Default::default()
        };
        meta.done_ns[Stage::Raycast.index()] = meta.capture_ns + lat_us * 1000;
        ActorPose {
            meta,
            x,
            y: 0.0,
            theta_world: theta,
            status: pose_status::VALID,
            ..Default::default()
        }
    }

    fn truth(seq: u64) -> GroundTruth {
        GroundTruth {
            meta: FrameMeta {
                seq,
                ..Default::default()
            },
            x: 0.0,
            y: 0.0,
            theta_world: 3.1,
            ..Default::default()
        }
    }

    #[test]
    fn summary_scores_against_truth_in_any_arrival_order() {
        let mut r = Recorder::default();
        r.truth(truth(0));
        r.pose(&pose(0, 0.1, 3.1, 500));
        // Pose before its truth.
        r.pose(&pose(1, 0.3, -3.1, 700));
        r.truth(truth(1));
        r.truth(truth(2));
        r.pose(&pose(2, 0.2, 3.1 - 1.0, 900));
        let mut invalid = pose(3, 9.0, 0.0, 100);
        invalid.status = pose_status::RAY_MISSES_GROUND;
        r.pose(&invalid);
        let s = r.summary(4, 1, 0);
        assert_eq!((s.frames, s.poses, s.restarts), (4, 3, 1));
        let pe = s.position_error_m.unwrap();
        assert!((pe.median - 0.2).abs() < 1e-9 && (pe.p95 - 0.3).abs() < 1e-9);
        // Errors: 0°, wrap(−6.2 rad) = 2π − 6.2 rad = 4.77°, 57.3°.
        let he = s.heading_error_deg.unwrap();
        assert!((he.median - 4.77).abs() < 0.01, "{he:?}");
        assert!((s.acc_22_5.unwrap() - 2.0 / 3.0).abs() < 1e-3);
        assert_eq!(s.latency_us.p50, 700.0);
        assert_eq!(s.latency_us.max, 900.0);
        assert!((s.fps - 2.0 / 0.0664).abs() < 0.01, "{}", s.fps);
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"acc_22_5\""));
        assert!(
            json.contains("\"invalid_poses\":{\"ray_misses_ground\":1}"),
            "{json}"
        );
    }
}
