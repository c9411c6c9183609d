//! The recording's files: names, the rows of `index.csv` (the trainer's
//! dataset index) and `tracks.csv` (what the recorder knows about each
//! crop), and where an earlier session left the sequence numbers.

use std::io::BufRead;
use std::path::Path;

use hde_shm_types::ActorClass;

use super::intake::Job;

/// The trainer's index (`train/src/data.rs`).
pub const INDEX: &str = "index.csv";
/// One row per recorded crop with its track, timing, geometry and pose.
pub const TRACKS: &str = "tracks.csv";
/// One JSON line per recorder session: its counters and configuration.
pub const SESSIONS: &str = "sessions.jsonl";

/// The header of `index.csv`.
pub const INDEX_HEADER: &str = "file,sequence,frame,class,theta_image\n";
/// The header of `tracks.csv` (documented in `deploy/README.md`).
pub const TRACKS_HEADER: &str = "file,sequence,frame,track_id,seq,capture_ns,class,\
box_x0,box_y0,box_x1,box_y1,square_cx,square_cy,square_side,frame_width,frame_height,\
context_file,context_left,context_top,context_side,foot_vx_px_s,foot_vy_px_s,\
pose_status,ground_x,ground_y,ground_vx,ground_vy\n";

/// `s<sequence>_f<frame>.png`, as the trainer names its own crops.
pub fn crop_name(sequence: u32, frame: u32) -> String {
    format!("s{sequence:05}_f{frame:05}.png")
}

/// The `index.csv` row of a job: unlabelled (`theta_image` empty).
pub fn index_line(crop_rel: &str, job: &Job) -> String {
    format!(
        "{crop_rel},{},{},{},\n",
        job.sequence,
        job.frame,
        ActorClass::from_u32(job.row.class).name()
    )
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map(|v| format!("{v:.digits$}")).unwrap_or_default()
}

/// The `tracks.csv` row of a job.
pub fn tracks_line(crop_rel: &str, context_rel: &str, job: &Job) -> String {
    let r = &job.row;
    let b = &r.source_box;
    let (sl, st, ss) = r
        .context
        .map(|c| (c.left.to_string(), c.top.to_string(), c.side.to_string()))
        .unwrap_or_default();
    let (vx, vy) = (r.foot_velocity.map(|v| v.0), r.foot_velocity.map(|v| v.1));
    let p = r.pose.as_ref();
    format!(
        "{crop_rel},{},{},{},{},{},{},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{},{},{context_rel},{sl},{st},{ss},{},{},{},{},{},{},{}\n",
        job.sequence,
        job.frame,
        r.track_id,
        r.seq,
        r.capture_ns,
        ActorClass::from_u32(r.class).name(),
        b.x0,
        b.y0,
        b.x1,
        b.y1,
        r.square.0,
        r.square.1,
        r.square.2,
        r.frame_size.0,
        r.frame_size.1,
        opt(vx, 2),
        opt(vy, 2),
        p.map(|p| p.status.to_string()).unwrap_or_default(),
        opt(p.and_then(|p| p.ground.map(|g| g.0)), 3),
        opt(p.and_then(|p| p.ground.map(|g| g.1)), 3),
        opt(p.and_then(|p| p.velocity.map(|v| v.0)), 3),
        opt(p.and_then(|p| p.velocity.map(|v| v.1)), 3),
    )
}

/// The first free sequence number of a recording folder: one more than
/// the largest in its `index.csv` (0 for a new folder). A later session
/// into the same folder adds sequences after the earlier ones.
pub fn next_sequence(dir: &Path) -> std::io::Result<u32> {
    let file = match std::fs::File::open(dir.join(INDEX)) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(e),
    };
    let mut next = 0u32;
    for line in std::io::BufReader::new(file).lines().skip(1) {
        let line = line?;
        if let Some(s) = line.split(',').nth(1).and_then(|s| s.parse::<u32>().ok()) {
            next = next.max(s.saturating_add(1));
        }
    }
    Ok(next)
}
