//! Which label a crop gets from its candidates (the rules in the parent
//! module's docs), and `--keep-per-track`.

use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::PI;

use super::{Candidate, Hand, TrackRow};

/// Where a label comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Source {
    /// Set by hand (`manual.csv`, `--manual`, or a label already in
    /// `index.csv` that the labeller did not write).
    Manual,
    /// The pose teacher.
    Teacher,
    /// The foot point's motion.
    Motion,
}

impl Source {
    /// The name in `labels.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Source::Manual => "manual",
            Source::Teacher => "teacher",
            Source::Motion => "motion",
        }
    }
}

/// How the candidates become a crop's label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChoiceRule {
    /// Teacher and motion further apart than this (radians): neither is
    /// used.
    pub max_disagreement: f64,
    /// At most this many automatic labels per track.
    pub keep_per_track: Option<usize>,
    /// Where teacher and motion agree, the motion's label wins (by default
    /// the teacher's): for a fixed camera looking steeply down on walkers,
    /// whose backs the teacher reads ±35° about the way they walk.
    pub prefer_motion: bool,
}

impl Default for ChoiceRule {
    fn default() -> Self {
        ChoiceRule {
            max_disagreement: PI / 4.0,
            keep_per_track: None,
            prefer_motion: false,
        }
    }
}

/// A crop's candidates and the label chosen.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The crop's file.
    pub file: String,
    /// Its sequence.
    pub sequence: u32,
    /// Its frame.
    pub frame: u32,
    /// Every candidate with its verdict.
    pub candidates: Vec<(Source, Candidate, Verdict)>,
    /// The label: its source and θ_image.
    pub label: Option<(Source, f64)>,
}

/// What became of a candidate label (its text is `labels.csv`'s
/// `verdict` column).
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// The crop's label.
    Used,
    /// Failed its labeller's rules: the reason.
    Rejected(String),
    /// Usable, but a label of higher precedence was used.
    Overridden,
    /// Teacher and motion disagree by this many degrees: neither is used.
    Disagrees(f64),
    /// Used, then dropped by `--keep-per-track`.
    Dropped,
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Verdict::Used => f.write_str("used"),
            Verdict::Rejected(why) => write!(f, "rejected: {why}"),
            Verdict::Overridden => f.write_str("overridden"),
            Verdict::Disagrees(deg) => write!(f, "disagrees: teacher and motion {deg:.0}° apart"),
            Verdict::Dropped => f.write_str("dropped: keep-per-track"),
        }
    }
}

/// The signed difference `a − b` wrapped into (−π, π].
pub fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(2.0 * PI);
    if d > PI {
        d - 2.0 * PI
    } else {
        d
    }
}

/// The label of every row, by the rules in the module's docs.
pub fn choose(
    rows: &[TrackRow],
    manual: &BTreeMap<String, Hand>,
    teacher: &BTreeMap<String, Candidate>,
    motion: &BTreeMap<String, Candidate>,
    rule: &ChoiceRule,
) -> Vec<Decision> {
    let mut out: Vec<Decision> = rows
        .iter()
        .map(|r| {
            // Verdicts stay `None` while a candidate is usable.
            let mut cands: Vec<(Source, Candidate, Option<Verdict>)> = Vec::new();
            if let Some(h) = manual.get(&r.file) {
                // A hand rejection is a hand label of no direction: it
                // wins, and the crop gets no label.
                let c = Candidate {
                    theta_image: h.theta_image.unwrap_or(f64::NAN),
                    confidence: 1.0,
                    note: h.note.clone(),
                    rejected: false,
                };
                cands.push((Source::Manual, c, None));
            }
            let automatic = if rule.prefer_motion {
                [(Source::Motion, motion), (Source::Teacher, teacher)]
            } else {
                [(Source::Teacher, teacher), (Source::Motion, motion)]
            };
            for (s, m) in automatic {
                if let Some(c) = m.get(&r.file) {
                    let verdict = c.rejected.then(|| Verdict::Rejected(c.note.clone()));
                    cands.push((s, c.clone(), verdict));
                }
            }
            let usable = |s: Source| cands.iter().position(|c| c.0 == s && c.2.is_none());
            let hand = usable(Source::Manual).is_some();
            if let (Some(t), Some(m), false) =
                (usable(Source::Teacher), usable(Source::Motion), hand)
            {
                let d = angle_diff(cands[t].1.theta_image, cands[m].1.theta_image);
                if d.abs() > rule.max_disagreement {
                    let v = Verdict::Disagrees(d.to_degrees().abs());
                    cands[t].2 = Some(v.clone());
                    cands[m].2 = Some(v);
                }
            }
            let chosen = cands.iter().position(|c| c.2.is_none());
            let label = chosen
                .map(|i| (cands[i].0, cands[i].1.theta_image))
                .filter(|(_, t)| t.is_finite());
            let cands = cands
                .into_iter()
                .enumerate()
                .map(|(i, (s, c, v))| {
                    let v = v.unwrap_or(if Some(i) == chosen {
                        Verdict::Used
                    } else {
                        Verdict::Overridden
                    });
                    (s, c, v)
                })
                .collect();
            Decision {
                file: r.file.clone(),
                sequence: r.sequence,
                frame: r.frame,
                label,
                candidates: cands,
            }
        })
        .collect();
    if let Some(k) = rule.keep_per_track {
        keep_per_track(&mut out, k);
    }
    out
}

/// Keeps at most `k` automatic labels per sequence: the sequence's labelled
/// crops (in frame order) cut into `k` equal stretches, the most confident
/// of each kept. Hand labels stay and count towards nothing.
fn keep_per_track(decisions: &mut [Decision], k: usize) {
    let mut by_seq: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, d) in decisions.iter().enumerate() {
        if matches!(d.label, Some((s, _)) if s != Source::Manual) {
            by_seq.entry(d.sequence).or_default().push(i);
        }
    }
    let confidence = |d: &Decision| {
        d.candidates
            .iter()
            .find(|c| c.2 == Verdict::Used)
            .map_or(0.0, |c| c.1.confidence)
    };
    for mut idx in by_seq.into_values() {
        idx.sort_by_key(|&i| decisions[i].frame);
        let n = idx.len();
        let mut keep = BTreeSet::new();
        for s in 0..k.min(n) {
            let stretch = &idx[s * n / k.min(n)..(s + 1) * n / k.min(n)];
            let best = stretch
                .iter()
                .copied()
                .max_by(|&a, &b| confidence(&decisions[a]).total_cmp(&confidence(&decisions[b])));
            keep.extend(best);
        }
        for i in idx {
            if !keep.contains(&i) {
                let d = &mut decisions[i];
                d.label = None;
                for c in &mut d.candidates {
                    if c.2 == Verdict::Used {
                        c.2 = Verdict::Dropped;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::label::tests::scripted;

    fn cand(theta_deg: f64, confidence: f64, rejected: bool) -> Candidate {
        Candidate {
            theta_image: theta_deg.to_radians(),
            confidence,
            note: if rejected { "presence 0.10 < 0.5" } else { "" }.into(),
            rejected,
        }
    }

    /// A decision's label in degrees, to a tenth.
    fn rounded(d: &Decision) -> Option<(Source, f64)> {
        d.label
            .map(|(s, t)| (s, (t.to_degrees() * 10.0).round() / 10.0))
    }

    #[test]
    fn hand_beats_teacher_beats_motion_and_a_disagreement_uses_neither() {
        let rows = scripted(0, &[(5, (10.0, 0.0))]);
        let f = |k: usize| rows[k].file.clone();
        let manual = BTreeMap::from([(f(0), Hand::set(1.0, "")), (f(4), Hand::reject(""))]);
        let teacher = BTreeMap::from([
            (f(0), cand(10.0, 0.9, false)),
            (f(1), cand(10.0, 0.9, false)),
            (f(2), cand(100.0, 0.9, false)),
            (f(3), cand(100.0, 0.1, true)),
            (f(4), cand(10.0, 0.9, false)),
        ]);
        let motion = BTreeMap::from([
            (f(1), cand(30.0, 0.5, false)),
            (f(2), cand(0.0, 0.5, false)),
            (f(3), cand(-20.0, 0.5, false)),
        ]);
        let d = choose(&rows, &manual, &teacher, &motion, &ChoiceRule::default());
        let label = |k: usize| rounded(&d[k]);
        assert_eq!(label(0), Some((Source::Manual, 57.3)));
        assert_eq!(label(1), Some((Source::Teacher, 10.0)), "20° apart: agree");
        assert_eq!(label(2), None, "100° apart: neither");
        assert!(d[2]
            .candidates
            .iter()
            .all(|c| c.2.to_string() == "disagrees: teacher and motion 100° apart"));
        assert_eq!(label(3), Some((Source::Motion, -20.0)), "teacher rejected");
        assert!(d[3].candidates[0]
            .2
            .to_string()
            .starts_with("rejected: presence"));
        assert_eq!(label(4), None, "rejected by hand");
        assert_eq!(d[4].candidates[0].2, Verdict::Used);
        assert_eq!(d[4].candidates[1].2, Verdict::Overridden);
        assert_eq!(d[0].candidates[1].2, Verdict::Overridden);
        // Preferring the motion swaps the two where both are usable and
        // agree; nothing else changes.
        let rule = ChoiceRule {
            prefer_motion: true,
            ..ChoiceRule::default()
        };
        let d = choose(&rows, &manual, &teacher, &motion, &rule);
        let label = |k: usize| rounded(&d[k]);
        assert_eq!(label(0), Some((Source::Manual, 57.3)));
        assert_eq!(label(1), Some((Source::Motion, 30.0)), "agree: motion's");
        assert_eq!(label(2), None, "100° apart: still neither");
        assert_eq!(label(3), Some((Source::Motion, -20.0)));
        assert_eq!(label(4), None);
        let teacher_verdict = |k: usize| {
            d[k].candidates
                .iter()
                .find(|c| c.0 == Source::Teacher)
                .map(|c| c.2.clone())
        };
        assert_eq!(teacher_verdict(1), Some(Verdict::Overridden));
    }

    #[test]
    fn keep_per_track_keeps_the_surest_of_each_stretch_and_every_hand_label() {
        let rows = scripted(0, &[(9, (10.0, 0.0))]);
        let conf = [0.1, 0.9, 0.2, 0.3, 0.2, 0.8, 0.5, 0.4, 0.6];
        let teacher: BTreeMap<_, _> = rows
            .iter()
            .zip(conf)
            .map(|(r, c)| (r.file.clone(), cand(0.0, c, false)))
            .collect();
        let manual = BTreeMap::from([(rows[3].file.clone(), Hand::set(0.5, ""))]);
        let rule = ChoiceRule {
            keep_per_track: Some(2),
            ..ChoiceRule::default()
        };
        let d = choose(&rows, &manual, &teacher, &BTreeMap::new(), &rule);
        let kept: Vec<u32> = d
            .iter()
            .filter(|d| d.label.is_some())
            .map(|d| d.frame)
            .collect();
        // Automatic labels of frames 0-2,4-8 in two stretches (0,1,2,4 and
        // 5,6,7,8): 1 and 5; the hand label at 3 stays.
        assert_eq!(kept, [1, 3, 5]);
        assert_eq!(d[0].candidates[0].2, Verdict::Dropped);
    }
}
