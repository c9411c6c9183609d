//! The hand-label file `manual.csv` (`file,theta_image_deg,verdict,who,when`):
//! read by the labeller (`--manual` semantics: hand labels override every
//! other label) and changed one crop at a time by the labelling page
//! ([`super::serve`]).
//!
//! A change ([`apply`]) takes an exclusive lock on `manual.csv.lock`, reads
//! the file again, changes one row and writes the whole file to a `.part`
//! that is synced and renamed over it: a server killed at any point leaves
//! either the old file or the new one, and two pages (or two servers) on one
//! dataset each see the other's labels before writing theirs.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use super::{angle_diff, io_err, Csv, Hand, LabelError};

/// The header `apply` writes.
pub const HEADER: &str = "file,theta_image_deg,verdict,who,when";

/// What a hand row says of its crop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandVerdict {
    /// A direction set (or corrected) by hand.
    Set,
    /// The automatic label, checked and kept: it becomes a hand label.
    Accepted,
    /// The automatic label is wrong and no direction is given: the crop
    /// gets no label.
    Rejected,
}

impl HandVerdict {
    /// The text in the `verdict` column.
    pub fn name(self) -> &'static str {
        match self {
            HandVerdict::Set => "set",
            HandVerdict::Accepted => "accepted",
            HandVerdict::Rejected => "rejected",
        }
    }

    fn parse(text: &str) -> Option<HandVerdict> {
        match text {
            "" | "set" => Some(HandVerdict::Set),
            "accepted" => Some(HandVerdict::Accepted),
            "rejected" => Some(HandVerdict::Rejected),
            _ => None,
        }
    }
}

/// One row of `manual.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct HandRow {
    /// θ_image, degrees as written (none for a rejection).
    pub theta_deg: Option<f64>,
    /// What the row says.
    pub verdict: HandVerdict,
    /// Who set it (empty when the file does not say).
    pub who: String,
    /// When, RFC 3339 UTC (empty when the file does not say).
    pub when: String,
}

impl HandRow {
    /// The label it gives, or `None` for a row that gives nothing (no
    /// angle and no rejection).
    pub fn hand(&self) -> Option<Hand> {
        let mut note = self.verdict.name().to_owned();
        if !self.who.is_empty() {
            note.push_str(&format!(" by {}", self.who));
        }
        if !self.when.is_empty() {
            note.push_str(&format!(" at {}", self.when));
        }
        match (self.verdict, self.theta_deg) {
            (HandVerdict::Rejected, _) => Some(Hand::reject(&note)),
            (_, Some(d)) => Some(Hand::set(angle_diff(d.to_radians(), 0.0), &note)),
            (_, None) => None,
        }
    }
}

/// A change to one crop's hand label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Edit {
    /// Set this direction (θ_image, degrees).
    Set(f64),
    /// Keep the automatic label, this direction (degrees), as checked.
    Accept(f64),
    /// Reject the crop's label: it gets none.
    Reject,
    /// Remove the hand row: the automatic label (if any) comes back.
    Clear,
}

/// Reads `manual.csv` (later rows of one crop win). Needs the columns
/// `file` and `theta_image_deg`; `verdict`, `who` and `when` are optional.
pub fn read(path: &Path) -> Result<BTreeMap<String, HandRow>, LabelError> {
    let csv = Csv::read(path)?;
    const EXPECTED: &str = "file,theta_image_deg";
    let (file, deg) = (
        csv.col("file", EXPECTED)?,
        csv.col("theta_image_deg", EXPECTED)?,
    );
    let optional = |name: &str| csv.col(name, "").ok();
    let (verdict, who, when) = (optional("verdict"), optional("who"), optional("when"));
    let mut out = BTreeMap::new();
    for (line, l) in csv.rows() {
        let f: Vec<&str> = l.split(',').map(str::trim).collect();
        let get = |k: Option<usize>| k.and_then(|k| f.get(k)).copied().unwrap_or_default();
        let name = get(Some(file));
        if name.is_empty() {
            continue;
        }
        let v = get(Some(deg));
        let theta_deg = if v.is_empty() {
            None
        } else {
            let d = v.parse::<f64>().ok().filter(|d| d.is_finite());
            Some(d.ok_or_else(|| {
                csv.bad(line, format!("`theta_image_deg` is {v:?}, not an angle"))
            })?)
        };
        let verdict = HandVerdict::parse(get(verdict)).ok_or_else(|| {
            csv.bad(
                line,
                format!("`verdict` is {:?}: set, accepted or rejected", get(verdict)),
            )
        })?;
        let row = HandRow {
            theta_deg,
            verdict,
            who: get(who).to_owned(),
            when: get(when).to_owned(),
        };
        out.insert(name.to_owned(), row);
    }
    Ok(out)
}

/// Applies `edit` to crop `file` in the hand-label file `path` (created
/// when missing) as `who`, at `now`, under the file's lock; returns the
/// file's rows after the change.
pub fn apply(
    path: &Path,
    file: &str,
    edit: Edit,
    who: &str,
    now: SystemTime,
) -> Result<BTreeMap<String, HandRow>, LabelError> {
    if file.is_empty() || file.contains([',', '\n', '\r']) {
        return Err(LabelError::Format {
            path: path.to_owned(),
            line: 0,
            message: format!("{file:?} is not a crop's file name"),
        });
    }
    let lock_path = path.with_extension("csv.lock");
    let lock = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock_path)
        .map_err(|e| io_err(&lock_path, e))?;
    lock.lock().map_err(|e| io_err(&lock_path, e))?;
    let mut rows = if path.exists() {
        read(path)?
    } else {
        BTreeMap::new()
    };
    let row = |theta_deg, verdict| HandRow {
        theta_deg,
        verdict,
        who: clean(who),
        when: rfc3339(now),
    };
    match edit {
        Edit::Set(d) => rows.insert(file.to_owned(), row(Some(d), HandVerdict::Set)),
        Edit::Accept(d) => rows.insert(file.to_owned(), row(Some(d), HandVerdict::Accepted)),
        Edit::Reject => rows.insert(file.to_owned(), row(None, HandVerdict::Rejected)),
        Edit::Clear => rows.remove(file),
    };
    let mut text = String::from(HEADER);
    text.push('\n');
    for (f, r) in &rows {
        let deg = r.theta_deg.map(|d| format!("{d:.1}")).unwrap_or_default();
        text.push_str(&format!(
            "{f},{deg},{},{},{}\n",
            r.verdict.name(),
            r.who,
            r.when
        ));
    }
    write_synced(path, &text)?;
    // The lock goes with `lock` when it is dropped, after the rename.
    drop(lock);
    Ok(rows)
}

/// `text` into `path` through a synced `.part` renamed over it.
fn write_synced(path: &Path, text: &str) -> Result<(), LabelError> {
    let part = path.with_extension("csv.part");
    let mut f = File::create(&part).map_err(|e| io_err(&part, e))?;
    f.write_all(text.as_bytes())
        .and_then(|()| f.sync_all())
        .map_err(|e| io_err(&part, e))?;
    std::fs::rename(&part, path).map_err(|e| io_err(path, e))
}

/// A name fit for one CSV field.
fn clean(who: &str) -> String {
    let s: String = who
        .chars()
        .filter(|c| !c.is_control() && *c != ',')
        .take(64)
        .collect();
    s.trim().to_owned()
}

/// `t` as RFC 3339 UTC to the second, e.g. `2026-12-17T14:05:09Z`.
pub fn rfc3339(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Days since 1970-01-01 to a civil date (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3_600,
        rem % 3_600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::label::tests::recording;
    use std::time::Duration;

    fn at(secs: u64) -> SystemTime {
        UNIX_EPOCH + Duration::from_secs(secs)
    }

    #[test]
    fn rfc3339_is_the_civil_date() {
        assert_eq!(rfc3339(at(0)), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339(at(951_782_400)), "2000-02-29T00:00:00Z");
        assert_eq!(rfc3339(at(1_797_516_309)), "2026-12-17T14:05:09Z");
    }

    #[test]
    fn edits_set_accept_reject_and_clear_one_row_each() {
        let dir = recording("hand-edits");
        let p = dir.join("manual.csv");
        apply(&p, "crops/a.png", Edit::Set(90.0), "ana", at(0)).unwrap();
        apply(&p, "crops/b.png", Edit::Accept(-45.0), "ana", at(1)).unwrap();
        apply(&p, "crops/c.png", Edit::Reject, "bo,b", at(2)).unwrap();
        apply(&p, "crops/d.png", Edit::Set(10.0), "ana", at(3)).unwrap();
        let rows = apply(&p, "crops/d.png", Edit::Clear, "ana", at(4)).unwrap();
        assert_eq!(rows.len(), 3);
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(
            text,
            "file,theta_image_deg,verdict,who,when\n\
             crops/a.png,90.0,set,ana,1970-01-01T00:00:00Z\n\
             crops/b.png,-45.0,accepted,ana,1970-01-01T00:00:01Z\n\
             crops/c.png,,rejected,bob,1970-01-01T00:00:02Z\n"
        );
        let labels = crate::label::read_manual(&p).unwrap();
        assert_eq!(labels["crops/c.png"].theta_image, None);
        assert!(
            (labels["crops/b.png"].theta_image.unwrap() + 0.25 * std::f64::consts::PI).abs()
                < 1e-12
        );
        assert!(!dir.join("manual.csv.part").exists());
        assert!(apply(&p, "x,y", Edit::Reject, "", at(5)).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn concurrent_writers_lose_no_label() {
        let dir = recording("hand-concurrent");
        let p = dir.join("manual.csv");
        std::thread::scope(|s| {
            for t in 0..4 {
                let p = &p;
                s.spawn(move || {
                    for k in 0..25u32 {
                        let f = format!("crops/t{t}_{k}.png");
                        apply(p, &f, Edit::Set(f64::from(k)), "w", at(k.into())).unwrap();
                    }
                });
            }
        });
        assert_eq!(read(&p).unwrap().len(), 100);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_bad_verdict_is_named() {
        let dir = recording("hand-bad");
        let p = dir.join("manual.csv");
        std::fs::write(&p, "file,theta_image_deg,verdict\na.png,10,maybe\n").unwrap();
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains(":2: `verdict` is \"maybe\""), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
