//! Software renderer: ray-cast ground and sky per pixel, z-buffered flat
//! shaded boxes for the actor, a soft contact shadow and sensor noise.

use nalgebra::{Point3, Vector3};
use rand_chacha::ChaCha8Rng;

use crate::camera::PinholeCamera;
use crate::geometry::Part;
use crate::motion::ActorState;
use crate::rand_range;
use crate::texture::{pixel_hash, Ground};

/// Sun and exposure of a sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Lighting {
    sun: Vector3<f64>,
    ambient: f32,
    gain: f32,
}

impl Lighting {
    pub(crate) fn random(rng: &mut ChaCha8Rng) -> Lighting {
        let az = rand_range(rng, -3.1, 3.1);
        let el = rand_range(rng, 0.5, 1.3);
        Lighting {
            sun: Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()),
            ambient: rand_range(rng, 0.45, 0.65) as f32,
            gain: rand_range(rng, 0.75, 1.2) as f32,
        }
    }
}

pub(crate) struct Target {
    pub width: usize,
    pub height: usize,
    pub stride: usize,
}

const FACE_NORMALS: [Vector3<f64>; 6] = [
    Vector3::new(1.0, 0.0, 0.0),
    Vector3::new(-1.0, 0.0, 0.0),
    Vector3::new(0.0, 1.0, 0.0),
    Vector3::new(0.0, -1.0, 0.0),
    Vector3::new(0.0, 0.0, 1.0),
    Vector3::new(0.0, 0.0, -1.0),
];

/// Corner indices (into [`Part::corners`]) of each face, as a quad.
const FACE_CORNERS: [[usize; 4]; 6] = [
    [1, 3, 7, 5], // +x
    [0, 4, 6, 2], // −x
    [2, 6, 7, 3], // +y
    [0, 1, 5, 4], // −y
    [4, 5, 7, 6], // +z
    [0, 2, 3, 1], // −z
];

#[allow(clippy::too_many_arguments)]
pub(crate) fn frame(
    t: &Target,
    out: &mut [u8],
    zbuf: &mut [f32],
    cam: &PinholeCamera,
    ground: &Ground,
    light: &Lighting,
    parts: &[Part],
    actor: &ActorState,
    noise: f64,
    frame_seed: u64,
) {
    let gain = light.gain;
    let shadow_r2 = match actor.kind {
        crate::ActorKind::Person => 0.35f64 * 0.35,
        crate::ActorKind::Car => 2.6f64 * 2.6,
    };
    let o = cam.translation;
    let du = cam.rotation * Vector3::new(1.0 / cam.fx, 0.0, 0.0);
    let f = cam.fx.max(cam.fy);
    // Ground and sky.
    for v in 0..t.height {
        let row = &mut out[v * t.stride..v * t.stride + t.width * 3];
        let mut d = cam.ray(0.0, v as f64);
        for px in row.chunks_exact_mut(3) {
            let c = if d.z < -1e-9 {
                let s = -o.z / d.z;
                let (gx, gy) = (o.x + s * d.x, o.y + s * d.y);
                let footprint = s * d.norm() / f;
                let mut c = ground.color(gx, gy, footprint);
                // Soft contact shadow under the actor.
                let (dx, dy) = (gx - actor.x, gy - actor.y);
                let r2 = (dx * dx + dy * dy) / shadow_r2;
                if r2 < 1.0 {
                    let k = 1.0 - 0.45 * (1.0 - r2 as f32);
                    c = [c[0] * k, c[1] * k, c[2] * k];
                }
                c
            } else {
                let up = (d.z / d.norm()).clamp(0.0, 1.0) as f32;
                [150.0 - 60.0 * up, 185.0 - 40.0 * up, 230.0 - 10.0 * up]
            };
            px[0] = (c[0] * gain).clamp(0.0, 255.0) as u8;
            px[1] = (c[1] * gain).clamp(0.0, 255.0) as u8;
            px[2] = (c[2] * gain).clamp(0.0, 255.0) as u8;
            d += du;
        }
    }
    zbuf.fill(f32::INFINITY);
    for part in parts {
        let corners = part.corners();
        let cam_pts: [Vector3<f64>; 8] = corners.map(|p| cam.to_camera(&p));
        if cam_pts.iter().any(|p| p.z < 0.05) {
            continue; // never happens for a followed actor; refuse to clip
        }
        let screen: [(f64, f64, f64); 8] = cam_pts.map(|p| {
            (
                cam.fx * p.x / p.z + cam.cx,
                cam.fy * p.y / p.z + cam.cy,
                p.z,
            )
        });
        for (fi, quad) in FACE_CORNERS.iter().enumerate() {
            let n = part.rotation * FACE_NORMALS[fi];
            let centre: Point3<f64> =
                Point3::from((corners[quad[0]].coords + corners[quad[2]].coords) * 0.5);
            if n.dot(&(centre - cam.centre())) >= 0.0 {
                continue; // back face
            }
            let shade = light.ambient + (1.0 - light.ambient) * n.dot(&light.sun).max(0.0) as f32;
            let base = part.colors[fi];
            let col = [
                base[0] * shade * gain,
                base[1] * shade * gain,
                base[2] * shade * gain,
            ];
            let q = quad.map(|i| screen[i]);
            raster_triangle(t, out, zbuf, [q[0], q[1], q[2]], col);
            raster_triangle(t, out, zbuf, [q[0], q[2], q[3]], col);
        }
    }
    if noise > 0.0 {
        // One hash per pixel gives three 16-bit noise values; noise is the
        // same distribution per channel (uniform, σ = `noise`).
        let amp = (noise * 3f64.sqrt()) as f32 / 32767.5;
        for v in 0..t.height {
            let row = &mut out[v * t.stride..v * t.stride + t.width * 3];
            for (i, px) in row.chunks_exact_mut(3).enumerate() {
                let h = pixel_hash((v * t.width + i) as u64, frame_seed);
                for (k, ch) in px.iter_mut().enumerate() {
                    let n = ((h >> (16 * k)) & 0xFFFF) as f32 - 32767.5;
                    *ch = (*ch as f32 + n * amp).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
}

/// Fills the pixels whose centres lie inside the triangle, with depth test
/// (depth interpolated as 1/z, exact for planar faces).
fn raster_triangle(
    t: &Target,
    out: &mut [u8],
    zbuf: &mut [f32],
    p: [(f64, f64, f64); 3],
    col: [f32; 3],
) {
    let (x0, y0, z0) = p[0];
    let (x1, y1, z1) = p[1];
    let (x2, y2, z2) = p[2];
    let area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0);
    if area.abs() < 1e-12 {
        return;
    }
    let min_x = x0.min(x1).min(x2).ceil().max(0.0) as i64;
    let max_x = x0.max(x1).max(x2).floor().min(t.width as f64 - 1.0) as i64;
    let min_y = y0.min(y1).min(y2).ceil().max(0.0) as i64;
    let max_y = y0.max(y1).max(y2).floor().min(t.height as f64 - 1.0) as i64;
    let rgb = [
        col[0].clamp(0.0, 255.0) as u8,
        col[1].clamp(0.0, 255.0) as u8,
        col[2].clamp(0.0, 255.0) as u8,
    ];
    let (iz0, iz1, iz2) = (1.0 / z0, 1.0 / z1, 1.0 / z2);
    for y in min_y..=max_y {
        let py = y as f64;
        for x in min_x..=max_x {
            let px = x as f64;
            let w0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) / area;
            let w1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) / area;
            let w2 = 1.0 - w0 - w1;
            if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                continue;
            }
            let z = (1.0 / (w0 * iz0 + w1 * iz1 + w2 * iz2)) as f32;
            let i = y as usize * t.width + x as usize;
            if z < zbuf[i] {
                zbuf[i] = z;
                let o = y as usize * t.stride + x as usize * 3;
                out[o..o + 3].copy_from_slice(&rgb);
            }
        }
    }
}
