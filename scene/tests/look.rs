//! The looks: the default one draws exactly what every bundled model and
//! test was made with, and the street look changes persons only.

#![allow(clippy::unwrap_used)]

use hde_scene::{ActorKind, Look, Scene, SceneConfig};

fn frame(actor: ActorKind, seed: u64, index: u64, look: Look) -> Vec<u8> {
    let mut scene = Scene::new(SceneConfig {
        seed,
        width: 320,
        height: 240,
        actor,
        look,
        ..SceneConfig::default()
    })
    .unwrap();
    let state = scene.state_at(index);
    let mut rgb = vec![0u8; 320 * 240 * 3];
    scene.render(&state, &mut rgb, 320 * 3).unwrap();
    rgb
}

/// FNV-1a, 64 bits.
fn fnv(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

#[test]
fn the_default_look_renders_what_it_always_rendered() {
    // Hashes of frames rendered before the street look existed.
    assert_eq!(
        fnv(&frame(ActorKind::Person, 7, 10, Look::Blocks)),
        PERSON_7_10
    );
    assert_eq!(fnv(&frame(ActorKind::Car, 8, 20, Look::Blocks)), CAR_8_20);
    assert_eq!(SceneConfig::default().look, Look::Blocks);
}

#[test]
fn the_street_look_changes_persons_and_leaves_cars_alone() {
    for seed in 1..6 {
        assert_eq!(
            frame(ActorKind::Car, seed, 15, Look::Street),
            frame(ActorKind::Car, seed, 15, Look::Blocks)
        );
        assert_ne!(
            frame(ActorKind::Person, seed, 15, Look::Street),
            frame(ActorKind::Person, seed, 15, Look::Blocks)
        );
    }
}

#[test]
fn looks_have_names() {
    for look in Look::ALL {
        assert_eq!(Look::from_name(look.name()), Some(look));
    }
    assert_eq!(Look::from_name("photoreal"), None);
}

const PERSON_7_10: u64 = 0x89c1_216c_089d_1bc3;
const CAR_8_20: u64 = 0x51e8_f992_7d08_4727;
