//! Labels from a pose teacher: MediaPipe BlazePose (full) run by
//! `tools/pose_teacher.py` on each recorded context crop, its torso turned
//! into θ_image with the recording's camera.
//!
//! The teacher is a training-time tool (an interpreter behind a script,
//! `make teacher` installs both); it never runs in the pipeline. Its
//! answers are kept in `DIR/teacher.jsonl` (one JSON line per crop, the
//! script's own output), so a second `label` run, or one with other
//! rules, asks it only about crops it has not seen.
//!
//! Geometry: the teacher's shoulder-plus-hip line (`across`, the person's
//! left to right, in the frame of a camera looking at the crop's centre) is
//! turned into the world with the camera of the recording session
//! (`sessions.jsonl` holds its config), the facing is the world's up × that
//! line, and θ_image is that heading drawn at the foot point
//! ([`hde_vision::geometry::facing_from_across`]). Rules a crop must pass
//! ([`TeacherRule`]): the person present, the four torso points visible,
//! the mirrored crop's answer agreeing (the teacher's known failure is a
//! front/back flip, which the mirror exposes), a torso line that lies in
//! the ground plane. A rejected crop keeps its candidate, with the reason,
//! in `labels.csv`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use hde_config::Config;
use hde_shm_types::CameraPose;
use hde_vision::geometry::{facing_from_across, CameraModel};
use nalgebra::Vector3;

use super::{io_err, Candidate, LabelError, TrackRow};

/// The teacher's answers, cached in the recording.
pub const ANSWERS: &str = "teacher.jsonl";
/// How far a labelled foot point may be: the heading at the foot needs
/// only the ray's direction, so labels go beyond the pipeline's
/// `raycast.max_range_m` (which guards the planner's positions).
const LABEL_RANGE_M: f64 = 1e4;
/// The crops still to ask about, as the script's manifest.
pub const MANIFEST: &str = "teacher-manifest.jsonl";

/// How to run the teacher (paths relative to the current folder: the
/// repository root, where `make teacher` puts them).
#[derive(Debug, Clone, PartialEq)]
pub struct TeacherCommand {
    /// The venv's interpreter.
    pub python: PathBuf,
    /// `tools/pose_teacher.py`.
    pub script: PathBuf,
    /// `pose_landmark_full.tflite`.
    pub model: PathBuf,
}

impl Default for TeacherCommand {
    fn default() -> Self {
        TeacherCommand {
            python: ".deps/teacher/venv/bin/python".into(),
            script: "tools/pose_teacher.py".into(),
            model: ".deps/teacher/pose_landmark_full.tflite".into(),
        }
    }
}

/// One answer of the teacher about one crop.
#[derive(Debug, Clone, PartialEq)]
pub struct TeacherAnswer {
    /// The person's left-to-right line (shoulders plus hips), crop frame
    /// (x right, y down, z away), metres.
    pub across: [f64; 3],
    /// Pose presence, 0–1.
    pub presence: f64,
    /// The least visible of both shoulders and hips, 0–1.
    pub visibility: f64,
    /// Whether the mirrored crop gave the same heading (`None`: not run).
    pub mirror_agrees: Option<bool>,
    /// The 17 body landmarks ([`crate::landmarks`]), when the answer has
    /// them (answers of the script before it wrote `world` do not).
    pub world: Option<Box<crate::landmarks::Landmarks>>,
}

/// What a crop must show for its teacher label to be used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TeacherRule {
    /// Least pose presence.
    pub min_presence: f64,
    /// Least visibility of each shoulder and hip.
    pub min_visibility: f64,
    /// The mirrored crop's heading must agree.
    pub require_mirror: bool,
    /// Least share of the torso line in the ground plane (a person seen
    /// from straight above, or lying, has no heading to read).
    pub min_horizontal: f64,
}

impl Default for TeacherRule {
    fn default() -> Self {
        TeacherRule {
            min_presence: 0.5,
            min_visibility: 0.5,
            require_mirror: true,
            min_horizontal: 0.5,
        }
    }
}

/// Reads the cached answers (`teacher.jsonl`): per crop file, the answer,
/// or the script's error for that crop. A later line about the same crop
/// replaces an earlier one.
pub fn read_answers(
    path: &Path,
) -> Result<BTreeMap<String, Result<TeacherAnswer, String>>, LabelError> {
    let mut out = BTreeMap::new();
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(io_err(path, e)),
    };
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |message: String| LabelError::Format {
            path: path.to_owned(),
            line: i + 1,
            message,
        };
        let v: serde_json::Value =
            serde_json::from_str(line).map_err(|e| bad(format!("not JSON: {e}")))?;
        let id = v["id"]
            .as_str()
            .ok_or_else(|| bad("no string `id`".into()))?
            .to_owned();
        if let Some(e) = v["error"].as_str() {
            out.insert(id, Err(e.to_owned()));
            continue;
        }
        let num = |x: &serde_json::Value, what: &str| {
            x.as_f64()
                .ok_or_else(|| bad(format!("`{what}` is {x}, not a number")))
        };
        let a = &v["across"];
        let across = [
            num(&a[0], "across")?,
            num(&a[1], "across")?,
            num(&a[2], "across")?,
        ];
        let vis = &v["visibility"];
        let mut visibility = f64::INFINITY;
        for k in ["left_shoulder", "right_shoulder", "left_hip", "right_hip"] {
            visibility = visibility.min(num(&vis[k], k)?);
        }
        let world = match v.get("world") {
            None | Some(serde_json::Value::Null) => None,
            Some(w) => Some(Box::new(crate::landmarks::parse(w).map_err(bad)?)),
        };
        out.insert(
            id,
            Ok(TeacherAnswer {
                across,
                presence: num(&v["presence"], "presence")?,
                visibility,
                mirror_agrees: v["mirror_agrees"].as_bool(),
                world,
            }),
        );
    }
    Ok(out)
}

/// The teacher's answers about every row with a context crop: the cached
/// ones, and the script run once over the rest (its output appended to
/// `teacher.jsonl` as it comes, so an interrupted run keeps what it did).
pub fn ask(
    dir: &Path,
    rows: &[TrackRow],
    cmd: &TeacherCommand,
) -> Result<BTreeMap<String, Result<TeacherAnswer, String>>, LabelError> {
    let answers_path = dir.join(ANSWERS);
    let known = read_answers(&answers_path)?;
    let todo: Vec<&TrackRow> = rows
        .iter()
        .filter(|r| r.context_file.is_some() && !known.contains_key(&r.file))
        .collect();
    if todo.is_empty() {
        return Ok(known);
    }
    for (what, p) in [
        ("interpreter", &cmd.python),
        ("script", &cmd.script),
        ("model", &cmd.model),
    ] {
        if !p.exists() {
            return Err(LabelError::Teacher(format!(
                "the pose teacher's {what} {} is missing: run `make teacher` \
                 (from the repository root)",
                p.display()
            )));
        }
    }
    let manifest = dir.join(MANIFEST);
    let mut m = String::new();
    for r in &todo {
        let line = serde_json::json!({ "id": r.file, "crop": r.context_file });
        m.push_str(&format!("{line}\n"));
    }
    std::fs::write(&manifest, m).map_err(|e| io_err(&manifest, e))?;
    let out = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&answers_path)
        .map_err(|e| io_err(&answers_path, e))?;
    eprintln!(
        "asking the pose teacher about {} crops ({} known)",
        todo.len(),
        known.len()
    );
    let status = Command::new(&cmd.python)
        .arg(&cmd.script)
        .arg("--model")
        .arg(&cmd.model)
        .arg("--keep-going")
        .arg(&manifest)
        .stdout(Stdio::from(out))
        .stderr(Stdio::inherit())
        .status()
        .map_err(|e| LabelError::Teacher(format!("cannot run {}: {e}", cmd.python.display())))?;
    // Exit 2: some crops could not be read (their error lines are kept);
    // anything else but 0 means the teacher itself is broken.
    if !(status.success() || status.code() == Some(2)) {
        return Err(LabelError::Teacher(format!(
            "{} {} failed ({status}); its answers so far are in {}",
            cmd.python.display(),
            cmd.script.display(),
            answers_path.display()
        )));
    }
    let _ = std::fs::remove_file(&manifest);
    read_answers(&answers_path)
}

/// The recording's cameras: per session (`sessions.jsonl`), its first
/// sequence and its config.
#[derive(Debug, Clone)]
pub struct Cameras {
    sessions: Vec<(u32, Config)>,
}

impl Cameras {
    /// Reads `sessions.jsonl`.
    pub fn read(dir: &Path) -> Result<Cameras, LabelError> {
        let path = dir.join("sessions.jsonl");
        let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
        let mut sessions = Vec::new();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let bad = |message: String| LabelError::Format {
                path: path.clone(),
                line: i + 1,
                message,
            };
            let v: serde_json::Value =
                serde_json::from_str(line).map_err(|e| bad(format!("not JSON: {e}")))?;
            let first = v["summary"]["first_sequence"]
                .as_u64()
                .and_then(|n| u32::try_from(n).ok())
                .ok_or_else(|| bad("no `summary.first_sequence`".into()))?;
            let toml = v["config"]
                .as_str()
                .ok_or_else(|| bad("no `config`".into()))?;
            let cfg = Config::parse(toml, &format!("{}:{}", path.display(), i + 1))
                .map_err(|e| bad(format!("its config: {e}")))?;
            sessions.push((first, cfg));
        }
        sessions.sort_by_key(|s| s.0);
        Ok(Cameras { sessions })
    }

    /// The config of the session that recorded `sequence`.
    pub fn config(&self, sequence: u32) -> Option<&Config> {
        self.sessions
            .iter()
            .rev()
            .find(|(first, _)| *first <= sequence)
            .map(|(_, c)| c)
    }

    /// The camera that filmed `sequence` in frames of `size`; `Err` says
    /// why there is none to use (a moving camera's poses are not recorded).
    pub fn model(&self, sequence: u32, size: (u32, u32)) -> Result<CameraModel, String> {
        let cfg = self
            .config(sequence)
            .ok_or_else(|| format!("no session in sessions.jsonl recorded sequence {sequence}"))?;
        if cfg.camera.pose != hde_config::CameraPose::Static {
            return Err(format!(
                "its session's camera.pose is \"{}\": teacher labels need a static \
                 camera (its calibration in [camera])",
                cfg.camera.pose
            ));
        }
        let (intrinsics, rotation, translation) = cfg.camera.static_pose(size.0, size.1);
        CameraModel::from_pose(&CameraPose {
            intrinsics,
            rotation,
            translation,
            ..Default::default()
        })
        .map_err(|e| format!("its session's camera: {e}"))
    }
}

/// Teacher candidates for `rows`: every row with an answer gets one, those
/// failing `rule` marked rejected with the reason.
pub fn teacher_labels(
    rows: &[TrackRow],
    answers: &BTreeMap<String, Result<TeacherAnswer, String>>,
    cameras: &Cameras,
    rule: &TeacherRule,
) -> BTreeMap<String, Candidate> {
    let mut out = BTreeMap::new();
    for r in rows {
        let Some(answer) = answers.get(&r.file) else {
            continue;
        };
        let rejected = |note: String| Candidate {
            theta_image: f64::NAN,
            confidence: 0.0,
            note,
            rejected: true,
        };
        let c = match (answer, cameras.model(r.sequence, r.frame_size)) {
            (Err(e), _) => rejected(format!("teacher failed: {e}")),
            (_, Err(e)) => rejected(e),
            (Ok(a), Ok(cam)) => judge(r, a, &cam, cameras.config(r.sequence), rule),
        };
        out.insert(r.file.clone(), c);
    }
    out
}

fn judge(
    r: &TrackRow,
    a: &TeacherAnswer,
    cam: &CameraModel,
    cfg: Option<&Config>,
    rule: &TeacherRule,
) -> Candidate {
    let [x0, y0, x1, y1] = r.bbox;
    // Pixel-index coordinates (the raycast's convention): the box centre,
    // which is the context square's, and the bottom-centre foot point.
    let centre = (0.5 * (x0 + x1) - 0.5, 0.5 * (y0 + y1) - 0.5);
    let foot = (0.5 * (x0 + x1) - 0.5, y1 - 0.5);
    let ground_z = cfg.map_or(0.0, |c| c.raycast.ground_z);
    let across = Vector3::new(a.across[0], a.across[1], a.across[2]);
    let facing = facing_from_across(cam, centre, foot, across, ground_z, LABEL_RANGE_M);
    let confidence = a.presence * a.visibility;
    let mut why = Vec::new();
    if a.presence < rule.min_presence {
        why.push(format!(
            "presence {:.2} < {}",
            a.presence, rule.min_presence
        ));
    }
    if a.visibility < rule.min_visibility {
        why.push(format!(
            "a torso point's visibility {:.2} < {}",
            a.visibility, rule.min_visibility
        ));
    }
    if rule.require_mirror && a.mirror_agrees != Some(true) {
        why.push("the mirrored crop disagrees".into());
    }
    match facing {
        Ok(g) => {
            if g.horizontal < rule.min_horizontal {
                why.push(format!(
                    "the torso line is {:.2} horizontal < {}",
                    g.horizontal, rule.min_horizontal
                ));
            }
            Candidate {
                theta_image: g.theta_image,
                confidence,
                note: if why.is_empty() {
                    format!("presence {:.2}, visibility {:.2}", a.presence, a.visibility)
                } else {
                    why.join("; ")
                },
                rejected: !why.is_empty(),
            }
        }
        Err(e) => Candidate {
            theta_image: f64::NAN,
            confidence,
            note: format!("the foot ray misses the ground: {e}"),
            rejected: true,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::label::tests::{recording, scripted};

    #[test]
    fn answers_are_read_with_their_errors_and_the_last_line_wins() {
        let dir = recording("teacher-answers");
        let line = |id: &str, x: f64| {
            format!(
                "{{\"id\": \"{id}\", \"across\": [{x}, 0.0, 0.0], \"presence\": 0.9, \
                 \"visibility\": {{\"left_shoulder\": 0.8, \"right_shoulder\": 0.7, \
                 \"left_hip\": 0.95, \"right_hip\": 0.9}}, \"mirror_agrees\": true}}\n"
            )
        };
        let text = line("a.png", 1.0)
            + "{\"id\": \"b.png\", \"line\": 2, \"error\": \"cannot read b.png\"}\n"
            + &line("a.png", -1.0);
        std::fs::write(dir.join(ANSWERS), text).unwrap();
        let got = read_answers(&dir.join(ANSWERS)).unwrap();
        let a = got["a.png"].as_ref().unwrap();
        assert_eq!(a.across, [-1.0, 0.0, 0.0]);
        assert_eq!((a.presence, a.visibility), (0.9, 0.7));
        assert_eq!(a.mirror_agrees, Some(true));
        assert_eq!(got["b.png"], Err("cannot read b.png".into()));
        std::fs::write(dir.join(ANSWERS), "{\"id\": \"c\", \"across\": [1]}\n").unwrap();
        let e = read_answers(&dir.join(ANSWERS)).unwrap_err().to_string();
        assert!(e.contains(":1: `across` is null, not a number"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_missing_teacher_is_named_with_the_command_that_installs_it() {
        let dir = recording("teacher-missing");
        let mut rows = scripted(0, &[(2, (10.0, 0.0))]);
        rows[0].context_file = Some("context/s00000_f00000.png".into());
        let cmd = TeacherCommand {
            python: dir.join("no-such-python"),
            ..TeacherCommand::default()
        };
        let e = ask(&dir, &rows, &cmd).unwrap_err().to_string();
        assert!(
            e.contains("interpreter") && e.contains("make teacher"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
