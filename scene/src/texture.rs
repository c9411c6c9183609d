//! Procedural ground textures: grass, dirt or asphalt with optional paving
//! lines, filtered by the pixel footprint so far ground does not shimmer.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::rand_range;

/// A ground material.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Ground {
    a: [f32; 3],
    b: [f32; 3],
    coarse_m: f64,
    fine_m: f64,
    tile: Option<(f64, [f32; 3])>,
    /// Random values on a 256×256 lattice that wraps; value noise reads it
    /// instead of hashing per pixel.
    lattice: Box<[f32]>,
}

const LATTICE: usize = 256;

const MATERIALS: &[([f32; 3], [f32; 3])] = &[
    ([70.0, 110.0, 45.0], [110.0, 140.0, 60.0]),    // grass
    ([120.0, 100.0, 75.0], [150.0, 130.0, 100.0]),  // dirt
    ([85.0, 85.0, 90.0], [115.0, 115.0, 118.0]),    // asphalt
    ([170.0, 160.0, 130.0], [195.0, 185.0, 160.0]), // sand / concrete
];

impl Ground {
    pub(crate) fn random(rng: &mut ChaCha8Rng) -> Ground {
        let (a, b) = MATERIALS[rng.random_range(0..MATERIALS.len())];
        let tile = rng.random_bool(0.4).then(|| {
            (
                rand_range(rng, 1.5, 5.0),
                [a[0] * 0.6, a[1] * 0.6, a[2] * 0.6],
            )
        });
        Ground {
            a,
            b,
            coarse_m: rand_range(rng, 3.0, 9.0),
            fine_m: rand_range(rng, 0.3, 0.9),
            tile,
            lattice: {
                let seed: u32 = rng.random();
                (0..LATTICE * LATTICE)
                    .map(|i| hash((i % LATTICE) as i64, (i / LATTICE) as i64, seed) as f32)
                    .collect()
            },
        }
    }

    /// Colour at ground point `(x, y)` seen with a pixel footprint of
    /// `footprint` metres.
    #[inline]
    pub(crate) fn color(&self, x: f64, y: f64, footprint: f64) -> [f32; 3] {
        let (ic, i_f) = (1.0 / self.coarse_m, 1.0 / self.fine_m);
        let coarse = self.noise(x * ic, y * ic);
        // Fade detail that is finer than a pixel towards its mean (and skip
        // computing it where it is invisible).
        let fine_w = (1.0 - footprint * i_f).clamp(0.0, 1.0);
        let fine = if fine_w > 0.0 {
            // Offset so the two octaves do not share lattice points.
            0.5 + fine_w * (self.noise(x * i_f + 97.3, y * i_f + 41.7) - 0.5)
        } else {
            0.5
        };
        let t = (0.65 * coarse + 0.35 * fine) as f32;
        let mut c = [
            self.a[0] + (self.b[0] - self.a[0]) * t,
            self.a[1] + (self.b[1] - self.a[1]) * t,
            self.a[2] + (self.b[2] - self.a[2]) * t,
        ];
        if let Some((size, line)) = self.tile {
            let width = 0.06;
            let (tx, ty) = (x / size, y / size);
            let fx = (tx - fast_floor(tx)) * size;
            let fy = (ty - fast_floor(ty)) * size;
            let on = fx < width || fy < width;
            // Blend the exact line mask into the lines' mean coverage as the
            // pixel footprint grows past the line width.
            let mean = (2.0 * width / size) as f32;
            let w = ((footprint - width) / width).clamp(0.0, 1.0) as f32;
            let cover = (1.0 - w) * if on { 1.0 } else { 0.0 } + w * mean;
            for (ch, l) in c.iter_mut().zip(line) {
                *ch += (l - *ch) * cover;
            }
        }
        c
    }

    /// Smooth value noise in [0, 1] on the wrapping lattice.
    #[inline(always)]
    fn noise(&self, x: f64, y: f64) -> f64 {
        let (xf, yf) = (fast_floor(x), fast_floor(y));
        let (tx, ty) = ((x - xf) as f32, (y - yf) as f32);
        let m = LATTICE as i64 - 1;
        let (ix, iy) = ((xf as i64 & m) as usize, (yf as i64 & m) as usize);
        let (jx, jy) = ((ix + 1) & m as usize, (iy + 1) & m as usize);
        let l = &self.lattice;
        let (a, b) = (l[iy * LATTICE + ix], l[iy * LATTICE + jx]);
        let (c, d) = (l[jy * LATTICE + ix], l[jy * LATTICE + jx]);
        let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
        let top = a + (b - a) * sx;
        let bottom = c + (d - c) * sx;
        (top + (bottom - top) * sy) as f64
    }
}

#[inline]
fn hash(ix: i64, iy: i64, seed: u32) -> f64 {
    let mut h = (ix as u64).wrapping_mul(0x9E37_79B1_85EB_CA87)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (seed as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    (h & 0xFFFF_FFFF) as f64 * (1.0 / 4_294_967_296.0)
}

/// `floor` without a libm call (the baseline x86-64 target has no rounding
/// instruction); exact for |x| < 2^53.
#[inline(always)]
fn fast_floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// 64-bit hash of pixel `i` of the frame with `frame_seed`.
#[inline]
pub(crate) fn pixel_hash(i: u64, frame_seed: u64) -> u64 {
    let mut h = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ frame_seed;
    h ^= h >> 31;
    h = h.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    h ^ (h >> 32)
}
