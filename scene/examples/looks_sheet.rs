//! Renders a contact sheet of the two looks: a row of persons in the default
//! `blocks` look over a row in the `street` look (the same seeds, so the
//! same scene settings; the looks draw their people differently, so not the
//! same people), each cut around its ground-truth box. `docs/footage.md`'s
//! picture of the looks comes from here.
//!
//! `cargo run --release -p hde-scene --example looks_sheet -- OUT.png [FIRST_SEED] [COUNT]`

use hde_scene::{ActorKind, Look, Scene, SceneConfig};

/// One cell of the sheet, pixels.
const CELL: (usize, usize) = (96, 160);

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = args
        .first()
        .ok_or("usage: looks_sheet OUT.png [FIRST_SEED] [COUNT]")?;
    let first: u64 = args.get(1).map(|s| s.parse()).transpose()?.unwrap_or(100);
    let count: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(10);
    let width = count * CELL.0;
    let mut sheet = vec![128u8; width * 2 * CELL.1 * 3];
    for (row, look) in [Look::Blocks, Look::Street].into_iter().enumerate() {
        for n in 0..count {
            // The real footage's sizes: persons 60-145 px tall.
            let cfg = SceneConfig {
                seed: first + n as u64,
                width: 480,
                height: 360,
                actor: ActorKind::Person,
                range_m: (6.0, 12.0),
                elevation_deg: (5.0, 35.0),
                look,
                ..SceneConfig::default()
            };
            let (w, h) = (cfg.width as usize, cfg.height as usize);
            let mut scene = Scene::new(cfg)?;
            let state = scene.state_at(30);
            let mut rgb = vec![0u8; w * h * 3];
            scene.render(&state, &mut rgb, w * 3)?;
            // A window 0.6 × 1.0 of 1.1 × the box's longer side, centred on it.
            let r = state.truth.rect;
            let side = (r.x1 - r.x0).max(r.y1 - r.y0) * 1.1;
            let (cx, cy) = ((r.x0 + r.x1) / 2.0, (r.y0 + r.y1) / 2.0);
            for y in 0..CELL.1 {
                for x in 0..CELL.0 {
                    let sx = cx + side * 0.6 * (x as f64 / CELL.0 as f64 - 0.5);
                    let sy = cy + side * (y as f64 / CELL.1 as f64 - 0.5);
                    if sx < 0.0 || sy < 0.0 || sx >= w as f64 || sy >= h as f64 {
                        continue;
                    }
                    let i = (sy as usize * w + sx as usize) * 3;
                    let o = ((row * CELL.1 + y) * width + n * CELL.0 + x) * 3;
                    sheet[o..o + 3].copy_from_slice(&rgb[i..i + 3]);
                }
            }
        }
    }
    let mut enc = png::Encoder::new(
        std::io::BufWriter::new(std::fs::File::create(out)?),
        width as u32,
        (2 * CELL.1) as u32,
    );
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(&sheet)?;
    println!("wrote {out}");
    Ok(())
}
