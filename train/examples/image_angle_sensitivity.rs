//! How much does an error in the actor's facing on the ground cost in the
//! image-plane metric, on the frames of a synthetic set?
//!
//! θ_image (`docs/architecture.md`, "Angles") is the direction of the *projected* ground heading at
//! the foot point. Seen from a low camera, a person facing nearly towards it
//! projects to a short, almost vertical image vector whose direction swings
//! fast with the true facing: a few degrees on the ground can be tens of
//! degrees in the image. This program replays the scenes behind a
//! `hde-train gen-synthetic` set (same flags, same seeds; no rendering) and
//! reports, per class and elevation band, the share of frames on which an
//! estimator that is off by exactly ±δ on the ground would still be within
//! 22.5° in the image, the accuracy metric of the paper and the model card.
//! It is a sensitivity, not a bound: a regressor reads the image, and the
//! projected direction of a long actor (a car's axis) is visible directly.
//!
//! ```text
//! cargo run --release -p hde-train --example image_angle_sensitivity -- \
//!     --seed 9000 --sequences 40 --frames 12 --step 7
//! ```
//!
//! (the flags of the model card's held-out test set; the others are
//! `gen-synthetic`'s, with the same defaults).

use anyhow::{Context, Result};
use clap::Parser;
use hde_scene::{theta_image, wrap_angle, ActorKind, Scene};
use hde_train::cli::SyntheticArgs;

#[derive(Parser)]
#[command(
    about = "Share of a synthetic set's frames on which a ground-heading error of ±δ stays within 22.5° in the image"
)]
struct Args {
    #[command(flatten)]
    synthetic: SyntheticArgs,
    /// Ground-heading errors to try, degrees.
    #[arg(long, value_delimiter = ',', default_value = "5,10,15,20")]
    delta_deg: Vec<f64>,
}

/// Frames of one group: per δ, how many stay within 22.5°.
#[derive(Default)]
struct Tally {
    n: usize,
    within: Vec<usize>,
}

fn main() -> Result<()> {
    let a = Args::parse();
    let spec = a.synthetic.spec();
    let bands = [(0.0, 30.0), (30.0, 55.0), (55.0, 90.0)];
    let tol = 22.5f64.to_radians();
    // [class][band + 1 for "all elevations"]
    let mut tally: Vec<Vec<Tally>> = (0..2)
        .map(|_| (0..=bands.len()).map(|_| Tally::default()).collect())
        .collect();
    for s in 0..spec.sequences {
        let cfg = spec.scene_config(s);
        let class = usize::from(cfg.actor == ActorKind::Car);
        let mut scene = Scene::new(cfg).context("scene")?;
        for f in 0..spec.frames {
            let st = scene.state_at(f as u64 * spec.step);
            if !st.truth.visible {
                continue;
            }
            let truth = st.truth.theta_image;
            let within: Vec<bool> = a
                .delta_deg
                .iter()
                .map(|d| {
                    [-1.0, 1.0].iter().all(|sign| {
                        let wrong = st.truth.theta_world + sign * d.to_radians();
                        theta_image(&st.camera, [st.actor.x, st.actor.y], wrong)
                            .is_some_and(|t| wrap_angle(t - truth).abs() < tol)
                    })
                })
                .collect();
            let band = bands
                .iter()
                .position(|(lo, hi)| st.truth.elevation_deg >= *lo && st.truth.elevation_deg < *hi)
                .unwrap_or(bands.len() - 1);
            for g in [band, bands.len()] {
                let t = &mut tally[class][g];
                t.n += 1;
                t.within.resize(a.delta_deg.len(), 0);
                for (w, ok) in t.within.iter_mut().zip(&within) {
                    *w += usize::from(*ok);
                }
            }
        }
    }
    let head: Vec<String> = a.delta_deg.iter().map(|d| format!("±{d}°")).collect();
    println!("| class | elevation | n | {} |", head.join(" | "));
    println!("|---|---|---|{}", "---|".repeat(head.len()));
    for (class, name) in ["person", "car"].iter().enumerate() {
        for (g, t) in tally[class].iter().enumerate() {
            if t.n == 0 {
                continue;
            }
            let label = match bands.get(g) {
                Some((lo, hi)) => format!("{lo}–{hi}°"),
                None => "all".to_string(),
            };
            let cells: Vec<String> = t
                .within
                .iter()
                .map(|w| format!("{:.3}", *w as f64 / t.n as f64))
                .collect();
            println!("| {name} | {label} | {} | {} |", t.n, cells.join(" | "));
        }
    }
    Ok(())
}
