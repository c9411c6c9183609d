//! Times rendering: `cargo run --release -p hde-scene --example time_render -- [FRAMES]`.

use hde_scene::{Scene, SceneConfig};
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(200);
    let cfg = SceneConfig::default();
    let (w, h) = (cfg.width as usize, cfg.height as usize);
    let mut scene = Scene::new(cfg)?;
    let mut rgb = vec![0u8; w * h * 3];
    let t0 = std::time::Instant::now();
    for i in 0..n {
        let st = scene.state_at(i);
        scene.render(&st, &mut rgb, w * 3)?;
    }
    println!(
        "{:.2} ms per {}x{} frame",
        t0.elapsed().as_secs_f64() * 1e3 / n as f64,
        w,
        h
    );
    Ok(())
}
