//! What a `label` run leaves in the recording for the labelling page to
//! decide as it did: the rule (`label-rule.json`) and every candidate
//! (`labels.csv`).

use std::collections::BTreeMap;
use std::path::Path;

use super::{io_err, replace_as, Candidate, Candidates, ChoiceRule, Csv, LabelError, LABELS};

/// The rule a `label` run chose by (`--max-disagreement-deg`,
/// `--keep-per-track`, `--prefer-motion`), kept so the labelling page
/// decides as it did.
pub const RULE: &str = "label-rule.json";

/// Writes `rule` as `dir/label-rule.json`.
pub fn write_rule(dir: &Path, rule: &ChoiceRule) -> Result<(), LabelError> {
    let v = serde_json::json!({
        "max_disagreement_deg": rule.max_disagreement.to_degrees(),
        "keep_per_track": rule.keep_per_track,
        "prefer_motion": rule.prefer_motion,
    });
    replace_as(&dir.join(RULE), &format!("{v:#}\n"), "json.part")
}

/// The rule of the last `label` run in `dir`, or the default one.
pub fn read_rule(dir: &Path) -> Result<ChoiceRule, LabelError> {
    let path = dir.join(RULE);
    if !path.exists() {
        return Ok(ChoiceRule::default());
    }
    let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
    let bad = |message: String| LabelError::Format {
        path: path.clone(),
        line: 1,
        message,
    };
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let deg = v["max_disagreement_deg"]
        .as_f64()
        .filter(|d| d.is_finite() && *d >= 0.0)
        .ok_or_else(|| bad("`max_disagreement_deg` is not an angle".into()))?;
    let keep = match &v["keep_per_track"] {
        serde_json::Value::Null => None,
        k => Some(
            k.as_u64()
                .ok_or_else(|| bad("`keep_per_track` is not a count".into()))? as usize,
        ),
    };
    // Absent in the files of runs before the key existed: the teacher.
    let prefer_motion = match &v["prefer_motion"] {
        serde_json::Value::Null => false,
        p => p
            .as_bool()
            .ok_or_else(|| bad("`prefer_motion` is not true or false".into()))?,
    };
    Ok(ChoiceRule {
        max_disagreement: deg.to_radians(),
        keep_per_track: keep,
        prefer_motion,
    })
}

/// The teacher's and the motion's candidates as the last `label` run wrote
/// them into `labels.csv` (none when there is no such file).
pub fn read_candidates(dir: &Path) -> Result<(Candidates, Candidates), LabelError> {
    let (mut teacher, mut motion) = (BTreeMap::new(), BTreeMap::new());
    let path = dir.join(LABELS);
    if !path.exists() {
        return Ok((teacher, motion));
    }
    let csv = Csv::read(&path)?;
    let col = |name: &str| csv.col(name, "");
    let (file, source, theta, confidence, verdict, note) = (
        col("file")?,
        col("source")?,
        col("theta_image")?,
        col("confidence")?,
        col("verdict")?,
        col("note")?,
    );
    for (line, l) in csv.rows() {
        let f: Vec<&str> = l.split(',').collect();
        let get = |k: usize| f.get(k).copied().unwrap_or_default();
        let map = match get(source) {
            "teacher" => &mut teacher,
            "motion" => &mut motion,
            _ => continue,
        };
        let number = |k: usize, empty: f64| match get(k) {
            "" => Ok(empty),
            v => v
                .parse::<f64>()
                .map_err(|_| csv.bad(line, format!("`{}` is {v:?}, not a number", csv.name(k)))),
        };
        let v = get(verdict);
        let c = Candidate {
            theta_image: number(theta, f64::NAN)?,
            confidence: number(confidence, 0.0)?,
            note: v.strip_prefix("rejected: ").unwrap_or(get(note)).to_owned(),
            rejected: v.starts_with("rejected"),
        };
        map.insert(get(file).to_owned(), c);
    }
    Ok((teacher, motion))
}
