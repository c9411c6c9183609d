//! Labels for recorded tracks (`hde run --record-tracks`), the paper's
//! semi-automatic labels: a walking person faces where it walks.
//!
//! For a fixed camera the image motion of the foot point is the projection
//! of the ground motion at the foot point, so its direction on screen *is*
//! θ_image (`docs/architecture.md`, "Angles") to first order, with no
//! calibration: `θ = atan2(−v_y, v_x)`. The velocity is smoothed over a
//! centred window of the track's crops, and a crop gets a label only while
//! the actor moves faster than a threshold in box heights per second (a
//! standing person has no heading to read off its motion). A moving camera
//! adds its own image motion; compensating it (by the background's motion)
//! is not done here, so use this on fixed-camera footage.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Labelling a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A file is not what `hde record` writes.
    #[error("{path}:{line}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// How motion becomes a label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionRule {
    /// Crops on each side of a crop whose foot velocities are averaged.
    pub half_window: usize,
    /// Slowest motion that is labelled, box heights per second.
    pub min_speed: f64,
}

impl Default for MotionRule {
    fn default() -> Self {
        // A walker covers about 0.8 of its height a second; 0.25 leaves out
        // standing, shuffling and turning on the spot.
        MotionRule {
            half_window: 2,
            min_speed: 0.25,
        }
    }
}

/// One recorded crop's motion, from `tracks.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackRow {
    /// The crop's file, relative to the recording (`crops/…png`).
    pub file: String,
    /// Dataset sequence (one per track).
    pub sequence: u32,
    /// Index within the sequence.
    pub frame: u32,
    /// Box height, pixels.
    pub box_height: f64,
    /// Foot point's image velocity, px/s (none for a track's first crop).
    pub foot_velocity: Option<(f64, f64)>,
}

/// A motion label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionLabel {
    /// θ_image, radians.
    pub theta_image: f64,
    /// The smoothed speed, box heights per second (the label's confidence:
    /// the faster, the surer).
    pub speed: f64,
}

/// Reads `tracks.csv` of a recording.
pub fn read_tracks(path: &Path) -> Result<Vec<TrackRow>, LabelError> {
    let text = std::fs::read_to_string(path).map_err(|source| LabelError::Io {
        path: path.to_owned(),
        source,
    })?;
    let bad = |line: usize, message: String| LabelError::Format {
        path: path.to_owned(),
        line,
        message,
    };
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| bad(1, format!("no column `{name}`")))
    };
    let (file, sequence, frame) = (col("file")?, col("sequence")?, col("frame")?);
    let (y0, y1) = (col("box_y0")?, col("box_y1")?);
    let (vx, vy) = (col("foot_vx_px_s")?, col("foot_vy_px_s")?);
    let mut rows = Vec::new();
    for (i, l) in lines.enumerate() {
        if l.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split(',').collect();
        let get = |k: usize| f.get(k).copied().unwrap_or_default();
        let num = |k: usize, what: &str| {
            get(k)
                .parse::<f64>()
                .map_err(|_| bad(i + 2, format!("`{what}` is {:?}, not a number", get(k))))
        };
        let index = |k: usize, what: &str| {
            get(k)
                .parse::<u32>()
                .map_err(|_| bad(i + 2, format!("`{what}` is {:?}, not an index", get(k))))
        };
        let velocity = match (get(vx), get(vy)) {
            ("", _) | (_, "") => None,
            _ => Some((num(vx, "foot_vx_px_s")?, num(vy, "foot_vy_px_s")?)),
        };
        rows.push(TrackRow {
            file: get(file).to_owned(),
            sequence: index(sequence, "sequence")?,
            frame: index(frame, "frame")?,
            box_height: num(y1, "box_y1")? - num(y0, "box_y0")?,
            foot_velocity: velocity,
        });
    }
    Ok(rows)
}

/// Motion labels of `rows` by `rule`, per crop file (crops standing still,
/// or without a velocity, get none).
pub fn motion_labels(rows: &[TrackRow], rule: &MotionRule) -> BTreeMap<String, MotionLabel> {
    let mut by_track: BTreeMap<u32, Vec<&TrackRow>> = BTreeMap::new();
    for r in rows {
        by_track.entry(r.sequence).or_default().push(r);
    }
    let mut out = BTreeMap::new();
    for track in by_track.values_mut() {
        track.sort_by_key(|r| r.frame);
        for (i, r) in track.iter().enumerate() {
            let lo = i.saturating_sub(rule.half_window);
            let hi = (i + rule.half_window + 1).min(track.len());
            let vs: Vec<(f64, f64)> = track[lo..hi]
                .iter()
                .filter_map(|r| r.foot_velocity)
                .collect();
            if vs.is_empty() || r.box_height.is_nan() || r.box_height <= 0.0 {
                continue;
            }
            let n = vs.len() as f64;
            let (vx, vy) = vs
                .iter()
                .fold((0.0, 0.0), |(a, b), v| (a + v.0 / n, b + v.1 / n));
            let speed = vx.hypot(vy) / r.box_height;
            if speed.is_finite() && speed >= rule.min_speed {
                // No "-0.0000" in the files: +0 for straight right.
                let theta = (-vy).atan2(vx);
                let theta_image = if theta == 0.0 { 0.0 } else { theta };
                out.insert(r.file.clone(), MotionLabel { theta_image, speed });
            }
        }
    }
    out
}

/// Writes the labels into the recording's `index.csv` (its `theta_image`
/// column, for rows that have none: a label already there, a hand label
/// say, is kept) and every label with its source into `labels.csv`; both
/// atomically (`.part` + rename). Returns how many rows got a label.
pub fn write_labels(
    dir: &Path,
    labels: &BTreeMap<String, MotionLabel>,
) -> Result<usize, LabelError> {
    let index = dir.join("index.csv");
    let text = std::fs::read_to_string(&index).map_err(|source| LabelError::Io {
        path: index.clone(),
        source,
    })?;
    let mut out = String::with_capacity(text.len() + 16 * labels.len());
    let mut set = 0;
    for (i, line) in text.lines().enumerate() {
        let mut f: Vec<String> = line.split(',').map(str::to_owned).collect();
        if i > 0 && f.len() == 5 && f[4].is_empty() {
            if let Some(l) = labels.get(&f[0]) {
                f[4] = format!("{:.4}", l.theta_image);
                set += 1;
            }
        }
        out.push_str(&f.join(","));
        out.push('\n');
    }
    let mut provenance = String::from("file,theta_image,source,speed_heights_per_s\n");
    for (file, l) in labels {
        provenance.push_str(&format!(
            "{file},{:.4},motion,{:.3}\n",
            l.theta_image, l.speed
        ));
    }
    replace(&index, &out)?;
    replace(&dir.join("labels.csv"), &provenance)?;
    Ok(set)
}

fn replace(path: &Path, text: &str) -> Result<(), LabelError> {
    let part = path.with_extension("csv.part");
    let io = |source| LabelError::Io {
        path: path.to_owned(),
        source,
    };
    std::fs::write(&part, text).map_err(io)?;
    std::fs::rename(&part, path).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// A scripted track: `steps` of (frames, image velocity px/s) with a
    /// 100 px box.
    fn scripted(sequence: u32, steps: &[(u32, (f64, f64))]) -> Vec<TrackRow> {
        let mut rows = Vec::new();
        for &(n, v) in steps {
            for _ in 0..n {
                let frame = rows.len() as u32;
                rows.push(TrackRow {
                    file: format!("crops/s{sequence:05}_f{frame:05}.png"),
                    sequence,
                    frame,
                    box_height: 100.0,
                    foot_velocity: (frame > 0).then_some(v),
                });
            }
        }
        rows
    }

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
        let labels = motion_labels(&rows, &MotionRule::default());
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
        // At the change from walking to standing the window averages the two;
        // slower than the threshold, no label.
        let rule = MotionRule {
            half_window: 2,
            min_speed: 0.6,
        };
        let strict = motion_labels(&rows, &rule);
        assert!(strict.contains_key("crops/s00000_f00005.png"));
        assert!(!strict.contains_key("crops/s00000_f00010.png"));
    }

    #[test]
    fn tracks_are_smoothed_apart() {
        let mut rows = scripted(0, &[(6, (50.0, 0.0))]);
        rows.extend(scripted(1, &[(6, (-50.0, 0.0))]));
        let labels = motion_labels(&rows, &MotionRule::default());
        assert!(labels["crops/s00000_f00005.png"].theta_image.abs() < 1e-9);
        assert!((labels["crops/s00001_f00001.png"].theta_image.abs() - PI).abs() < 1e-9);
    }

    #[test]
    fn a_recording_is_labelled_in_place_keeping_hand_labels() {
        let dir = std::env::temp_dir().join(format!("hde-label-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let tracks = "file,sequence,frame,track_id,seq,capture_ns,class,box_x0,box_y0,box_x1,box_y1,foot_vx_px_s,foot_vy_px_s\n\
                      crops/s00000_f00000.png,0,0,7,10,0,person,0,0,40,100,,\n\
                      crops/s00000_f00001.png,0,1,7,11,0,person,2,0,42,100,60.00,0.00\n\
                      crops/s00000_f00002.png,0,2,7,12,0,person,4,0,44,100,60.00,0.00\n";
        std::fs::write(dir.join("tracks.csv"), tracks).unwrap();
        std::fs::write(
            dir.join("index.csv"),
            "file,sequence,frame,class,theta_image\n\
             crops/s00000_f00000.png,0,0,person,\n\
             crops/s00000_f00001.png,0,1,person,1.0000\n\
             crops/s00000_f00002.png,0,2,person,\n",
        )
        .unwrap();
        let labels = motion_labels(
            &read_tracks(&dir.join("tracks.csv")).unwrap(),
            &MotionRule::default(),
        );
        assert_eq!(
            labels.len(),
            3,
            "the first crop borrows its neighbours' motion"
        );
        assert_eq!(write_labels(&dir, &labels).unwrap(), 2);
        let index = std::fs::read_to_string(dir.join("index.csv")).unwrap();
        assert_eq!(
            index,
            "file,sequence,frame,class,theta_image\n\
             crops/s00000_f00000.png,0,0,person,0.0000\n\
             crops/s00000_f00001.png,0,1,person,1.0000\n\
             crops/s00000_f00002.png,0,2,person,0.0000\n"
        );
        let provenance = std::fs::read_to_string(dir.join("labels.csv")).unwrap();
        assert!(
            provenance.contains("crops/s00000_f00002.png,0.0000,motion,0.600"),
            "{provenance}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_tracks_file_without_its_columns_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("hde-label-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("tracks.csv"), "file,sequence\nx,0\n").unwrap();
        let e = read_tracks(&dir.join("tracks.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no column `frame`"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
