//! Software renderer: ray-cast ground and sky per pixel, z-buffered flat
//! shaded boxes (or ray-cast, smoothly shaded ellipsoids) for the actor, a
//! soft contact shadow and sensor noise.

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
        if part.round {
            raster_ellipsoid(t, out, zbuf, cam, light, part);
            continue;
        }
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

/// Ray-casts the ellipsoid inscribed in `part`'s box at the pixels of its
/// box's projection: depth-tested, shaded by its normal, coloured by the
/// box face its surface point lies under (the axis its normal points most
/// along).
fn raster_ellipsoid(
    t: &Target,
    out: &mut [u8],
    zbuf: &mut [f32],
    cam: &PinholeCamera,
    light: &Lighting,
    part: &Part,
) {
    let mut bounds = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for corner in part.corners() {
        let Some((u, v)) = cam.project(&corner) else {
            return; // never happens for a followed actor; refuse to clip
        };
        bounds = (
            bounds.0.min(u),
            bounds.1.min(v),
            bounds.2.max(u),
            bounds.3.max(v),
        );
    }
    let (xs, ys) = (
        pixel_span(bounds.0, bounds.2, t.width),
        pixel_span(bounds.1, bounds.3, t.height),
    );
    let inverse = part.rotation.inverse();
    // In the ellipsoid's own frame, scaled to the unit sphere.
    let origin = (inverse * (cam.centre() - part.centre)).component_div(&part.half);
    let gain = light.gain;
    for y in ys {
        for x in xs.clone() {
            let d = cam.ray(x as f64, y as f64);
            let dl = (inverse * d).component_div(&part.half);
            let (a, b, c) = (dl.dot(&dl), origin.dot(&dl), origin.dot(&origin) - 1.0);
            let disc = b * b - a * c;
            if disc < 0.0 {
                continue;
            }
            // The ray's camera-z component is 1, so `depth` is the hit's depth.
            let depth = (-b - disc.sqrt()) / a;
            let i = y as usize * t.width + x as usize;
            if depth <= 0.05 || depth as f32 >= zbuf[i] {
                continue;
            }
            zbuf[i] = depth as f32;
            let p = origin + dl * depth;
            let axis = (0..3)
                .max_by(|&m, &n| p[m].abs().total_cmp(&p[n].abs()))
                .unwrap_or(0);
            let base = part.colors[2 * axis + usize::from(p[axis] < 0.0)];
            let n = (part.rotation * p.component_div(&part.half)).normalize();
            let shade = light.ambient + (1.0 - light.ambient) * n.dot(&light.sun).max(0.0) as f32;
            let o = y as usize * t.stride + x as usize * 3;
            for (ch, b) in out[o..o + 3].iter_mut().zip(base) {
                *ch = (b * shade * gain).clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// The pixel indices whose centres lie in `[lo, hi]` (pixel-index
/// coordinates), clipped to an image `size` pixels wide.
fn pixel_span(lo: f64, hi: f64, size: usize) -> std::ops::RangeInclusive<i64> {
    lo.ceil().max(0.0) as i64..=hi.floor().min(size as f64 - 1.0) as i64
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
    let xs = pixel_span(x0.min(x1).min(x2), x0.max(x1).max(x2), t.width);
    let ys = pixel_span(y0.min(y1).min(y2), y0.max(y1).max(y2), t.height);
    let rgb = [
        col[0].clamp(0.0, 255.0) as u8,
        col[1].clamp(0.0, 255.0) as u8,
        col[2].clamp(0.0, 255.0) as u8,
    ];
    let (iz0, iz1, iz2) = (1.0 / z0, 1.0 / z1, 1.0 / z2);
    for y in ys {
        let py = y as f64;
        for x in xs.clone() {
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, UnitQuaternion};

    fn camera() -> PinholeCamera {
        // Looking along +y from 10 m back, x right, z up.
        PinholeCamera {
            fx: 400.0,
            fy: 400.0,
            cx: 100.0,
            cy: 100.0,
            width: 200,
            height: 200,
            rotation: Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
                1.0, 0.0, 0.0, //
                0.0, 0.0, 1.0, //
                0.0, -1.0, 0.0,
            )),
            translation: Vector3::new(0.0, -10.0, 0.0),
        }
    }

    fn draw(part: &Part) -> Vec<u8> {
        let t = Target {
            width: 200,
            height: 200,
            stride: 600,
        };
        let light = Lighting {
            sun: Vector3::new(0.0, -1.0, 0.0),
            ambient: 1.0,
            gain: 1.0,
        };
        let mut out = vec![0u8; 200 * 200 * 3];
        let mut zbuf = vec![f32::INFINITY; 200 * 200];
        raster_ellipsoid(&t, &mut out, &mut zbuf, &camera(), &light, part);
        out
    }

    fn part(half: Vector3<f64>, colors: [[f32; 3]; 6]) -> Part {
        Part {
            centre: Point3::origin(),
            rotation: UnitQuaternion::identity(),
            half,
            colors,
            round: true,
        }
    }

    #[test]
    fn an_ellipsoid_covers_exactly_its_silhouette() {
        // Half extents a = 1 m (x), b = 1 m (y, along the view), c = 0.5 m
        // (z) at d = 10 m on the optical axis: the tangent cone meets the
        // image in the ellipse of half axes f·a/√(d² − b²) and f·c/√(d² −
        // b²) (40.2 × 20.1 px), and a pixel is drawn exactly when its
        // centre lies inside it.
        let out = draw(&part(Vector3::new(1.0, 1.0, 0.5), [[200.0; 3]; 6]));
        let root = (10.0f64 * 10.0 - 1.0).sqrt();
        let (ha, hc) = (400.0 / root, 400.0 * 0.5 / root);
        // Every pixel but one on the ellipse itself (to rounding) is
        // checked, so the drawn area is the ellipse's to the pixel.
        for (i, p) in out.chunks_exact(3).enumerate() {
            let (u, v) = ((i % 200) as f64 - 100.0, (i / 200) as f64 - 100.0);
            let q = (u / ha).powi(2) + (v / hc).powi(2);
            if (q - 1.0).abs() > 1e-9 {
                assert_eq!(p[0] > 0, q < 1.0, "pixel at {u}, {v}: q = {q}");
            }
        }
    }

    #[test]
    fn an_ellipsoid_takes_the_colour_of_the_face_it_lies_under() {
        // The camera sees the −y face; +z (top) and −z (bottom) beyond 45°
        // of latitude show their own colours.
        let mut colors = [[10.0; 3]; 6];
        colors[3] = [100.0; 3]; // −y, facing the camera
        colors[4] = [200.0; 3]; // +z, the top
        let out = draw(&part(Vector3::new(1.0, 1.0, 1.0), colors));
        let at = |u: usize, v: usize| out[(v * 200 + u) * 3];
        assert_eq!(at(100, 100), 100, "the centre lies under the −y face");
        assert_eq!(at(100, 65), 200, "near the top: +z");
        assert_eq!(at(100, 135), 10, "near the bottom: −z");
    }
}
