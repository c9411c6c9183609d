//! No silent zero: why poses stay invalid, named with the fix. The
//! supervisor feeds every pose and tick into a [`Watch`], which says once
//! (a WARN) when one reason has lasted [`WARN_AFTER`]; `hde status` and
//! `hde top` name the newest pose's reason; the summary counts invalid
//! poses by [`Reason::key`].

use std::time::{Duration, Instant};

use hde_shm_types::pose_status;

/// How long one reason must last before the supervisor warns.
pub const WARN_AFTER: Duration = Duration::from_secs(1);

/// Why a frame gave no valid pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Reason {
    /// The camera poses stopped (a flight controller's link went quiet).
    CameraPoseStale,
    /// No camera pose within tolerance of the frame.
    NoCameraPose,
    /// The box or camera pose was malformed.
    BadInput,
    /// The foot ray misses the ground plane.
    RayMissesGround,
    /// The ground hit is beyond `raycast.max_range_m`.
    BeyondRange,
    /// Another flag (e.g. low confidence) without `VALID`.
    Other,
    /// Frames arrive but no actor is detected (no pose is published at all).
    NoDetection,
}

impl Reason {
    /// The reason of an invalid pose's status bits; `None` for a valid one.
    pub fn of(status: u32) -> Option<Reason> {
        if status & pose_status::VALID != 0 {
            return None;
        }
        Some(if status & pose_status::CAMERA_POSE_STALE != 0 {
            Reason::CameraPoseStale
        } else if status & pose_status::NO_CAMERA_POSE != 0 {
            Reason::NoCameraPose
        } else if status & pose_status::BAD_INPUT != 0 {
            Reason::BadInput
        } else if status & pose_status::RAY_MISSES_GROUND != 0 {
            Reason::RayMissesGround
        } else if status & pose_status::BEYOND_RANGE != 0 {
            Reason::BeyondRange
        } else {
            Reason::Other
        })
    }

    /// The summary's key.
    pub fn key(self) -> &'static str {
        match self {
            Reason::CameraPoseStale => "camera_pose_stale",
            Reason::NoCameraPose => "no_camera_pose",
            Reason::BadInput => "bad_input",
            Reason::RayMissesGround => "ray_misses_ground",
            Reason::BeyondRange => "beyond_range",
            Reason::Other => "other",
            Reason::NoDetection => "no_detection",
        }
    }

    /// The cause and the fix, in one sentence for the log and `hde status`.
    pub fn advice(self) -> &'static str {
        match self {
            Reason::CameraPoseStale => {
                "the camera poses stopped: the newest is older than raycast.pose_tolerance_ms (the \
                 flight controller's MAVLink link went quiet or its bridge is down); check the link, \
                 [mavlink] url and the autopilot's ATTITUDE_QUATERNION / LOCAL_POSITION_NED rates"
            }
            Reason::NoCameraPose => {
                "no camera pose: nothing publishes <prefix>/camera_pose (camera.pose = \"external\" \
                 expects a flight controller bridge); for a fixed camera set [camera] pose = \"static\" \
                 with its position, yaw_deg and pitch_deg, on a drone set [camera] pose = \"mavlink\" \
                 and [mavlink] url (the flight controller's MAVLink bridge)"
            }
            Reason::BadInput => {
                "the boxes or camera poses are malformed (see the errors logged by raycast): fix the \
                 external tracker or flight controller bridge that publishes them"
            }
            Reason::RayMissesGround => {
                "every foot ray misses the ground: the camera looks above the horizon; check [camera] \
                 pitch_deg (degrees below the horizontal) and position, or raycast.ground_z"
            }
            Reason::BeyondRange => {
                "the ground points are beyond raycast.max_range_m: check [camera] position (z is the \
                 height above the ground) and pitch_deg, or raise raycast.max_range_m"
            }
            Reason::Other => "the poses are flagged invalid (see their status bits)",
            Reason::NoDetection => {
                "no actor detected: frames arrive but the detector finds no person or car (check \
                 detect.classes and detect.min_score, and that the actor is in view)"
            }
        }
    }
}

/// What the supervisor logs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Note {
    /// A reason lasted [`WARN_AFTER`]: the cause and the fix (a WARN).
    Invalid(Reason, String),
    /// Valid poses again after a warning (an INFO).
    ValidAgain(Reason),
}

impl std::fmt::Display for Note {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Note::Invalid(_, text) => f.write_str(text),
            Note::ValidAgain(r) => write!(f, "poses are valid again (were: {})", r.key()),
        }
    }
}

/// Remembers since when poses have been invalid for one reason.
#[derive(Debug, Default)]
pub struct Watch {
    since: Option<(Reason, Instant)>,
    warned: Option<Reason>,
    /// Frames captured and pose samples at the last tick that had a pose.
    last_counts: (u64, u64),
    frames_since_pose: Option<Instant>,
}

impl Watch {
    /// A pose arrived; returns a warning to log when its reason has now
    /// lasted [`WARN_AFTER`] (once per episode) or, after a warning, a note
    /// that poses are valid again.
    pub fn pose(&mut self, status: u32, now: Instant) -> Option<Note> {
        self.frames_since_pose = None;
        self.observe(Reason::of(status), now, now)
    }

    /// A tick: `frames` captured and `samples` poses so far. Frames that
    /// come for [`WARN_AFTER`] without a single pose sample mean no actor is
    /// detected.
    pub fn tick(&mut self, frames: u64, samples: u64, now: Instant) -> Option<Note> {
        let (f0, s0) = self.last_counts;
        if samples != s0 || frames == f0 {
            self.last_counts = (frames, samples);
            self.frames_since_pose = None;
            return None;
        }
        let since = *self.frames_since_pose.get_or_insert(now);
        (now.duration_since(since) >= WARN_AFTER)
            .then(|| self.observe(Some(Reason::NoDetection), since, now))
            .flatten()
    }

    /// `reason` holds now; if it is new, it began at `began`.
    fn observe(&mut self, reason: Option<Reason>, began: Instant, now: Instant) -> Option<Note> {
        let Some(r) = reason else {
            self.since = None;
            return self.warned.take().map(Note::ValidAgain);
        };
        let since = match self.since {
            Some((prev, t)) if prev == r => t,
            _ => {
                self.since = Some((r, began));
                began
            }
        };
        (now.duration_since(since) >= WARN_AFTER && self.warned != Some(r)).then(|| {
            self.warned = Some(r);
            let text = format!(
                "poses invalid for {:.1} s: {}",
                now.duration_since(since).as_secs_f64(),
                r.advice()
            );
            Note::Invalid(r, text)
        })
    }
}

/// Logs what the watch has to say: a WARN with the cause and the fix, or
/// an INFO when poses are valid again.
pub fn say(note: Option<Note>) {
    match note {
        Some(n @ Note::Invalid(r, _)) => {
            tracing::warn!(reason = r.key(), error_kind = "invalid_poses", "{n}")
        }
        Some(n) => tracing::info!("{n}"),
        None => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_warning_per_lasting_reason_and_a_note_when_it_ends() {
        let t0 = Instant::now();
        let ms = |n| t0 + Duration::from_millis(n);
        let mut w = Watch::default();
        let none = pose_status::NO_CAMERA_POSE;
        assert_eq!(w.pose(none, ms(0)), None);
        assert_eq!(w.pose(none, ms(500)), None);
        let warn = w.pose(none, ms(1000)).unwrap().to_string();
        assert!(
            warn.contains("pose = \"static\"") && warn.contains("MAVLink"),
            "{warn}"
        );
        assert_eq!(w.pose(none, ms(1500)), None, "once");
        let stale = none | pose_status::CAMERA_POSE_STALE;
        assert_eq!(Reason::of(stale), Some(Reason::CameraPoseStale));
        assert!(Reason::CameraPoseStale.advice().contains("[mavlink] url"));
        // Another reason starts its own clock.
        let up = pose_status::RAY_MISSES_GROUND;
        assert_eq!(w.pose(up, ms(1600)), None);
        assert!(w
            .pose(up, ms(2700))
            .unwrap()
            .to_string()
            .contains("pitch_deg"));
        let again = w.pose(pose_status::VALID, ms(2800)).unwrap();
        assert_eq!(again, Note::ValidAgain(Reason::RayMissesGround));
        assert!(again.to_string().contains("valid again"));
        assert_eq!(w.pose(pose_status::VALID, ms(2900)), None);
    }

    #[test]
    fn frames_without_any_pose_mean_no_detection() {
        let t0 = Instant::now();
        let ms = |n| t0 + Duration::from_millis(n);
        let mut w = Watch::default();
        assert_eq!(w.tick(10, 0, ms(0)), None);
        assert_eq!(w.tick(20, 0, ms(500)), None);
        let note = w.tick(40, 0, ms(1600)).unwrap();
        assert!(note.to_string().contains("no actor detected"), "{note}");
        assert_eq!(w.tick(50, 0, ms(1700)), None, "once");
        // Poses again.
        assert_eq!(w.tick(60, 5, ms(1800)), None);
        assert_eq!(
            Reason::of(pose_status::VALID | pose_status::POSE_NEAREST),
            None
        );
        assert_eq!(
            Reason::of(pose_status::BEYOND_RANGE).map(Reason::key),
            Some("beyond_range")
        );
    }
}
