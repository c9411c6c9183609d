//! Labels for recorded tracks (`hde run --record-tracks`): from the
//! actor's motion ([`motion`], the paper's semi-automatic labels), from a
//! pose teacher ([`teacher`]) and by hand (`--manual`), combined per crop
//! into the dataset's `index.csv` with every candidate and its verdict in
//! `labels.csv`.
//!
//! Which label a crop gets ([`choose`]): a hand label if it has one;
//! otherwise the teacher's, when it passed the teacher's rules and, where
//! the actor walks, agrees with the motion within `max_disagreement`
//! (disagreeing, neither is used: one of them is wrong and nothing says
//! which); otherwise the motion's (`prefer_motion` swaps the two where
//! both are usable and agree). `keep_per_track` then keeps at most K
//! automatic labels per track, spread over it, the surest of each stretch
//! (the paper's few labels per video; hand labels are always kept).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

mod choice;
pub mod hand;
pub mod motion;
mod saved;
pub mod serve;
pub mod teacher;

pub use choice::{angle_diff, choose, ChoiceRule, Decision, Source, Verdict};

pub use motion::{motion_labels, MotionRule};
pub use saved::{read_candidates, read_rule, write_rule, RULE};

/// One labeller's candidates by crop file.
pub type Candidates = BTreeMap<String, Candidate>;

/// Hand labels: `file,theta_image_deg`, optionally `verdict` (`rejected`:
/// the crop's automatic label is wrong and it gets none), `who` and `when`
/// (the labelling page writes all five, [`hand`]).
pub const MANUAL: &str = "manual.csv";
/// The note of a hand label typed into `index.csv` itself.
pub const IN_INDEX: &str = "in index.csv";
/// Every candidate label and its verdict.
pub const LABELS: &str = "labels.csv";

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
    /// A file is not what `hde record` (or the labeller) writes.
    #[error("{path}:{line}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The pose teacher could not be run.
    #[error("{0}")]
    Teacher(String),
}

pub(crate) fn io_err(path: &Path, source: std::io::Error) -> LabelError {
    LabelError::Io {
        path: path.to_owned(),
        source,
    }
}

/// One recorded crop, from `tracks.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackRow {
    /// The crop's file, relative to the recording (`crops/…png`).
    pub file: String,
    /// Dataset sequence (one per track).
    pub sequence: u32,
    /// Index within the sequence.
    pub frame: u32,
    /// The detector's box `[x0, y0, x1, y1]`, frame pixels.
    pub bbox: [f64; 4],
    /// The frame's width and height.
    pub frame_size: (u32, u32),
    /// The context crop (`context/…png`), if one was recorded.
    pub context_file: Option<String>,
    /// Foot point's image velocity, px/s (none for a track's first crop).
    pub foot_velocity: Option<(f64, f64)>,
    /// Capture time, seconds (from `capture_ns`, when the file has it).
    pub time_s: Option<f64>,
    /// The tracker's id (when the file has it).
    pub track_id: Option<u64>,
    /// The frame's `seq` on the source's timeline: for a video file, its
    /// frame index (when the file has it).
    pub seq: Option<u64>,
    /// The actor's class (when the file has it).
    pub class: String,
    /// Where the context crop lies in the frame: `[left, top, side]`,
    /// frame pixels (when the file has it).
    pub context_square: Option<[f64; 3]>,
}

impl TrackRow {
    /// Box height, pixels.
    pub fn box_height(&self) -> f64 {
        self.bbox[3] - self.bbox[1]
    }
}

/// A CSV file read whole, its header's columns found by name (trimmed).
pub(crate) struct Csv {
    path: PathBuf,
    text: String,
    header: Vec<String>,
}

impl Csv {
    pub(crate) fn read(path: &Path) -> Result<Csv, LabelError> {
        let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
        let header = text
            .lines()
            .next()
            .unwrap_or_default()
            .split(',')
            .map(|h| h.trim().to_owned())
            .collect();
        Ok(Csv {
            path: path.to_owned(),
            text,
            header,
        })
    }

    /// A format error at 1-based `line`.
    pub(crate) fn bad(&self, line: usize, message: String) -> LabelError {
        LabelError::Format {
            path: self.path.clone(),
            line,
            message,
        }
    }

    /// The column named `name`, or an error naming it and what the file
    /// should hold (`expected`, e.g. "file,theta_image_deg").
    pub(crate) fn col(&self, name: &str, expected: &str) -> Result<usize, LabelError> {
        self.header.iter().position(|h| h == name).ok_or_else(|| {
            let also = if expected.is_empty() {
                String::new()
            } else {
                format!(" (expected {expected})")
            };
            self.bad(1, format!("no column `{name}`{also}"))
        })
    }

    /// How many columns the header has.
    pub(crate) fn columns(&self) -> usize {
        self.header.len()
    }

    /// The name of column `k`.
    pub(crate) fn name(&self, k: usize) -> &str {
        self.header.get(k).map_or("?", String::as_str)
    }

    /// The rows after the header, with their 1-based line numbers.
    pub(crate) fn rows(&self) -> impl Iterator<Item = (usize, &str)> {
        self.text
            .lines()
            .enumerate()
            .skip(1)
            .map(|(i, l)| (i + 1, l))
    }
}

/// Reads `tracks.csv` of a recording.
pub fn read_tracks(path: &Path) -> Result<Vec<TrackRow>, LabelError> {
    let csv = Csv::read(path)?;
    let col = |name: &str| csv.col(name, "");
    let (file, sequence, frame) = (col("file")?, col("sequence")?, col("frame")?);
    let corners = [
        col("box_x0")?,
        col("box_y0")?,
        col("box_x1")?,
        col("box_y1")?,
    ];
    let (vx, vy) = (col("foot_vx_px_s")?, col("foot_vy_px_s")?);
    let (fw, fh) = (col("frame_width")?, col("frame_height")?);
    let context = col("context_file")?;
    let time = csv.col("capture_ns", "").ok();
    let optional = |name: &str| csv.col(name, "").ok();
    let (track_id, class) = (optional("track_id"), optional("class"));
    let seq = optional("seq");
    let square = [
        optional("context_left"),
        optional("context_top"),
        optional("context_side"),
    ];
    let mut rows = Vec::new();
    for (line, l) in csv.rows() {
        if l.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split(',').collect();
        let get = |k: usize| f.get(k).copied().unwrap_or_default();
        let num = |k: usize| {
            get(k).parse::<f64>().map_err(|_| {
                csv.bad(
                    line,
                    format!("`{}` is {:?}, not a number", csv.name(k), get(k)),
                )
            })
        };
        let index = |k: usize| {
            get(k).parse::<u32>().map_err(|_| {
                csv.bad(
                    line,
                    format!("`{}` is {:?}, not an index", csv.name(k), get(k)),
                )
            })
        };
        let velocity = match (get(vx), get(vy)) {
            ("", _) | (_, "") => None,
            _ => Some((num(vx)?, num(vy)?)),
        };
        rows.push(TrackRow {
            file: get(file).to_owned(),
            sequence: index(sequence)?,
            frame: index(frame)?,
            bbox: [
                num(corners[0])?,
                num(corners[1])?,
                num(corners[2])?,
                num(corners[3])?,
            ],
            frame_size: (index(fw)?, index(fh)?),
            context_file: Some(get(context))
                .filter(|c| !c.is_empty())
                .map(str::to_owned),
            foot_velocity: velocity,
            time_s: time
                .and_then(|k| get(k).parse::<u64>().ok())
                .map(|ns| ns as f64 * 1e-9),
            track_id: track_id.and_then(|k| get(k).parse().ok()),
            seq: seq.and_then(|k| get(k).parse().ok()),
            class: class.map(|k| get(k).to_owned()).unwrap_or_default(),
            context_square: match square {
                [Some(l), Some(t), Some(s)] => {
                    let v = [get(l), get(t), get(s)].map(|v| v.parse::<f64>().ok());
                    match v {
                        [Some(l), Some(t), Some(s)] if s > 0.0 => Some([l, t, s]),
                        _ => None,
                    }
                }
                _ => None,
            },
        });
    }
    Ok(rows)
}

/// One labeller's label for one crop.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// θ_image, radians (NaN when the labeller had none to give).
    pub theta_image: f64,
    /// 0–1: how sure the labeller is (teacher: presence × the least torso
    /// visibility; motion: the speed; hand: 1).
    pub confidence: f64,
    /// Why it was rejected, or what it rests on.
    pub note: String,
    /// Failed its labeller's own rules.
    pub rejected: bool,
}

/// A hand label: a direction, or a rejection (the crop's automatic label
/// is wrong; it gets no label).
#[derive(Debug, Clone, PartialEq)]
pub struct Hand {
    /// θ_image, radians; `None`: rejected.
    pub theta_image: Option<f64>,
    /// Who set it, when, from where (`labels.csv`'s note).
    pub note: String,
}

impl Hand {
    /// A direction set by hand.
    pub fn set(theta_image: f64, note: &str) -> Hand {
        Hand {
            theta_image: Some(theta_image),
            note: note.to_owned(),
        }
    }

    /// A crop rejected by hand.
    pub fn reject(note: &str) -> Hand {
        Hand {
            theta_image: None,
            note: note.to_owned(),
        }
    }
}

/// Reads hand labels: a CSV with a header naming `file` and
/// `theta_image_deg` (θ_image in degrees, 0 = facing image right,
/// counter-clockwise on screen) and optionally `verdict`, `who`, `when`. A
/// row whose verdict is `rejected` rejects the crop; any other row whose
/// angle is empty clears nothing and is skipped.
pub fn read_manual(path: &Path) -> Result<BTreeMap<String, Hand>, LabelError> {
    Ok(hand::read(path)?
        .into_iter()
        .filter_map(|(file, row)| Some((file, row.hand()?)))
        .collect())
}

/// Labels already in `index.csv` that the labeller did not write (no
/// `used` row of `labels.csv` gives them, other than one that came from
/// `index.csv` itself): hand labels, kept as such. Those that came from a
/// hand-label file are not: the file is read again.
pub fn hand_labels_in_index(dir: &Path) -> Result<BTreeMap<String, Hand>, LabelError> {
    let mut written = BTreeMap::new();
    let previous = dir.join(LABELS);
    if previous.exists() {
        let csv = Csv::read(&previous)?;
        let col = |name: &str| csv.col(name, "");
        let (file, source, theta, verdict, note) = (
            col("file")?,
            col("source")?,
            col("theta_image")?,
            col("verdict")?,
            col("note")?,
        );
        for (_, l) in csv.rows() {
            let f: Vec<&str> = l.split(',').collect();
            let get = |k: usize| f.get(k).copied().unwrap_or_default();
            // An empty note: a hand label of the time before notes.
            let from_index = get(source) == Source::Manual.name()
                && (get(note).is_empty() || get(note) == IN_INDEX);
            if get(verdict) == "used" && !from_index {
                written.insert(get(file).to_owned(), get(theta).to_owned());
            }
        }
    }
    let index = Csv::read(&dir.join("index.csv"))?;
    let (file, theta) = (index.col("file", "")?, index.col("theta_image", "")?);
    let mut out = BTreeMap::new();
    for (line, l) in index.rows() {
        let f: Vec<&str> = l.split(',').collect();
        let (Some(name), Some(t)) = (f.get(file), f.get(theta)) else {
            continue;
        };
        if t.is_empty() || written.get(*name).is_some_and(|w| w == t) {
            continue;
        }
        let v: f64 = t
            .parse()
            .map_err(|_| index.bad(line, format!("`theta_image` is {t:?}, not a number")))?;
        out.insert((*name).to_owned(), Hand::set(v, IN_INDEX));
    }
    Ok(out)
}

/// Writes the decisions: `index.csv`'s `theta_image` column (every row's
/// chosen label, or empty) and `labels.csv` (every candidate with its
/// verdict), both atomically (`.part` + rename). Returns how many rows are
/// labelled per source.
pub fn write_labels(
    dir: &Path,
    decisions: &[Decision],
) -> Result<BTreeMap<Source, usize>, LabelError> {
    let index = dir.join("index.csv");
    let text = std::fs::read_to_string(&index).map_err(|e| io_err(&index, e))?;
    let by_file: BTreeMap<&str, &Decision> =
        decisions.iter().map(|d| (d.file.as_str(), d)).collect();
    let mut out = String::with_capacity(text.len() + 16 * decisions.len());
    let mut counts = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let mut f: Vec<String> = line.split(',').map(str::to_owned).collect();
        if i > 0 && f.len() == 5 {
            if let Some(d) = by_file.get(f[0].as_str()) {
                f[4] = match d.label {
                    Some((s, t)) => {
                        *counts.entry(s).or_insert(0) += 1;
                        theta_text(t)
                    }
                    None => String::new(),
                };
            }
        }
        out.push_str(&f.join(","));
        out.push('\n');
    }
    let mut provenance =
        String::from("file,sequence,frame,source,theta_image,confidence,verdict,note\n");
    for d in decisions {
        for (s, c, verdict) in &d.candidates {
            let theta = if c.theta_image.is_finite() {
                theta_text(c.theta_image)
            } else {
                String::new()
            };
            provenance.push_str(&format!(
                "{},{},{},{},{theta},{:.3},{verdict},{}\n",
                d.file,
                d.sequence,
                d.frame,
                s.name(),
                c.confidence,
                c.note.replace(',', ";")
            ));
        }
    }
    replace(&index, &out)?;
    replace(&dir.join(LABELS), &provenance)?;
    Ok(counts)
}

/// θ in `index.csv`'s format (4 decimals, no negative zero).
fn theta_text(t: f64) -> String {
    let s = format!("{t:.4}");
    if s == "-0.0000" {
        "0.0000".into()
    } else {
        s
    }
}

fn replace(path: &Path, text: &str) -> Result<(), LabelError> {
    replace_as(path, text, "csv.part")
}

pub(crate) fn replace_as(path: &Path, text: &str, part: &str) -> Result<(), LabelError> {
    let part = path.with_extension(part);
    std::fs::write(&part, text).map_err(|e| io_err(path, e))?;
    std::fs::rename(&part, path).map_err(|e| io_err(path, e))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A scripted track: `steps` of (frames, image velocity px/s) with a
    /// 100 px box.
    pub(crate) fn scripted(sequence: u32, steps: &[(u32, (f64, f64))]) -> Vec<TrackRow> {
        let mut rows = Vec::new();
        for &(n, v) in steps {
            for _ in 0..n {
                let frame = rows.len() as u32;
                rows.push(TrackRow {
                    file: format!("crops/s{sequence:05}_f{frame:05}.png"),
                    sequence,
                    frame,
                    bbox: [0.0, 0.0, 40.0, 100.0],
                    frame_size: (640, 480),
                    context_file: None,
                    foot_velocity: (frame > 0).then_some(v),
                    time_s: Some(0.1 * frame as f64),
                    track_id: Some(u64::from(sequence)),
                    seq: Some(u64::from(frame)),
                    class: "person".into(),
                    context_square: None,
                });
            }
        }
        rows
    }

    /// A fresh folder for one test.
    pub(crate) fn recording(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hde-label-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_recording_is_labelled_in_place_keeping_hand_labels() {
        let dir = recording("in-place");
        let tracks = "file,sequence,frame,track_id,seq,capture_ns,class,box_x0,box_y0,box_x1,box_y1,frame_width,frame_height,context_file,foot_vx_px_s,foot_vy_px_s\n\
                      crops/s00000_f00000.png,0,0,7,10,0,person,0,0,40,100,640,480,,,\n\
                      crops/s00000_f00001.png,0,1,7,11,0,person,2,0,42,100,640,480,context/s00000_f00001.png,60.00,0.00\n\
                      crops/s00000_f00002.png,0,2,7,12,0,person,4,0,44,100,640,480,,60.00,0.00\n";
        std::fs::write(dir.join("tracks.csv"), tracks).unwrap();
        std::fs::write(
            dir.join("index.csv"),
            "file,sequence,frame,class,theta_image\n\
             crops/s00000_f00000.png,0,0,person,\n\
             crops/s00000_f00001.png,0,1,person,1.0000\n\
             crops/s00000_f00002.png,0,2,person,\n",
        )
        .unwrap();
        let rows = read_tracks(&dir.join("tracks.csv")).unwrap();
        assert_eq!(
            rows[1].context_file.as_deref(),
            Some("context/s00000_f00001.png")
        );
        assert_eq!(rows[2].bbox, [4.0, 0.0, 44.0, 100.0]);
        let motion = motion_labels(&rows, &MotionRule::default());
        assert_eq!(
            motion.len(),
            3,
            "the first crop borrows its neighbours' motion"
        );
        let run = |dir: &Path| {
            let hand = hand_labels_in_index(dir).unwrap();
            let d = choose(
                &rows,
                &hand,
                &BTreeMap::new(),
                &motion,
                &ChoiceRule::default(),
            );
            write_labels(dir, &d).unwrap()
        };
        let counts = run(&dir);
        assert_eq!(counts[&Source::Motion], 2);
        assert_eq!(counts[&Source::Manual], 1);
        let index = std::fs::read_to_string(dir.join("index.csv")).unwrap();
        let want = "file,sequence,frame,class,theta_image\n\
             crops/s00000_f00000.png,0,0,person,0.0000\n\
             crops/s00000_f00001.png,0,1,person,1.0000\n\
             crops/s00000_f00002.png,0,2,person,0.0000\n";
        assert_eq!(index, want);
        let provenance = std::fs::read_to_string(dir.join(LABELS)).unwrap();
        assert!(
            provenance.contains("crops/s00000_f00002.png,0,2,motion,0.0000,0.600,used,speed 0.600"),
            "{provenance}"
        );
        assert!(provenance.contains("crops/s00000_f00001.png,0,1,manual,1.0000,1.000,used"));
        // Again: the labeller's own labels are not taken for hand labels.
        run(&dir);
        assert_eq!(
            std::fs::read_to_string(dir.join("index.csv")).unwrap(),
            want
        );
        assert_eq!(hand_labels_in_index(&dir).unwrap().len(), 1);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn hand_labels_are_degrees_and_a_bad_angle_is_named() {
        let dir = recording("manual");
        let p = dir.join(MANUAL);
        std::fs::write(
            &p,
            "file,theta_image_deg,who\na.png,90,me\nb.png,,me\nc.png,270,me\n",
        )
        .unwrap();
        let m = read_manual(&p).unwrap();
        let theta = |f: &str| m[f].theta_image.unwrap();
        assert!((theta("a.png") - PI / 2.0).abs() < 1e-12);
        assert!(
            (theta("c.png") + PI / 2.0).abs() < 1e-12,
            "wrapped into (-180, 180]"
        );
        assert!(!m.contains_key("b.png"));
        std::fs::write(
            &p,
            "file,theta_image_deg,verdict,who,when\na.png,,rejected,ana,2026-12-17T14:00:00Z\n",
        )
        .unwrap();
        let m = read_manual(&p).unwrap();
        assert_eq!(m["a.png"].theta_image, None);
        assert_eq!(m["a.png"].note, "rejected by ana at 2026-12-17T14:00:00Z");
        std::fs::write(&p, "file,theta_image_deg\na.png,north\n").unwrap();
        let e = read_manual(&p).unwrap_err().to_string();
        assert!(e.contains(":2: `theta_image_deg` is \"north\""), "{e}");
        std::fs::write(&p, "file,theta\n").unwrap();
        assert!(read_manual(&p)
            .unwrap_err()
            .to_string()
            .contains("no column `theta_image_deg`"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_tracks_file_without_its_columns_is_refused_by_name() {
        let dir = recording("bad");
        std::fs::write(dir.join("tracks.csv"), "file,sequence\nx,0\n").unwrap();
        let e = read_tracks(&dir.join("tracks.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no column `frame`"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
