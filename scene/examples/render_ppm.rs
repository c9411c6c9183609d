//! Renders frames of a synthetic scene as binary PPM files, for a look.
//!
//! `cargo run --release -p hde-scene --example render_ppm -- OUT_DIR [person|car] [SEED] [FRAMES...]`

use std::io::Write;

use hde_scene::{ActorKind, Scene, SceneConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = args
        .first()
        .ok_or("usage: render_ppm OUT_DIR [person|car] [SEED] [FRAMES...]")?;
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
        vec![0, 30, 60, 90]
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
        let path = format!("{out}/{}_{seed}_{i:05}.ppm", actor.name());
        let mut f = std::fs::File::create(&path)?;
        write!(f, "P6\n{w} {h}\n255\n")?;
        f.write_all(&rgb)?;
        println!("{path}: {:?}", st.truth);
    }
    Ok(())
}
