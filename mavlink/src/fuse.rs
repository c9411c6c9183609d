//! The parts of the camera's pose — the vehicle's attitude, its position,
//! the gimbal's attitude — each from its own message at its own rate,
//! brought to one instant by their rates (attitude by the body rates,
//! position by the velocity, the gimbal by its angular velocity) and
//! combined with the mount into `T_world_camera`.

use nalgebra::{UnitQuaternion, Vector3};

use crate::geometry::{self, Carrier, Mount};

/// The vehicle's attitude at an instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attitude {
    /// Local `CLOCK_MONOTONIC`, ns.
    pub t_ns: u64,
    /// Body → NED.
    pub q: UnitQuaternion<f64>,
    /// Body rates, rad/s (zero where unknown).
    pub rates: Vector3<f64>,
}

/// The vehicle's position at an instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Position {
    /// Local `CLOCK_MONOTONIC`, ns.
    pub t_ns: u64,
    /// Metres north, east, down of the world's origin.
    pub ned: Vector3<f64>,
    /// Velocity, m/s, NED.
    pub velocity: Vector3<f64>,
}

/// The gimbal's attitude at an instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gimbal {
    /// Local `CLOCK_MONOTONIC`, ns.
    pub t_ns: u64,
    /// The camera's FRD axes → the vehicle-heading frame or NED.
    pub q: UnitQuaternion<f64>,
    /// Angular velocity in the frame of `q`, rad/s (zero where unknown).
    pub rates: Vector3<f64>,
    /// `q` is relative to north, not to the vehicle's heading.
    pub earth_frame: bool,
}

/// Which part of the pose is missing or older than `max_age` at an instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Missing {
    /// No recent `ATTITUDE` / `ATTITUDE_QUATERNION`.
    Attitude,
    /// No recent `LOCAL_POSITION_NED` / `GLOBAL_POSITION_INT`.
    Position,
    /// No recent `GIMBAL_DEVICE_ATTITUDE_STATUS`.
    Gimbal,
}

impl Missing {
    /// The message(s) that would supply it.
    pub fn messages(self) -> &'static str {
        match self {
            Missing::Attitude => "ATTITUDE_QUATERNION or ATTITUDE",
            Missing::Position => "LOCAL_POSITION_NED or GLOBAL_POSITION_INT",
            Missing::Gimbal => "GIMBAL_DEVICE_ATTITUDE_STATUS",
        }
    }
}

/// The newest of each part.
#[derive(Debug, Clone)]
pub struct Fusion {
    mount: Mount,
    gimbal: bool,
    max_age_ns: u64,
    attitude: Option<Attitude>,
    position: Option<Position>,
    gimbal_att: Option<Gimbal>,
}

/// A camera pose: `T_world_camera` at a local instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseAt {
    /// Local `CLOCK_MONOTONIC`, ns.
    pub t_ns: u64,
    /// Row-major rotation, OpenCV camera axes in the world (ENU).
    pub rotation: [f64; 9],
    /// The camera centre in the world, metres.
    pub translation: [f64; 3],
}

/// Seconds from `from` to `to` (negative when `to` is earlier).
fn dt(from: u64, to: u64) -> f64 {
    (to as i128 - from as i128) as f64 * 1e-9
}

impl Fusion {
    /// Parts older than `max_age_ns` are not used; with `gimbal` the camera
    /// rides on one.
    pub fn new(mount: Mount, gimbal: bool, max_age_ns: u64) -> Fusion {
        Fusion {
            mount,
            gimbal,
            max_age_ns,
            attitude: None,
            position: None,
            gimbal_att: None,
        }
    }

    /// A newer attitude replaces the one held (an older one is dropped).
    pub fn attitude(&mut self, a: Attitude) {
        if self.attitude.is_none_or(|o| o.t_ns <= a.t_ns) {
            self.attitude = Some(a);
        }
    }

    /// A newer position replaces the one held.
    pub fn position(&mut self, p: Position) {
        if self.position.is_none_or(|o| o.t_ns <= p.t_ns) {
            self.position = Some(p);
        }
    }

    /// A newer gimbal attitude replaces the one held.
    pub fn gimbal(&mut self, g: Gimbal) {
        if self.gimbal_att.is_none_or(|o| o.t_ns <= g.t_ns) {
            self.gimbal_att = Some(g);
        }
    }

    /// The camera's pose at `t_ns`, every part brought to that instant by
    /// its rates; the part that is missing or older than `max_age` if not.
    pub fn pose_at(&self, t_ns: u64) -> Result<PoseAt, Missing> {
        let fresh = |t: u64| t.abs_diff(t_ns) <= self.max_age_ns;
        let a = self
            .attitude
            .filter(|a| fresh(a.t_ns))
            .ok_or(Missing::Attitude)?;
        let p = self
            .position
            .filter(|p| fresh(p.t_ns))
            .ok_or(Missing::Position)?;
        let body = geometry::turn_body(&a.q, &a.rates, dt(a.t_ns, t_ns));
        let ned = p.ned + p.velocity * dt(p.t_ns, t_ns);
        let carrier = if self.gimbal {
            let g = self
                .gimbal_att
                .filter(|g| fresh(g.t_ns))
                .ok_or(Missing::Gimbal)?;
            let q = geometry::turn_frame(&g.q, &g.rates, dt(g.t_ns, t_ns));
            if g.earth_frame {
                Carrier::GimbalEarth(q)
            } else {
                Carrier::GimbalVehicle(q)
            }
        } else {
            Carrier::Body
        };
        let (rotation, translation) = geometry::camera_in_world(&body, &ned, carrier, &self.mount);
        Ok(PoseAt {
            t_ns,
            rotation,
            translation,
        })
    }

    /// The newest instant of the parts that make a pose, each with its
    /// message; the oldest of them says how stale the pose is.
    pub fn oldest_part_ns(&self) -> Option<(u64, Missing)> {
        let mut parts = vec![
            (self.attitude?.t_ns, Missing::Attitude),
            (self.position?.t_ns, Missing::Position),
        ];
        if self.gimbal {
            parts.push((self.gimbal_att?.t_ns, Missing::Gimbal));
        }
        parts.into_iter().min_by_key(|(t, _)| *t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn fusion(gimbal: bool) -> Fusion {
        Fusion::new(Mount::new([0.0; 3], [0.0; 3]), gimbal, 200 * MS)
    }

    #[test]
    fn parts_are_brought_to_the_instant_by_their_rates() {
        let mut f = fusion(false);
        assert_eq!(f.pose_at(0), Err(Missing::Attitude));
        f.attitude(Attitude {
            t_ns: 1_000 * MS,
            q: geometry::from_euler(0.0, 0.0, 0.0),
            rates: Vector3::new(0.0, 0.0, 1.0),
        });
        assert_eq!(f.pose_at(1_000 * MS), Err(Missing::Position));
        f.position(Position {
            t_ns: 990 * MS,
            ned: Vector3::new(10.0, 0.0, -20.0),
            velocity: Vector3::new(2.0, 0.0, 0.0),
        });
        let p = f.pose_at(1_050 * MS).unwrap();
        // 60 ms at 2 m/s north: 10.12 m north = ENU y.
        assert!(
            (p.translation[1] - 10.12).abs() < 1e-9,
            "{:?}",
            p.translation
        );
        assert!((p.translation[2] - 20.0).abs() < 1e-9);
        // 50 ms at 1 rad/s yaw: the optical axis (column 2) at 0.05 rad
        // from north towards east.
        let z = [p.rotation[2], p.rotation[5]];
        assert!((z[0].atan2(z[1]) - 0.05).abs() < 1e-9, "{z:?}");
        // An older attitude does not replace a newer one.
        f.attitude(Attitude {
            t_ns: 900 * MS,
            q: geometry::from_euler(0.0, 0.0, 1.0),
            rates: Vector3::zeros(),
        });
        assert_eq!(f.pose_at(1_050 * MS).unwrap(), p);
        assert_eq!(f.oldest_part_ns(), Some((990 * MS, Missing::Position)));
        // Too old: 200 ms after the position.
        assert_eq!(f.pose_at(1_191 * MS), Err(Missing::Position));
    }

    #[test]
    fn a_gimbal_camera_needs_the_gimbal() {
        let mut f = fusion(true);
        f.attitude(Attitude {
            t_ns: 0,
            q: geometry::from_euler(0.0, 0.0, 0.5),
            rates: Vector3::zeros(),
        });
        f.position(Position {
            t_ns: 0,
            ned: Vector3::zeros(),
            velocity: Vector3::zeros(),
        });
        assert_eq!(f.pose_at(0), Err(Missing::Gimbal));
        f.gimbal(Gimbal {
            t_ns: 0,
            q: geometry::from_euler(0.0, 0.0, 0.25),
            rates: Vector3::new(0.0, 0.0, 1.0),
            earth_frame: false,
        });
        // Heading 0.5 + gimbal 0.25 + 0.1 s at 1 rad/s.
        let p = f.pose_at(100 * MS).unwrap();
        let (e, n) = (p.rotation[2], p.rotation[5]);
        assert!((e.atan2(n) - 0.85).abs() < 1e-9);
    }
}
