//! Detection quality of one run against another on the same frames.

use std::collections::BTreeSet;

use hde_shm_types::PixelBox;
use hde_vision::tracker::iou;
use serde::Serialize;

use super::FrameFound;

/// IoU at which two boxes count as the same person.
pub const MATCH_IOU: f32 = 0.5;

/// Boxes of `a` matched one to one to boxes of `b` at IoU ≥ [`MATCH_IOU`]
/// (greedy, best pair first).
pub fn matched(a: &[PixelBox], b: &[PixelBox]) -> usize {
    let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            let v = iou(x, y);
            if v >= MATCH_IOU {
                pairs.push((v, i, j));
            }
        }
    }
    pairs.sort_by(|p, q| q.0.total_cmp(&p.0));
    let (mut ta, mut tb) = (vec![false; a.len()], vec![false; b.len()]);
    let mut n = 0;
    for (_, i, j) in pairs {
        if !ta[i] && !tb[j] {
            (ta[i], tb[j]) = (true, true);
            n += 1;
        }
    }
    n
}

/// Detection quality of a run against a reference run on the same frames.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Quality {
    /// Frames compared.
    pub frames: usize,
    /// Person boxes the detector found, on the frames both detected.
    pub persons_detected: usize,
    /// The reference's, on the same frames.
    pub reference_detected: usize,
    /// Of those, matched to the reference's box for box.
    pub detected_matched: usize,
    /// Person boxes published on every frame (tracks, coasting included).
    pub persons_tracked: usize,
    /// The reference's.
    pub reference_tracked: usize,
    /// Of those, matched to the reference's box for box.
    pub tracked_matched: usize,
    /// Person tracks started.
    pub person_tracks: usize,
    /// The reference's.
    pub reference_tracks: usize,
    /// Times the chosen actor's track changed between frames with one.
    pub actor_switches: usize,
    /// The reference's.
    pub reference_switches: usize,
    /// Frames that became a pose.
    pub poses: usize,
    /// The reference's.
    pub reference_poses: usize,
}

impl Quality {
    /// The Markdown table row of run `name`: each figure with the
    /// reference's in brackets, in the columns `persons detected (ref) |
    /// matched | tracked (ref) | matched | person tracks (ref) | actor
    /// switches (ref) | poses (ref)`.
    pub fn markdown_row(&self, name: &str) -> String {
        format!(
            "| {name} | {} ({}) | {} | {} ({}) | {} | {} ({}) | {} ({}) | {} ({}) |",
            self.persons_detected,
            self.reference_detected,
            self.detected_matched,
            self.persons_tracked,
            self.reference_tracked,
            self.tracked_matched,
            self.person_tracks,
            self.reference_tracks,
            self.actor_switches,
            self.reference_switches,
            self.poses,
            self.reference_poses
        )
    }
}

fn switches(found: &[FrameFound]) -> usize {
    let actors: Vec<u64> = found.iter().map(|f| f.actor).filter(|&a| a != 0).collect();
    actors.windows(2).filter(|w| w[0] != w[1]).count()
}

fn tracks(found: &[FrameFound]) -> usize {
    found
        .iter()
        .flat_map(|f| f.tracked.iter().map(|t| t.0))
        .collect::<BTreeSet<_>>()
        .len()
}

/// Compares `run` with `reference` frame by frame.
pub fn quality(run: &[FrameFound], reference: &[FrameFound]) -> Quality {
    let mut q = Quality {
        frames: run.len().min(reference.len()),
        person_tracks: tracks(run),
        reference_tracks: tracks(reference),
        actor_switches: switches(run),
        reference_switches: switches(reference),
        ..Default::default()
    };
    for (a, r) in run.iter().zip(reference) {
        if let (Some(da), Some(dr)) = (&a.detected, &r.detected) {
            q.persons_detected += da.len();
            q.reference_detected += dr.len();
            q.detected_matched += matched(da, dr);
        }
        let ta: Vec<PixelBox> = a.tracked.iter().map(|t| t.1).collect();
        let tr: Vec<PixelBox> = r.tracked.iter().map(|t| t.1).collect();
        q.persons_tracked += ta.len();
        q.reference_tracked += tr.len();
        q.tracked_matched += matched(&ta, &tr);
        q.poses += usize::from(a.pose);
        q.reference_poses += usize::from(r.pose);
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x: f32) -> PixelBox {
        PixelBox {
            x0: x,
            y0: 0.0,
            x1: x + 10.0,
            y1: 30.0,
        }
    }

    fn frame(detected: Option<&[f32]>, tracked: &[(u64, f32)], actor: u64) -> FrameFound {
        FrameFound {
            detected: detected.map(|d| d.iter().map(|&x| b(x)).collect()),
            tracked: tracked.iter().map(|&(id, x)| (id, b(x))).collect(),
            actor,
            pose: actor != 0,
        }
    }

    #[test]
    fn boxes_are_matched_one_to_one_at_half_overlap() {
        // 2 px off: IoU 8/12; 6 px off: 4/16, no match; one box takes one.
        assert_eq!(matched(&[b(0.0)], &[b(2.0)]), 1);
        assert_eq!(matched(&[b(0.0)], &[b(6.0)]), 0);
        assert_eq!(matched(&[b(0.0), b(1.0)], &[b(0.5)]), 1);
        assert_eq!(matched(&[], &[b(0.0)]), 0);
    }

    #[test]
    fn quality_counts_persons_tracks_switches_and_poses_against_the_reference() {
        let reference = [
            frame(Some(&[0.0, 50.0]), &[(1, 0.0), (2, 50.0)], 1),
            frame(Some(&[1.0, 51.0]), &[(1, 1.0), (2, 51.0)], 1),
            frame(Some(&[2.0]), &[(1, 2.0), (2, 52.0)], 1),
        ];
        let run = [
            frame(Some(&[0.0]), &[(1, 0.0)], 1),
            frame(None, &[(1, 1.0), (3, 51.0)], 3),
            frame(Some(&[2.0, 80.0]), &[(1, 2.0), (3, 52.0)], 1),
        ];
        let q = quality(&run, &reference);
        assert_eq!(q.frames, 3);
        // Only frames both detected: 0 and 2.
        assert_eq!((q.persons_detected, q.reference_detected), (3, 3));
        assert_eq!(q.detected_matched, 2);
        assert_eq!((q.persons_tracked, q.reference_tracked), (5, 6));
        assert_eq!(q.tracked_matched, 5);
        assert_eq!((q.person_tracks, q.reference_tracks), (2, 2));
        assert_eq!((q.actor_switches, q.reference_switches), (2, 0));
        assert_eq!((q.poses, q.reference_poses), (3, 3));
        assert_eq!(quality(&reference, &reference).detected_matched, 5);
    }
}
