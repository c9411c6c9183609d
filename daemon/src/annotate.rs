//! Annotated output (`hde run --annotate DIR`): every frame with its boxes,
//! track ids, the chosen actor's heading arrow (θ_image drawn at the foot
//! point) and an inset plot of the actor's path on the ground, as PNG files
//! `DIR/frame-<seq>.png`.
//!
//! `hde annotate` is a helper process beside the pipeline, like a planner: it
//! subscribes to `frames`, `detections` and `actor_pose`, copies each frame
//! out of shared memory, waits briefly for its pose, draws and writes. It is
//! never on the pipeline's path: when it falls behind, iceoryx2 drops the
//! oldest samples of its queues, not the stages' frames.
//!
//! [`draw`] is the pure part: it paints onto an RGB buffer.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use hde_shm_types::open;
use hde_shm_types::{pose_status, ActorClass, ActorPose, Detections, FrameHeader, ServiceNames};
use iceoryx2::prelude::*;
use plotters::prelude::*;
use tracing::{info, warn};

use crate::ipc::{self, Svc};
use hde_config::Config;

/// Font of the labels (Debian's fonts-dejavu-core, installed by setup).
pub const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Frames waiting for their pose before they are drawn without one.
const WAIT_FRAMES: u64 = 8;
/// Ground positions kept for the path inset.
const TRAIL: usize = 600;

/// Annotation failed.
#[derive(Debug, thiserror::Error)]
pub enum AnnotateError {
    /// The label font is missing.
    #[error("font {path}: {reason} (run `make setup`: fonts-dejavu-core)")]
    Font {
        /// The font file.
        path: &'static str,
        /// Why.
        reason: String,
    },
    /// Drawing failed.
    #[error("drawing failed: {0}")]
    Draw(String),
    /// The PNG could not be written.
    #[error("cannot write {path}: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Ports.
    #[error(transparent)]
    Ipc(#[from] ipc::IpcError),
    /// The prefix.
    #[error(transparent)]
    Name(#[from] hde_shm_types::NameError),
    /// The annotator's WaitSet failed.
    #[error("the annotator's WaitSet failed")]
    WaitSet(#[source] ipc::Cause),
}

/// Registers the label font with plotters once per process.
pub fn register_font() -> Result<(), AnnotateError> {
    static DONE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    DONE.get_or_init(|| {
        let font = std::fs::read(FONT).map_err(|e| e.to_string())?;
        let font: &'static [u8] = Box::leak(font.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, font)
            .map_err(|_| "not a TrueType font".to_owned())
    })
    .clone()
    .map_err(|reason| AnnotateError::Font { path: FONT, reason })
}

fn derr<E: std::fmt::Display>(e: E) -> AnnotateError {
    AnnotateError::Draw(e.to_string())
}

/// A heading arrow in image pixels ([`heading_arrow`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrow {
    /// The foot point, where it starts.
    pub foot: (f32, f32),
    /// Its tip.
    pub tip: (f32, f32),
    /// The two ends of its head.
    pub heads: [(f32, f32); 2],
}

/// The heading arrow of a pose in image pixels: from the foot point to the
/// tip along θ_image (0 = image right, +π/2 = image up), 0.6 × the box's
/// height long (25–120 px), and the two ends of its head, 12 px back at
/// ±0.45 rad. `None` for a box that is not well formed.
pub fn heading_arrow(p: &ActorPose) -> Option<Arrow> {
    if !p.source_box.is_well_formed() {
        return None;
    }
    let (fx, fy) = p.source_box.foot();
    let len = (p.source_box.height() * 0.6).clamp(25.0, 120.0);
    let tip = (
        fx + len * p.theta_image.cos(),
        fy - len * p.theta_image.sin(),
    );
    let head = |a: f32| {
        let (hc, hs) = ((p.theta_image + a).cos(), (p.theta_image + a).sin());
        (tip.0 - 12.0 * hc, tip.1 + 12.0 * hs)
    };
    Some(Arrow {
        foot: (fx, fy),
        tip,
        heads: [head(0.45), head(-0.45)],
    })
}

/// The line written beside a pose: its ground position, heading and
/// confidence, or why it has none.
pub fn pose_label(p: &ActorPose) -> String {
    if p.status & pose_status::VALID != 0 {
        format!(
            "x {:.1} m  y {:.1} m  heading {:.0}°  conf {:.2}",
            p.x,
            p.y,
            p.theta_world.to_degrees(),
            p.confidence
        )
    } else {
        format!("no ground pose (status {:#x})", p.status)
    }
}

/// A colour per track id (0: grey).
pub fn track_colour(id: u64) -> RGBColor {
    const PALETTE: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(23, 190, 207),
    ];
    if id == 0 {
        RGBColor(160, 160, 160)
    } else {
        PALETTE[(id as usize - 1) % PALETTE.len()]
    }
}

const ACTOR: RGBColor = RGBColor(255, 230, 0);

/// Paints boxes, ids, the actor's heading arrow and the ground path inset
/// onto `rgb` (`width × height × 3`, rows packed).
pub fn draw(
    rgb: &mut [u8],
    width: u32,
    height: u32,
    dets: Option<&Detections>,
    pose: Option<&ActorPose>,
    trail: &[(f64, f64)],
) -> Result<(), AnnotateError> {
    register_font()?;
    let root = BitMapBackend::with_buffer(rgb, (width, height)).into_drawing_area();
    let label = ("sans-serif", 14).into_font();
    let actor_id = dets.map_or(0, |d| d.actor_track_id);
    if let Some(d) = dets {
        for b in d.valid() {
            if !b.rect.is_well_formed() {
                continue;
            }
            let is_actor = b.track_id != 0 && b.track_id == actor_id;
            let colour = if is_actor {
                ACTOR
            } else {
                track_colour(b.track_id)
            };
            let (x0, y0, x1, y1) = (
                b.rect.x0 as i32,
                b.rect.y0 as i32,
                b.rect.x1 as i32,
                b.rect.y1 as i32,
            );
            let stroke = if is_actor { 3 } else { 2 };
            root.draw(&Rectangle::new(
                [(x0, y0), (x1, y1)],
                colour.stroke_width(stroke),
            ))
            .map_err(derr)?;
            let text = format!(
                "#{} {} {:.2}",
                b.track_id,
                ActorClass::from_u32(b.class).name(),
                b.score
            );
            let ty = (y0 - 16).max(0);
            root.draw(&Rectangle::new(
                [(x0, ty), (x0 + 7 * text.len() as i32 + 4, ty + 16)],
                colour.filled(),
            ))
            .map_err(derr)?;
            root.draw(&Text::new(text, (x0 + 2, ty + 1), label.color(&BLACK)))
                .map_err(derr)?;
        }
    }
    if let Some((p, Arrow { foot, tip, heads })) =
        pose.and_then(|p| heading_arrow(p).map(|a| (p, a)))
    {
        let px = |q: (f32, f32)| (q.0 as i32, q.1 as i32);
        let (f, t) = (px(foot), px(tip));
        let style = ACTOR.stroke_width(3);
        root.draw(&PathElement::new(vec![f, t], style))
            .map_err(derr)?;
        root.draw(&PathElement::new(
            vec![px(heads[0]), t, px(heads[1])],
            style,
        ))
        .map_err(derr)?;
        root.draw(&Circle::new(f, 4, ACTOR.filled()))
            .map_err(derr)?;
        let text = pose_label(p);
        root.draw(&Rectangle::new(
            [(0, 0), (7 * text.len() as i32 + 10, 20)],
            BLACK.mix(0.6).filled(),
        ))
        .map_err(derr)?;
        root.draw(&Text::new(text, (5, 3), label.color(&WHITE)))
            .map_err(derr)?;
    }
    draw_path(&root, width, height, trail, pose)?;
    root.present().map_err(derr)
}

/// The inset: the actor's ground path (world x right, y up), newest point
/// with its heading.
fn draw_path<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    width: u32,
    height: u32,
    trail: &[(f64, f64)],
    pose: Option<&ActorPose>,
) -> Result<(), AnnotateError> {
    if trail.is_empty() {
        return Ok(());
    }
    let side = (width.min(height) / 3).clamp(80, 260) as i32;
    let x0 = width as i32 - side - 8;
    let y0 = height as i32 - side - 8;
    let inset = root.clone().shrink((x0, y0), (side as u32, side as u32));
    inset.fill(&WHITE.mix(0.85)).map_err(derr)?;
    let (mut lo_x, mut hi_x, mut lo_y, mut hi_y) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in trail {
        lo_x = lo_x.min(x);
        hi_x = hi_x.max(x);
        lo_y = lo_y.min(y);
        hi_y = hi_y.max(y);
    }
    // Square metres, at least 4 m across, 10% margin.
    let span = (hi_x - lo_x).max(hi_y - lo_y).max(4.0) * 1.1;
    let (cx, cy) = (0.5 * (lo_x + hi_x), 0.5 * (lo_y + hi_y));
    let mut chart = ChartBuilder::on(&inset)
        .margin(4)
        .x_label_area_size(16)
        .y_label_area_size(24)
        .caption("ground path (m)", ("sans-serif", 11))
        .build_cartesian_2d(
            cx - span / 2.0..cx + span / 2.0,
            cy - span / 2.0..cy + span / 2.0,
        )
        .map_err(derr)?;
    chart
        .configure_mesh()
        .x_labels(4)
        .y_labels(4)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style(("sans-serif", 9))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(derr)?;
    chart
        .draw_series(LineSeries::new(
            trail.iter().copied(),
            RGBColor(31, 119, 180).stroke_width(2),
        ))
        .map_err(derr)?;
    if let Some(p) = pose.filter(|p| p.status & pose_status::VALID != 0) {
        let l = span * 0.12;
        let tip = (p.x + l * p.theta_world.cos(), p.y + l * p.theta_world.sin());
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(p.x, p.y), tip],
                RGBColor(214, 39, 40).stroke_width(2),
            )))
            .map_err(derr)?;
        chart
            .draw_series(std::iter::once(Circle::new(
                (p.x, p.y),
                3,
                RGBColor(214, 39, 40).filled(),
            )))
            .map_err(derr)?;
    }
    Ok(())
}

/// One frame copied out of shared memory, packed rows.
struct Held {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

/// Writes `DIR/frame-<seq>.png`.
fn write_png(dir: &Path, seq: u64, f: Held) -> Result<PathBuf, AnnotateError> {
    let path = dir.join(format!("frame-{seq:06}.png"));
    let img = image::RgbImage::from_raw(f.width, f.height, f.rgb).ok_or_else(|| {
        AnnotateError::Write {
            path: path.clone(),
            reason: "buffer does not match the frame size".into(),
        }
    })?;
    img.save(&path).map_err(|e| AnnotateError::Write {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    Ok(path)
}

/// Runs `hde annotate` until SIGINT/SIGTERM: frames of the instance of
/// `cfg`, annotated, into `dir`. Returns the number of files written.
pub fn run(cfg: &Config, dir: &Path) -> Result<u64, AnnotateError> {
    register_font()?;
    std::fs::create_dir_all(dir).map_err(|e| AnnotateError::Write {
        path: dir.to_owned(),
        reason: e.to_string(),
    })?;
    let node = ipc::node(cfg, "annotate")?;
    let n = ServiceNames::new(&cfg.instance.prefix)?;
    let frames = ipc::input_slice::<u8, FrameHeader>(&node, &n.frames(), &open::FRAMES)?;
    let dets = ipc::input::<Detections, ()>(&node, &n.detections(), &open::DETECTIONS)?;
    let poses = ipc::input::<ActorPose, ()>(&node, &n.actor_pose(), &open::ACTOR_POSE)?;
    let ws = WaitSetBuilder::new()
        .create::<Svc>()
        .map_err(|e| AnnotateError::WaitSet(Box::new(e)))?;
    let wse = |e: iceoryx2::waitset::WaitSetAttachmentError| AnnotateError::WaitSet(Box::new(e));
    let _g1 = ws.attach_notification(&frames.listener).map_err(wse)?;
    let _g2 = ws.attach_notification(&dets.listener).map_err(wse)?;
    let _g3 = ws.attach_notification(&poses.listener).map_err(wse)?;
    crate::signals::accept_termination(&ws);
    info!(dir = %dir.display(), "annotating frames");
    let mut a = Annotator::default();
    loop {
        let go = crate::signals::wait_unless_stopped(&ws, Duration::from_millis(200))
            .map_err(|e| AnnotateError::WaitSet(Box::new(e)))?;
        a.take(&frames, &dets, &poses);
        // Draw every frame whose pose arrived, or that waited long enough
        // (no actor, or the pipeline dropped it); all of them at the end.
        a.draw_ready(dir, !go);
        a.forget_unmatched();
        if !go {
            break;
        }
    }
    let written = a.written;
    info!(written, dir = %dir.display(), "annotation stopped");
    Ok(written)
}

/// What the annotator holds between wake-ups: frames (copied out of shared
/// memory) waiting for their boxes and pose, and the filmed actor's trail.
#[derive(Default)]
struct Annotator {
    held: BTreeMap<u64, Held>,
    boxes: BTreeMap<u64, Detections>,
    pose_of: BTreeMap<u64, ActorPose>,
    trail: Vec<(f64, f64)>,
    trail_track: u64,
    written: u64,
    newest: u64,
}

impl Annotator {
    /// Everything that arrived on `frames`, `detections` and `actor_pose`.
    fn take(
        &mut self,
        frames: &ipc::Input<[u8], FrameHeader>,
        dets: &ipc::Input<Detections, ()>,
        poses: &ipc::Input<ActorPose, ()>,
    ) {
        frames.drain_events();
        dets.drain_events();
        poses.drain_events();
        while let Ok(Some(f)) = frames.sub.receive() {
            let h = *f.user_header();
            if h.validate(f.payload().len()).is_err() {
                continue;
            }
            let (w, hh, stride) = (h.width as usize, h.height as usize, h.stride as usize);
            let mut rgb = Vec::with_capacity(w * hh * 3);
            for row in 0..hh {
                rgb.extend_from_slice(&f.payload()[row * stride..][..w * 3]);
            }
            self.newest = self.newest.max(h.meta.seq);
            self.held.insert(
                h.meta.seq,
                Held {
                    width: h.width,
                    height: h.height,
                    rgb,
                },
            );
        }
        while let Ok(Some(d)) = dets.sub.receive() {
            self.boxes.insert(d.meta.seq, *d.payload());
        }
        while let Ok(Some(p)) = poses.sub.receive() {
            self.pose_of.insert(p.meta.seq, *p.payload());
        }
    }

    /// Draws and writes the frames whose pose arrived or that waited
    /// `WAIT_FRAMES`; every held frame when `all`.
    fn draw_ready(&mut self, dir: &Path, all: bool) {
        let newest = self.newest;
        let ready: Vec<u64> = self
            .held
            .keys()
            .copied()
            .filter(|s| all || self.pose_of.contains_key(s) || s + WAIT_FRAMES <= newest)
            .collect();
        for seq in ready {
            let Some(mut f) = self.held.remove(&seq) else {
                continue;
            };
            let pose = self.pose_of.remove(&seq);
            if let Some(p) = pose.filter(|p| p.status & pose_status::VALID != 0) {
                self.extend_trail(&p);
            }
            let d = self.boxes.remove(&seq);
            if let Err(e) = draw(
                &mut f.rgb,
                f.width,
                f.height,
                d.as_ref(),
                pose.as_ref(),
                &self.trail,
            ) {
                warn!(seq, error = %e, error_kind = "annotate", "cannot draw");
                continue;
            }
            match write_png(dir, seq, f) {
                Ok(_) => self.written += 1,
                Err(e) => warn!(seq, error = %e, error_kind = "annotate", "cannot write"),
            }
        }
    }

    /// The path of the actor being filmed, not a mix of actors.
    fn extend_trail(&mut self, p: &ActorPose) {
        if p.track_id != self.trail_track {
            self.trail.clear();
            self.trail_track = p.track_id;
        }
        self.trail.push((p.x, p.y));
        if self.trail.len() > TRAIL {
            self.trail.remove(0);
        }
    }

    /// Boxes and poses of frames never seen (or already drawn).
    fn forget_unmatched(&mut self) {
        let oldest = self
            .held
            .keys()
            .next()
            .copied()
            .unwrap_or(self.newest.saturating_sub(WAIT_FRAMES));
        self.boxes.retain(|s, _| *s + 2 * WAIT_FRAMES > oldest);
        self.pose_of.retain(|s, _| *s + 2 * WAIT_FRAMES > oldest);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hde_shm_types::{Detection, PixelBox};

    #[test]
    fn the_heading_arrow_starts_at_the_foot_and_points_along_theta_image() {
        let pose = |theta: f32, y0: f32| ActorPose {
            source_box: PixelBox {
                x0: 100.0,
                y0,
                x1: 140.0,
                y1: 200.0,
            },
            theta_image: theta,
            ..Default::default()
        };
        // 100 px tall: 60 px long; image right (θ 0), then image up (θ π/2).
        let a = heading_arrow(&pose(0.0, 100.0)).unwrap();
        assert_eq!(a.foot, (120.0, 200.0));
        assert!((a.tip.0 - 180.0).abs() < 1e-4 && (a.tip.1 - 200.0).abs() < 1e-4);
        let up = heading_arrow(&pose(std::f32::consts::FRAC_PI_2, 100.0)).unwrap();
        assert!((up.tip.0 - 120.0).abs() < 1e-4 && (up.tip.1 - 140.0).abs() < 1e-4);
        // The head's two ends lie 12 px back from the tip, either side of the shaft.
        for h in a.heads {
            let back = ((h.0 - a.tip.0).powi(2) + (h.1 - a.tip.1).powi(2)).sqrt();
            assert!((back - 12.0).abs() < 1e-4 && h.0 < a.tip.0, "{h:?}");
        }
        assert!(a.heads[0].1 > a.tip.1 && a.heads[1].1 < a.tip.1);
        // Length bounds: a 10 px box gets 25 px, a 400 px one 120 px.
        let short = heading_arrow(&pose(0.0, 190.0)).unwrap();
        let long = heading_arrow(&pose(0.0, -200.0)).unwrap();
        assert!((short.tip.0 - short.foot.0 - 25.0).abs() < 1e-4);
        assert!((long.tip.0 - long.foot.0 - 120.0).abs() < 1e-4);
        // A box that is not well formed has no arrow.
        assert_eq!(heading_arrow(&pose(0.0, 250.0)), None);
    }

    #[test]
    fn boxes_arrows_and_the_path_are_painted_where_they_belong() {
        let (w, h) = (320u32, 240u32);
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        let mut d = Detections {
            count: 2,
            actor_index: 0,
            actor_track_id: 1,
            ..Default::default()
        };
        let rect = PixelBox {
            x0: 40.0,
            y0: 60.0,
            x1: 80.0,
            y1: 160.0,
        };
        d.boxes[0] = Detection {
            rect,
            class: 1,
            score: 0.9,
            track_id: 1,
        };
        d.boxes[1] = Detection {
            rect: PixelBox {
                x0: 150.0,
                y0: 40.0,
                x1: 190.0,
                y1: 120.0,
            },
            class: 1,
            score: 0.8,
            track_id: 2,
        };
        let pose = ActorPose {
            source_box: rect,
            theta_image: std::f32::consts::FRAC_PI_2, // facing image up
            x: 1.0,
            y: 2.0,
            status: pose_status::VALID,
            ..Default::default()
        };
        let trail = [(0.0, 0.0), (1.0, 2.0)];
        draw(&mut rgb, w, h, Some(&d), Some(&pose), &trail).unwrap();
        let px = |x: u32, y: u32| {
            let i = ((y * w + x) * 3) as usize;
            [rgb[i], rgb[i + 1], rgb[i + 2]]
        };
        let yellow = [255, 230, 0];
        // The actor's box edge (left side, mid-height) is yellow, the other
        // track's is its own colour, the inside stays black.
        assert_eq!(px(40, 110), yellow);
        assert_eq!(px(150, 80), [255, 127, 14]);
        assert_eq!(px(50, 110), [0, 0, 0]);
        // The arrow leaves the foot (60, 160) upwards, not downwards.
        assert_eq!(px(60, 130), yellow);
        assert_eq!(px(60, 190), [0, 0, 0]);
        // The inset sits in the bottom-right corner and is light; the
        // bottom-left corner is untouched.
        let light = |x0: u32| {
            (x0..x0 + 60)
                .flat_map(|x| (h - 70..h - 10).map(move |y| (x, y)))
                .filter(|&(x, y)| px(x, y).iter().all(|&v| v > 150))
                .count()
        };
        assert!(light(w - 75) > 60 * 60 / 2, "{}", light(w - 75));
        assert_eq!(light(10), 0);
    }
}
