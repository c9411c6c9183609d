//! Recording tracks from the running pipeline (`hde run --record-tracks
//! DIR`): a user's own flight becomes training data.
//!
//! `hde record DIR` is a helper process beside the pipeline, like the
//! annotator: it subscribes to `crops` (the exact tensor infer gets, with
//! its `CropHeader`), `frames` (for the pose teacher's context crop) and
//! `actor_pose` (ground position and velocity), and writes, per tracked
//! actor, one sequence in the trainer's dataset layout
//! (`train/src/data.rs`): `crops/<name>.png` (the tensor quantised as the
//! trainer stores crops), `context/<name>.png` (256², `hde_vision::context`),
//! an unlabelled `index.csv` row, and a `tracks.csv` row (track id, seq,
//! time, class, box, squares, the foot point's image motion, the pose).
//! With `--record-actors all` it also subscribes to `detections` and cuts
//! every other actor's crop from the frame with the crop stage's kernel
//! (`hde_vision::crop::crop_into`, the same limits), so a busy scene gives
//! a sequence per person, not only the one the planner follows.
//!
//! It never slows the pipeline: its subscriber queues overflow into its own
//! losses (iceoryx2 safe overflow), the port thread copies frames, quantises
//! each crop and cuts its context crop, then hands owned buffers to a
//! writer thread (PNG encoding, files) through a bounded queue, and a full
//! queue drops the crop and counts it. A full disk or `--record-max-mb`
//! stops the recording (one clear line), not the run. Layout and
//! guarantees: `deploy/README.md` ("Recording your own flight").

mod files;
mod intake;
mod writer;

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use hde_config::Config;
use hde_shm_types::open;
use hde_shm_types::{ActorPose, CropHeader, Detections, FrameHeader, ServiceNames};
use iceoryx2::prelude::*;
use tracing::{info, warn};

use crate::ipc::{self, Svc};
pub use files::{INDEX, SESSIONS, TRACKS};
use intake::{Intake, Job};
pub use writer::StopKind;
use writer::{Shared, Writer};

/// Default of `--record-max-mb`.
pub const DEFAULT_MAX_MB: u64 = 2048;

/// Crops queued for the writer thread at most (about 300 KB each).
const QUEUE: usize = 64;

/// How long the writer may take for what is queued when the recorder
/// stops; the rest is counted as dropped.
const FINISH_TIMEOUT: Duration = Duration::from_secs(5);

/// The recorder's nice value: on a small companion computer the stages get
/// the CPU first (the recorder's losses are counted, the pipeline's would
/// not be).
const NICE: i32 = 10;

/// Lowers this process's scheduling priority to [`NICE`]; failing to is
/// said, not fatal.
fn yield_to_the_stages() {
    // SAFETY: setpriority only changes this process's nice value; it takes
    // plain integers and touches no memory of ours.
    let r = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, NICE) };
    if r != 0 {
        warn!(error = %std::io::Error::last_os_error(), "cannot lower the recorder's priority");
    }
}

/// The recorder could not run.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The folder or its index files.
    #[error("cannot record into {dir}")]
    Folder {
        /// The recording folder.
        dir: PathBuf,
        /// Why.
        #[source]
        source: ipc::Cause,
    },
    /// Ports.
    #[error(transparent)]
    Ipc(#[from] ipc::IpcError),
    /// The prefix.
    #[error(transparent)]
    Name(#[from] hde_shm_types::NameError),
    /// The recorder's WaitSet failed.
    #[error("the recorder's WaitSet failed")]
    WaitSet(#[source] ipc::Cause),
    /// The writer thread could not be started.
    #[error("cannot start the recorder's writer thread")]
    Thread(#[source] std::io::Error),
}

/// What to record, and how much at most.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The recording folder (created if missing; a later session adds
    /// sequences after the earlier ones).
    pub dir: PathBuf,
    /// Stop recording after this many bytes written this session.
    pub max_bytes: u64,
    /// Whose crops.
    pub actors: RecordActors,
}

/// Whose crops are recorded (`--record-actors`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum RecordActors {
    /// The chosen actor's: the crops infer gets, with their poses.
    #[default]
    Chosen,
    /// Every detected actor's (the others' without a pose): training data
    /// from a busy scene.
    All,
}

impl RecordOptions {
    /// The arguments of `hde record` that ask for these options.
    pub fn helper_args(&self) -> Vec<std::ffi::OsString> {
        let mut args: Vec<std::ffi::OsString> = vec![
            self.dir.clone().into(),
            "--max-mb".into(),
            (self.max_bytes >> 20).to_string().into(),
        ];
        if self.actors == RecordActors::All {
            args.extend(["--actors".into(), "all".into()]);
        }
        args
    }
}

/// A session's counters: `recorded + dropped = crops_seen`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RecordSummary {
    /// The folder.
    pub dir: PathBuf,
    /// Crops received from `crops`.
    pub crops_seen: u64,
    /// Crops whose files and rows were written.
    pub recorded: u64,
    /// Crops not recorded: `dropped_behind + dropped_after_stop + failed`.
    pub dropped: u64,
    /// Dropped because the writer was behind (its queue full).
    pub dropped_behind: u64,
    /// Not written because the recording had stopped (full disk, size
    /// limit, the end of a stop that took too long).
    pub dropped_after_stop: u64,
    /// Failed to write for another reason (logged).
    pub failed: u64,
    /// Recorded without a context crop (the frame had left the recorder's
    /// ring, or its box gave no square).
    pub context_missing: u64,
    /// Other actors' boxes not recorded (`--record-actors all`: their
    /// frame was gone, or the crop kernel refused the box).
    pub others_missed: u64,
    /// Tracks (dataset sequences) started this session.
    pub tracks: u32,
    /// The first sequence number of this session.
    pub first_sequence: u32,
    /// Bytes written this session.
    pub bytes: u64,
    /// The `--record-max-mb` limit, bytes.
    pub max_bytes: u64,
    /// Why the recording stopped before the run ended, if it did.
    pub stopped: Option<StopKind>,
    /// The stop in words.
    pub stop_message: Option<String>,
}

fn folder_err(dir: &Path, e: impl std::error::Error + Send + Sync + 'static) -> RecordError {
    RecordError::Folder {
        dir: dir.to_owned(),
        source: Box::new(e),
    }
}

/// The recorder's ports.
struct Ports {
    frames: ipc::Input<[u8], FrameHeader>,
    crops: ipc::Input<[f32], CropHeader>,
    poses: ipc::Input<ActorPose, ()>,
    /// With `--record-actors all`.
    detections: Option<ipc::Input<Detections, ()>>,
}

impl Ports {
    /// Everything that arrived: frames first (a crop's frame was sent
    /// before it), again after each crop (its context crop takes a
    /// moment, and the `frames` queue is short), then poses.
    fn take(&self, intake: &mut Intake, jobs: &std::sync::mpsc::SyncSender<Job>) {
        self.frames.drain_events();
        self.crops.drain_events();
        self.poses.drain_events();
        self.take_frames(intake);
        while let Ok(Some(c)) = self.crops.sub.receive() {
            intake.crop(c.user_header(), c.payload(), jobs);
            self.take_frames(intake);
        }
        while let Ok(Some(p)) = self.poses.sub.receive() {
            intake.pose(p.payload());
        }
        if let Some(d) = &self.detections {
            d.drain_events();
            while let Ok(Some(s)) = d.sub.receive() {
                self.take_frames(intake);
                intake.detections(s.payload(), jobs);
            }
        }
    }

    fn take_frames(&self, intake: &mut Intake) {
        while let Ok(Some(f)) = self.frames.sub.receive() {
            let h = *f.user_header();
            if h.validate(f.payload().len()).is_ok() {
                intake.frame(&h, f.payload());
            }
        }
    }
}

/// Runs `hde record` until SIGINT/SIGTERM; returns the session's counters
/// (also logged, and appended to `DIR/sessions.jsonl`).
pub fn run(cfg: &Config, opts: &RecordOptions) -> Result<RecordSummary, RecordError> {
    let dir = &opts.dir;
    yield_to_the_stages();
    std::fs::create_dir_all(dir).map_err(|e| folder_err(dir, e))?;
    let first_sequence = files::next_sequence(dir).map_err(|e| folder_err(dir, e))?;
    let shared = Arc::new(Shared::default());
    let writer =
        Writer::open(dir, opts.max_bytes, shared.clone()).map_err(|e| folder_err(dir, e))?;
    let node = ipc::node(cfg, "record")?;
    let n = ServiceNames::new(&cfg.instance.prefix)?;
    let ports = Ports {
        frames: ipc::input_slice::<u8, FrameHeader>(&node, &n.frames(), &open::FRAMES)?,
        crops: ipc::input_slice::<f32, CropHeader>(&node, &n.crops(), &open::CROPS)?,
        poses: ipc::input::<ActorPose, ()>(&node, &n.actor_pose(), &open::ACTOR_POSE)?,
        detections: match opts.actors {
            RecordActors::Chosen => None,
            RecordActors::All => Some(ipc::input::<Detections, ()>(
                &node,
                &n.detections(),
                &open::DETECTIONS,
            )?),
        },
    };
    let ws = WaitSetBuilder::new()
        .create::<Svc>()
        .map_err(|e| RecordError::WaitSet(Box::new(e)))?;
    let wse = |e: iceoryx2::waitset::WaitSetAttachmentError| RecordError::WaitSet(Box::new(e));
    let _g1 = ws
        .attach_notification(&ports.frames.listener)
        .map_err(wse)?;
    let _g2 = ws.attach_notification(&ports.crops.listener).map_err(wse)?;
    let _g3 = ws.attach_notification(&ports.poses.listener).map_err(wse)?;
    let _g4 = match &ports.detections {
        Some(d) => Some(ws.attach_notification(&d.listener).map_err(wse)?),
        None => None,
    };
    let (tx, rx) = std::sync::mpsc::sync_channel::<Job>(QUEUE);
    let handle = std::thread::Builder::new()
        .name("record-writer".into())
        .spawn(move || writer.run(rx))
        .map_err(RecordError::Thread)?;
    crate::signals::accept_termination(&ws);
    info!(dir = %dir.display(), first_sequence, max_mb = opts.max_bytes >> 20, actors = ?opts.actors, "recording tracks");
    let others = (opts.actors == RecordActors::All).then(|| cfg.box_limits());
    let mut intake = Intake::new(first_sequence, shared.clone(), others);
    loop {
        let go = crate::signals::wait_unless_stopped(&ws, Duration::from_millis(200))
            .map_err(|e| RecordError::WaitSet(Box::new(e)))?;
        ports.take(&mut intake, &tx);
        intake.release(&tx, !go);
        if !go {
            break;
        }
    }
    drop(tx);
    let t0 = Instant::now();
    while !handle.is_finished() && t0.elapsed() < FINISH_TIMEOUT {
        std::thread::sleep(Duration::from_millis(10));
    }
    shared.hurry.store(true, Ordering::Relaxed);
    let report = handle.join().unwrap_or_default();
    let c = intake.counts;
    let (recorded, failed) = (
        shared.recorded.load(Ordering::Relaxed),
        shared.failed.load(Ordering::Relaxed),
    );
    let after_stop = shared.dropped_stopped.load(Ordering::Relaxed);
    let summary = RecordSummary {
        dir: dir.clone(),
        crops_seen: c.seen,
        recorded,
        dropped: c.dropped_behind + after_stop + failed,
        dropped_behind: c.dropped_behind,
        dropped_after_stop: after_stop,
        failed,
        context_missing: c.context_missing,
        others_missed: c.others_missed,
        tracks: intake.tracks(),
        first_sequence,
        bytes: shared.bytes.load(Ordering::Relaxed),
        max_bytes: opts.max_bytes,
        stopped: report.stop.as_ref().map(|s| s.0.clone()),
        stop_message: report.stop.map(|s| s.1),
    };
    finish(cfg, &summary);
    Ok(summary)
}

/// The final summary line, and the session appended to `sessions.jsonl`
/// (which a full disk may refuse: said, not fatal).
fn finish(cfg: &Config, s: &RecordSummary) {
    let json = serde_json::to_string(s).unwrap_or_default();
    if s.dropped > 0 {
        warn!(
            dropped = s.dropped,
            behind = s.dropped_behind,
            after_stop = s.dropped_after_stop,
            failed = s.failed,
            "the recorder could not write {} of {} crops",
            s.dropped,
            s.crops_seen
        );
    }
    info!(
        recorded = s.recorded,
        dropped = s.dropped,
        tracks = s.tracks,
        mb = format!("{:.1}", s.bytes as f64 / 1e6),
        summary = %json,
        "recording finished"
    );
    let session = serde_json::json!({ "summary": s, "config": cfg.to_toml() });
    let path = s.dir.join(SESSIONS);
    let line = format!("{session}\n");
    let result = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .and_then(|mut f| std::io::Write::write_all(&mut f, line.as_bytes()));
    if let Err(e) = result {
        warn!(path = %path.display(), error = %e, error_kind = "record_write", "cannot append the session");
    }
}
