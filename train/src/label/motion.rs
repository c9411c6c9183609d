//! The paper's semi-automatic labels: a walking person faces where it walks.
//!
//! For a fixed camera the image motion of the foot point is the projection
//! of the ground motion at the foot point, so its direction on screen *is*
//! θ_image (`docs/architecture.md`, "Angles") to first order, with no
//! calibration: `θ = atan2(−v_y, v_x)`. The velocity is averaged over a
//! centred window of the track's crops one stride long (the box's bottom
//! edge bobs with every step: on 30 fps footage a window of five crops
//! left a third of the labels 20°+ off the teacher's, see
//! `docs/footage.md`), and a crop gets a label only while
//! the actor moves faster than a threshold in box heights per second (a
//! standing person has no heading to read off its motion). A moving camera
//! adds its own image motion; compensating it (by the background's motion)
//! is not done here, so use this on fixed-camera footage.

use std::collections::BTreeMap;

use super::{Candidate, TrackRow};

/// Crops on each side looked at, at most (a window of a second at 120 fps).
const MAX_WINDOW: usize = 64;

/// How motion becomes a label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionRule {
    /// Seconds on each side of a crop whose foot velocities are averaged
    /// (crops without a time: this many times 10 crops).
    pub half_window_s: f64,
    /// Slowest motion that is labelled, box heights per second.
    pub min_speed: f64,
}

impl Default for MotionRule {
    fn default() -> Self {
        // A walker covers about 0.8 of its height a second; 0.25 leaves out
        // standing, shuffling and turning on the spot.
        // A stride (two steps) takes about a second.
        MotionRule {
            half_window_s: 0.5,
            min_speed: 0.25,
        }
    }
}

/// Motion labels of `rows` by `rule`, per crop file (crops standing still,
/// or without a velocity, get none). The confidence is the smoothed speed
/// over four times the threshold, at most 1 (a brisk walk is sure).
pub fn motion_labels(rows: &[TrackRow], rule: &MotionRule) -> BTreeMap<String, Candidate> {
    let mut by_track: BTreeMap<u32, Vec<&TrackRow>> = BTreeMap::new();
    for r in rows {
        by_track.entry(r.sequence).or_default().push(r);
    }
    let mut out = BTreeMap::new();
    for track in by_track.values_mut() {
        track.sort_by_key(|r| r.frame);
        for (i, r) in track.iter().enumerate() {
            let near = |o: &&&TrackRow| match (o.time_s, r.time_s) {
                (Some(a), Some(b)) => (a - b).abs() <= rule.half_window_s + 1e-9,
                _ => (o.frame as f64 - r.frame as f64).abs() <= 10.0 * rule.half_window_s,
            };
            let vs: Vec<(f64, f64)> = track[..]
                .iter()
                .skip(i.saturating_sub(MAX_WINDOW))
                .take(2 * MAX_WINDOW + 1)
                .filter(near)
                .filter_map(|r| r.foot_velocity)
                .collect();
            let height = r.box_height();
            if vs.is_empty() || height.is_nan() || height <= 0.0 {
                continue;
            }
            let n = vs.len() as f64;
            let (vx, vy) = vs
                .iter()
                .fold((0.0, 0.0), |(a, b), v| (a + v.0 / n, b + v.1 / n));
            let speed = vx.hypot(vy) / height;
            if speed.is_finite() && speed >= rule.min_speed {
                // No "-0.0000" in the files: +0 for straight right.
                let theta = (-vy).atan2(vx);
                let theta_image = if theta == 0.0 { 0.0 } else { theta };
                out.insert(
                    r.file.clone(),
                    Candidate {
                        theta_image,
                        confidence: (speed / (4.0 * rule.min_speed.max(1e-9))).min(1.0),
                        note: format!("speed {speed:.3} box heights/s"),
                        rejected: false,
                    },
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::label::tests::scripted;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn walkers_face_where_they_walk_and_standing_gets_no_label() {
        // Right at 80 px/s, standing, then up the image (v negative), then
        // down-left.
        let rows = scripted(
            0,
            &[
                (10, (80.0, 0.0)),
                (10, (0.0, 0.0)),
                (10, (0.0, -80.0)),
                (10, (-60.0, 60.0)),
            ],
        );
        // 10 fps: ±0.2 s is ±2 crops.
        let short = MotionRule {
            half_window_s: 0.2,
            ..MotionRule::default()
        };
        let labels = motion_labels(&rows, &short);
        let at = |f: u32| {
            labels
                .get(&format!("crops/s00000_f{f:05}.png"))
                .map(|l| l.theta_image)
        };
        // The first crop has no velocity of its own; it takes its
        // neighbours'.
        assert!(at(0).is_some_and(|t| t.abs() < 1e-9), "{:?}", at(0));
        assert!(at(4).is_some_and(|t| t.abs() < 1e-9), "{:?}", at(4));
        assert!(at(15).is_none(), "standing: {:?}", at(15));
        assert!(
            at(25).is_some_and(|t| (t - FRAC_PI_2).abs() < 1e-9),
            "{:?}",
            at(25)
        );
        assert!(
            at(35).is_some_and(|t| (t + 3.0 * PI / 4.0).abs() < 1e-9),
            "{:?}",
            at(35)
        );
        // 0.8 box heights/s over 4 × 0.25.
        let c = labels["crops/s00000_f00004.png"].confidence;
        assert!((c - 0.8).abs() < 1e-9, "{c}");
        // At the change from walking to standing the window averages the two;
        // slower than the threshold, no label.
        let rule = MotionRule {
            half_window_s: 0.2,
            min_speed: 0.6,
        };
        let strict = motion_labels(&rows, &rule);
        assert!(strict.contains_key("crops/s00000_f00005.png"));
        assert!(!strict.contains_key("crops/s00000_f00010.png"));
        // The default window is a stride, ±0.5 s: ±5 crops here.
        let wide = motion_labels(&rows, &MotionRule::default());
        let t = wide["crops/s00000_f00024.png"].theta_image;
        assert!((t - FRAC_PI_2).abs() < 1e-9, "{t}");
        let t = wide["crops/s00000_f00026.png"].theta_image;
        assert!(
            t > FRAC_PI_2 + 0.05,
            "the down-left walk enters the window: {t}"
        );
    }

    #[test]
    fn tracks_are_smoothed_apart() {
        let mut rows = scripted(0, &[(6, (50.0, 0.0))]);
        rows.extend(scripted(1, &[(6, (-50.0, 0.0))]));
        let labels = motion_labels(&rows, &MotionRule::default());
        assert!(labels["crops/s00000_f00005.png"].theta_image.abs() < 1e-9);
        assert!((labels["crops/s00001_f00001.png"].theta_image.abs() - PI).abs() < 1e-9);
    }
}
