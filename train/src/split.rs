//! Splitting a labelled recording into training and validation sets by
//! track (`hde-train split`): whole sequences go to one side, so no actor's
//! neighbouring frames sit on both. The outputs are index files only; their
//! rows name the recording's crops by a relative path (`../rec/crops/…`),
//! nothing is copied. Labels found wrong by eye (a CSV `file,reason`) are
//! cleared on both sides: the crop stays as unlabelled data.

use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};

use crate::label::{io_err, Csv, LabelError};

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
}

/// Reads a list of rejected labels: a CSV whose header names `file`
/// (other columns, such as the reason, are for people).
pub fn read_rejected(path: &Path) -> Result<BTreeMap<String, String>, LabelError> {
    let csv = Csv::read(path)?;
    let file = csv.col("file", "file,reason")?;
    let columns = csv.columns();
    Ok(csv
        .rows()
        .filter_map(|(_, l)| {
            let f: Vec<&str> = l.splitn(columns.max(file + 1), ',').collect();
            let name = f.get(file)?.trim();
            let rest = f.iter().enumerate().filter(|(i, _)| *i != file);
            let reason: Vec<&str> = rest.map(|(_, v)| v.trim()).collect();
            (!name.is_empty()).then(|| (name.to_owned(), reason.join(",")))
        })
        .collect())
}

/// Splits `dir`'s `index.csv` into `train/index.csv` and `val/index.csv`
/// by `rule`, clearing the labels of the `rejected` crops.
pub fn split(
    dir: &Path,
    rule: SplitRule,
    train: &Path,
    val: &Path,
    rejected: &BTreeMap<String, String>,
) -> Result<SplitCounts, LabelError> {
    let index = dir.join("index.csv");
    let text = std::fs::read_to_string(&index).map_err(|e| io_err(&index, e))?;
    let mut outs = [String::new(), String::new()];
    let mut counts = SplitCounts::default();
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
        let side = usize::from(sequence % rule.every.max(1) == rule.offset);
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
        let rejected =
            BTreeMap::from([("crops/s00002_f00001.png".to_owned(), "a horse".to_owned())]);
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
                rejected: 1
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
        let r = read_rejected(&p).unwrap();
        assert_eq!(r["a.png"], "a horse, not a person");
        assert_eq!(r.len(), 2);
        std::fs::write(&p, "name,reason\n").unwrap();
        assert!(read_rejected(&p)
            .unwrap_err()
            .to_string()
            .contains("no column `file`"));
        let _ = std::fs::remove_dir_all(&root);
    }
}
