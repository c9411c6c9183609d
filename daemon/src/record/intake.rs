//! What the recorder's port thread does with each sample: frames copied
//! into a small ring (for the context crop), crops quantised and held
//! until their pose arrives, then numbered per track and handed to the
//! writer thread — never waiting on it: a full queue drops the crop and
//! counts it.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{SyncSender, TrySendError};
use std::sync::Arc;

use hde_shm_types::{
    pose_status, ActorPose, CropHeader, Detections, FrameHeader, PixelBox, CROP_TENSOR_LEN,
    MAX_DETECTIONS,
};
use hde_vision::context::{context_crop, context_square, ContextSquare, CONTEXT_SCALE};
use hde_vision::crop::{crop_to_vec, tensor_to_rgb8, BoxLimits, FrameView};

use super::writer::Shared;

/// Frames kept for the context crop (a crop arrives a few frames after its
/// frame: detect and crop ran in between).
const FRAME_RING: usize = 12;
/// At most this many bytes of frames are kept (large frames: fewer).
const FRAME_RING_BYTES: usize = 96 << 20;
/// Crops waiting for their pose at most (with every actor recorded, two
/// frames' worth of boxes besides).
const PENDING: usize = 32;
const PENDING_ALL: usize = PENDING + 2 * MAX_DETECTIONS;
/// A crop waits for its pose until a frame this many frames newer arrived
/// (the pose normally comes within a frame or two; raycast may be down).
const POSE_WAIT_FRAMES: u64 = 30;

/// The ground pose of a recorded crop, as `actor_pose` had it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PoseInfo {
    /// [`pose_status`] bits.
    pub status: u32,
    /// `(x, y)`, metres, when the pose is valid.
    pub ground: Option<(f64, f64)>,
    /// `(vx, vy)`, m/s, when the velocity is valid.
    pub velocity: Option<(f64, f64)>,
}

impl PoseInfo {
    fn of(p: &ActorPose) -> PoseInfo {
        let valid = p.status & pose_status::VALID != 0;
        PoseInfo {
            status: p.status,
            ground: valid.then_some((p.x, p.y)),
            velocity: (valid && p.status & pose_status::VELOCITY_VALID != 0)
                .then_some((p.velocity[0], p.velocity[1])),
        }
    }
}

/// What `tracks.csv` says about one crop besides its file names.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Row {
    pub track_id: u64,
    pub seq: u64,
    pub capture_ns: u64,
    pub class: u32,
    pub source_box: PixelBox,
    /// The contract crop's square: centre x, centre y, side.
    pub square: (f32, f32, f32),
    pub frame_size: (u32, u32),
    /// The context square, when its frame was still held.
    pub context: Option<ContextSquare>,
    /// Image motion of the foot point since the track's previous recorded
    /// crop, px/s.
    pub foot_velocity: Option<(f64, f64)>,
    /// The pose of this frame and track, if one arrived.
    pub pose: Option<PoseInfo>,
}

/// One crop for the writer thread: owned buffers only.
#[derive(Debug)]
pub(crate) struct Job {
    /// Dataset sequence (one per track id).
    pub sequence: u32,
    /// Index within the sequence.
    pub frame: u32,
    /// The contract crop as HWC RGB8 (the trainer's quantisation).
    pub crop: Vec<u8>,
    /// The context crop, 256² HWC RGB8.
    pub context: Option<Vec<u8>>,
    pub row: Row,
}

/// Image motion of the foot point, px/s, from the track's previous
/// recorded crop `(foot, capture_ns)`; `None` for its first crop or when
/// the clock did not advance.
pub(crate) fn foot_motion(
    prev: Option<((f32, f32), u64)>,
    foot: (f32, f32),
    ns: u64,
) -> Option<(f64, f64)> {
    let ((px, py), pns) = prev?;
    if ns <= pns {
        return None;
    }
    let dt = (ns - pns) as f64 * 1e-9;
    Some((
        (foot.0 as f64 - px as f64) / dt,
        (foot.1 as f64 - py as f64) / dt,
    ))
}

struct HeldFrame {
    seq: u64,
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl HeldFrame {
    /// The packed RGB copy as the crop kernels read frames.
    fn view(&self) -> FrameView<'_> {
        FrameView {
            data: &self.rgb,
            width: self.width,
            height: self.height,
            stride: self.width as usize * 3,
        }
    }
}

/// A track's place in the dataset.
struct Track {
    sequence: u32,
    next_frame: u32,
    last: ((f32, f32), u64),
}

/// Counters of the port thread.
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct IntakeCounts {
    /// Crops received.
    pub seen: u64,
    /// Crops dropped because the writer's queue was full.
    pub dropped_behind: u64,
    /// Crops recorded without a context crop (their frame was gone).
    pub context_missing: u64,
    /// Boxes of the other actors (`--record-actors all`) not recorded:
    /// their frame had left the ring, or the crop kernel refused the box
    /// (too small, outside the frame), as the crop stage would.
    pub others_missed: u64,
}

/// The port thread's state.
pub(crate) struct Intake {
    frames: VecDeque<HeldFrame>,
    spare: Vec<Vec<u8>>,
    pending: VecDeque<Job>,
    pending_max: usize,
    /// Cut the other actors' crops from the frame and their boxes.
    limits: Option<BoxLimits>,
    poses: BTreeMap<u64, ActorPose>,
    newest_frame: u64,
    newest_pose: Option<u64>,
    tracks: HashMap<u64, Track>,
    next_sequence: u32,
    pub(crate) first_sequence: u32,
    pub(crate) counts: IntakeCounts,
    shared: Arc<Shared>,
}

impl Intake {
    /// Records the chosen actor's crops (those infer gets) and, with
    /// `others`, every other detected actor's, cut by the crop stage's
    /// kernel within the same limits.
    pub(crate) fn new(
        first_sequence: u32,
        shared: Arc<Shared>,
        others: Option<BoxLimits>,
    ) -> Intake {
        let pending_max = if others.is_some() {
            PENDING_ALL
        } else {
            PENDING
        };
        Intake {
            frames: VecDeque::with_capacity(FRAME_RING),
            spare: Vec::new(),
            pending: VecDeque::with_capacity(pending_max),
            pending_max,
            limits: others,
            poses: BTreeMap::new(),
            newest_frame: 0,
            newest_pose: None,
            tracks: HashMap::new(),
            next_sequence: first_sequence,
            first_sequence,
            counts: IntakeCounts::default(),
            shared,
        }
    }

    /// Sequences (tracks) started this session.
    pub(crate) fn tracks(&self) -> u32 {
        self.next_sequence - self.first_sequence
    }

    /// Copies a frame (packed rows) into the ring, reusing the oldest
    /// buffer when the ring is full.
    pub(crate) fn frame(&mut self, h: &FrameHeader, data: &[u8]) {
        let (w, hh, stride) = (h.width as usize, h.height as usize, h.stride as usize);
        let bytes = w * hh * 3;
        let cap = (FRAME_RING_BYTES / bytes.max(1)).clamp(2, FRAME_RING);
        while self.frames.len() >= cap {
            if let Some(f) = self.frames.pop_front() {
                self.spare.push(f.rgb);
            }
        }
        let mut rgb = self.spare.pop().unwrap_or_default();
        rgb.clear();
        for row in 0..hh {
            if let Some(r) = data.get(row * stride..row * stride + w * 3) {
                rgb.extend_from_slice(r);
            }
        }
        self.spare.truncate(2);
        self.newest_frame = self.newest_frame.max(h.meta.seq);
        self.frames.push_back(HeldFrame {
            seq: h.meta.seq,
            width: h.width,
            height: h.height,
            rgb,
        });
    }

    /// A pose; it completes the crop of its frame.
    pub(crate) fn pose(&mut self, p: &ActorPose) {
        self.newest_pose = Some(self.newest_pose.map_or(p.meta.seq, |n| n.max(p.meta.seq)));
        self.poses.insert(p.meta.seq, *p);
    }

    /// A crop: quantised, its context cut, held for its pose. Nothing is
    /// kept once the writer stopped (the crop is counted).
    pub(crate) fn crop(&mut self, h: &CropHeader, tensor: &[f32], jobs: &SyncSender<Job>) {
        self.counts.seen += 1;
        if tensor.len() < CROP_TENSOR_LEN {
            // Not a crop of the contract (crop's samples always are).
            self.shared.failed.fetch_add(1, Ordering::Relaxed);
            return;
        }
        if self.shared.stopped.load(Ordering::Relaxed) {
            self.shared.dropped_stopped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        if self.pending.len() >= self.pending_max {
            self.release_oldest(jobs);
        }
        let mut crop = Vec::new();
        tensor_to_rgb8(tensor, &mut crop);
        let square = context_square(&h.source_box, CONTEXT_SCALE);
        let frame = self.frames.iter().find(|f| f.seq == h.meta.seq);
        let (context, square) = match (frame, square) {
            (Some(f), Some(sq)) => {
                let mut px = Vec::new();
                context_crop(&f.view(), &sq, &mut px);
                (Some(px), Some(sq))
            }
            _ => {
                self.counts.context_missing += 1;
                (None, None)
            }
        };
        self.pending.push_back(Job {
            sequence: 0,
            frame: 0,
            crop,
            context,
            row: Row {
                track_id: h.track_id,
                seq: h.meta.seq,
                capture_ns: h.meta.capture_ns,
                class: h.class,
                source_box: h.source_box,
                square: (h.square_cx, h.square_cy, h.square_side),
                frame_size: (h.frame_width, h.frame_height),
                context: square,
                foot_velocity: None,
                pose: None,
            },
        });
    }

    /// A frame's boxes: with `--record-actors all`, every actor but the
    /// chosen one (whose crop comes from the crop stage) is cut from the
    /// held frame with the crop stage's kernel, and recorded like it.
    pub(crate) fn detections(&mut self, d: &Detections, jobs: &SyncSender<Job>) {
        let Some(limits) = self.limits else {
            return;
        };
        let n = (d.count as usize).min(MAX_DETECTIONS);
        let others = (0..n).filter(|&i| i as i64 != i64::from(d.actor_index));
        let Some(f) = self.frames.iter().find(|f| f.seq == d.meta.seq) else {
            self.counts.others_missed += others.count() as u64;
            return;
        };
        let view = f.view();
        let mut cut = Vec::new();
        for i in others {
            let det = &d.boxes[i];
            match crop_to_vec(&view, &det.rect, &limits) {
                Ok((tensor, g)) => cut.push((
                    CropHeader {
                        meta: d.meta,
                        source_box: det.rect,
                        square_cx: g.cx,
                        square_cy: g.cy,
                        square_side: g.side,
                        class: det.class,
                        track_id: det.track_id,
                        frame_width: f.width,
                        frame_height: f.height,
                    },
                    tensor,
                )),
                Err(_) => self.counts.others_missed += 1,
            }
        }
        for (h, tensor) in cut {
            self.crop(&h, &tensor, jobs);
        }
    }

    /// Hands on every crop whose pose arrived or will not come; all of them
    /// when `all` (the end of the run).
    pub(crate) fn release(&mut self, jobs: &SyncSender<Job>, all: bool) {
        while let Some(j) = self.pending.front() {
            let seq = j.row.seq;
            let ready = all
                || self.poses.contains_key(&seq)
                || self.newest_pose.is_some_and(|n| n > seq)
                || self.newest_frame >= seq + POSE_WAIT_FRAMES;
            if !ready {
                break;
            }
            self.release_oldest(jobs);
        }
        // Poses of frames no crop is waiting for any more.
        let oldest = self
            .pending
            .front()
            .map_or(self.newest_frame, |j| j.row.seq);
        self.poses.retain(|&s, _| s + 2 * POSE_WAIT_FRAMES > oldest);
    }

    fn release_oldest(&mut self, jobs: &SyncSender<Job>) {
        let Some(mut job) = self.pending.pop_front() else {
            return;
        };
        if self.shared.stopped.load(Ordering::Relaxed) {
            self.shared.dropped_stopped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let r = &mut job.row;
        r.pose = self
            .poses
            .get(&r.seq)
            .filter(|p| p.track_id == r.track_id)
            .map(PoseInfo::of);
        let foot = r.source_box.foot();
        let track = self.tracks.get(&r.track_id);
        r.foot_velocity = foot_motion(track.map(|t| t.last), foot, r.capture_ns);
        let (sequence, frame) =
            track.map_or((self.next_sequence, 0), |t| (t.sequence, t.next_frame));
        job.sequence = sequence;
        job.frame = frame;
        let (track_id, ns) = (r.track_id, r.capture_ns);
        match jobs.try_send(job) {
            Ok(()) => {
                if frame == 0 {
                    self.next_sequence += 1;
                }
                self.tracks.insert(
                    track_id,
                    Track {
                        sequence,
                        next_frame: frame + 1,
                        last: (foot, ns),
                    },
                );
            }
            Err(TrySendError::Full(_)) => self.counts.dropped_behind += 1,
            // The writer is gone (it cannot be, while the intake lives):
            // counted like a stopped recording.
            Err(TrySendError::Disconnected(_)) => {
                self.shared.dropped_stopped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn foot_motion_is_pixels_per_second_since_the_previous_recorded_crop() {
        // 12 px right and 3 px down in 100 ms.
        let v = foot_motion(
            Some(((100.0, 200.0), 1_000_000_000)),
            (112.0, 203.0),
            1_100_000_000,
        )
        .unwrap();
        assert!(
            (v.0 - 120.0).abs() < 1e-6 && (v.1 - 30.0).abs() < 1e-6,
            "{v:?}"
        );
        // A standing actor: no motion.
        assert_eq!(
            foot_motion(Some(((5.0, 5.0), 10)), (5.0, 5.0), 20),
            Some((0.0, 0.0))
        );
        // The first crop of a track, or a clock that did not advance.
        assert_eq!(foot_motion(None, (1.0, 1.0), 5), None);
        assert_eq!(foot_motion(Some(((0.0, 0.0), 50)), (1.0, 1.0), 50), None);
    }

    fn header(seq: u64, track_id: u64, x0: f32) -> CropHeader {
        let mut h = CropHeader {
            source_box: PixelBox {
                x0,
                y0: 10.0,
                x1: x0 + 20.0,
                y1: 70.0,
            },
            class: 1,
            track_id,
            frame_width: 64,
            frame_height: 80,
            ..Default::default()
        };
        h.meta.seq = seq;
        h.meta.capture_ns = seq * 100_000_000;
        h
    }

    #[test]
    fn tracks_get_their_own_sequences_and_the_motion_of_their_own_previous_crop() {
        let shared = Arc::new(Shared::default());
        let mut intake = Intake::new(7, shared.clone(), None);
        let (tx, rx) = std::sync::mpsc::sync_channel(16);
        let t = vec![0.0f32; CROP_TENSOR_LEN];
        // Track 3 moves 10 px per frame; track 9 appears at frame 1.
        intake.crop(&header(0, 3, 0.0), &t, &tx);
        intake.crop(&header(1, 9, 40.0), &t, &tx);
        intake.crop(&header(2, 3, 20.0), &t, &tx);
        intake.release(&tx, true);
        let jobs: Vec<Job> = rx.try_iter().collect();
        let got: Vec<_> = jobs
            .iter()
            .map(|j| (j.row.track_id, j.sequence, j.frame))
            .collect();
        assert_eq!(got, [(3, 7, 0), (9, 8, 0), (3, 7, 1)]);
        assert_eq!(intake.tracks(), 2);
        // 20 px in 200 ms along x (from frame 0, not from track 9's crop).
        assert_eq!(jobs[2].row.foot_velocity, Some((100.0, 0.0)));
        assert_eq!(jobs[0].row.foot_velocity, None);
        // No frame was held: recorded without context, and counted.
        assert!(jobs.iter().all(|j| j.context.is_none()));
        assert_eq!(intake.counts.context_missing, 3);
        assert_eq!(intake.counts.seen, 3);
    }

    #[test]
    fn a_full_queue_drops_and_counts_without_numbering_the_crop() {
        let shared = Arc::new(Shared::default());
        let mut intake = Intake::new(0, shared.clone(), None);
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        let t = vec![0.0f32; CROP_TENSOR_LEN];
        for s in 0..3 {
            intake.crop(&header(s, 1, 0.0), &t, &tx);
        }
        intake.release(&tx, true);
        assert_eq!(intake.counts.dropped_behind, 2);
        let jobs: Vec<Job> = rx.try_iter().collect();
        assert_eq!(jobs.len(), 1);
        // The next recorded crop continues the track at frame 1.
        intake.crop(&header(3, 1, 0.0), &t, &tx);
        intake.release(&tx, true);
        let next: Vec<Job> = rx.try_iter().collect();
        assert_eq!((next[0].sequence, next[0].frame), (0, 1));
        // After a stop nothing is queued; it is counted as dropped.
        shared.stopped.store(true, Ordering::Relaxed);
        intake.crop(&header(4, 1, 0.0), &t, &tx);
        assert_eq!(shared.dropped_stopped.load(Ordering::Relaxed), 1);
    }

    #[test]
    fn a_crop_waits_for_its_pose_and_takes_only_its_own_tracks() {
        let shared = Arc::new(Shared::default());
        let mut intake = Intake::new(0, shared, None);
        let (tx, rx) = std::sync::mpsc::sync_channel(8);
        let t = vec![0.0f32; CROP_TENSOR_LEN];
        intake.crop(&header(5, 2, 0.0), &t, &tx);
        intake.release(&tx, false);
        assert_eq!(rx.try_iter().count(), 0, "waits for the pose");
        let mut p = ActorPose {
            x: 1.5,
            y: -2.0,
            velocity: [0.5, 0.25],
            status: pose_status::VALID | pose_status::VELOCITY_VALID,
            track_id: 2,
            ..Default::default()
        };
        p.meta.seq = 5;
        intake.pose(&p);
        intake.release(&tx, false);
        let j: Vec<Job> = rx.try_iter().collect();
        assert_eq!(
            j[0].row.pose,
            Some(PoseInfo {
                status: p.status,
                ground: Some((1.5, -2.0)),
                velocity: Some((0.5, 0.25)),
            })
        );
        // Another track's pose for the same frame is not this crop's.
        intake.crop(&header(6, 3, 0.0), &t, &tx);
        p.meta.seq = 6;
        intake.pose(&p);
        intake.release(&tx, false);
        let j: Vec<Job> = rx.try_iter().collect();
        assert_eq!(j[0].row.pose, None);
    }

    #[test]
    fn every_other_actor_is_cut_by_the_crop_kernel_and_numbered_per_track() {
        let shared = Arc::new(Shared::default());
        let limits = BoxLimits::default();
        let mut intake = Intake::new(0, shared, Some(limits));
        let (tx, rx) = std::sync::mpsc::sync_channel(16);
        // A 64x80 frame whose pixel (x, y) is (x, y, 200).
        let (w, h) = (64u32, 80u32);
        let mut data = vec![0u8; (w * h * 3) as usize];
        for y in 0..h {
            for x in 0..w {
                let i = ((y * w + x) * 3) as usize;
                data[i..i + 3].copy_from_slice(&[x as u8, y as u8, 200]);
            }
        }
        let mut fh = FrameHeader {
            width: w,
            height: h,
            stride: w * 3,
            ..Default::default()
        };
        fh.meta.seq = 4;
        intake.frame(&fh, &data);
        let mut d = Detections {
            count: 3,
            actor_index: 1,
            ..Default::default()
        };
        d.meta.seq = 4;
        let boxes = [(0.0, 11), (30.0, 12), (40.0, 13)];
        for (k, (x0, id)) in boxes.iter().enumerate() {
            d.boxes[k].rect = header(4, *id, *x0).source_box;
            d.boxes[k].track_id = *id;
            d.boxes[k].class = 1;
        }
        // A box the kernel refuses (outside the frame) is counted.
        d.count = 4;
        d.boxes[3].rect = PixelBox {
            x0: 100.0,
            y0: 100.0,
            x1: 120.0,
            y1: 160.0,
        };
        d.boxes[3].track_id = 14;
        intake.detections(&d, &tx);
        intake.release(&tx, true);
        let jobs: Vec<Job> = rx.try_iter().collect();
        // The chosen actor (index 1, track 12) is left to the crop stage.
        let ids: Vec<u64> = jobs.iter().map(|j| j.row.track_id).collect();
        assert_eq!(ids, [11, 13]);
        assert_eq!(intake.counts.others_missed, 1);
        let view = FrameView {
            data: &data,
            width: w,
            height: h,
            stride: (w * 3) as usize,
        };
        for j in &jobs {
            let (t, g) = crop_to_vec(&view, &j.row.source_box, &limits).unwrap();
            let mut want = Vec::new();
            tensor_to_rgb8(&t, &mut want);
            assert_eq!(j.crop, want, "the crop stage's kernel, quantised");
            assert_eq!(j.row.square, (g.cx, g.cy, g.side));
            assert_eq!(j.row.frame_size, (w, h));
            assert!(j.context.is_some(), "the frame was held");
            assert_eq!(j.row.pose, None);
        }
        assert_eq!(
            jobs.iter()
                .map(|j| (j.sequence, j.frame))
                .collect::<Vec<_>>(),
            [(0, 0), (1, 0)]
        );
        // Without the option, boxes are ignored.
        let shared = Arc::new(Shared::default());
        let mut chosen_only = Intake::new(0, shared, None);
        chosen_only.frame(&fh, &data);
        chosen_only.detections(&d, &tx);
        chosen_only.release(&tx, true);
        assert_eq!(rx.try_iter().count(), 0);
    }
}
