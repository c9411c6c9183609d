//! Writes average-pooled crops of synthetic scenes with their θ_image labels,
//! the training data of the stand-in linear model (`models/standin/`).
//!
//! `cargo run --release -p hde-vision --example dump_crops -- OUT.bin FIRST_SEED SEEDS FRAMES_PER_SEED CELLS`
//!
//! Record layout (little-endian f32): `3·CELLS·CELLS` average-pooled features (CELLS must divide 192), then
//! `cos θ_image, sin θ_image, class (1 person, 2 car)`.

use std::io::Write;

use hde_scene::{ActorKind, Scene, SceneConfig};
use hde_shm_types::{PixelBox, CROP_SIZE};
use hde_vision::crop::{crop_to_vec, BoxLimits, FrameView};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    if a.len() != 5 {
        return Err("usage: dump_crops OUT.bin FIRST_SEED SEEDS FRAMES_PER_SEED CELLS".into());
    }
    let (first, seeds, per_seed, pool): (u64, u64, u64, usize) =
        (a[1].parse()?, a[2].parse()?, a[3].parse()?, a[4].parse()?);
    if !CROP_SIZE.is_multiple_of(pool) {
        return Err(format!("CELLS must divide {CROP_SIZE}").into());
    }
    let cell = CROP_SIZE / pool;
    let mut out = std::io::BufWriter::new(std::fs::File::create(&a[0])?);
    let mut n = 0u64;
    for seed in first..first + seeds {
        for (kind, class) in [(ActorKind::Person, 1.0f32), (ActorKind::Car, 2.0)] {
            let cfg = SceneConfig {
                seed,
                actor: kind,
                ..SceneConfig::default()
            };
            let (w, h) = (cfg.width as usize, cfg.height as usize);
            let mut scene = Scene::new(cfg)?;
            let mut rgb = vec![0u8; w * h * 3];
            for k in 0..per_seed {
                let st = scene.state_at(k * 7);
                scene.render(&st, &mut rgb, w * 3)?;
                let r = st.truth.rect;
                let b = PixelBox {
                    x0: r.x0 as f32,
                    y0: r.y0 as f32,
                    x1: r.x1 as f32,
                    y1: r.y1 as f32,
                };
                let frame = FrameView {
                    data: &rgb,
                    width: w as u32,
                    height: h as u32,
                    stride: w * 3,
                };
                let Ok((t, _)) = crop_to_vec(&frame, &b, &BoxLimits::default()) else {
                    continue;
                };
                let mut feat = vec![0f32; 3 * pool * pool];
                for c in 0..3 {
                    for i in 0..CROP_SIZE {
                        for j in 0..CROP_SIZE {
                            feat[(c * pool + i / cell) * pool + j / cell] +=
                                t[(c * CROP_SIZE + i) * CROP_SIZE + j];
                        }
                    }
                }
                let norm = 1.0 / (cell * cell) as f32;
                for f in &feat {
                    out.write_all(&(f * norm).to_le_bytes())?;
                }
                let th = st.truth.theta_image as f32;
                for v in [th.cos(), th.sin(), class] {
                    out.write_all(&v.to_le_bytes())?;
                }
                n += 1;
            }
        }
    }
    eprintln!("{n} samples written to {}", a[0]);
    Ok(())
}
