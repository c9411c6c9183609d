//! The street look ([`Look::Street`](crate::Look::Street)): persons as
//! people in a street look, not as toys.
//!
//! The default look's persons are boxes in saturated shirts, alone on the
//! ground. Real crops (a plaza seen from above, a 1906 street) show rounded
//! bodies in dark, grey, beige and denim clothes, coats over the thighs,
//! bags, and other people beside the one in the box. This look draws the
//! same articulated skeleton and gait (`geometry.rs`) with:
//!
//! * every part of a person as the ellipsoid inscribed in its box;
//! * clothes from a muted street palette (a few bright ones stay);
//! * a coat (its colour on the torso and sleeves, a skirt over the upper
//!   thighs) on 35 % of persons, a backpack on 25 %, a brimmed hat on 20 %
//!   (as on nearly every man of a 1906 street);
//! * a companion on 40 % of person sequences: a second street person
//!   0.7–2 m away, walking beside the actor (heading within ±20°, its own
//!   gait phase). It is drawn, but it is not the actor: the box and the
//!   labels stay the actor's, so it only shows where it overlaps the box,
//!   as neighbours do in a real detector's boxes.
//!
//! Cars keep the default look's boxes and colours.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::geometry::{color, hair_for, Appearance, Dress, Rgb, SKIN};
use crate::motion::ActorState;
use crate::{rand_range, ActorKind};

/// Street clothes: mostly dark, grey, beige, brown and denim; a few bright.
const STREET_TOPS: &[Rgb] = &[
    [28.0, 28.0, 32.0],
    [55.0, 55.0, 60.0],
    [95.0, 95.0, 100.0],
    [150.0, 150.0, 150.0],
    [215.0, 212.0, 205.0],
    [40.0, 48.0, 80.0],
    [70.0, 90.0, 130.0],
    [90.0, 70.0, 50.0],
    [160.0, 140.0, 110.0],
    [75.0, 80.0, 55.0],
    [150.0, 40.0, 40.0],
    [190.0, 160.0, 60.0],
];
const STREET_TROUSERS: &[Rgb] = &[
    [25.0, 25.0, 28.0],
    [45.0, 55.0, 85.0],
    [70.0, 85.0, 120.0],
    [80.0, 80.0, 85.0],
    [120.0, 105.0, 85.0],
    [60.0, 50.0, 40.0],
];
const COATS: &[Rgb] = &[
    [25.0, 25.0, 28.0],
    [50.0, 50.0, 55.0],
    [35.0, 40.0, 65.0],
    [85.0, 65.0, 45.0],
    [150.0, 130.0, 100.0],
    [100.0, 100.0, 105.0],
];
const BAGS: &[Rgb] = &[
    [20.0, 20.0, 22.0],
    [60.0, 60.0, 65.0],
    [40.0, 50.0, 90.0],
    [110.0, 70.0, 40.0],
    [150.0, 45.0, 40.0],
];
const SHOES: &[Rgb] = &[
    [20.0, 20.0, 20.0],
    [225.0, 225.0, 225.0],
    [90.0, 55.0, 30.0],
];

/// A random street-look appearance for `kind`.
pub(crate) fn appearance(kind: ActorKind, rng: &mut ChaCha8Rng) -> Appearance {
    match kind {
        ActorKind::Person => {
            let scale = rand_range(rng, 0.9, 1.08);
            let coat = rng.random_bool(0.35).then(|| color(rng, COATS));
            let backpack = rng.random_bool(0.25).then(|| color(rng, BAGS));
            let hat = rng.random_bool(0.2).then(|| color(rng, COATS));
            let shirt = color(rng, STREET_TOPS);
            let secondary = color(rng, STREET_TROUSERS);
            let skin = color(rng, SKIN);
            Appearance {
                kind,
                scale,
                primary: coat.unwrap_or(shirt),
                secondary,
                skin,
                hair: hair_for(skin, rng),
                shoes: color(rng, SHOES),
                dress: Dress {
                    round: true,
                    coat,
                    backpack,
                    hat,
                },
            }
        }
        ActorKind::Car => Appearance::random(kind, rng),
    }
}

/// A second person walking beside the actor; see the module documentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Companion {
    look: Appearance,
    /// Ground offset from the actor, metres.
    offset: [f64; 2],
    /// Heading relative to the actor's, radians.
    turn: f64,
    /// Gait phase relative to the actor's, radians.
    phase: f64,
}

impl Companion {
    /// A companion for a person sequence with probability 0.4, none for a
    /// car.
    pub(crate) fn random(kind: ActorKind, rng: &mut ChaCha8Rng) -> Option<Companion> {
        if kind != ActorKind::Person || !rng.random_bool(0.4) {
            return None;
        }
        // Any direction. ±3.14, not ±π: the sets `docs/footage.md` measured
        // were rendered so, and render again byte for byte.
        #[allow(clippy::approx_constant)]
        let (r, a) = (rand_range(rng, 0.7, 2.0), rand_range(rng, -3.14, 3.14));
        Some(Companion {
            look: appearance(ActorKind::Person, rng),
            offset: [r * a.cos(), r * a.sin()],
            turn: rand_range(rng, -0.35, 0.35),
            phase: rand_range(rng, 0.0, std::f64::consts::TAU),
        })
    }

    /// The companion's state and look when the actor is in `actor`.
    pub(crate) fn at(&self, actor: &ActorState) -> (ActorState, &Appearance) {
        let state = ActorState {
            x: actor.x + self.offset[0],
            y: actor.y + self.offset[1],
            heading: actor.heading + self.turn,
            phase: actor.phase + self.phase,
            ..*actor
        };
        (state, &self.look)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn street_persons_are_round_and_cars_are_the_default_boxes() {
        let mut coats = 0;
        for seed in 0..200 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let p = appearance(ActorKind::Person, &mut rng);
            assert!(p.dress.round);
            if let Some(c) = p.dress.coat {
                coats += 1;
                assert_eq!(p.primary, c, "the coat covers the shirt");
            }
            let car = appearance(ActorKind::Car, &mut ChaCha8Rng::seed_from_u64(seed));
            let default = Appearance::random(ActorKind::Car, &mut ChaCha8Rng::seed_from_u64(seed));
            assert_eq!(car, default);
        }
        // 35 % of 200: well inside 40..=100 for any fair draw.
        assert!((40..=100).contains(&coats), "{coats} coats in 200");
    }

    #[test]
    fn a_companion_walks_beside_the_actor_within_two_metres() {
        let actor = ActorState {
            kind: ActorKind::Person,
            x: 3.0,
            y: -1.0,
            heading: 0.5,
            speed: 1.4,
            phase: 0.2,
            swing: 0.4,
        };
        let mut seen = 0;
        for seed in 0..100 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            assert!(Companion::random(ActorKind::Car, &mut rng).is_none());
            if let Some(c) = Companion::random(ActorKind::Person, &mut rng) {
                seen += 1;
                let (s, _) = c.at(&actor);
                let d = (s.x - actor.x).hypot(s.y - actor.y);
                assert!((0.7..=2.0).contains(&d), "{d} m apart");
                assert!((s.heading - actor.heading).abs() <= 0.35);
                assert_eq!((s.speed, s.swing), (actor.speed, actor.swing));
            }
        }
        assert!((20..=60).contains(&seen), "{seen} companions in 100");
    }
}
