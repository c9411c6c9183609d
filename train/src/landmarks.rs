//! The pose teacher's body landmarks as an auxiliary training target.
//!
//! `hde-train label --teacher pose` keeps the teacher's answer per crop in
//! the recording's `teacher.jsonl`; since the teacher writes `"world"` it
//! holds 17 body landmarks in metres, in the crop's camera-aligned axes
//! (x right, y down, z away from the camera; `tools/pose_teacher.py`).
//! `hde-train train --aux-landmarks W` has the network regress them from its
//! pooled features through a second linear layer that is used in training
//! only (the exported model is the heading network alone): a few hundred
//! real labels say one angle per crop, the landmarks 51 numbers about where
//! the face, the shoulders, the arms and the feet are.
//!
//! A crop gets its landmarks when it is labelled and the teacher's answer
//! passes the default teacher rule's presence and mirror checks
//! ([`crate::label::teacher::TeacherRule`]): a crop whose label was cleared by eye,
//! or whose teacher answer was refused, teaches no pose either.

use std::collections::hash_map::Entry;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::data::Dataset;
use crate::label::teacher::{TeacherRule, ANSWERS};
use crate::label::LabelError;

/// The teacher's landmarks in `"world"`, as BlazePose indices: nose, left
/// and right eye, ear, shoulder, elbow, wrist, hip, knee, ankle.
pub const POINTS: [usize; 17] = [
    0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28,
];

/// Numbers in one crop's target (17 × xyz).
pub const LEN: usize = POINTS.len() * 3;

/// One crop's target: 17 points × (x, y, z), metres.
pub type Landmarks = [f32; LEN];

/// For each of the 17 points, the point it becomes in the mirror image
/// (left and right swap; the nose stays).
const MIRROR: [usize; 17] = [0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15];

/// The landmarks of the left–right mirrored crop: x negated, each left
/// point the mirrored right one and the other way round.
pub fn mirrored(l: &Landmarks) -> Landmarks {
    let mut out = [0.0; LEN];
    for (i, &j) in MIRROR.iter().enumerate() {
        out[3 * i] = -l[3 * j];
        out[3 * i + 1] = l[3 * j + 1];
        out[3 * i + 2] = l[3 * j + 2];
    }
    out
}

/// `world` of a teacher answer: 17 points of 3 finite numbers.
pub fn parse(world: &serde_json::Value) -> Result<Landmarks, String> {
    let points = world
        .as_array()
        .ok_or_else(|| format!("`world` is {world}, not a list of points"))?;
    if points.len() != POINTS.len() {
        return Err(format!(
            "`world` has {} points, not {} (answers of another teacher script: ask again)",
            points.len(),
            POINTS.len()
        ));
    }
    let mut out = [0.0; LEN];
    for (i, p) in points.iter().enumerate() {
        for k in 0..3 {
            let x = p[k]
                .as_f64()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("`world[{i}][{k}]` is {}, not a number", p[k]))?;
            out[3 * i + k] = x as f32;
        }
    }
    Ok(out)
}

/// The landmarks of every crop of the recording `footage` whose teacher
/// answer (its `teacher.jsonl`) has them and passes the default rule's
/// presence and mirror checks, by the crop's file name relative to it.
fn read_answers(footage: &Path) -> Result<HashMap<String, Landmarks>, LabelError> {
    let rule = TeacherRule::default();
    let answers = crate::label::teacher::read_answers(&footage.join(ANSWERS))?;
    Ok(answers
        .into_iter()
        .filter_map(|(id, a)| {
            let a = a.ok()?;
            let passes = a.presence >= rule.min_presence
                && (!rule.require_mirror || a.mirror_agrees == Some(true));
            Some((id, *a.world.filter(|_| passes)?))
        })
        .collect())
}

/// Attaches the teacher's landmarks to the labelled crops of `data` read
/// from disk ([`Dataset::read`]): each crop's file is looked up in the
/// `teacher.jsonl` of the recording it lies in (the folder above its
/// `crops/`). Returns how many crops got landmarks; crops of a folder
/// without teacher answers get none, which the caller reports.
pub fn attach(data: &mut Dataset) -> Result<usize, LabelError> {
    let mut answers: HashMap<PathBuf, HashMap<String, Landmarks>> = HashMap::new();
    let mut n = 0;
    for c in &mut data.crops {
        let Some(file) = c.file.as_deref().filter(|_| c.theta.is_some()) else {
            continue;
        };
        let (Some(crops), Some(name)) = (file.parent(), file.file_name()) else {
            continue;
        };
        let (Some(footage), Some(crops_name)) = (crops.parent(), crops.file_name()) else {
            continue;
        };
        let here = match answers.entry(footage.to_path_buf()) {
            Entry::Occupied(e) => e.into_mut(),
            Entry::Vacant(e) => e.insert(read_answers(footage)?),
        };
        let id = format!(
            "{}/{}",
            crops_name.to_string_lossy(),
            name.to_string_lossy()
        );
        if let Some(l) = here.get(&id) {
            c.landmarks = Some(Box::new(*l));
            n += 1;
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbered() -> Landmarks {
        std::array::from_fn(|i| i as f32 + 1.0)
    }

    #[test]
    fn mirroring_twice_is_the_identity_and_swaps_left_and_right() {
        let l = numbered();
        assert_eq!(mirrored(&mirrored(&l)), l);
        let m = mirrored(&l);
        // The nose keeps its place, x negated.
        assert_eq!(&m[0..3], &[-1.0, 2.0, 3.0]);
        // The left shoulder (point 5) is the right one (point 6) mirrored.
        assert_eq!(&m[15..18], &[-l[18], l[19], l[20]]);
        assert_eq!(&m[18..21], &[-l[15], l[16], l[17]]);
        // Every point's partner is a point of the other side, never itself
        // but for the nose.
        for (i, &j) in MIRROR.iter().enumerate() {
            assert_eq!(MIRROR[j], i);
            assert_eq!(i == j, i == 0);
        }
    }

    #[test]
    fn the_list_is_the_teacher_scripts_list() {
        let script = include_str!("../../tools/pose_teacher.py");
        let list = POINTS
            .iter()
            .map(|p| p.to_string())
            .collect::<Vec<_>>()
            .join(", ");
        assert!(
            script.contains(&format!("BODY_POINTS = [{list}]")),
            "tools/pose_teacher.py's BODY_POINTS differs from {list}"
        );
    }

    fn line(id: &str, presence: f64, agrees: bool, points: usize) -> String {
        let world: Vec<[f64; 3]> = (0..points).map(|i| [i as f64, 0.5, -0.25]).collect();
        let v = 0.9;
        serde_json::json!({
            "id": id, "across": [0.4, 0.0, 0.1], "presence": presence, "mirror_agrees": agrees,
            "visibility": {"left_shoulder": v, "right_shoulder": v, "left_hip": v, "right_hip": v},
            "world": world
        })
        .to_string()
    }

    #[test]
    fn labelled_crops_get_the_answers_that_pass_the_rule() {
        let root = std::env::temp_dir().join(format!("hde-landmarks-{}", std::process::id()));
        let footage = root.join("rec");
        let split = root.join("split");
        std::fs::create_dir_all(footage.join("crops")).unwrap();
        std::fs::create_dir_all(&split).unwrap();
        let answers = [
            line("crops/a.png", 0.9, true, 17),
            line("crops/b.png", 0.9, false, 17), // the mirror disagrees
            line("crops/c.png", 0.2, true, 17),  // too little presence
            line("crops/d.png", 0.9, true, 17),  // unlabelled below
            r#"{"id": "crops/e.png", "error": "no person"}"#.to_string(),
        ];
        std::fs::write(footage.join("teacher.jsonl"), answers.join("\n")).unwrap();
        let mut data = Dataset::default();
        for (frame, (name, theta)) in [
            ("a", Some(1.0)),
            ("b", Some(1.0)),
            ("c", Some(1.0)),
            ("d", None),
            ("e", Some(1.0)),
        ]
        .into_iter()
        .enumerate()
        {
            data.crops.push(crate::data::Crop {
                pixels: Vec::new(),
                theta,
                class: 1,
                sequence: 0,
                frame: frame as u32,
                source: 0,
                landmarks: None,
                // As a split's index names its recording's crops.
                file: Some(split.join(format!("../rec/crops/{name}.png"))),
            });
        }
        // A crop generated in memory has no recording to look in.
        data.crops.push(crate::data::Crop {
            file: None,
            ..data.crops[0].clone()
        });
        assert_eq!(attach(&mut data).unwrap(), 1);
        let got: Vec<bool> = data.crops.iter().map(|c| c.landmarks.is_some()).collect();
        assert_eq!(got, [true, false, false, false, false, false]);
        let l = data.crops[0].landmarks.as_ref().unwrap();
        assert_eq!(&l[3..6], &[1.0, 0.5, -0.25]);

        // Answers of another script version are refused with the fix.
        std::fs::write(
            footage.join("teacher.jsonl"),
            line("crops/a.png", 0.9, true, 4),
        )
        .unwrap();
        let e = attach(&mut data).unwrap_err().to_string();
        assert!(e.contains("ask again"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
