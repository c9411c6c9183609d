//! Multi-object tracker for the detector's boxes: associates detections
//! across frames by IoU with each track's constant-velocity prediction,
//! keeps track ids through short misses (coasting on the prediction), and
//! chooses the filmed actor.
//!
//! ```
//! use hde_vision::tracker::{Tracker, TrackerConfig, Selection, Observation};
//! use hde_shm_types::{ActorClass, PixelBox};
//!
//! let mut t = Tracker::new(TrackerConfig { selection: Selection::Largest, ..Default::default() });
//! let person = |x: f32| Observation {
//!     rect: PixelBox { x0: x, y0: 100.0, x1: x + 40.0, y1: 200.0 },
//!     class: ActorClass::Person,
//!     score: 0.9,
//! };
//! let a = t.update(&[person(100.0)]);
//! let b = t.update(&[person(104.0)]);
//! assert_eq!(a.actor_track_id, b.actor_track_id);
//! ```

use hde_shm_types::{ActorClass, Detection, Detections, PixelBox, MAX_DETECTIONS};

/// How the filmed actor is chosen among the tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Selection {
    /// This track id (none while it is not tracked).
    TrackId(u64),
    /// The largest track of this class.
    Class(ActorClass),
    /// The largest track.
    Largest,
    /// The track closest to the image centre `(cx, cy)`.
    Centre(f32, f32),
}

/// Tracker parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Smallest IoU between a prediction and a detection to associate them.
    pub iou_min: f32,
    /// Frames a track coasts without a detection before it is dropped.
    pub max_misses: u32,
    /// Weight of the newest displacement in the velocity estimate (0–1].
    pub velocity_gain: f32,
    /// How the actor is chosen.
    pub selection: Selection,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            iou_min: 0.2,
            max_misses: 10,
            velocity_gain: 0.5,
            selection: Selection::Largest,
        }
    }
}

/// One detection handed to the tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// The box.
    pub rect: PixelBox,
    /// Its class.
    pub class: ActorClass,
    /// Detector score.
    pub score: f32,
}

/// A tracked object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Stable id (never reused), from 1.
    pub id: u64,
    /// Latest box (the prediction while coasting).
    pub rect: PixelBox,
    /// The last detected box.
    seen: PixelBox,
    /// Class.
    pub class: ActorClass,
    /// Score of the latest detection.
    pub score: f32,
    /// Centre displacement per frame, pixels.
    pub velocity: (f32, f32),
    /// Consecutive frames without a detection.
    pub misses: u32,
}

impl Track {
    fn predicted(&self) -> PixelBox {
        let (dx, dy) = self.velocity;
        PixelBox {
            x0: self.rect.x0 + dx,
            y0: self.rect.y0 + dy,
            x1: self.rect.x1 + dx,
            y1: self.rect.y1 + dy,
        }
    }

    fn area(&self) -> f32 {
        self.rect.width() * self.rect.height()
    }
}

/// Intersection over union of two boxes (0 for malformed ones).
pub fn iou(a: &PixelBox, b: &PixelBox) -> f32 {
    if !a.is_well_formed() || !b.is_well_formed() {
        return 0.0;
    }
    let w = (a.x1.min(b.x1) - a.x0.max(b.x0)).max(0.0);
    let h = (a.y1.min(b.y1) - a.y0.max(b.y0)).max(0.0);
    let inter = w * h;
    let union = a.width() * a.height() + b.width() * b.height() - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

fn centre(b: &PixelBox) -> (f32, f32) {
    (0.5 * (b.x0 + b.x1), 0.5 * (b.y0 + b.y1))
}

/// The tracker.
#[derive(Debug, Clone)]
pub struct Tracker {
    cfg: TrackerConfig,
    tracks: Vec<Track>,
    next_id: u64,
    actor: Option<u64>,
}

impl Tracker {
    /// A tracker without tracks.
    pub fn new(cfg: TrackerConfig) -> Tracker {
        Tracker {
            cfg,
            tracks: Vec::new(),
            next_id: 1,
            actor: None,
        }
    }

    /// Changes how the actor is chosen (from the next update on).
    pub fn set_selection(&mut self, selection: Selection) {
        self.cfg.selection = selection;
    }

    /// The live tracks.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Advances one frame with its detections (malformed boxes are
    /// ignored); returns every track (coasting ones at their prediction)
    /// and the chosen actor, ready for the `detections` service (`meta` is
    /// left for the caller).
    pub fn update(&mut self, observations: &[Observation]) -> Detections {
        let obs: Vec<&Observation> = observations
            .iter()
            .filter(|o| o.rect.is_well_formed())
            .collect();
        // Candidate pairs (track, observation) of the same class, best IoU
        // first; greedy assignment.
        let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
        for (ti, t) in self.tracks.iter().enumerate() {
            let p = t.predicted();
            for (oi, o) in obs.iter().enumerate() {
                if o.class != t.class {
                    continue;
                }
                let v = iou(&p, &o.rect);
                if v >= self.cfg.iou_min {
                    pairs.push((v, ti, oi));
                }
            }
        }
        pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut track_taken = vec![false; self.tracks.len()];
        let mut obs_taken = vec![false; obs.len()];
        let g = self.cfg.velocity_gain.clamp(0.0, 1.0);
        for (_, ti, oi) in pairs {
            if track_taken[ti] || obs_taken[oi] {
                continue;
            }
            track_taken[ti] = true;
            obs_taken[oi] = true;
            let t = &mut self.tracks[ti];
            let o = obs[oi];
            // Displacement since the last detection, per frame.
            let frames = (t.misses + 1) as f32;
            let (c0, c1) = (centre(&t.seen), centre(&o.rect));
            let d = ((c1.0 - c0.0) / frames, (c1.1 - c0.1) / frames);
            t.velocity = (
                t.velocity.0 + g * (d.0 - t.velocity.0),
                t.velocity.1 + g * (d.1 - t.velocity.1),
            );
            t.rect = o.rect;
            t.seen = o.rect;
            t.score = o.score;
            t.misses = 0;
        }
        for (ti, t) in self.tracks.iter_mut().enumerate() {
            if !track_taken[ti] {
                t.rect = t.predicted();
                t.misses += 1;
            }
        }
        let max_misses = self.cfg.max_misses;
        self.tracks.retain(|t| t.misses <= max_misses);
        for (oi, o) in obs.iter().enumerate() {
            if !obs_taken[oi] && self.tracks.len() < MAX_DETECTIONS {
                self.tracks.push(Track {
                    id: self.next_id,
                    rect: o.rect,
                    seen: o.rect,
                    class: o.class,
                    score: o.score,
                    velocity: (0.0, 0.0),
                    misses: 0,
                });
                self.next_id += 1;
            }
        }
        self.choose();
        self.detections()
    }

    /// The boxes of the next frame before its detections are known: every
    /// track coasted one frame on its prediction (as `update(&[])` would),
    /// the actor kept while its track lasts, but no new actor chosen (a
    /// track that replaces it is seen only once its detection is in).
    /// The tracker itself does not move: `update` with the frame's
    /// detections still follows.
    pub fn predict(&self) -> Detections {
        let mut next = self.clone();
        let actor = self.actor;
        next.cfg.selection = Selection::TrackId(0);
        next.actor = None;
        next.update(&[]);
        next.actor = actor.filter(|id| next.tracks.iter().any(|t| t.id == *id));
        next.detections()
    }

    fn choose(&mut self) {
        // A chosen actor stays chosen while it is tracked.
        if let Some(id) = self.actor {
            let wanted = match self.cfg.selection {
                Selection::TrackId(want) => want == id,
                _ => true,
            };
            if wanted && self.tracks.iter().any(|t| t.id == id) {
                return;
            }
        }
        let largest = |it: &mut dyn Iterator<Item = &Track>| {
            it.max_by(|a, b| a.area().total_cmp(&b.area()))
                .map(|t| t.id)
        };
        self.actor = match self.cfg.selection {
            Selection::TrackId(want) => self.tracks.iter().find(|t| t.id == want).map(|t| t.id),
            Selection::Class(c) => largest(&mut self.tracks.iter().filter(|t| t.class == c)),
            Selection::Largest => largest(&mut self.tracks.iter()),
            Selection::Centre(cx, cy) => self
                .tracks
                .iter()
                .min_by(|a, b| {
                    let d = |t: &Track| {
                        let (x, y) = centre(&t.rect);
                        (x - cx).hypot(y - cy)
                    };
                    d(a).total_cmp(&d(b))
                })
                .map(|t| t.id),
        };
    }

    fn detections(&self) -> Detections {
        let mut d = Detections {
            count: self.tracks.len().min(MAX_DETECTIONS) as u32,
            ..Default::default()
        };
        for (i, t) in self.tracks.iter().take(MAX_DETECTIONS).enumerate() {
            d.boxes[i] = Detection {
                rect: t.rect,
                class: t.class as u32,
                score: t.score,
                track_id: t.id,
            };
            if Some(t.id) == self.actor {
                d.actor_index = i as i32;
                d.actor_track_id = t.id;
            }
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn person(x: f32, y: f32) -> Observation {
        Observation {
            rect: PixelBox {
                x0: x,
                y0: y,
                x1: x + 30.0,
                y1: y + 80.0,
            },
            class: ActorClass::Person,
            score: 0.9,
        }
    }

    fn id_near(d: &Detections, x: f32) -> u64 {
        d.valid()
            .iter()
            .min_by(|a, b| (a.rect.x0 - x).abs().total_cmp(&(b.rect.x0 - x).abs()))
            .map(|b| b.track_id)
            .unwrap()
    }

    #[test]
    fn iou_of_known_boxes() {
        let a = PixelBox {
            x0: 0.0,
            y0: 0.0,
            x1: 10.0,
            y1: 10.0,
        };
        let b = PixelBox {
            x0: 5.0,
            y0: 0.0,
            x1: 15.0,
            y1: 10.0,
        };
        assert!((iou(&a, &b) - 50.0 / 150.0).abs() < 1e-6);
        assert_eq!(
            iou(
                &a,
                &PixelBox {
                    x0: 20.0,
                    y0: 0.0,
                    x1: 30.0,
                    y1: 10.0
                }
            ),
            0.0
        );
        assert_eq!(iou(&a, &PixelBox { x0: f32::NAN, ..a }), 0.0);
    }

    #[test]
    fn two_walkers_crossing_keep_their_ids() {
        // A walks right, B walks left, 4 px per frame, crossing at x ≈ 200
        // with overlapping boxes; the velocity prediction keeps them apart.
        let mut t = Tracker::new(TrackerConfig::default());
        let (mut a_id, mut b_id) = (0, 0);
        for k in 0..100 {
            let (ax, bx) = (100.0 + 4.0 * k as f32, 300.0 - 4.0 * k as f32);
            let d = t.update(&[person(ax, 100.0), person(bx, 104.0)]);
            let (ia, ib) = (id_near(&d, ax), id_near(&d, bx));
            if k == 0 {
                (a_id, b_id) = (ia, ib);
                assert_ne!(a_id, b_id);
            } else if (ax - bx).abs() > 8.0 {
                assert_eq!((ia, ib), (a_id, b_id), "frame {k}: ids switched");
            }
        }
        assert_eq!(t.tracks().len(), 2, "no spurious tracks");
    }

    #[test]
    fn a_short_miss_keeps_the_id_and_a_long_one_ends_the_track() {
        let mut t = Tracker::new(TrackerConfig {
            max_misses: 5,
            ..Default::default()
        });
        let first = t.update(&[person(100.0, 100.0)]).actor_track_id;
        for k in 1..10 {
            t.update(&[person(100.0 + 5.0 * k as f32, 100.0)]);
        }
        // Hidden for 4 frames (it keeps walking), then seen again.
        for _ in 0..4 {
            let d = t.update(&[]);
            assert_eq!(d.actor_track_id, first, "coasting track stays the actor");
        }
        let back = t.update(&[person(100.0 + 5.0 * 14.0, 100.0)]);
        assert_eq!(back.actor_track_id, first, "same id after a 4-frame miss");
        // Gone for longer than max_misses: a new id when it comes back.
        for _ in 0..7 {
            t.update(&[]);
        }
        assert!(t.tracks().is_empty());
        let again = t.update(&[person(400.0, 100.0)]).actor_track_id;
        assert!(again > first, "ids are never reused");
    }

    #[test]
    fn selection_policies_choose_as_configured_and_stick() {
        let car = Observation {
            rect: PixelBox {
                x0: 400.0,
                y0: 300.0,
                x1: 560.0,
                y1: 380.0,
            },
            class: ActorClass::Car,
            score: 0.8,
        };
        let small = person(300.0, 200.0);
        let frame = [small, car];
        let pick = |sel| {
            let mut t = Tracker::new(TrackerConfig {
                selection: sel,
                ..Default::default()
            });
            let d = t.update(&frame);
            d.actor().map(|a| ActorClass::from_u32(a.class))
        };
        assert_eq!(pick(Selection::Largest), Some(ActorClass::Car));
        assert_eq!(
            pick(Selection::Class(ActorClass::Person)),
            Some(ActorClass::Person)
        );
        assert_eq!(
            pick(Selection::Centre(320.0, 240.0)),
            Some(ActorClass::Person)
        );
        assert_eq!(pick(Selection::TrackId(2)), Some(ActorClass::Car));
        assert_eq!(pick(Selection::TrackId(9)), None);
        // Largest sticks to its choice when another grows bigger.
        let mut t = Tracker::new(TrackerConfig::default());
        let chosen = t.update(&frame).actor_track_id;
        let big = Observation {
            rect: PixelBox {
                x0: 280.0,
                y0: 150.0,
                x1: 380.0,
                y1: 450.0,
            },
            ..small
        };
        let d = t.update(&[big, car]);
        assert_eq!(d.actor_track_id, chosen);
    }

    #[test]
    fn malformed_boxes_never_become_tracks() {
        let mut t = Tracker::new(TrackerConfig::default());
        let bad = Observation {
            rect: PixelBox {
                x0: f32::NAN,
                y0: 0.0,
                x1: 10.0,
                y1: 10.0,
            },
            ..person(0.0, 0.0)
        };
        let d = t.update(&[bad, person(50.0, 50.0)]);
        assert_eq!(d.count, 1);
        assert!(d.valid().iter().all(|b| b.rect.is_well_formed()));
    }

    #[test]
    fn a_prediction_coasts_the_tracks_keeps_the_actor_and_moves_nothing() {
        let mut t = Tracker::new(TrackerConfig {
            selection: Selection::Largest,
            max_misses: 2,
            ..Default::default()
        });
        t.update(&[person(100.0, 100.0)]);
        let d = t.update(&[person(104.0, 100.0)]);
        let actor = d.actor_track_id;
        let before = t.clone();
        let p = t.predict();
        // One frame on at the track's velocity, the same actor, nothing moved.
        assert_eq!(p.actor_track_id, actor);
        assert!(p.valid()[0].rect.x0 > d.valid()[0].rect.x0);
        assert_eq!(t.tracks(), before.tracks());
        assert_eq!(t.update(&[]).valid()[0].rect, p.valid()[0].rect);
        // The actor's track ends in the prediction (its third miss) while
        // another is tracked: the prediction chooses no one; the update
        // with the frame's detections does.
        t.update(&[person(400.0, 100.0)]);
        assert_eq!(t.tracks().len(), 2);
        let p = t.predict();
        assert_eq!((p.actor_track_id, p.actor_index, p.count), (0, -1, 1));
        let d = t.update(&[person(401.0, 100.0)]);
        assert_ne!(d.actor_track_id, 0);
        assert_ne!(d.actor_track_id, actor);
    }
}
