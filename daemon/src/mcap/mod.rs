//! Recording a run as MCAP and serving it live to Foxglove (`hde run
//! --record run.mcap`, `--foxglove 127.0.0.1:8765`).
//!
//! `hde mcap` is a helper process beside the pipeline, like the annotator
//! and the track recorder: it subscribes to `frames`, `detections`,
//! `camera_pose`, `actor_pose` and `stats`, turns them into Foxglove's
//! schemas ([`channels`]) and hands each message to the MCAP file and to
//! the WebSocket server ([`sink`]). It never slows the pipeline: its
//! subscriber queues overflow into its own losses (iceoryx2's safe
//! overflow), the port thread copies a frame out of shared memory only at
//! the image rate and hands owned messages to a writer thread through a
//! bounded queue (at most [`FRAMES_IN_FLIGHT`] frames), and a full queue
//! drops and counts. A full disk or `--record-max-mb` stops the recording
//! (one clear line), not the run; a viewer that does not read loses its
//! oldest messages in the server's bounded queue.
//! Channels and guarantees: `docs/architecture.md`, "Recording and live
//! view"; the choices: `docs/decisions/0012-mcap-recording-and-live-view.md`.

pub mod channels;
pub mod sink;

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::Duration;

use hde_config::Config;
use hde_shm_types::open;
use hde_shm_types::{
    pose_status, ActorPose, CameraPose, Detections, FrameHeader, ServiceNames, StageStats,
};
use iceoryx2::prelude::*;
use tracing::{info, warn};

use crate::ipc::{self, Svc};
pub use channels::ImageFormat;
use channels::{FrameCopy, Msg, Topic};
use sink::{FileSink, LiveSink, StopKind};

/// Default of `--record-image-hz`.
pub const DEFAULT_IMAGE_HZ: f64 = 10.0;
/// Items queued for the writer thread at most.
const QUEUE: usize = 256;
/// Frames among them at most (each a copy of the frame).
pub const FRAMES_IN_FLIGHT: usize = 4;
/// JPEG quality.
const JPEG_QUALITY: u8 = 85;
/// The path on the ground is sent at most this often.
const PATH_PERIOD_NS: u64 = 500_000_000;

/// Frames remembered whose calibration waits for the first camera message
/// (a frame can reach the recorder before the camera pose does); beyond
/// this many the oldest go without one.
const UNCALIBRATED: usize = 64;
/// The recorder's nice value (as the track recorder's).
const NICE: i32 = 10;

/// `hde run`'s recording and live-view options.
#[derive(Debug, Clone, clap::Args)]
pub struct McapArgs {
    /// Record the run into this MCAP file (refused if it exists): the
    /// frames, boxes, heading arrows, camera calibration and transforms,
    /// the actor's pose and path, the stage stats, in Foxglove's schemas.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Frames recorded per second at most (the rest of the channels get
    /// every frame); 0 = every frame.
    #[arg(long, value_name = "HZ", default_value_t = DEFAULT_IMAGE_HZ)]
    pub record_image_hz: f64,
    /// How frames are recorded: jpeg (CompressedImage, lossy) or raw
    /// (RawImage rgb8: `--source mcap:FILE` replays it bit-equal).
    #[arg(long, value_enum, default_value_t)]
    pub record_images: ImageFormat,
    /// Serve the same channels live over Foxglove's WebSocket protocol on
    /// HOST:PORT (open it in Foxglove: "Open connection", ws://HOST:PORT).
    #[arg(long, value_name = "HOST:PORT")]
    pub foxglove: Option<String>,
    /// Allow --foxglove on an address other than loopback (anyone who
    /// reaches it sees the camera).
    #[arg(long, requires = "foxglove")]
    pub foxglove_any_address: bool,
}

/// What `hde mcap` does.
#[derive(Debug, Clone, clap::Args)]
pub struct McapOptions {
    /// The MCAP file to create.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Stop recording once the file would pass this many MB.
    #[arg(long, value_name = "MB", default_value_t = crate::record::DEFAULT_MAX_MB)]
    pub max_mb: u64,
    /// Frames per second at most (0: every frame).
    #[arg(long, value_name = "HZ", default_value_t = DEFAULT_IMAGE_HZ)]
    pub image_hz: f64,
    /// jpeg or raw.
    #[arg(long, value_enum, default_value_t)]
    pub images: ImageFormat,
    /// Serve live on HOST:PORT.
    #[arg(long, value_name = "HOST:PORT")]
    pub foxglove: Option<String>,
    /// Allow a non-loopback --foxglove address.
    #[arg(long)]
    pub foxglove_any_address: bool,
}

impl McapArgs {
    /// The helper's options, when a recording or a live view was asked;
    /// checked before any stage starts (an existing file, a bad rate, a
    /// non-loopback address not allowed).
    pub fn options(&self, max_mb: u64) -> Result<Option<McapOptions>, String> {
        if self.record.is_none() && self.foxglove.is_none() {
            return Ok(None);
        }
        if !(self.record_image_hz.is_finite() && self.record_image_hz >= 0.0) {
            return Err(format!(
                "--record-image-hz {}: use a rate >= 0 (0 = every frame)",
                self.record_image_hz
            ));
        }
        if let Some(p) = &self.record {
            if p.exists() {
                return Err(format!(
                    "--record {}: the file exists; hde never overwrites a recording (move it or choose another name)",
                    p.display()
                ));
            }
        }
        if let Some(a) = &self.foxglove {
            sink::viewer_address(a, self.foxglove_any_address)?;
        }
        Ok(Some(McapOptions {
            out: self.record.clone(),
            max_mb,
            image_hz: self.record_image_hz,
            images: self.record_images,
            foxglove: self.foxglove.clone(),
            foxglove_any_address: self.foxglove_any_address,
        }))
    }
}

impl McapOptions {
    /// The arguments of `hde mcap` that ask for these options.
    pub fn helper_args(&self) -> Vec<std::ffi::OsString> {
        let mut a: Vec<std::ffi::OsString> = Vec::new();
        if let Some(p) = &self.out {
            a.extend(["--out".into(), p.into()]);
        }
        a.extend([
            "--max-mb".into(),
            self.max_mb.to_string().into(),
            "--image-hz".into(),
            self.image_hz.to_string().into(),
            "--images".into(),
            match self.images {
                ImageFormat::Jpeg => "jpeg".into(),
                ImageFormat::Raw => "raw".into(),
            },
        ]);
        if let Some(f) = &self.foxglove {
            a.extend(["--foxglove".into(), f.into()]);
        }
        if self.foxglove_any_address {
            a.push("--foxglove-any-address".into());
        }
        a
    }
}

/// The helper could not run.
#[derive(Debug, thiserror::Error)]
pub enum McapError {
    /// The file cannot be created (it exists, or the folder is missing).
    #[error("cannot create the recording {path}")]
    Create {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: mcap::McapError,
    },
    /// The live view cannot start (the address is taken or not allowed).
    #[error("cannot serve the Foxglove live view on {addr}: {reason}")]
    Live {
        /// The address.
        addr: String,
        /// Why.
        reason: String,
    },
    /// Ports.
    #[error(transparent)]
    Ipc(#[from] ipc::IpcError),
    /// The prefix.
    #[error(transparent)]
    Name(#[from] hde_shm_types::NameError),
    /// The helper's WaitSet failed.
    #[error("the MCAP recorder's WaitSet failed")]
    WaitSet(#[source] ipc::Cause),
    /// The writer thread.
    #[error("cannot start the MCAP writer thread")]
    Thread(#[source] std::io::Error),
}

/// What the port thread hands the writer thread.
enum Item {
    Frame(FrameCopy),
    Detections(Box<Detections>),
    Pose(Box<ActorPose>),
    Camera(Box<CameraPose>),
    Stats(StageStats),
}

/// The session's counters (logged at the end as `summary=`).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct McapSummary {
    /// The file, if recording.
    pub path: Option<PathBuf>,
    /// Samples taken from the services.
    pub received: u64,
    /// Frames copied for an image (at the image rate).
    pub images_taken: u64,
    /// Items dropped because the writer thread was behind.
    pub dropped_behind: u64,
    /// Images that could not be encoded.
    pub failed: u64,
    /// Messages written into the file, per topic.
    pub written: std::collections::BTreeMap<String, u64>,
    /// Messages handed to the live view, per topic.
    pub sent_live: std::collections::BTreeMap<String, u64>,
    /// Bytes in the file.
    pub bytes: u64,
    /// CPU time of the helper (both threads and the server), ms.
    pub cpu_ms: u64,
    /// Why the recording stopped before the run ended.
    pub stopped: Option<StopKind>,
    /// The stop in words.
    pub stop_message: Option<String>,
}

struct Ports {
    frames: ipc::Input<[u8], FrameHeader>,
    detections: ipc::Input<Detections, ()>,
    poses: ipc::Input<ActorPose, ()>,
    camera: ipc::Input<CameraPose, ()>,
    stats: ipc::Input<StageStats, ()>,
}

/// The port thread's state.
struct Intake {
    tx: SyncSender<Item>,
    in_flight: Arc<AtomicUsize>,
    image_period_ns: u64,
    next_image_ns: Option<u64>,
    received: u64,
    images: u64,
    dropped: u64,
}

impl Intake {
    fn push(&mut self, item: Item) {
        self.received += 1;
        match self.tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(i)) | Err(TrySendError::Disconnected(i)) => {
                if matches!(i, Item::Frame(_)) {
                    self.in_flight.fetch_sub(1, Ordering::Relaxed);
                }
                self.dropped += 1;
            }
        }
    }

    fn take(&mut self, p: &Ports) {
        p.camera.drain_events();
        p.frames.drain_events();
        p.detections.drain_events();
        p.poses.drain_events();
        p.stats.drain_events();
        while let Ok(Some(s)) = p.camera.sub.receive() {
            self.push(Item::Camera(Box::new(*s.payload())));
        }
        while let Ok(Some(f)) = p.frames.sub.receive() {
            let h = *f.user_header();
            if h.validate(f.payload().len()).is_err() {
                continue;
            }
            let t = h.meta.capture_ns;
            let due = self.next_image_ns.is_none_or(|n| t >= n);
            if !due {
                continue;
            }
            if self.in_flight.load(Ordering::Relaxed) >= FRAMES_IN_FLIGHT {
                self.received += 1;
                self.dropped += 1;
                continue;
            }
            // On a fixed schedule (the rate holds on average at any frame
            // rate), restarted after a gap.
            let p = self.image_period_ns;
            self.next_image_ns = Some(match self.next_image_ns {
                Some(n) if t < n + p => n + p,
                _ => t + p,
            });
            let (w, hh, stride) = (h.width as usize, h.height as usize, h.stride as usize);
            let mut rgb = Vec::with_capacity(w * hh * 3);
            for row in 0..hh {
                if let Some(r) = f.payload().get(row * stride..row * stride + w * 3) {
                    rgb.extend_from_slice(r);
                }
            }
            self.images += 1;
            self.in_flight.fetch_add(1, Ordering::Relaxed);
            self.push(Item::Frame(FrameCopy {
                seq: h.meta.seq,
                capture_ns: h.meta.capture_ns,
                width: h.width,
                height: h.height,
                rgb: rgb.into(),
            }));
        }
        while let Ok(Some(s)) = p.detections.sub.receive() {
            self.push(Item::Detections(Box::new(*s.payload())));
        }
        while let Ok(Some(s)) = p.poses.sub.receive() {
            self.push(Item::Pose(Box::new(*s.payload())));
        }
        while let Ok(Some(s)) = p.stats.sub.receive() {
            self.push(Item::Stats(*s.payload()));
        }
    }
}

/// The calibration every image gets: at once when the camera is known,
/// else when its first message comes (a frame can reach the recorder
/// before the camera pose does), at the frame's own time: the intrinsics
/// do not change with the pose.
#[derive(Default)]
struct Calibrations {
    camera: Option<CameraPose>,
    /// `(capture_ns, seq)` of the frames seen before any camera message,
    /// at most [`UNCALIBRATED`] (the oldest go without).
    waiting: VecDeque<(u64, u64)>,
}

impl Calibrations {
    /// The calibration of a frame, or `None` while no camera is known
    /// (the frame is remembered).
    fn frame(&mut self, time_ns: u64, seq: u64) -> Option<Msg> {
        match &self.camera {
            Some(c) => Some(channels::calibration(c, time_ns, seq)),
            None => {
                if self.waiting.len() == UNCALIBRATED {
                    self.waiting.pop_front();
                }
                self.waiting.push_back((time_ns, seq));
                None
            }
        }
    }

    /// A camera message: the calibrations of the frames that came before
    /// the first one.
    fn camera(&mut self, c: &CameraPose) -> Vec<Msg> {
        self.camera = Some(*c);
        self.waiting
            .drain(..)
            .map(|(t, seq)| channels::calibration(c, t, seq))
            .collect()
    }
}

/// The writer thread: messages into the sinks.
struct Writer {
    file: Option<FileSink>,
    live: Option<LiveSink>,
    images: ImageFormat,
    ground_z: f64,
    calibrations: Calibrations,
    trail: VecDeque<(f64, f64)>,
    last_path_ns: u64,
    failed: u64,
    in_flight: Arc<AtomicUsize>,
}

impl Writer {
    fn wanted(&self, t: Topic) -> bool {
        self.file.as_ref().is_some_and(|f| f.active())
            || self.live.as_ref().is_some_and(|l| l.wanted(t.index()))
    }

    fn out(&mut self, m: &Msg) {
        if let Some(f) = self.file.as_mut() {
            f.write(m);
        }
        if let Some(l) = self.live.as_mut() {
            l.send(m);
        }
    }

    fn handle(&mut self, item: Item) {
        match item {
            Item::Frame(f) => {
                self.in_flight.fetch_sub(1, Ordering::Relaxed);
                if self.wanted(Topic::Image) {
                    match channels::image(&f, self.images, JPEG_QUALITY) {
                        Ok(m) => self.out(&m),
                        Err(e) => {
                            self.failed += 1;
                            warn!(seq = f.seq, error = %e, "cannot encode the frame");
                        }
                    }
                }
                if let Some(m) = self.calibrations.frame(f.capture_ns, f.seq) {
                    self.out(&m);
                }
            }
            Item::Detections(d) => {
                for m in channels::detections(&d) {
                    self.out(&m);
                }
            }
            Item::Camera(c) => {
                for m in channels::camera(&c) {
                    self.out(&m);
                }
                for m in self.calibrations.camera(&c) {
                    self.out(&m);
                }
            }
            Item::Stats(s) => self.out(&channels::stats(&s)),
            Item::Pose(p) => {
                for m in channels::pose(&p, self.ground_z) {
                    self.out(&m);
                }
                if p.status & pose_status::VALID != 0 {
                    if self.trail.len() >= channels::TRAIL {
                        self.trail.pop_front();
                    }
                    self.trail.push_back((p.x, p.y));
                    let t = p.meta.capture_ns;
                    if t >= self.last_path_ns + PATH_PERIOD_NS {
                        self.last_path_ns = t;
                        let m = channels::path(&self.trail, self.ground_z, t, p.meta.seq);
                        self.out(&m);
                    }
                }
            }
        }
    }

    fn run(mut self, rx: Receiver<Item>) -> Writer {
        while let Ok(item) = rx.recv() {
            self.handle(item);
        }
        if let Some(f) = self.file.as_mut() {
            f.finish();
        }
        if let Some(l) = self.live.as_mut() {
            l.stop();
        }
        self
    }
}

/// This process's user + system CPU time, ms.
fn cpu_ms() -> u64 {
    // SAFETY: getrusage writes one rusage struct, which we own.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is a valid, writable rusage.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return 0;
    }
    let ms = |t: libc::timeval| t.tv_sec as u64 * 1000 + t.tv_usec as u64 / 1000;
    ms(u.ru_utime) + ms(u.ru_stime)
}

fn lower_priority() {
    // SAFETY: setpriority only changes this process's nice value; it takes
    // plain integers and touches no memory of ours.
    let r = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, NICE) };
    if r != 0 {
        warn!(error = %std::io::Error::last_os_error(), "cannot lower the MCAP recorder's priority");
    }
}

/// The file (created, never over an existing one) and the live view.
fn open_sinks(
    opts: &McapOptions,
    specs: &[channels::ChannelSpec],
) -> Result<(Option<FileSink>, Option<LiveSink>), McapError> {
    let file = match &opts.out {
        Some(p) => Some(
            FileSink::create(p, opts.max_mb.saturating_mul(1 << 20), specs).map_err(|source| {
                McapError::Create {
                    path: p.clone(),
                    source,
                }
            })?,
        ),
        None => None,
    };
    let live = match &opts.foxglove {
        Some(a) => {
            let live_err = |reason: String| McapError::Live {
                addr: a.clone(),
                reason,
            };
            let addr = sink::viewer_address(a, opts.foxglove_any_address).map_err(live_err)?;
            Some(LiveSink::start(addr, specs).map_err(|e| live_err(e.to_string()))?)
        }
        None => None,
    };
    Ok((file, live))
}

/// What the writer thread counted, into the summary.
fn add_writer_counts(s: &mut McapSummary, w: &Writer) {
    s.failed = w.failed;
    if let Some(f) = &w.file {
        for t in Topic::ALL {
            s.written.insert(t.name().into(), f.written[t.index()]);
        }
        s.stopped = f.stop.as_ref().map(|x| x.0);
        s.stop_message = f.stop.as_ref().map(|x| x.1.clone());
    }
    if let Some(l) = &w.live {
        for t in Topic::ALL {
            s.sent_live.insert(t.name().into(), l.sent[t.index()]);
        }
    }
}

/// Runs `hde mcap` until SIGINT/SIGTERM; returns the session's counters
/// (also logged as `summary=` on the "mcap recorder finished" line).
pub fn run(cfg: &Config, opts: &McapOptions) -> Result<McapSummary, McapError> {
    lower_priority();
    let specs = channels::specs(opts.images);
    let (file, live) = open_sinks(opts, &specs)?;
    let node = ipc::node(cfg, "mcap")?;
    let n = ServiceNames::new(&cfg.instance.prefix)?;
    let ports = Ports {
        frames: ipc::input_slice::<u8, FrameHeader>(&node, &n.frames(), &open::FRAMES)?,
        detections: ipc::input::<Detections, ()>(&node, &n.detections(), &open::DETECTIONS)?,
        poses: ipc::input::<ActorPose, ()>(&node, &n.actor_pose(), &open::ACTOR_POSE)?,
        camera: ipc::input::<CameraPose, ()>(&node, &n.camera_pose(), &open::CAMERA_POSE)?,
        stats: ipc::input::<StageStats, ()>(&node, &n.stats(), &open::STATS)?,
    };
    let ws = WaitSetBuilder::new()
        .create::<Svc>()
        .map_err(|e| McapError::WaitSet(Box::new(e)))?;
    let wse = |e: iceoryx2::waitset::WaitSetAttachmentError| McapError::WaitSet(Box::new(e));
    let _g = [
        ws.attach_notification(&ports.frames.listener)
            .map_err(wse)?,
        ws.attach_notification(&ports.detections.listener)
            .map_err(wse)?,
        ws.attach_notification(&ports.poses.listener).map_err(wse)?,
        ws.attach_notification(&ports.camera.listener)
            .map_err(wse)?,
        ws.attach_notification(&ports.stats.listener).map_err(wse)?,
    ];
    let in_flight = Arc::new(AtomicUsize::new(0));
    let (tx, rx) = sync_channel::<Item>(QUEUE);
    let bytes = file
        .as_ref()
        .map_or_else(|| Arc::new(AtomicU64::new(0)), |f| f.bytes.clone());
    let writer = Writer {
        file,
        live,
        images: opts.images,
        ground_z: cfg.raycast.ground_z,
        calibrations: Calibrations::default(),
        trail: VecDeque::new(),
        last_path_ns: 0,
        failed: 0,
        in_flight: in_flight.clone(),
    };
    let handle = std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || writer.run(rx))
        .map_err(McapError::Thread)?;
    crate::signals::accept_termination(&ws);
    let image_period_ns = if opts.image_hz > 0.0 {
        (1e9 / opts.image_hz) as u64
    } else {
        0
    };
    info!(out = ?opts.out, images = ?opts.images, image_hz = opts.image_hz, max_mb = opts.max_mb, live = ?opts.foxglove, "MCAP recorder running");
    let mut intake = Intake {
        tx,
        in_flight,
        image_period_ns,
        next_image_ns: None,
        received: 0,
        images: 0,
        dropped: 0,
    };
    loop {
        let go = crate::signals::wait_unless_stopped(&ws, Duration::from_millis(200))
            .map_err(|e| McapError::WaitSet(Box::new(e)))?;
        intake.take(&ports);
        if !go {
            break;
        }
    }
    let Intake {
        tx,
        received,
        images,
        dropped,
        ..
    } = intake;
    drop(tx);
    let w = handle.join().ok();
    let mut s = McapSummary {
        path: opts.out.clone(),
        received,
        images_taken: images,
        dropped_behind: dropped,
        bytes: bytes.load(Ordering::Relaxed),
        cpu_ms: cpu_ms(),
        ..Default::default()
    };
    if let Some(w) = &w {
        add_writer_counts(&mut s, w);
    }
    if let Some(p) = &opts.out {
        // What is on disk (the writer's count includes rewritten headers).
        s.bytes = std::fs::metadata(p).map_or(s.bytes, |m| m.len());
    }
    if s.dropped_behind > 0 {
        warn!(
            dropped = s.dropped_behind,
            "the MCAP recorder could not keep up with {} of {} samples (dropped, counted)",
            s.dropped_behind,
            s.received
        );
    }
    let json = serde_json::to_string(&s).unwrap_or_default();
    info!(bytes = s.bytes, summary = %json, "mcap recorder finished");
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_frame_gets_one_calibration_even_before_the_camera_is_known() {
        let mut cal = Calibrations::default();
        // Two frames before the first camera message: none yet.
        assert!(cal.frame(100, 1).is_none());
        assert!(cal.frame(200, 2).is_none());
        let mut cam = CameraPose::default();
        cam.intrinsics.fx = 800.0;
        cam.intrinsics.width = 640;
        // The camera brings theirs, at their own times and seqs, once.
        let late = cal.camera(&cam);
        assert_eq!(
            late.iter()
                .map(|m| (m.topic, m.time_ns, m.seq))
                .collect::<Vec<_>>(),
            [(Topic::Calibration, 100, 1), (Topic::Calibration, 200, 2)]
        );
        assert!(cal.camera(&cam).is_empty(), "not twice");
        // Later frames get theirs at once.
        let m = cal.frame(300, 3).map(|m| (m.topic, m.time_ns, m.seq));
        assert_eq!(m, Some((Topic::Calibration, 300, 3)));
        // Without a camera, only the newest UNCALIBRATED wait.
        let mut cal = Calibrations::default();
        for k in 0..UNCALIBRATED as u64 + 5 {
            assert!(cal.frame(k, k).is_none());
        }
        let late = cal.camera(&cam);
        assert_eq!(late.len(), UNCALIBRATED);
        assert_eq!(late[0].seq, 5);
    }
}
