//! Splitting a labelled recording into training and validation sets by
//! track (`hde-train split`): whole sequences go to one side, so no actor's
//! neighbouring frames sit on both. The outputs are index files only; their
//! rows name the recording's crops by a relative path (`../rec/crops/…`),
//! nothing is copied. Labels found wrong by eye are cleared on both sides:
//! the crop stays as unlabelled data.
//!
//! A list of wrong labels names its crops one of two ways. By file
//! (`file,reason`): exact, but only for the recording it was made on, since
//! another recording of the same video (another machine, other load)
//! detects, tracks and drops differently and numbers its sequences
//! differently. By what the crop shows (`seq,box_x0,box_y0,box_x1,box_y1,
//! reason`: the frame's index on the video's timeline and the detector's
//! box): a crop of any recording of that video matches an entry of its own
//! frame whose box overlaps its own by [`MATCH_IOU`], so the check made by
//! eye once carries over. [`content_keys`] turns a by-file list into one.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Component, Path, PathBuf};

use hde_vision::detection::iou;

use crate::label::{io_err, read_tracks, Csv, LabelError, TrackRow};

/// Which sequences go to validation: those with `sequence % every ==
/// offset`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SplitRule {
    /// One sequence in this many.
    pub every: u32,
    /// Which one.
    pub offset: u32,
}

/// What a split wrote.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SplitCounts {
    /// Crops and labels of the training side.
    pub train: (usize, usize),
    /// Crops and labels of the validation side.
    pub val: (usize, usize),
    /// Labels cleared as wrong.
    pub rejected: usize,
    /// Entries of the lists by content that match no crop of this
    /// recording (a recording that found other boxes, or another video).
    pub unmatched: usize,
}

/// The least intersection over union at which a box of a list by content
/// names a recorded crop of the same frame. Two recordings of one video
/// give the same box for the same person to well above it (the detector is
/// the same); two people of one frame rarely overlap that much.
pub const MATCH_IOU: f64 = 0.5;

/// The columns of a list by content, before its reason.
pub const CONTENT_COLUMNS: &str = "seq,box_x0,box_y0,box_x1,box_y1";

/// One entry of a list by content.
#[derive(Debug, Clone, PartialEq)]
pub struct ContentKey {
    /// The frame's index on the video's timeline (`tracks.csv`'s `seq`).
    pub seq: u64,
    /// The detector's box `[x0, y0, x1, y1]`, frame pixels.
    pub bbox: [f64; 4],
    /// Why the label is wrong (for people).
    pub reason: String,
}

/// Labels found wrong by eye, from one or more lists.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rejections {
    /// By crop file: the reason.
    pub by_file: BTreeMap<String, String>,
    /// By what the crop shows.
    pub by_content: Vec<ContentKey>,
}

impl Rejections {
    /// Adds another list's entries.
    pub fn extend(&mut self, other: Rejections) {
        self.by_file.extend(other.by_file);
        self.by_content.extend(other.by_content);
    }
}

/// Reads a list of rejected labels: by content when its header has the
/// columns of [`CONTENT_COLUMNS`], else by the `file` column. Every other
/// column (the reason, a `file` beside the content) is for people; the
/// last may hold commas.
pub fn read_rejected(path: &Path) -> Result<Rejections, LabelError> {
    let csv = Csv::read(path)?;
    let columns = csv.columns();
    let content: Option<Vec<usize>> = CONTENT_COLUMNS
        .split(',')
        .map(|c| csv.col(c, "").ok())
        .collect();
    let key_columns = match &content {
        Some(c) => c.clone(),
        None => vec![csv.col("file", &format!("file,reason or {CONTENT_COLUMNS},reason"))?],
    };
    let mut out = Rejections::default();
    for (line, l) in csv.rows() {
        if l.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = l.splitn(columns.max(1), ',').map(str::trim).collect();
        let get = |k: usize| f.get(k).copied().unwrap_or_default();
        let reason: Vec<&str> = (0..f.len())
            .filter(|k| !key_columns.contains(k) && csv.name(*k) != "file")
            .map(get)
            .collect();
        let reason = reason.join(",");
        match &content {
            None => {
                let name = get(key_columns[0]);
                if !name.is_empty() {
                    out.by_file.insert(name.to_owned(), reason);
                }
            }
            Some(c) => {
                let num = |k: usize| {
                    get(c[k]).parse::<f64>().map_err(|_| {
                        csv.bad(
                            line,
                            format!("`{}` is {:?}, not a number", csv.name(c[k]), get(c[k])),
                        )
                    })
                };
                let seq = get(c[0]).parse::<u64>().map_err(|_| {
                    csv.bad(line, format!("`seq` is {:?}, not a frame index", get(c[0])))
                })?;
                out.by_content.push(ContentKey {
                    seq,
                    bbox: [num(1)?, num(2)?, num(3)?, num(4)?],
                    reason,
                });
            }
        }
    }
    Ok(out)
}

/// For each crop of `rows` that an entry of `keys` names, the entry's
/// index, and how many entries named no crop. A crop matches the entry of
/// its frame whose box overlaps its own most, if that is ≥ [`MATCH_IOU`]
/// (`hde_vision::detection::iou`, the detector's own).
fn content_hits<'a>(
    rows: &'a [TrackRow],
    keys: &[ContentKey],
) -> (BTreeMap<&'a str, usize>, usize) {
    let mut by_seq: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
    for (k, key) in keys.iter().enumerate() {
        by_seq.entry(key.seq).or_default().push(k);
    }
    let boxed = |b: &[f64; 4]| b.map(|v| v as f32);
    let mut hits = BTreeMap::new();
    let mut used = vec![false; keys.len()];
    for r in rows {
        let Some(candidates) = r.seq.and_then(|s| by_seq.get(&s)) else {
            continue;
        };
        let best = candidates
            .iter()
            .map(|&k| (k, iou(&boxed(&r.bbox), &boxed(&keys[k].bbox))))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((k, _)) = best.filter(|(_, o)| f64::from(*o) >= MATCH_IOU) {
            used[k] = true;
            hits.insert(r.file.as_str(), k);
        }
    }
    (hits, used.iter().filter(|u| !**u).count())
}

/// The crop files that `rejections` name among `rows` (by file, then by
/// content), each with its reason, and how many entries by content named
/// no crop.
fn rejected_files(rows: &[TrackRow], rejections: &Rejections) -> (BTreeMap<String, String>, usize) {
    let (hits, unmatched) = content_hits(rows, &rejections.by_content);
    let mut out = rejections.by_file.clone();
    for (file, k) in hits {
        out.entry(file.to_owned())
            .or_insert_with(|| rejections.by_content[k].reason.clone());
    }
    (out, unmatched)
}

/// The recording's `tracks.csv`, for a list by content: refused when its
/// rows have no frame index to match on.
fn keyed_tracks(dir: &Path) -> Result<Vec<TrackRow>, LabelError> {
    let path = dir.join("tracks.csv");
    let rows = read_tracks(&path)?;
    if !rows.is_empty() && rows.iter().all(|r| r.seq.is_none()) {
        return Err(LabelError::Format {
            path,
            line: 1,
            message: "no `seq` column: a list by content needs the frames' indices \
                      (record again with this version of hde)"
                .into(),
        });
    }
    Ok(rows)
}

/// `rows`' crops that `hit` names, as a list by content
/// (`seq,box_x0,box_y0,box_x1,box_y1,file,reason`, the file for people).
fn keyed_csv(rows: &[TrackRow], hit: &BTreeMap<String, String>) -> String {
    let mut out = format!("{CONTENT_COLUMNS},file,reason\n");
    for r in rows {
        let (Some(reason), Some(seq)) = (hit.get(&r.file), r.seq) else {
            continue;
        };
        let [x0, y0, x1, y1] = r.bbox;
        out.push_str(&format!(
            "{seq},{x0:.1},{y0:.1},{x1:.1},{y1:.1},{},{reason}\n",
            r.file
        ));
    }
    out
}

/// The labelled crops of the recording in `dir` that `rejections` name, as a
/// list by content, so that the check carries over to other recordings of
/// the same video.
pub fn content_keys(dir: &Path, rejections: &Rejections) -> Result<String, LabelError> {
    let rows = keyed_tracks(dir)?;
    let (hit, _) = rejected_files(&rows, rejections);
    Ok(keyed_csv(&rows, &hit))
}

/// Which tracks a split holds out for validation.
#[derive(Debug, Clone, PartialEq)]
pub enum Holdout {
    /// Those with `sequence % every == offset`: this recording's numbering.
    Every(SplitRule),
    /// Those of which at least half the crops match a list by content (the
    /// validation crops of an earlier recording of the same video,
    /// [`validation_keys`]), so that another recording holds out the same
    /// people.
    Listed(Vec<ContentKey>),
}

impl From<SplitRule> for Holdout {
    fn from(rule: SplitRule) -> Holdout {
        Holdout::Every(rule)
    }
}

/// A [`Holdout`] resolved on one recording.
enum HeldOut {
    /// By the rule, on any sequence number.
    Every(SplitRule),
    /// These sequences.
    Sequences(BTreeSet<u32>),
}

impl HeldOut {
    /// Resolves `holdout` on the recording of `rows` (its `tracks.csv`;
    /// read only for a list): a list holds out the sequences with at least
    /// half their crops on it.
    fn new(holdout: &Holdout, rows: &[TrackRow]) -> HeldOut {
        let keys = match holdout {
            Holdout::Every(rule) => return HeldOut::Every(*rule),
            Holdout::Listed(keys) => keys,
        };
        let (hits, _) = content_hits(rows, keys);
        let mut per: BTreeMap<u32, (usize, usize)> = BTreeMap::new();
        for r in rows {
            let e = per.entry(r.sequence).or_default();
            e.0 += 1;
            e.1 += usize::from(hits.contains_key(r.file.as_str()));
        }
        HeldOut::Sequences(
            per.into_iter()
                .filter(|(_, (n, m))| *m > 0 && 2 * m >= *n)
                .map(|(s, _)| s)
                .collect(),
        )
    }

    /// Whether `sequence` is held out.
    fn contains(&self, sequence: u32) -> bool {
        match self {
            HeldOut::Every(rule) => sequence % rule.every.max(1) == rule.offset,
            HeldOut::Sequences(set) => set.contains(&sequence),
        }
    }
}

/// Every crop of the tracks that `holdout` sends to validation in the
/// recording in `dir`, as a list by content: `--val-list` of a later
/// split, on this recording or another of the same video.
pub fn validation_keys(dir: &Path, holdout: &Holdout) -> Result<String, LabelError> {
    let rows = keyed_tracks(dir)?;
    let held = HeldOut::new(holdout, &rows);
    let hit = rows
        .iter()
        .filter(|r| held.contains(r.sequence))
        .map(|r| (r.file.clone(), "validation".to_owned()))
        .collect();
    Ok(keyed_csv(&rows, &hit))
}

/// Splits `dir`'s `index.csv` into `train/index.csv` and `val/index.csv`,
/// holding out the tracks that `holdout` names, clearing the labels of the
/// crops that `rejections` name.
pub fn split(
    dir: &Path,
    holdout: impl Into<Holdout>,
    train: &Path,
    val: &Path,
    rejections: &Rejections,
) -> Result<SplitCounts, LabelError> {
    let holdout = holdout.into();
    // tracks.csv is read once, and only when a list by content needs it.
    let by_content = !rejections.by_content.is_empty() || matches!(holdout, Holdout::Listed(_));
    let rows = if by_content {
        keyed_tracks(dir)?
    } else {
        Vec::new()
    };
    let (rejected, unmatched) = rejected_files(&rows, rejections);
    let held = HeldOut::new(&holdout, &rows);
    let index = dir.join("index.csv");
    let text = std::fs::read_to_string(&index).map_err(|e| io_err(&index, e))?;
    let mut outs = [String::new(), String::new()];
    let mut counts = SplitCounts {
        unmatched,
        ..SplitCounts::default()
    };
    let mut prefixes = Vec::new();
    for out in [train, val] {
        std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
        prefixes.push(relative(out, dir)?);
    }
    for (i, line) in text.lines().enumerate() {
        if i == 0 {
            for o in &mut outs {
                o.push_str(line);
                o.push('\n');
            }
            continue;
        }
        if line.trim().is_empty() {
            continue;
        }
        let mut f: Vec<String> = line.split(',').map(str::to_owned).collect();
        let sequence: u32 = match f.get(1).map(|s| s.parse()) {
            Some(Ok(s)) if f.len() == 5 => s,
            _ => {
                return Err(LabelError::Format {
                    path: index.clone(),
                    line: i + 1,
                    message: "expected file,sequence,frame,class,theta_image".into(),
                })
            }
        };
        if rejected.contains_key(&f[0]) && !f[4].is_empty() {
            f[4].clear();
            counts.rejected += 1;
        }
        let side = usize::from(held.contains(sequence));
        let c = if side == 1 {
            &mut counts.val
        } else {
            &mut counts.train
        };
        c.0 += 1;
        c.1 += usize::from(!f[4].is_empty());
        f[0] = format!("{}/{}", prefixes[side], f[0]);
        outs[side].push_str(&f.join(","));
        outs[side].push('\n');
    }
    for (out, text) in [train, val].iter().zip(&outs) {
        let p = out.join("index.csv");
        std::fs::write(&p, text).map_err(|e| io_err(&p, e))?;
    }
    Ok(counts)
}

/// The path from folder `from` to folder `to`, with `/` separators.
fn relative(from: &Path, to: &Path) -> Result<String, LabelError> {
    let canon = |p: &Path| std::fs::canonicalize(p).map_err(|e| io_err(p, e));
    let (a, b) = (canon(from)?, canon(to)?);
    let (a, b): (Vec<Component>, Vec<Component>) =
        (a.components().collect(), b.components().collect());
    let common = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut p = PathBuf::new();
    for _ in common..a.len() {
        p.push("..");
    }
    for c in &b[common..] {
        p.push(c);
    }
    Ok(p.to_string_lossy().replace('\\', "/"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::label::tests::recording;

    #[test]
    fn whole_tracks_go_to_one_side_and_rejected_labels_are_cleared() {
        let root = recording("split");
        let rec = root.join("rec");
        std::fs::create_dir_all(&rec).unwrap();
        let mut index = String::from("file,sequence,frame,class,theta_image\n");
        for s in 0..4 {
            for f in 0..3 {
                index.push_str(&format!(
                    "crops/s{s:05}_f{f:05}.png,{s},{f},person,0.5000\n"
                ));
            }
        }
        std::fs::write(rec.join("index.csv"), index).unwrap();
        let rejected = Rejections {
            by_file: BTreeMap::from([("crops/s00002_f00001.png".to_owned(), "a horse".into())]),
            by_content: Vec::new(),
        };
        let rule = SplitRule {
            every: 2,
            offset: 0,
        };
        let (t, v) = (root.join("out/train"), root.join("out/val"));
        let c = split(&rec, rule, &t, &v, &rejected).unwrap();
        assert_eq!(
            c,
            SplitCounts {
                train: (6, 6),
                val: (6, 5),
                rejected: 1,
                unmatched: 0
            }
        );
        let val = std::fs::read_to_string(v.join("index.csv")).unwrap();
        assert!(
            val.contains("../../rec/crops/s00000_f00000.png,0,0,person,0.5000"),
            "{val}"
        );
        assert!(
            val.contains("../../rec/crops/s00002_f00001.png,2,1,person,\n"),
            "{val}"
        );
        assert!(!val.contains(",1,0,person"), "sequence 1 is training's");
        // The trainer reads the crops through the relative paths.
        let train = std::fs::read_to_string(t.join("index.csv")).unwrap();
        assert!(train
            .lines()
            .skip(1)
            .all(|l| l.starts_with("../../rec/crops/s0000")));
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn rejected_lists_name_the_file_column() {
        let root = recording("rejected");
        let p = root.join("r.csv");
        std::fs::write(&p, "file,reason\na.png,a horse, not a person\n\nb.png,\n").unwrap();
        let r = read_rejected(&p).unwrap().by_file;
        assert_eq!(r["a.png"], "a horse, not a person");
        assert_eq!(r.len(), 2);
        std::fs::write(&p, "name,reason\n").unwrap();
        assert!(read_rejected(&p)
            .unwrap_err()
            .to_string()
            .contains("no column `file`"));
        let _ = std::fs::remove_dir_all(&root);
    }

    /// A recording of two tracks over frames 10..13: track 0 at x 0..40,
    /// track 1 at x 100..140, its `tracks.csv` and `index.csv` (all
    /// labelled); `first` numbers its sequences (another recording of the
    /// same video numbers them differently).
    fn two_tracks(rec: &Path, first: u32, shift: f64) {
        std::fs::create_dir_all(rec).unwrap();
        let mut tracks = String::from(
            "file,sequence,frame,track_id,seq,capture_ns,class,box_x0,box_y0,box_x1,box_y1,\
             frame_width,frame_height,context_file,foot_vx_px_s,foot_vy_px_s\n",
        );
        let mut index = String::from("file,sequence,frame,class,theta_image\n");
        for (t, x) in [(0u32, 0.0), (1, 100.0)] {
            let s = first + t;
            for f in 0..3u32 {
                let name = format!("crops/s{s:05}_f{f:05}.png");
                let (x0, x1) = (x + shift, x + 40.0 + shift);
                tracks.push_str(&format!(
                    "{name},{s},{f},{t},{},0,person,{x0},0,{x1},100,640,480,,,\n",
                    10 + f
                ));
                index.push_str(&format!("{name},{s},{f},person,0.5000\n"));
            }
        }
        std::fs::write(rec.join("tracks.csv"), tracks).unwrap();
        std::fs::write(rec.join("index.csv"), index).unwrap();
    }

    /// Two recordings of one video under a scratch root: `a` as
    /// [`two_tracks`] writes it, `b` numbering its sequences from 5 and
    /// finding the boxes 3 px to the right.
    fn two_recordings(name: &str) -> (PathBuf, PathBuf, PathBuf) {
        let root = recording(name);
        let (a, b) = (root.join("a"), root.join("b"));
        two_tracks(&a, 0, 0.0);
        two_tracks(&b, 5, 3.0);
        (root, a, b)
    }

    #[test]
    fn a_list_by_content_carries_over_to_another_recording_of_the_video() {
        let (root, a, b) = two_recordings("by-content");
        let by_file = Rejections {
            by_file: BTreeMap::from([
                (
                    "crops/s00001_f00001.png".to_owned(),
                    "two people, one box".into(),
                ),
                ("crops/s00000_f00002.png".to_owned(), "a horse".into()),
            ]),
            by_content: Vec::new(),
        };
        let list = content_keys(&a, &by_file).unwrap();
        let lines: Vec<&str> = list.lines().collect();
        assert_eq!(lines[0], "seq,box_x0,box_y0,box_x1,box_y1,file,reason");
        assert_eq!(lines.len(), 3, "{list}");
        assert!(
            list.contains("11,100.0,0.0,140.0,100.0,crops/s00001_f00001.png,two people, one box")
        );
        let p = root.join("keyed.csv");
        std::fs::write(&p, &list).unwrap();
        let keyed = read_rejected(&p).unwrap();
        assert!(keyed.by_file.is_empty());
        assert_eq!(keyed.by_content.len(), 2);
        assert_eq!(keyed.by_content[1].reason, "two people, one box");
        let rule = SplitRule {
            every: 2,
            offset: 1,
        };
        let c = split(&b, rule, &root.join("t"), &root.join("v"), &keyed).unwrap();
        assert_eq!((c.rejected, c.unmatched), (2, 0));
        let all = [root.join("t/index.csv"), root.join("v/index.csv")]
            .map(|p| std::fs::read_to_string(p).unwrap())
            .join("");
        // The other recording's names for the same two crops.
        assert!(all.contains("s00006_f00001.png,6,1,person,\n"), "{all}");
        assert!(all.contains("s00005_f00002.png,5,2,person,\n"), "{all}");
        assert_eq!(all.matches("person,0.5000").count(), 4, "{all}");
        // A box of another place in the frame names nothing and is counted.
        std::fs::write(
            &p,
            "seq,box_x0,box_y0,box_x1,box_y1,reason\n11,300,0,340,100,gone\n",
        )
        .unwrap();
        let far = read_rejected(&p).unwrap();
        let c = split(&b, rule, &root.join("t"), &root.join("v"), &far).unwrap();
        assert_eq!((c.rejected, c.unmatched), (0, 1));
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_list_of_validation_crops_holds_out_the_same_tracks_in_another_recording() {
        let (root, a, b) = two_recordings("val-list");
        // Recording a holds out its sequence 1 (the track at x 100..140).
        let rule = SplitRule {
            every: 2,
            offset: 1,
        };
        let list = validation_keys(&a, &Holdout::Every(rule)).unwrap();
        assert_eq!(list.lines().count(), 4, "{list}");
        let p = root.join("val.csv");
        std::fs::write(&p, &list).unwrap();
        let keys = read_rejected(&p).unwrap().by_content;
        // Recording b numbers that track 6: the rule would hold out 5.
        let none = Rejections::default();
        let (t, v) = (root.join("t"), root.join("v"));
        let c = split(&b, Holdout::Listed(keys.clone()), &t, &v, &none).unwrap();
        assert_eq!((c.train, c.val), ((3, 3), (3, 3)));
        let val = std::fs::read_to_string(v.join("index.csv")).unwrap();
        assert!(val.contains("s00006_f00000.png,6,0"), "{val}");
        assert!(!val.contains("s00005_"), "{val}");
        // The list of b's validation side is a's, in b's names.
        let again = validation_keys(&b, &Holdout::Listed(keys)).unwrap();
        assert!(
            again.contains("crops/s00006_f00002.png,validation"),
            "{again}"
        );
        assert_eq!(again.lines().count(), 4);
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_list_by_content_needs_the_frames_indices() {
        let root = recording("no-seq");
        let rec = root.join("rec");
        std::fs::create_dir_all(&rec).unwrap();
        std::fs::write(
            rec.join("tracks.csv"),
            "file,sequence,frame,box_x0,box_y0,box_x1,box_y1,frame_width,frame_height,\
             context_file,foot_vx_px_s,foot_vy_px_s\ncrops/s00000_f00000.png,0,0,0,0,40,100,640,480,,,\n",
        )
        .unwrap();
        std::fs::write(
            rec.join("index.csv"),
            "file,sequence,frame,class,theta_image\ncrops/s00000_f00000.png,0,0,person,0.5\n",
        )
        .unwrap();
        let keyed = Rejections {
            by_file: BTreeMap::new(),
            by_content: vec![ContentKey {
                seq: 0,
                bbox: [0.0, 0.0, 40.0, 100.0],
                reason: "a horse".into(),
            }],
        };
        let rule = SplitRule {
            every: 2,
            offset: 1,
        };
        let e = split(&rec, rule, &root.join("t"), &root.join("v"), &keyed).unwrap_err();
        assert!(e.to_string().contains("no `seq` column"), "{e}");
        // Nor is a list by content written from such a recording.
        let e = content_keys(&rec, &keyed).unwrap_err();
        assert!(e.to_string().contains("no `seq` column"), "{e}");
        let e = validation_keys(&rec, &Holdout::Every(rule)).unwrap_err();
        assert!(e.to_string().contains("no `seq` column"), "{e}");
        let _ = std::fs::remove_dir_all(&root);
    }
}
