//! Renders frames of a synthetic scene as PNG files, with the ground-truth
//! box drawn, for a look (the README's pictures come from here).
//!
//! `cargo run --release -p hde-scene --example render_png -- OUT_DIR [person|car] [SEED] [FRAMES...]`

use hde_scene::{ActorKind, Scene, SceneConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = args
        .first()
        .ok_or("usage: render_png OUT_DIR [person|car] [SEED] [FRAMES...]")?;
    let actor = match args.get(1).map(String::as_str) {
        Some("car") => ActorKind::Car,
        _ => ActorKind::Person,
    };
    let seed = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(1);
    let frames: Vec<u64> = if args.len() > 3 {
        args[3..]
            .iter()
            .map(|s| s.parse())
            .collect::<Result<_, _>>()?
    } else {
        vec![0]
    };
    let cfg = SceneConfig {
        seed,
        actor,
        ..SceneConfig::default()
    };
    let (w, h) = (cfg.width as usize, cfg.height as usize);
    let mut scene = Scene::new(cfg)?;
    let mut rgb = vec![0u8; w * h * 3];
    std::fs::create_dir_all(out)?;
    for i in frames {
        let st = scene.state_at(i);
        scene.render(&st, &mut rgb, w * 3)?;
        // Ground-truth box, one pixel outside the actor, in yellow.
        let r = st.truth.rect;
        let (x0, y0) = (
            (r.x0 - 1.0).max(0.0) as usize,
            (r.y0 - 1.0).max(0.0) as usize,
        );
        let (x1, y1) = (
            (r.x1.min(w as f64 - 1.0)) as usize,
            (r.y1.min(h as f64 - 1.0)) as usize,
        );
        for x in x0..=x1 {
            for y in [y0, y1] {
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&[255, 220, 0]);
            }
        }
        for y in y0..=y1 {
            for x in [x0, x1] {
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&[255, 220, 0]);
            }
        }
        let path = format!("{out}/{}-{seed}-{i:05}.png", actor.name());
        let mut enc = png::Encoder::new(
            std::io::BufWriter::new(std::fs::File::create(&path)?),
            w as u32,
            h as u32,
        );
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header()?.write_image_data(&rgb)?;
        println!(
            "{path}: range {:.1} m, elevation {:.1} deg, theta_image {:.2} rad",
            st.truth.range_m, st.truth.elevation_deg, st.truth.theta_image
        );
    }
    Ok(())
}
