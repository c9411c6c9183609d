//! Temporally continuous motion of the actor and the drone.
//!
//! The actor is simulated step by step (walk, turn, stop) with a seeded RNG;
//! the drone rig is a smooth closed-form function of time so range, elevation
//! and azimuth stay inside the configured bounds.

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr_normal as normal;

use crate::camera::{look_at, PinholeCamera};
use crate::{rand_range, ActorKind, SceneConfig};

/// The actor's state on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActorState {
    /// What it is.
    pub kind: ActorKind,
    /// Ground position x, metres.
    pub x: f64,
    /// Ground position y, metres.
    pub y: f64,
    /// Facing direction, radians counter-clockwise from +x.
    pub heading: f64,
    /// Ground speed, m/s.
    pub speed: f64,
    /// Gait phase (person) or wheel angle (car), radians.
    pub phase: f64,
    /// Current limb swing amplitude, radians (person).
    pub swing: f64,
}

/// Where the drone is relative to the actor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraRig {
    /// Distance to the actor's ground centre, metres.
    pub range_m: f64,
    /// Elevation, radians.
    pub elevation: f64,
    /// Azimuth of the camera seen from the actor, world radians.
    pub azimuth: f64,
    /// Roll about the optical axis, radians.
    pub roll: f64,
    /// Offset of the aim point from the actor, metres (world x, y, z).
    pub aim_offset: [f64; 3],
}

impl CameraRig {
    /// The camera for this rig around `actor`.
    pub fn camera(&self, cfg: &SceneConfig, actor: &ActorState) -> PinholeCamera {
        let (se, ce) = self.elevation.sin_cos();
        let (sa, ca) = self.azimuth.sin_cos();
        let ground = Point3::new(actor.x, actor.y, 0.0);
        let eye = ground + Vector3::new(ce * ca, ce * sa, se) * self.range_m;
        let half_height = match actor.kind {
            ActorKind::Person => 0.9,
            ActorKind::Car => 0.75,
        };
        let target = ground
            + Vector3::new(
                self.aim_offset[0],
                self.aim_offset[1],
                half_height + self.aim_offset[2],
            );
        let f = cfg.width as f64 / (2.0 * (cfg.hfov_deg.to_radians() / 2.0).tan());
        PinholeCamera {
            fx: f,
            fy: f,
            cx: cfg.width as f64 / 2.0 - 0.5,
            cy: cfg.height as f64 / 2.0 - 0.5,
            width: cfg.width,
            height: cfg.height,
            rotation: look_at(&eye, &target, self.roll),
            translation: eye.coords,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Move { target_speed: f64 },
    Stop,
}

/// Smooth bounded signal: a sum of two sinusoids mapped into [0, 1].
#[derive(Debug, Clone, Copy)]
struct Wave {
    w: [f64; 2],
    phi: [f64; 2],
}

impl Wave {
    fn random(rng: &mut ChaCha8Rng, period_s: (f64, f64)) -> Wave {
        let tau = std::f64::consts::TAU;
        Wave {
            w: [
                tau / rand_range(rng, period_s.0, period_s.1),
                tau / rand_range(rng, period_s.0 * 0.37, period_s.1 * 0.37),
            ],
            phi: [rand_range(rng, 0.0, tau), rand_range(rng, 0.0, tau)],
        }
    }
    fn at(&self, t: f64) -> f64 {
        let s =
            0.7 * (self.w[0] * t + self.phi[0]).sin() + 0.3 * (self.w[1] * t + self.phi[1]).sin();
        0.5 + 0.5 * s
    }
}

/// Deterministic simulator of one sequence.
#[derive(Debug, Clone)]
pub(crate) struct Simulator {
    seed: u64,
    kind: ActorKind,
    dt: f64,
    range: (f64, f64),
    elevation: (f64, f64),
    rng: ChaCha8Rng,
    index: u64,
    actor: ActorState,
    mode: Mode,
    mode_left_s: f64,
    turn_rate: f64,
    rig_waves: [Wave; 5],
    azimuth0: f64,
    azimuth_drift: f64,
}

impl Simulator {
    pub(crate) fn new(cfg: &SceneConfig, seed: u64) -> Simulator {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let rig_waves = [
            Wave::random(&mut rng, (20.0, 45.0)),
            Wave::random(&mut rng, (15.0, 35.0)),
            Wave::random(&mut rng, (10.0, 30.0)),
            Wave::random(&mut rng, (3.0, 8.0)),
            Wave::random(&mut rng, (4.0, 9.0)),
        ];
        let azimuth0 = rand_range(&mut rng, -3.1, 3.1);
        let azimuth_drift = rand_range(&mut rng, -0.12, 0.12);
        let mut sim = Simulator {
            seed,
            kind: cfg.actor,
            dt: 1.0 / cfg.fps,
            range: cfg.range_m,
            elevation: (
                cfg.elevation_deg.0.to_radians(),
                cfg.elevation_deg.1.to_radians(),
            ),
            rng: rng.clone(),
            index: 0,
            actor: ActorState {
                kind: cfg.actor,
                x: 0.0,
                y: 0.0,
                heading: 0.0,
                speed: 0.0,
                phase: 0.0,
                swing: 0.0,
            },
            mode: Mode::Stop,
            mode_left_s: 0.0,
            turn_rate: 0.0,
            rig_waves,
            azimuth0,
            azimuth_drift,
        };
        sim.reset();
        sim
    }

    fn reset(&mut self) {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0xA5A5_5A5A_DEAD_BEEF);
        self.actor.x = rand_range(&mut rng, -10.0, 10.0);
        self.actor.y = rand_range(&mut rng, -10.0, 10.0);
        self.actor.heading = rand_range(&mut rng, -std::f64::consts::PI, std::f64::consts::PI);
        self.actor.speed = match self.kind {
            ActorKind::Person => 1.2,
            ActorKind::Car => 6.0,
        };
        self.actor.phase = 0.0;
        self.actor.swing = 0.0;
        self.mode = Mode::Move {
            target_speed: self.actor.speed,
        };
        self.mode_left_s = rand_range(&mut rng, 2.0, 6.0);
        self.turn_rate = 0.0;
        self.rng = rng;
        self.index = 0;
    }

    /// Actor and rig at frame `index`.
    pub(crate) fn at(&mut self, index: u64) -> (ActorState, CameraRig) {
        if index < self.index {
            self.reset();
        }
        while self.index < index {
            self.step();
        }
        (self.actor, self.rig(index as f64 * self.dt))
    }

    fn rig(&self, t: f64) -> CameraRig {
        let lerp = |(a, b): (f64, f64), s: f64| a + (b - a) * s;
        let w = &self.rig_waves;
        CameraRig {
            range_m: lerp(self.range, w[0].at(t)),
            elevation: lerp(self.elevation, w[1].at(t)),
            azimuth: self.azimuth0 + self.azimuth_drift * t + 1.5 * (w[2].at(t) - 0.5),
            roll: 0.04 * (w[3].at(t) - 0.5),
            aim_offset: [
                1.2 * (w[3].at(t) - 0.5),
                1.2 * (w[4].at(t) - 0.5),
                0.6 * (w[4].at(t * 1.3) - 0.5),
            ],
        }
    }

    fn step(&mut self) {
        let dt = self.dt;
        let rng = &mut self.rng;
        self.mode_left_s -= dt;
        if self.mode_left_s <= 0.0 {
            let (stop_p, speeds, move_s, stop_s) = match self.kind {
                ActorKind::Person => (0.2, (0.8, 1.8), (3.0, 10.0), (1.0, 3.0)),
                ActorKind::Car => (0.12, (3.0, 11.0), (4.0, 12.0), (1.5, 4.0)),
            };
            if rng.random_bool(stop_p) {
                self.mode = Mode::Stop;
                self.mode_left_s = rand_range(rng, stop_s.0, stop_s.1);
            } else {
                self.mode = Mode::Move {
                    target_speed: rand_range(rng, speeds.0, speeds.1),
                };
                self.mode_left_s = rand_range(rng, move_s.0, move_s.1);
            }
        }
        let a = &mut self.actor;
        // Steer back towards the origin when far away, so the ground texture
        // and numbers stay in a sane range forever.
        let dist = (a.x * a.x + a.y * a.y).sqrt();
        let home = if dist > 40.0 {
            let to_home = (-a.y).atan2(-a.x);
            0.6 * crate::wrap_angle(to_home - a.heading)
        } else {
            0.0
        };
        let target_speed = match self.mode {
            Mode::Move { target_speed } => target_speed,
            Mode::Stop => 0.0,
        };
        match self.kind {
            ActorKind::Person => {
                // Ornstein-Uhlenbeck turn rate, τ = 2 s.
                let sigma = if self.mode == Mode::Stop { 0.3 } else { 0.7 };
                self.turn_rate +=
                    -self.turn_rate / 2.0 * dt + sigma * dt.sqrt() * normal::sample(rng);
                self.turn_rate = self.turn_rate.clamp(-1.5, 1.5);
                a.heading = crate::wrap_angle(a.heading + (self.turn_rate + home) * dt);
                let accel = 1.5 * dt;
                a.speed += (target_speed - a.speed).clamp(-accel, accel);
                a.phase = (a.phase + std::f64::consts::TAU * a.speed / 1.4 * dt)
                    .rem_euclid(std::f64::consts::TAU);
                a.swing = 0.45 * (a.speed / 1.4).min(1.2);
            }
            ActorKind::Car => {
                // Curvature-limited steering: ω = κ v.
                self.turn_rate +=
                    -self.turn_rate / 3.0 * dt + 0.06 * dt.sqrt() * normal::sample(rng);
                self.turn_rate = self.turn_rate.clamp(-0.12, 0.12);
                a.heading =
                    crate::wrap_angle(a.heading + (self.turn_rate + home * 0.1) * a.speed * dt);
                let accel = 2.5 * dt;
                a.speed += (target_speed - a.speed).clamp(-accel, accel);
                a.phase = (a.phase + a.speed / 0.32 * dt).rem_euclid(std::f64::consts::TAU);
                a.swing = 0.0;
            }
        }
        a.x += a.speed * a.heading.cos() * dt;
        a.y += a.speed * a.heading.sin() * dt;
        self.index += 1;
    }
}

/// Standard normal samples by Box–Muller (avoids a dependency for one
/// function).
mod rand_distr_normal {
    use rand::Rng;
    pub fn sample<R: Rng>(rng: &mut R) -> f64 {
        let u1: f64 = rng.random_range(f64::EPSILON..1.0);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}
