//! Synthetic aerial scenes with exact ground truth.
//!
//! A [`Scene`] is one temporally continuous sequence: an actor (a walking
//! person or a driving car) moves on the ground plane `z = 0` while a drone
//! camera follows it at a varying range, elevation and azimuth. Every frame is
//! a deterministic function of the seed and the frame index, so a restarted
//! capture process renders the very same frame for the same index.
//!
//! Actors are drawn in a [`Look`]: articulated boxes (the default, what every
//! bundled model was trained and tested on) or the street look, rounded
//! people in street clothes with a companion now and then (a training-set
//! option; `street.rs` says what it adds).
//!
//! The daemon's synthetic source renders straight into a loaned shared-memory
//! frame; the trainer renders sequences for its datasets. Both read the
//! ground truth from [`FrameState::truth`]: the actor's exact box, its ground
//! position and heading, and θ_image by the convention of
//! `docs/architecture.md`, "Angles" (the ground heading vector projected at
//! the actor's foot point).
//!
//! ```
//! use hde_scene::{ActorKind, Scene, SceneConfig};
//!
//! let cfg = SceneConfig { width: 320, height: 240, actor: ActorKind::Person, ..SceneConfig::default() };
//! let mut scene = Scene::new(cfg).unwrap();
//! let mut rgb = vec![0u8; 320 * 240 * 3];
//! let state = scene.state_at(10);
//! scene.render(&state, &mut rgb, 320 * 3).unwrap();
//! assert!(state.truth.rect.x1 > state.truth.rect.x0);
//! ```

mod camera;
mod geometry;
mod motion;
mod render;
mod street;
mod texture;

pub use camera::{look_at, PinholeCamera};
pub use geometry::{Appearance, Dress, Part, ROUND_SCALE};
pub use motion::{ActorState, CameraRig};

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Which actors a scene shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActorKind {
    /// A walking person.
    Person,
    /// A driving car.
    Car,
}

impl ActorKind {
    /// Every kind.
    pub const ALL: [ActorKind; 2] = [ActorKind::Person, ActorKind::Car];

    /// Lower-case name ("person", "car").
    pub fn name(self) -> &'static str {
        match self {
            ActorKind::Person => "person",
            ActorKind::Car => "car",
        }
    }

    /// The kind [`name`](Self::name) gives `name` for, if any.
    ///
    /// ```
    /// use hde_scene::ActorKind;
    /// assert_eq!(ActorKind::from_name("car"), Some(ActorKind::Car));
    /// assert_eq!(ActorKind::from_name("bike"), None);
    /// ```
    pub fn from_name(name: &str) -> Option<ActorKind> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// How actors are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Look {
    /// Articulated boxes in saturated colours, alone on the ground: the look
    /// every bundled model and test was made with.
    #[default]
    Blocks,
    /// Persons rounded, in street clothes, coats and bags, some with a
    /// companion beside them (`street.rs`); cars as in `Blocks`.
    Street,
}

impl Look {
    /// Every look.
    pub const ALL: [Look; 2] = [Look::Blocks, Look::Street];

    /// Lower-case name ("blocks", "street").
    pub fn name(self) -> &'static str {
        match self {
            Look::Blocks => "blocks",
            Look::Street => "street",
        }
    }

    /// The look [`name`](Self::name) gives `name` for, if any.
    pub fn from_name(name: &str) -> Option<Look> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// Parameters of a scene. Ranges are `(min, max)`.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneConfig {
    /// Seed of everything random: path, drone motion, appearance, textures.
    pub seed: u64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Frame rate the motion is simulated at (frames per second).
    pub fps: f64,
    /// The actor.
    pub actor: ActorKind,
    /// Camera distance to the actor, metres.
    pub range_m: (f64, f64),
    /// Camera elevation above the actor's horizon, degrees.
    pub elevation_deg: (f64, f64),
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Standard deviation of additive pixel noise (0–255 scale).
    pub noise: f64,
    /// How the actors are drawn.
    pub look: Look,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            seed: 1,
            width: 640,
            height: 480,
            fps: 30.0,
            actor: ActorKind::Person,
            range_m: (10.0, 40.0),
            elevation_deg: (15.0, 60.0),
            hfov_deg: 60.0,
            noise: 2.0,
            look: Look::Blocks,
        }
    }
}

/// A scene configuration that cannot be rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// Width or height is zero or absurd.
    #[error("image size {width}x{height} is outside 16x16 ..= 8192x8192")]
    BadSize {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// A numeric parameter is out of range.
    #[error("{what} = {value} is out of range: {expected}")]
    OutOfRange {
        /// The parameter.
        what: &'static str,
        /// Its value.
        value: f64,
        /// What is accepted.
        expected: &'static str,
    },
    /// The output buffer does not fit the image.
    #[error("output buffer of {len} bytes with stride {stride} cannot hold {width}x{height} RGB")]
    BufferTooSmall {
        /// Buffer length.
        len: usize,
        /// Row stride in bytes.
        stride: usize,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
}

/// Exact ground truth of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Tight box of the rendered actor, continuous pixel coordinates.
    pub rect: BoxF,
    /// Actor's ground centre, world metres.
    pub position: [f64; 2],
    /// Facing direction on the ground, radians counter-clockwise from +x.
    pub theta_world: f64,
    /// Facing direction in the image at the foot point (`docs/architecture.md`, "Angles").
    pub theta_image: f64,
    /// Distance camera centre → actor ground centre, metres.
    pub range_m: f64,
    /// Elevation of the camera seen from the actor, degrees.
    pub elevation_deg: f64,
    /// Whether any part of the actor is inside the image.
    pub visible: bool,
}

/// Axis-aligned box in continuous pixel coordinates (pixel k covers [k, k+1)).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BoxF {
    /// Left.
    pub x0: f64,
    /// Top.
    pub y0: f64,
    /// Right.
    pub x1: f64,
    /// Bottom.
    pub y1: f64,
}

/// Everything about one frame: camera, actor, ground truth.
#[derive(Debug, Clone)]
pub struct FrameState {
    /// Frame index in the sequence.
    pub index: u64,
    /// Seconds since the start of the sequence.
    pub time_s: f64,
    /// The camera.
    pub camera: PinholeCamera,
    /// The actor.
    pub actor: ActorState,
    /// Ground truth.
    pub truth: Truth,
}

/// A synthetic sequence. See the crate documentation.
#[derive(Debug, Clone)]
pub struct Scene {
    cfg: SceneConfig,
    appearance: Appearance,
    ground: texture::Ground,
    motion: motion::Simulator,
    zbuf: Vec<f32>,
    lighting: render::Lighting,
    companion: Option<street::Companion>,
}

impl Scene {
    /// Validates `cfg` and sets up the sequence.
    pub fn new(cfg: SceneConfig) -> Result<Scene, SceneError> {
        if !(16..=8192).contains(&cfg.width) || !(16..=8192).contains(&cfg.height) {
            return Err(SceneError::BadSize {
                width: cfg.width,
                height: cfg.height,
            });
        }
        let check = |what, value: f64, ok: bool, expected| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(SceneError::OutOfRange {
                    what,
                    value,
                    expected,
                })
            }
        };
        check(
            "fps",
            cfg.fps,
            cfg.fps > 0.0 && cfg.fps <= 1000.0,
            "0 < fps <= 1000",
        )?;
        check(
            "range_m.min",
            cfg.range_m.0,
            cfg.range_m.0 >= 2.0 && cfg.range_m.0 <= cfg.range_m.1,
            "2 <= min <= max",
        )?;
        check(
            "range_m.max",
            cfg.range_m.1,
            cfg.range_m.1 <= 500.0,
            "max <= 500",
        )?;
        check(
            "elevation_deg.min",
            cfg.elevation_deg.0,
            cfg.elevation_deg.0 >= 1.0 && cfg.elevation_deg.0 <= cfg.elevation_deg.1,
            "1 <= min <= max",
        )?;
        check(
            "elevation_deg.max",
            cfg.elevation_deg.1,
            cfg.elevation_deg.1 <= 89.0,
            "max <= 89",
        )?;
        check(
            "hfov_deg",
            cfg.hfov_deg,
            cfg.hfov_deg >= 5.0 && cfg.hfov_deg <= 150.0,
            "5 <= hfov <= 150",
        )?;
        check(
            "noise",
            cfg.noise,
            cfg.noise >= 0.0 && cfg.noise <= 64.0,
            "0 <= noise <= 64",
        )?;

        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        // The default look draws exactly what it always drew. The street
        // look draws its persons' appearance from the same stream (so its
        // ground, light and path differ from the default's for the same
        // seed) and its companion after the motion's seed.
        let appearance = match cfg.look {
            Look::Blocks => Appearance::random(cfg.actor, &mut rng),
            Look::Street => street::appearance(cfg.actor, &mut rng),
        };
        let ground = texture::Ground::random(&mut rng);
        let lighting = render::Lighting::random(&mut rng);
        let motion = motion::Simulator::new(&cfg, rng.random());
        let companion = match cfg.look {
            Look::Blocks => None,
            Look::Street => street::Companion::random(cfg.actor, &mut rng),
        };
        Ok(Scene {
            companion,
            zbuf: vec![f32::INFINITY; (cfg.width * cfg.height) as usize],
            cfg,
            appearance,
            ground,
            motion,
            lighting,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SceneConfig {
        &self.cfg
    }

    /// The actor's appearance.
    pub fn appearance(&self) -> &Appearance {
        &self.appearance
    }

    /// The state of frame `index` (cheap for increasing indices; a jump
    /// back re-simulates from the start).
    pub fn state_at(&mut self, index: u64) -> FrameState {
        let (actor, rig) = self.motion.at(index);
        let camera = rig.camera(&self.cfg, &actor);
        let parts = geometry::parts(&actor, &self.appearance);
        let truth = truth_of(&camera, &actor, &parts, &self.cfg);
        FrameState {
            index,
            time_s: index as f64 / self.cfg.fps,
            camera,
            actor,
            truth,
        }
    }

    /// Renders `state` as RGB8 into `out`, rows `stride` bytes apart.
    pub fn render(
        &mut self,
        state: &FrameState,
        out: &mut [u8],
        stride: usize,
    ) -> Result<(), SceneError> {
        let (w, h) = (self.cfg.width as usize, self.cfg.height as usize);
        if stride < w * 3 || out.len() < stride * (h - 1) + w * 3 {
            return Err(SceneError::BufferTooSmall {
                len: out.len(),
                stride,
                width: self.cfg.width,
                height: self.cfg.height,
            });
        }
        let mut parts = geometry::parts(&state.actor, &self.appearance);
        if let Some(companion) = &self.companion {
            let (actor, look) = companion.at(&state.actor);
            parts.extend(geometry::parts(&actor, look));
        }
        render::frame(
            &render::Target {
                width: w,
                height: h,
                stride,
            },
            out,
            &mut self.zbuf,
            &state.camera,
            &self.ground,
            &self.lighting,
            &parts,
            &state.actor,
            self.cfg.noise,
            self.cfg.seed ^ state.index.wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        Ok(())
    }
}

/// Ground truth from the geometry: the tight box of every part's corners
/// and θ_image from the projected ground heading vector.
fn truth_of(
    camera: &PinholeCamera,
    actor: &ActorState,
    parts: &[Part],
    cfg: &SceneConfig,
) -> Truth {
    let mut b = BoxF {
        x0: f64::INFINITY,
        y0: f64::INFINITY,
        x1: f64::NEG_INFINITY,
        y1: f64::NEG_INFINITY,
    };
    for part in parts {
        for corner in part.corners() {
            if let Some((u, v)) = camera.project(&corner) {
                // Pixel-index → continuous coordinates: +0.5.
                b.x0 = b.x0.min(u + 0.5);
                b.x1 = b.x1.max(u + 0.5);
                b.y0 = b.y0.min(v + 0.5);
                b.y1 = b.y1.max(v + 0.5);
            }
        }
    }
    let theta_image = theta_image(camera, [actor.x, actor.y], actor.heading).unwrap_or(f64::NAN);
    let to_cam = camera.centre() - Point3::new(actor.x, actor.y, 0.0);
    let range_m = to_cam.norm();
    let elevation_deg = (to_cam.z / range_m).asin().to_degrees();
    let (w, h) = (cfg.width as f64, cfg.height as f64);
    let visible = b.x1 > 0.0 && b.y1 > 0.0 && b.x0 < w && b.y0 < h && b.x0.is_finite();
    Truth {
        rect: b,
        position: [actor.x, actor.y],
        theta_world: actor.heading,
        theta_image,
        range_m,
        elevation_deg,
        visible,
    }
}

/// θ_image (`docs/architecture.md`, "Angles") of a ground heading `theta_world` at ground point
/// `at`: the direction in the image of the projected 5 cm ground vector,
/// counter-clockwise on screen. `None` when either end is behind the camera.
/// What the generator's ground truth uses; tools that ask what another
/// heading would look like call it too.
pub fn theta_image(camera: &PinholeCamera, at: [f64; 2], theta_world: f64) -> Option<f64> {
    let ground = Point3::new(at[0], at[1], 0.0);
    let dir = Vector3::new(theta_world.cos(), theta_world.sin(), 0.0);
    let (u0, v0) = camera.project(&ground)?;
    let (u1, v1) = camera.project(&(ground + dir * 0.05))?;
    Some((-(v1 - v0)).atan2(u1 - u0))
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let mut r = a.rem_euclid(std::f64::consts::TAU);
    if r > std::f64::consts::PI {
        r -= std::f64::consts::TAU;
    }
    r
}

pub(crate) fn rand_range(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi <= lo {
        lo
    } else {
        rng.random_range(lo..hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(actor: ActorKind, seed: u64) -> Scene {
        Scene::new(SceneConfig {
            seed,
            width: 320,
            height: 240,
            actor,
            ..SceneConfig::default()
        })
        .unwrap()
    }

    #[test]
    fn frames_are_deterministic_and_random_access_matches_sequential() {
        let mut a = small(ActorKind::Person, 7);
        let mut b = small(ActorKind::Person, 7);
        for i in 0..50 {
            a.state_at(i);
        }
        let sa = a.state_at(50);
        let sb = b.state_at(50);
        assert_eq!(sa.truth, sb.truth);
        let mut fa = vec![0u8; 320 * 240 * 3];
        let mut fb = vec![0u8; 320 * 240 * 3];
        a.render(&sa, &mut fa, 960).unwrap();
        b.render(&sb, &mut fb, 960).unwrap();
        assert_eq!(fa, fb);
        // Jumping back re-simulates to the same state.
        let again = a.state_at(10);
        assert_eq!(again.truth, small(ActorKind::Person, 7).state_at(10).truth);
    }

    #[test]
    fn truth_stays_within_configured_geometry() {
        for kind in [ActorKind::Person, ActorKind::Car] {
            let mut s = small(kind, 3);
            for i in (0..3000).step_by(7) {
                let t = s.state_at(i).truth;
                assert!(t.visible, "{kind:?} frame {i} not visible");
                assert!(t.range_m > 9.0 && t.range_m < 41.5, "range {}", t.range_m);
                assert!(t.elevation_deg > 14.0 && t.elevation_deg < 61.0);
                assert!(t.theta_image.is_finite());
            }
        }
    }

    #[test]
    fn rendered_actor_fills_its_box() {
        let mut s = small(ActorKind::Car, 11);
        let st = s.state_at(0);
        let mut f = vec![0u8; 320 * 240 * 3];
        s.render(&st, &mut f, 960).unwrap();
        let zb = &s.zbuf;
        // Every z-buffer hit lies inside the truth box, and the box is tight:
        // its extreme rows and columns contain a hit (within one pixel).
        let r = st.truth.rect;
        let (mut minx, mut maxx, mut miny, mut maxy) = (usize::MAX, 0, usize::MAX, 0);
        for y in 0..240 {
            for x in 0..320 {
                if zb[y * 320 + x].is_finite() {
                    assert!((x as f64) + 0.5 >= r.x0 - 1.0 && (x as f64) + 0.5 <= r.x1 + 1.0);
                    minx = minx.min(x);
                    maxx = maxx.max(x);
                    miny = miny.min(y);
                    maxy = maxy.max(y);
                }
            }
        }
        assert!((minx as f64 - r.x0).abs() < 1.5, "{minx} vs {}", r.x0);
        assert!((maxx as f64 + 1.0 - r.x1).abs() < 1.5, "{maxx} vs {}", r.x1);
        assert!((miny as f64 - r.y0).abs() < 1.5);
        assert!((maxy as f64 + 1.0 - r.y1).abs() < 1.5);
    }

    #[test]
    fn bad_configs_are_refused_with_the_parameter_named() {
        let e = Scene::new(SceneConfig {
            fps: 0.0,
            ..SceneConfig::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("fps"));
        assert!(Scene::new(SceneConfig {
            width: 4,
            ..SceneConfig::default()
        })
        .is_err());
    }

    #[test]
    fn wrap_angle_is_in_range() {
        for k in -20..20 {
            let a = wrap_angle(k as f64 * 0.77);
            assert!(a > -std::f64::consts::PI - 1e-12 && a <= std::f64::consts::PI + 1e-12);
        }
    }
}
