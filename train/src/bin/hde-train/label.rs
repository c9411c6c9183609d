//! `hde-train label`: label a recording, and the labelling page.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

/// The pose teachers `label --teacher` knows.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum TeacherKind {
    /// MediaPipe BlazePose (full), 3-D world landmarks.
    Pose,
}

#[derive(Args)]
pub struct LabelArgs {
    /// The recording folder (crops/, context/, index.csv, tracks.csv,
    /// sessions.jsonl).
    dir: PathBuf,
    /// Label from the foot point's motion (fixed cameras only).
    #[arg(long, required_unless_present_any = ["teacher", "manual", "serve"])]
    from_motion: bool,
    /// Label with a pose teacher: `pose` is MediaPipe BlazePose (full)
    /// through tools/pose_teacher.py (`make teacher` installs it); its
    /// answers are cached in DIR/teacher.jsonl.
    #[arg(long, value_enum)]
    teacher: Option<TeacherKind>,
    /// Hand labels, a CSV with columns file,theta_image_deg (default:
    /// DIR/manual.csv when it exists). They override every other label.
    #[arg(long, value_name = "FILE")]
    manual: Option<PathBuf>,
    /// Serve the labelling page on ADDR (default 127.0.0.1:8787; port 0
    /// picks a free one): check and correct the labels, set hand labels.
    /// Every change is written into DIR/manual.csv (who and when) and
    /// DIR/index.csv at once. Given with labelling flags, labels first.
    /// Loopback only unless you give another address: anyone who reaches
    /// it can change labels.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8787")]
    serve: Option<SocketAddr>,
    /// Who sets labels on the page (written beside each; the page can
    /// change it). Default: $USER.
    #[arg(long)]
    who: Option<String>,
    /// Keep at most K automatic labels per track, spread over it, the
    /// surest of each stretch (to train with few labels, as the paper's
    /// six per video); hand labels are all kept.
    #[arg(long, value_name = "K")]
    keep_per_track: Option<usize>,
    /// Slowest motion labelled, box heights per second.
    #[arg(long, default_value_t = 0.25)]
    min_speed: f64,
    /// Seconds on each side of a crop whose foot velocities are averaged
    /// (a stride, two steps, takes about a second: the bob of each step
    /// averages out).
    #[arg(long, default_value_t = 0.5)]
    half_window_s: f64,
    /// Least pose presence of a teacher label.
    #[arg(long, default_value_t = 0.5)]
    min_presence: f64,
    /// Least visibility of each shoulder and hip of a teacher label.
    #[arg(long, default_value_t = 0.5)]
    min_visibility: f64,
    /// Use teacher labels whose mirrored crop disagrees too (by default
    /// they are rejected: the teacher's front/back flips show that way).
    #[arg(long)]
    no_mirror_check: bool,
    /// Teacher and motion further apart than this many degrees: neither
    /// label is used.
    #[arg(long, default_value_t = 45.0)]
    max_disagreement_deg: f64,
    /// Where teacher and motion agree, use the motion's label instead of
    /// the teacher's (fixed cameras looking steeply down on walkers, whose
    /// backs the teacher reads up to ±35° off the way they walk:
    /// docs/footage.md, "The Oculus hall").
    #[arg(long, requires = "from_motion")]
    prefer_motion: bool,
    /// The teacher's Python interpreter.
    #[arg(long, default_value = ".deps/teacher/venv/bin/python")]
    teacher_python: PathBuf,
    /// The teacher's model.
    #[arg(long, default_value = ".deps/teacher/pose_landmark_full.tflite")]
    teacher_model: PathBuf,
}

pub fn run(a: LabelArgs) -> Result<()> {
    if a.from_motion || a.teacher.is_some() || a.manual.is_some() || a.serve.is_none() {
        label(&a)?;
    }
    let Some(addr) = a.serve else {
        return Ok(());
    };
    let ds = hde_train::label::serve::Dataset::open(&a.dir)
        .with_context(|| format!("reading {} for the labelling page", a.dir.display()))?;
    let who = a
        .who
        .clone()
        .or_else(|| std::env::var("USER").ok())
        .unwrap_or_else(|| "hand".into());
    if !addr.ip().is_loopback() {
        eprintln!(
            "warning: serving on {addr}, not loopback: anyone who can reach it can change the labels"
        );
    }
    let dir = a.dir.display().to_string();
    hde_train::label::serve::serve(ds, addr, &who, |bound| {
        eprintln!(
            "labelling page for {dir} on http://{bound}/ (every change is on disk at once; Ctrl-C stops it)"
        );
    })?;
    Ok(())
}

fn label(a: &LabelArgs) -> Result<()> {
    use hde_train::label::{self, teacher, ChoiceRule, MotionRule};
    let rows = label::read_tracks(&a.dir.join("tracks.csv"))?;
    let motion = if a.from_motion {
        let rule = MotionRule {
            half_window_s: a.half_window_s,
            min_speed: a.min_speed,
        };
        label::motion_labels(&rows, &rule)
    } else {
        Default::default()
    };
    let teacher = match a.teacher {
        Some(TeacherKind::Pose) => {
            let cmd = teacher::TeacherCommand {
                python: a.teacher_python.clone(),
                model: a.teacher_model.clone(),
                ..Default::default()
            };
            let answers = teacher::ask(&a.dir, &rows, &cmd)?;
            let cameras = teacher::Cameras::read(&a.dir)?;
            let rule = teacher::TeacherRule {
                min_presence: a.min_presence,
                min_visibility: a.min_visibility,
                require_mirror: !a.no_mirror_check,
                ..Default::default()
            };
            teacher::teacher_labels(&rows, &answers, &cameras, &rule)
        }
        None => Default::default(),
    };
    let mut manual = label::hand_labels_in_index(&a.dir)?;
    let manual_file = a.manual.clone().or_else(|| {
        let p = a.dir.join(label::MANUAL);
        p.exists().then_some(p)
    });
    if let Some(p) = &manual_file {
        manual.extend(label::read_manual(p).with_context(|| format!("--manual {}", p.display()))?);
    }
    let rule = ChoiceRule {
        max_disagreement: a.max_disagreement_deg.to_radians(),
        keep_per_track: a.keep_per_track,
        prefer_motion: a.prefer_motion,
    };
    let decisions = label::choose(&rows, &manual, &teacher, &motion, &rule);
    let counts = label::write_labels(&a.dir, &decisions)?;
    label::write_rule(&a.dir, &rule)?;
    let rejected = teacher.values().filter(|c| c.rejected).count();
    let labelled: usize = counts.values().sum();
    let by: Vec<String> = counts
        .iter()
        .map(|(s, n)| format!("{n} {}", s.name()))
        .collect();
    eprintln!(
        "{labelled} of {} crops labelled ({}); teacher: {} answers, {rejected} rejected; \
         motion: {} crops fast enough; written to {} and {}",
        rows.len(),
        if by.is_empty() {
            "none".into()
        } else {
            by.join(", ")
        },
        teacher.len(),
        motion.len(),
        a.dir.join("index.csv").display(),
        a.dir.join(label::LABELS).display()
    );
    Ok(())
}
