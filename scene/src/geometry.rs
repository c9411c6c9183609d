//! Actor geometry: articulated boxes with per-face colours (rendered as
//! boxes, or in the [`Look::Street`](crate::Look::Street) look as the
//! ellipsoids inscribed in them).
//!
//! A person faces +x in its own frame: feet and nose point forward, the face
//! (skin, eyes) is on the front of the head and hair, of a colour that stands
//! out from the skin, covers the back; arms and legs swing in opposition with
//! the gait phase, knees bend backwards (most while the leg swings through)
//! and elbows forwards, as in a human gait. A car faces +x: white
//! headlights and a windscreen at the front, red tail lights at the back.

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::{motion::ActorState, rand_range, ActorKind};

/// RGB colour, 0–255.
pub type Rgb = [f32; 3];

/// One rigid box of an actor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Part {
    /// Centre in the world.
    pub centre: Point3<f64>,
    /// Orientation in the world.
    pub rotation: UnitQuaternion<f64>,
    /// Half extents along the part's own axes.
    pub half: Vector3<f64>,
    /// Colours of the faces +x, −x, +y, −y, +z, −z (of a round part: of
    /// the surface whose normal points most along each axis).
    pub colors: [Rgb; 6],
    /// Rendered as the ellipsoid inscribed in the box instead of the box
    /// (whose half extents are then [`ROUND_SCALE`] × the block's).
    pub round: bool,
}

/// A round part's box is its block's scaled by this, so that the inscribed
/// ellipsoid has the block's silhouette area (π/4 of the box's: 1/√(π/4));
/// neighbouring limb segments then overlap at the joints instead of
/// narrowing to points.
pub const ROUND_SCALE: f64 = 1.128;

impl Part {
    /// The eight corners in the world.
    pub fn corners(&self) -> [Point3<f64>; 8] {
        let mut out = [Point3::origin(); 8];
        for (i, c) in out.iter_mut().enumerate() {
            let s = Vector3::new(
                if i & 1 == 0 { -1.0 } else { 1.0 },
                if i & 2 == 0 { -1.0 } else { 1.0 },
                if i & 4 == 0 { -1.0 } else { 1.0 },
            );
            *c = self.centre + self.rotation * self.half.component_mul(&s);
        }
        out
    }
}

/// How an actor looks; fixed for a sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Appearance {
    /// The actor.
    pub kind: ActorKind,
    /// Overall size factor (person height / 1.75 m, car length / 4.4 m).
    pub scale: f64,
    /// Person: shirt; car: body.
    pub primary: Rgb,
    /// Person: trousers; car: cabin roof.
    pub secondary: Rgb,
    /// Person: skin.
    pub skin: Rgb,
    /// Person: hair.
    pub hair: Rgb,
    /// Person: shoes; car: tyres.
    pub shoes: Rgb,
    /// What the [`Look::Street`](crate::Look::Street) look adds (nothing
    /// in the default look).
    pub dress: Dress,
}

/// The street look's additions to an actor.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Dress {
    /// Parts are ellipsoids (persons of the street look), not boxes.
    pub round: bool,
    /// A coat over the shirt: its colour (also the torso's and sleeves'),
    /// its skirt hanging over the thighs.
    pub coat: Option<Rgb>,
    /// A backpack on the back (−x): its colour.
    pub backpack: Option<Rgb>,
    /// A brimmed hat: its colour.
    pub hat: Option<Rgb>,
}

pub(crate) fn color(rng: &mut ChaCha8Rng, palette: &[Rgb]) -> Rgb {
    let base = palette[rng.random_range(0..palette.len())];
    let j = |c: f32, rng: &mut ChaCha8Rng| (c * rand_range(rng, 0.8, 1.2) as f32).clamp(0.0, 255.0);
    [j(base[0], rng), j(base[1], rng), j(base[2], rng)]
}

const CLOTHES: &[Rgb] = &[
    [200.0, 30.0, 30.0],
    [30.0, 60.0, 180.0],
    [40.0, 140.0, 60.0],
    [230.0, 200.0, 40.0],
    [240.0, 240.0, 240.0],
    [30.0, 30.0, 35.0],
    [120.0, 60.0, 160.0],
    [230.0, 120.0, 30.0],
    [90.0, 90.0, 100.0],
];
const TROUSERS: &[Rgb] = &[
    [35.0, 45.0, 90.0],
    [30.0, 30.0, 30.0],
    [110.0, 95.0, 70.0],
    [70.0, 70.0, 75.0],
    [150.0, 130.0, 100.0],
];
pub(crate) const SKIN: &[Rgb] = &[
    [240.0, 200.0, 170.0],
    [200.0, 150.0, 110.0],
    [140.0, 95.0, 65.0],
    [90.0, 60.0, 40.0],
];
const HAIR: &[Rgb] = &[
    [30.0, 20.0, 15.0],
    [90.0, 60.0, 30.0],
    [200.0, 170.0, 90.0],
    [120.0, 120.0, 120.0],
    [205.0, 205.0, 200.0],
];

/// Least colour distance (RGB, 0–255) between a person's skin and hair, so
/// that the face (front) and the back of the head differ: with the palettes
/// alone, dark skin under dark hair or fair skin under blond hair made the
/// two sides of the head the same colour, and such persons were the ones the
/// heading regressor confused front and back on most.
const HAIR_SKIN_CONTRAST: f32 = 80.0;

/// The un-jittered palette hairs a skin may get lie this much farther from
/// it than [`HAIR_SKIN_CONTRAST`], so most jittered draws keep the bound.
const HAIR_PALETTE_MARGIN: f32 = 1.25;

fn distance(a: Rgb, b: Rgb) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f32>()
        .sqrt()
}

/// A hair colour that stands out from `skin` by [`HAIR_SKIN_CONTRAST`].
pub(crate) fn hair_for(skin: Rgb, rng: &mut ChaCha8Rng) -> Rgb {
    let apart: Vec<Rgb> = HAIR
        .iter()
        .copied()
        .filter(|&h| distance(h, skin) >= HAIR_SKIN_CONTRAST * HAIR_PALETTE_MARGIN)
        .collect();
    // Every skin tone has palette hairs far from it (a unit test checks);
    // the fallbacks keep the function total regardless.
    let palette = if apart.is_empty() { HAIR } else { &apart[..] };
    for _ in 0..8 {
        let hair = color(rng, palette);
        if distance(hair, skin) >= HAIR_SKIN_CONTRAST {
            return hair;
        }
    }
    // Eight jittered draws all too close: the un-jittered colour farthest
    // from the skin (beyond the margin when `apart` is not empty).
    palette
        .iter()
        .copied()
        .max_by(|a, b| distance(*a, skin).total_cmp(&distance(*b, skin)))
        .unwrap_or(HAIR[0])
}

const CAR: &[Rgb] = &[
    [200.0, 20.0, 20.0],
    [20.0, 40.0, 160.0],
    [230.0, 230.0, 230.0],
    [25.0, 25.0, 25.0],
    [150.0, 150.0, 160.0],
    [30.0, 110.0, 50.0],
    [220.0, 180.0, 30.0],
];

impl Appearance {
    /// A random appearance for `kind`.
    pub fn random(kind: ActorKind, rng: &mut ChaCha8Rng) -> Appearance {
        match kind {
            ActorKind::Person => {
                let scale = rand_range(rng, 0.9, 1.08);
                let primary = color(rng, CLOTHES);
                let secondary = color(rng, TROUSERS);
                let skin = color(rng, SKIN);
                Appearance {
                    kind,
                    scale,
                    primary,
                    secondary,
                    skin,
                    hair: hair_for(skin, rng),
                    shoes: color(
                        rng,
                        &[
                            [20.0, 20.0, 20.0],
                            [230.0, 230.0, 230.0],
                            [110.0, 60.0, 30.0],
                        ],
                    ),
                    dress: Dress::default(),
                }
            }
            ActorKind::Car => {
                let body = color(rng, CAR);
                Appearance {
                    kind,
                    scale: rand_range(rng, 0.9, 1.1),
                    primary: body,
                    secondary: body,
                    skin: [0.0; 3],
                    hair: [0.0; 3],
                    shoes: [20.0, 20.0, 20.0],
                    dress: Dress::default(),
                }
            }
        }
    }
}

/// Builds parts in an actor's local frame (x forward, z up, origin at the
/// ground centre) and places them in the world.
struct Builder {
    origin: Translation3<f64>,
    yaw: UnitQuaternion<f64>,
    parts: Vec<Part>,
    round: bool,
}

impl Builder {
    /// A box centred at `c` (local), rotated by `r` (local), half size `h`.
    fn add(&mut self, c: Vector3<f64>, r: UnitQuaternion<f64>, h: Vector3<f64>, colors: [Rgb; 6]) {
        let h = if self.round { h * ROUND_SCALE } else { h };
        self.parts.push(Part {
            centre: self.origin * Point3::from(self.yaw * c),
            rotation: self.yaw * r,
            half: h,
            colors,
            round: self.round,
        });
    }

    /// A limb segment: a box of length `len` and half width `half` hanging
    /// from the joint `from` along its own −z, pitched by `r`; returns the
    /// joint at its far end.
    fn segment(
        &mut self,
        from: Vector3<f64>,
        r: UnitQuaternion<f64>,
        len: f64,
        half: f64,
        color: Rgb,
    ) -> Vector3<f64> {
        let down = r * Vector3::new(0.0, 0.0, -len);
        self.add(
            from + down / 2.0,
            r,
            Vector3::new(half, half, len / 2.0),
            uniform(color),
        );
        from + down
    }
}

fn uniform(c: Rgb) -> [Rgb; 6] {
    [c; 6]
}

/// The parts of `actor` in the world.
pub(crate) fn parts(actor: &ActorState, look: &Appearance) -> Vec<Part> {
    let mut b = Builder {
        origin: Translation3::new(actor.x, actor.y, 0.0),
        yaw: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), actor.heading),
        parts: Vec::with_capacity(24),
        round: look.dress.round,
    };
    match actor.kind {
        ActorKind::Person => person(&mut b, actor, look),
        ActorKind::Car => car(&mut b, actor, look),
    }
    b.parts
}

/// Knee flexion of a leg whose hip angle is `swing · sin(phase) · sign`
/// (positive swings the leg backwards): a little while the leg bears weight,
/// most while it swings forwards (the hip angle decreasing), none when the
/// person stands (`swing` = 0).
fn knee_flexion(swing: f64, phase: f64, sign: f64) -> f64 {
    swing * (0.3 + 1.6 * (-sign * phase.cos()).max(0.0))
}

fn person(b: &mut Builder, actor: &ActorState, look: &Appearance) {
    let k = look.scale;
    let swing = actor.swing * actor.phase.sin();
    let (thigh, shin) = (0.44 * k, 0.38 * k);
    let pitch = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::y_axis(), a);
    let none = UnitQuaternion::identity();
    // (hip angle, knee flexion) of each leg; a positive angle swings the
    // part backwards.
    let legs = [1.0, -1.0].map(|phase_sign| {
        (
            swing * phase_sign,
            knee_flexion(actor.swing, actor.phase, phase_sign),
        )
    });
    // The stance foot touches the ground: the hip sits as high as the longer
    // vertical reach of the two legs.
    let reach = |(a, knee): (f64, f64)| thigh * a.cos() + shin * (a + knee).cos();
    let hip_z = reach(legs[0]).max(reach(legs[1])) + 0.06 * k;
    for (side, (a, knee)) in [1.0, -1.0].into_iter().zip(legs) {
        let hip = Vector3::new(0.0, 0.1 * k * side, hip_z);
        let knee_at = b.segment(hip, pitch(a), thigh, 0.075 * k, look.secondary);
        let r = pitch(a + knee);
        let ankle = b.segment(knee_at, r, shin, 0.065 * k, look.secondary);
        // Foot: longer forward than back, so the front is visible.
        b.add(
            ankle + r * Vector3::new(0.07 * k, 0.0, -0.03 * k),
            r,
            Vector3::new(0.13, 0.055, 0.03) * k,
            uniform(look.shoes),
        );
    }
    let torso_z = hip_z + 0.29 * k;
    b.add(
        Vector3::new(0.0, 0.0, torso_z),
        none,
        Vector3::new(0.12, 0.2, 0.3) * k,
        uniform(look.primary),
    );
    let shoulder_z = hip_z + 0.56 * k;
    // Elbows bend forwards, a little more when walking.
    let elbow = 0.3 + 0.6 * actor.swing;
    for (side, phase_sign) in [(1.0, -1.0), (-1.0, 1.0)] {
        let a = swing * phase_sign * 0.8;
        let shoulder = Vector3::new(0.0, 0.26 * k * side, shoulder_z);
        let elbow_at = b.segment(shoulder, pitch(a), 0.3 * k, 0.05 * k, look.primary);
        let r = pitch(a - elbow);
        let wrist = b.segment(elbow_at, r, 0.3 * k, 0.045 * k, look.primary);
        b.add(
            wrist + r * Vector3::new(0.0, 0.0, -0.04 * k),
            r,
            Vector3::new(0.045, 0.04, 0.05) * k,
            uniform(look.skin),
        );
    }
    let head_z = shoulder_z + 0.19 * k;
    let mut head = uniform(look.hair);
    head[0] = look.skin; // face forward
    head[2] = look.skin; // ears
    head[3] = look.skin;
    b.add(
        Vector3::new(0.0, 0.0, head_z),
        none,
        Vector3::new(0.1, 0.09, 0.12) * k,
        head,
    );
    // Hair cap on top, slightly behind.
    b.add(
        Vector3::new(-0.015 * k, 0.0, head_z + 0.12 * k),
        none,
        Vector3::new(0.105, 0.095, 0.02) * k,
        uniform(look.hair),
    );
    // Eyes and nose on the face.
    for side in [1.0, -1.0] {
        b.add(
            Vector3::new(0.1 * k, 0.04 * k * side, head_z + 0.03 * k),
            none,
            Vector3::new(0.008, 0.018, 0.014) * k,
            uniform([25.0, 25.0, 30.0]),
        );
    }
    let nose = [look.skin[0] * 0.85, look.skin[1] * 0.8, look.skin[2] * 0.8];
    b.add(
        Vector3::new(0.115 * k, 0.0, head_z - 0.01 * k),
        none,
        Vector3::new(0.02, 0.018, 0.03) * k,
        uniform(nose),
    );
    dress(
        b,
        look,
        Heights {
            hip: hip_z,
            torso: torso_z,
            shoulder: shoulder_z,
            head: head_z,
        },
    );
}

/// Heights above the ground of a person's joints and parts (metres).
struct Heights {
    hip: f64,
    torso: f64,
    shoulder: f64,
    head: f64,
}

/// What the street look adds to a person (`street.rs`): shoulders under the
/// rounded torso, a coat's skirt, a hat, a backpack.
fn dress(b: &mut Builder, look: &Appearance, at: Heights) {
    let k = look.scale;
    let none = UnitQuaternion::identity();
    if look.dress.round {
        // Shoulders: without them the rounded torso is an egg.
        b.add(
            Vector3::new(0.0, 0.0, at.shoulder - 0.04 * k),
            none,
            Vector3::new(0.11, 0.25, 0.07) * k,
            uniform(look.primary),
        );
    }
    if let Some(coat) = look.dress.coat {
        // The coat's skirt, from the waist over the upper thighs.
        b.add(
            Vector3::new(0.0, 0.0, at.hip - 0.1 * k),
            none,
            Vector3::new(0.135, 0.215, 0.17) * k,
            uniform(coat),
        );
    }
    if let Some(hat) = look.dress.hat {
        // Crown over the hair cap, a brim all round.
        b.add(
            Vector3::new(-0.005 * k, 0.0, at.head + 0.15 * k),
            none,
            Vector3::new(0.1, 0.095, 0.06) * k,
            uniform(hat),
        );
        b.add(
            Vector3::new(0.0, 0.0, at.head + 0.1 * k),
            none,
            Vector3::new(0.16, 0.15, 0.012) * k,
            uniform(hat),
        );
    }
    if let Some(pack) = look.dress.backpack {
        b.add(
            Vector3::new(-0.17 * k, 0.0, at.torso + 0.06 * k),
            none,
            Vector3::new(0.07, 0.16, 0.2) * k,
            uniform(pack),
        );
    }
}

fn car(b: &mut Builder, actor: &ActorState, look: &Appearance) {
    let k = look.scale;
    let none = UnitQuaternion::identity();
    let body = look.primary;
    b.add(
        Vector3::new(0.0, 0.0, 0.67 * k),
        none,
        Vector3::new(2.2, 0.9, 0.37) * k,
        uniform(body),
    );
    let glass = [40.0, 55.0, 70.0];
    let mut cabin = uniform(glass);
    cabin[4] = look.secondary; // roof
    cabin[1] = [60.0, 70.0, 85.0]; // rear window, lighter than the windscreen
    b.add(
        Vector3::new(-0.35 * k, 0.0, 1.3 * k),
        none,
        Vector3::new(1.1, 0.78, 0.26) * k,
        cabin,
    );
    // Wheels (rotating boxes read as wheels at drone distances).
    let spin = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), actor.phase);
    for (x, y) in [(1.4, 0.86), (1.4, -0.86), (-1.4, 0.86), (-1.4, -0.86)] {
        b.add(
            Vector3::new(x * k, y * k, 0.32 * k),
            spin,
            Vector3::new(0.3, 0.11, 0.3) * k,
            uniform(look.shoes),
        );
    }
    // Headlights (front, +x) and tail lights (back).
    for y in [0.6, -0.6] {
        b.add(
            Vector3::new(2.2 * k, y * k, 0.8 * k),
            none,
            Vector3::new(0.03, 0.2, 0.08) * k,
            uniform([255.0, 250.0, 210.0]),
        );
        b.add(
            Vector3::new(-2.2 * k, y * k, 0.85 * k),
            none,
            Vector3::new(0.03, 0.2, 0.07) * k,
            uniform([210.0, 20.0, 20.0]),
        );
    }
    // Dark grille between the headlights.
    b.add(
        Vector3::new(2.2 * k, 0.0, 0.6 * k),
        none,
        Vector3::new(0.025, 0.35, 0.08) * k,
        uniform([30.0, 30.0, 30.0]),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;

    fn walker(phase: f64, swing: f64) -> ActorState {
        ActorState {
            kind: ActorKind::Person,
            x: 0.0,
            y: 0.0,
            heading: 0.0,
            speed: 1.4,
            phase,
            swing,
        }
    }

    fn look(seed: u64) -> Appearance {
        Appearance::random(ActorKind::Person, &mut ChaCha8Rng::seed_from_u64(seed))
    }

    // Part order of `person`: per leg thigh, shin, foot; torso; per arm
    // upper arm, forearm, hand; head, hair cap, eyes, nose.
    const SHINS: [usize; 2] = [1, 4];
    const FEET: [usize; 2] = [2, 5];
    const HANDS: [usize; 2] = [9, 12];

    #[test]
    fn every_skin_tone_has_a_hair_colour_that_stands_out() {
        for skin in SKIN {
            let far = HAIR
                .iter()
                .filter(|&&h| distance(h, *skin) >= HAIR_SKIN_CONTRAST * HAIR_PALETTE_MARGIN)
                .count();
            assert!(far >= 2, "skin {skin:?} has {far} contrasting hair colours");
        }
    }

    proptest! {
        #[test]
        fn hair_never_matches_the_skin(seed in any::<u64>()) {
            let l = look(seed);
            prop_assert!(distance(l.hair, l.skin) >= HAIR_SKIN_CONTRAST,
                "skin {:?} hair {:?}", l.skin, l.hair);
        }

        #[test]
        fn a_walking_person_stands_on_its_lowest_foot_with_knees_bent_back(
            phase in 0.0..std::f64::consts::TAU,
            swing in 0.0..0.55f64,
            seed in 0u64..64,
        ) {
            let l = look(seed);
            let parts = parts(&walker(phase, swing), &l);
            // The lower foot's sole is on the ground (within its own tilt).
            let lowest = FEET.iter().map(|&f| parts[f].centre.z).fold(f64::INFINITY, f64::min);
            prop_assert!((0.0..=0.06 * l.scale).contains(&lowest), "lowest foot at {lowest} m");
            for (side, &s) in SHINS.iter().enumerate() {
                // Knees bend backwards only: each shin is pitched at least as far
                // back as its thigh.
                let tilt = |p: &Part| (p.rotation * Vector3::z()).x;
                prop_assert!(tilt(&parts[s]) >= tilt(&parts[s - 1]) - 1e-9, "leg {side}");
            }
            // Elbows bend forwards: the arms swing in opposition about a
            // point ahead of the shoulder line.
            let hands = HANDS.iter().map(|&h| parts[h].centre.x).sum::<f64>() / 2.0;
            prop_assert!(hands > 0.05 * l.scale, "hands' mean x = {hands}");
        }
    }

    #[test]
    fn a_dressed_person_is_round_with_its_extras_after_the_blocks_parts() {
        let plain = look(3);
        let blocks = parts(&walker(1.0, 0.4), &plain);
        assert!(blocks.iter().all(|p| !p.round));
        let dressed = Appearance {
            dress: Dress {
                round: true,
                coat: Some([1.0; 3]),
                backpack: Some([2.0; 3]),
                hat: Some([3.0; 3]),
            },
            ..plain
        };
        let round = parts(&walker(1.0, 0.4), &dressed);
        // Shoulders, the coat's skirt, the hat's crown and brim, the pack.
        assert_eq!(round.len(), blocks.len() + 5);
        for (r, b) in round.iter().zip(&blocks) {
            assert!(r.round);
            assert_eq!((r.centre, r.rotation), (b.centre, b.rotation));
            assert!((r.half - b.half * ROUND_SCALE).norm() < 1e-12);
        }
        let colour = |i: usize| round[blocks.len() + i].colors[0];
        assert_eq!(
            [colour(1), colour(2), colour(3), colour(4)],
            [[1.0; 3], [3.0; 3], [3.0; 3], [2.0; 3]]
        );
    }

    #[test]
    fn the_leg_swinging_forwards_bends_its_knee_most_and_a_standing_one_not_at_all() {
        // phase π: the +1 leg's hip angle sin(phase) is decreasing (swinging
        // forwards), the −1 leg bears weight.
        let swing = 0.45;
        let forwards = knee_flexion(swing, std::f64::consts::PI, 1.0);
        let stance = knee_flexion(swing, std::f64::consts::PI, -1.0);
        assert!(forwards > 0.8 && stance < 0.15, "{forwards} {stance}");
        assert_eq!(knee_flexion(0.0, 1.0, 1.0), 0.0);
        let standing = parts(&walker(0.0, 0.0), &look(1));
        for &s in &SHINS {
            assert!((standing[s].rotation * Vector3::z()).x.abs() < 1e-12);
        }
    }
}
