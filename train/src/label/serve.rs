//! The labelling page, `hde-train label DIR --serve`: a local web page over
//! a recorded dataset (`hde run --record-tracks`) to check the automatic
//! labels, correct them and set the few hand labels the paper asks for.
//!
//! Everything the page needs is in the binary (`page.html`, no asset from
//! anywhere else). Each change goes through [`super::hand::apply`] into
//! `DIR/manual.csv` (who and when with it) and then, by the labeller's own
//! rules ([`super::choose`], with the rule the last `label` run used), into
//! `DIR/index.csv` and `DIR/labels.csv`: the trainer sees a label the moment
//! the page shows it, and a later `hde-train label DIR` run keeps it.
//!
//! Requests are answered one at a time (labels change one crop at a time;
//! the lock in [`super::hand`] covers another server on the same folder).
//! A change must come as `application/json` from a page whose `Host` is the
//! address served, so another web site open in the same browser cannot set
//! labels (no CORS preflight is ever answered).

use std::collections::{BTreeMap, BTreeSet};
use std::io::Read;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use serde_json::{json, Value};

use super::hand::{self, Edit, HandRow};
use super::{
    choose, hand_labels_in_index, read_candidates, read_rule, read_tracks, write_labels, Candidate,
    ChoiceRule, Decision, Hand, LabelError, TrackRow, MANUAL,
};

const PAGE: &str = include_str!("page.html");
/// The largest request body read.
const MAX_BODY: usize = 64 * 1024;

/// Serving the page failed.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The address could not be bound.
    #[error("cannot serve on {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The dataset could not be read.
    #[error(transparent)]
    Label(#[from] LabelError),
}

/// A recorded dataset as the page sees it: the crops, their candidate
/// labels (from `labels.csv`), the hand labels and the current decisions.
pub struct Dataset {
    dir: PathBuf,
    rows: Vec<TrackRow>,
    teacher: BTreeMap<String, Candidate>,
    motion: BTreeMap<String, Candidate>,
    in_index: BTreeMap<String, Hand>,
    rule: ChoiceRule,
    hand: BTreeMap<String, HandRow>,
    decisions: Vec<Decision>,
    images: BTreeSet<String>,
}

impl Dataset {
    /// Reads `dir` (its `tracks.csv`, `index.csv`, and `labels.csv`,
    /// `manual.csv` and `label-rule.json` where they exist). Writes
    /// nothing.
    pub fn open(dir: &Path) -> Result<Dataset, LabelError> {
        let rows = read_tracks(&dir.join("tracks.csv"))?;
        let (teacher, motion) = read_candidates(dir)?;
        let images = rows
            .iter()
            .flat_map(|r| std::iter::once(r.file.clone()).chain(r.context_file.clone()))
            .collect();
        let mut ds = Dataset {
            dir: dir.to_owned(),
            in_index: hand_labels_in_index(dir)?,
            rule: read_rule(dir)?,
            rows,
            teacher,
            motion,
            hand: BTreeMap::new(),
            decisions: Vec::new(),
            images,
        };
        let path = dir.join(MANUAL);
        let rows = if path.exists() {
            hand::read(&path)?
        } else {
            BTreeMap::new()
        };
        ds.decide(rows);
        Ok(ds)
    }

    /// The decisions from the candidates and the hand-label file's `rows`.
    fn decide(&mut self, rows: BTreeMap<String, HandRow>) {
        let mut manual = self.in_index.clone();
        manual.extend(
            rows.iter()
                .filter_map(|(f, r)| Some((f.clone(), r.hand()?))),
        );
        self.hand = rows;
        self.decisions = choose(&self.rows, &manual, &self.teacher, &self.motion, &self.rule);
    }

    /// Applies one change and writes the labels.
    pub fn edit(&mut self, file: &str, edit: Edit, who: &str) -> Result<(), LabelError> {
        if !self.rows.iter().any(|r| r.file == file) {
            return Err(LabelError::Format {
                path: self.dir.join("tracks.csv"),
                line: 0,
                message: format!("no crop {file:?} in this recording"),
            });
        }
        if matches!(edit, Edit::Clear) {
            // A label typed into index.csv is a hand label too: clearing it
            // clears it.
            self.in_index.remove(file);
        }
        let rows = hand::apply(&self.dir.join(MANUAL), file, edit, who, SystemTime::now())?;
        self.decide(rows);
        write_labels(&self.dir, &self.decisions)?;
        Ok(())
    }

    /// Every track: sequence, track id, class, crops, labelled, checked.
    pub fn summary(&self) -> Value {
        // Per track: id, class, then crops, labelled, checked.
        let mut tracks: BTreeMap<u32, (Option<u64>, &str, [usize; 3])> = BTreeMap::new();
        let mut total = [0usize; 3];
        for (r, d) in self.rows.iter().zip(&self.decisions) {
            let counts = [
                1,
                usize::from(d.label.is_some()),
                usize::from(self.hand.contains_key(&r.file)),
            ];
            let t = tracks
                .entry(r.sequence)
                .or_insert((r.track_id, r.class.as_str(), [0; 3]));
            for k in 0..3 {
                t.2[k] += counts[k];
                total[k] += counts[k];
            }
        }
        let list: Vec<Value> = tracks
            .iter()
            .map(|(s, (id, class, [n, labelled, checked]))| {
                json!({"sequence": s, "track_id": id, "class": class, "crops": n,
                       "labelled": labelled, "checked": checked})
            })
            .collect();
        let [n, labelled, checked] = total;
        json!({
            "dataset": self.dir.file_name().map(|n| n.to_string_lossy().into_owned()),
            "tracks": list,
            "progress": {"total": n, "labelled": labelled, "checked": checked},
        })
    }

    /// One track's crops in frame order, and the `k` crops suggested for
    /// hand labels (see [`suggest`]) when `k` is given.
    pub fn track(&self, sequence: u32, k: Option<usize>) -> Option<Value> {
        let mut crops: Vec<(&TrackRow, &Decision)> = self
            .rows
            .iter()
            .zip(&self.decisions)
            .filter(|(r, _)| r.sequence == sequence)
            .collect();
        if crops.is_empty() {
            return None;
        }
        crops.sort_by_key(|(r, _)| r.frame);
        let confidence: Vec<f64> = crops.iter().map(|(_, d)| label_confidence(d)).collect();
        let list: Vec<Value> = crops.iter().map(|(r, d)| self.crop(r, d)).collect();
        Some(json!({
            "sequence": sequence,
            "crops": list,
            "suggested": k.map(|k| suggest(&confidence, k)),
        }))
    }

    fn crop(&self, r: &TrackRow, d: &Decision) -> Value {
        let deg = |t: f64| {
            t.is_finite()
                .then(|| (t.to_degrees() * 10.0).round() / 10.0)
        };
        let label = d.label.map(|(s, t)| {
            json!({"source": s.name(), "theta_deg": deg(t), "confidence": label_confidence(d)})
        });
        let candidates: Vec<Value> = d
            .candidates
            .iter()
            .map(|(s, c, v)| {
                json!({"source": s.name(), "theta_deg": deg(c.theta_image),
                       "confidence": (c.confidence * 1000.0).round() / 1000.0,
                       "verdict": v.to_string(), "note": c.note})
            })
            .collect();
        let hand = self.hand.get(&r.file).map(|h| {
            json!({"verdict": h.verdict.name(), "theta_deg": h.theta_deg, "who": h.who,
                   "when": h.when})
        });
        // The box inside the context crop, as fractions of its side.
        let context_box = r.context_square.map(|[left, top, side]| {
            let b = r.bbox;
            [
                (b[0] - left) / side,
                (b[1] - top) / side,
                (b[2] - left) / side,
                (b[3] - top) / side,
            ]
        });
        json!({
            "file": r.file, "frame": r.frame, "context": r.context_file,
            "box": r.bbox, "frame_size": [r.frame_size.0, r.frame_size.1],
            "context_box": context_box, "label": label, "hand": hand,
            "candidates": candidates,
        })
    }

    /// A crop's or context crop's PNG, if it is one of the recording's.
    fn image(&self, file: &str) -> Option<Vec<u8>> {
        self.images
            .contains(file)
            .then(|| std::fs::read(self.dir.join(file)).ok())
            .flatten()
    }
}

/// The confidence of a crop's label (0 when it has none).
fn label_confidence(d: &Decision) -> f64 {
    d.candidates
        .iter()
        .find(|c| c.2 == super::Verdict::Used && d.label.is_some())
        .map_or(0.0, |c| c.1.confidence)
}

/// The `k` crops of a track (confidences in frame order) to check by hand:
/// the track cut into `k` equal stretches, the least confident of each,
/// least confident first (the paper's few labels per video, spread over
/// it, where the labellers are least sure).
pub fn suggest(confidence: &[f64], k: usize) -> Vec<usize> {
    let n = confidence.len();
    let k = k.min(n);
    let mut out: Vec<usize> = (0..k)
        .filter_map(|s| {
            (s * n / k..(s + 1) * n / k).min_by(|&a, &b| confidence[a].total_cmp(&confidence[b]))
        })
        .collect();
    out.sort_by(|&a, &b| confidence[a].total_cmp(&confidence[b]).then(a.cmp(&b)));
    out
}

/// Serves `ds` on `addr` until the process is stopped; `ready` is told the
/// address bound (port 0 picks a free one).
pub fn serve(
    mut ds: Dataset,
    addr: SocketAddr,
    who: &str,
    ready: impl FnOnce(SocketAddr),
) -> Result<(), ServeError> {
    let server =
        tiny_http::Server::http(addr).map_err(|source| ServeError::Bind { addr, source })?;
    let bound = server
        .server_addr()
        .to_ip()
        .ok_or_else(|| ServeError::Bind {
            addr,
            source: "not an IP address".into(),
        })?;
    ready(bound);
    for mut req in server.incoming_requests() {
        let response = respond(&mut ds, &mut req, bound, who);
        if let Err(e) = req.respond(response) {
            tracing::debug!(error = %e, "the page went away before its answer");
        }
    }
    Ok(())
}

type Response = tiny_http::Response<std::io::Cursor<Vec<u8>>>;

fn reply(status: u16, content_type: &str, body: Vec<u8>) -> Response {
    let mut r = tiny_http::Response::from_data(body).with_status_code(status);
    // ASCII constants of this file: from_bytes cannot refuse them.
    for (name, value) in [
        ("Content-Type", content_type),
        ("Cache-Control", "no-store"),
        ("X-Content-Type-Options", "nosniff"),
    ] {
        if let Ok(h) = tiny_http::Header::from_bytes(name.as_bytes(), value.as_bytes()) {
            r.add_header(h);
        }
    }
    r
}

fn json_reply(status: u16, v: &Value) -> Response {
    reply(status, "application/json", v.to_string().into_bytes())
}

fn error(status: u16, message: &str) -> Response {
    json_reply(status, &json!({ "error": message }))
}

fn respond(
    ds: &mut Dataset,
    req: &mut tiny_http::Request,
    bound: SocketAddr,
    who: &str,
) -> Response {
    let url = req.url().to_owned();
    let (path, query) = url.split_once('?').unwrap_or((&url, ""));
    let query: BTreeMap<&str, String> = query
        .split('&')
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k, percent_decode(v)))
        .collect();
    let get = matches!(req.method(), tiny_http::Method::Get);
    match (get, path) {
        (true, "/") => reply(200, "text/html; charset=utf-8", PAGE.as_bytes().to_vec()),
        (true, "/api/dataset") => {
            let mut v = ds.summary();
            v["who"] = json!(who);
            json_reply(200, &v)
        }
        (true, "/api/track") => {
            let seq = query.get("sequence").and_then(|s| s.parse().ok());
            let k = query
                .get("k")
                .and_then(|s| s.parse().ok())
                .filter(|&k| k > 0);
            match seq.and_then(|s| ds.track(s, k)) {
                Some(v) => json_reply(200, &v),
                None => error(404, "no such track: ?sequence=N of /api/dataset"),
            }
        }
        (true, "/img") => match query.get("file").and_then(|f| ds.image(f)) {
            Some(png) => reply(200, "image/png", png),
            None => error(404, "not an image of this recording"),
        },
        (false, "/api/label") if matches!(req.method(), tiny_http::Method::Post) => {
            match post_label(ds, req, bound) {
                Ok(v) => json_reply(200, &v),
                Err((status, message)) => error(status, &message),
            }
        }
        _ => error(404, "no such page"),
    }
}

/// `POST /api/label` `{"file", "action": set|accept|reject|clear,
/// "theta_deg", "who"}`: the change, then the crop's track as
/// `/api/track` gives it and the progress.
fn post_label(
    ds: &mut Dataset,
    req: &mut tiny_http::Request,
    bound: SocketAddr,
) -> Result<Value, (u16, String)> {
    let has = |name: &'static str, ok: &dyn Fn(&str) -> bool| {
        req.headers()
            .iter()
            .any(|h| h.field.equiv(name) && ok(h.value.as_str()))
    };
    if !has("Content-Type", &|v| v.starts_with("application/json")) {
        return Err((415, "a change is sent as application/json".into()));
    }
    let port = format!(":{}", bound.port());
    let same_host = |v: &str| {
        v.strip_suffix(&port)
            .is_some_and(|h| h == bound.ip().to_string() || h == "localhost" || h == "[::1]")
    };
    if !has("Host", &same_host) {
        return Err((
            403,
            format!("changes are taken from the page on {bound} only"),
        ));
    }
    let mut body = Vec::new();
    req.as_reader()
        .take(MAX_BODY as u64 + 1)
        .read_to_end(&mut body)
        .map_err(|e| (400, e.to_string()))?;
    if body.len() > MAX_BODY {
        return Err((413, "too long".into()));
    }
    let v: Value = serde_json::from_slice(&body).map_err(|e| (400, e.to_string()))?;
    let file = v["file"].as_str().ok_or((400, "no \"file\"".to_owned()))?;
    let theta = v["theta_deg"].as_f64().filter(|d| d.is_finite());
    let need = || theta.ok_or((400, "no \"theta_deg\"".to_owned()));
    let edit = match v["action"].as_str() {
        Some("set") => Edit::Set(need()?),
        Some("accept") => Edit::Accept(need()?),
        Some("reject") => Edit::Reject,
        Some("clear") => Edit::Clear,
        other => {
            return Err((
                400,
                format!("\"action\" {other:?}: set, accept, reject or clear"),
            ))
        }
    };
    let who = v["who"].as_str().unwrap_or_default();
    ds.edit(file, edit, who).map_err(|e| match e {
        LabelError::Format { message, .. } => (400, message),
        e => (500, e.to_string()),
    })?;
    let seq = ds
        .rows
        .iter()
        .find(|r| r.file == file)
        .map(|r| r.sequence)
        .unwrap_or_default();
    let k = v["k"].as_u64().map(|k| k as usize).filter(|&k| k > 0);
    Ok(json!({"track": ds.track(seq, k), "progress": ds.summary()["progress"]}))
}

/// `%XX` and `+` of a query value decoded (invalid escapes kept as they are).
fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        match b[i] {
            b'+' => out.push(b' '),
            b'%' if i + 2 < b.len() => match (hex(b[i + 1]), hex(b[i + 2])) {
                (Some(h), Some(l)) => {
                    out.push((h * 16 + l) as u8);
                    i += 2;
                }
                _ => out.push(b'%'),
            },
            c => out.push(c),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggestions_spread_over_the_track_least_confident_first() {
        let c = [0.9, 0.2, 0.8, 0.7, 0.1, 0.6, 0.5, 0.95, 0.3];
        // Stretches 0-2, 3-5, 6-8: the least sure of each is 1, 4, 8.
        assert_eq!(suggest(&c, 3), [4, 1, 8]);
        assert_eq!(suggest(&c[..2], 6).len(), 2, "never more than the track");
        assert!(suggest(&c, 0).is_empty());
    }

    #[test]
    fn query_values_are_decoded() {
        assert_eq!(
            percent_decode("crops%2Fs00001_f00002.png"),
            "crops/s00001_f00002.png"
        );
        assert_eq!(percent_decode("a+b%2"), "a b%2");
        assert_eq!(percent_decode("%zz"), "%zz");
    }

    #[test]
    fn a_change_goes_to_manual_csv_and_index_csv() {
        let dir = crate::label::tests::recording("serve-edit");
        let tracks = "file,sequence,frame,track_id,class,box_x0,box_y0,box_x1,box_y1,frame_width,frame_height,context_file,context_left,context_top,context_side,foot_vx_px_s,foot_vy_px_s\n\
                      crops/s00000_f00000.png,0,0,7,person,10,10,50,110,640,480,context/s00000_f00000.png,0,0,125,,\n\
                      crops/s00000_f00001.png,0,1,7,person,12,10,52,110,640,480,context/s00000_f00001.png,0,0,125,60.00,0.00\n";
        std::fs::write(dir.join("tracks.csv"), tracks).unwrap();
        std::fs::write(
            dir.join("index.csv"),
            "file,sequence,frame,class,theta_image\n\
             crops/s00000_f00000.png,0,0,person,\n\
             crops/s00000_f00001.png,0,1,person,\n",
        )
        .unwrap();
        std::fs::write(
            dir.join("labels.csv"),
            "file,sequence,frame,source,theta_image,confidence,verdict,note\n\
             crops/s00000_f00000.png,0,0,teacher,1.0000,0.800,used,presence 1.00\n\
             crops/s00000_f00001.png,0,1,teacher,2.0000,0.300,used,presence 1.00\n",
        )
        .unwrap();
        let mut ds = Dataset::open(&dir).unwrap();
        let t = ds.track(0, Some(1)).unwrap();
        assert_eq!(t["crops"][0]["label"]["source"], "teacher");
        assert_eq!(t["suggested"], json!([1]), "the least sure");
        let cb = &t["crops"][0]["context_box"];
        assert!((cb[2].as_f64().unwrap() - 0.4).abs() < 1e-12);
        ds.edit("crops/s00000_f00000.png", Edit::Set(90.0), "ana")
            .unwrap();
        ds.edit("crops/s00000_f00001.png", Edit::Reject, "ana")
            .unwrap();
        let index = std::fs::read_to_string(dir.join("index.csv")).unwrap();
        assert!(
            index.contains("crops/s00000_f00000.png,0,0,person,1.5708\n"),
            "{index}"
        );
        assert!(
            index.contains("crops/s00000_f00001.png,0,1,person,\n"),
            "{index}"
        );
        assert_eq!(
            ds.summary()["progress"],
            json!({"total": 2, "labelled": 1, "checked": 2})
        );
        // Reopened (a new server): the same; cleared, the teacher's is back.
        let mut ds = Dataset::open(&dir).unwrap();
        assert_eq!(ds.summary()["progress"]["checked"], 2);
        ds.edit("crops/s00000_f00001.png", Edit::Clear, "ana")
            .unwrap();
        let index = std::fs::read_to_string(dir.join("index.csv")).unwrap();
        assert!(
            index.contains("crops/s00000_f00001.png,0,1,person,2.0000\n"),
            "{index}"
        );
        assert!(ds.edit("crops/elsewhere.png", Edit::Reject, "ana").is_err());
        assert!(ds.image("../tracks.csv").is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
