//! The flight controller's side of hde: MAVLink messages of the common
//! dialect into the camera's pose (`T_world_camera`) at this machine's
//! `CLOCK_MONOTONIC`, what `hde mavlink` publishes on `camera_pose`
//! (`docs/decisions/0009-mavlink-bridge-process.md`).
//!
//! * the vehicle's attitude: `ATTITUDE_QUATERNION` (or `ATTITUDE` when the
//!   autopilot sends no quaternion), with its body rates;
//! * its position: `LOCAL_POSITION_NED`, or `GLOBAL_POSITION_INT` in metres
//!   from `mavlink.origin`, with its velocity;
//! * with `mavlink.gimbal`, the camera's attitude from
//!   `GIMBAL_DEVICE_ATTITUDE_STATUS` (vehicle or earth frame by its flags);
//! * the mount (`mavlink.mount_offset_m`, `mount_rotation_deg`);
//! * each message's `time_boot_ms` put on the local clock by TIMESYNC (or
//!   its arrival less `mavlink.latency_ms`).
//!
//! A pose is made at the instant of each attitude (and gimbal) message,
//! the other parts brought to it by their rates ([`fuse`]); none is made
//! while a part is missing or older than `mavlink.max_age_ms`. Pure but for
//! [`link`]: [`Bridge::handle`] takes a message and its arrival time.
//!
//! ```
//! use hde_mavlink::Bridge;
//! use mavlink::dialects::common::{MavMessage, ATTITUDE_QUATERNION_DATA, LOCAL_POSITION_NED_DATA};
//!
//! let cfg = hde_config::Mavlink { time: hde_config::MavTime::Receipt, ..Default::default() };
//! let mut bridge = Bridge::new(&cfg);
//! let h = mavlink::MavHeader { system_id: 1, component_id: 1, sequence: 0 };
//! let pos = LOCAL_POSITION_NED_DATA { z: -20.0, ..Default::default() };
//! bridge.handle(&h, &MavMessage::LOCAL_POSITION_NED(pos), 1_000_000);
//! let att = ATTITUDE_QUATERNION_DATA { q1: 1.0, ..Default::default() };
//! let out = bridge.handle(&h, &MavMessage::ATTITUDE_QUATERNION(att), 2_000_000);
//! // 20 m above the origin, looking north.
//! assert_eq!(out.pose.unwrap().translation, [0.0, 0.0, 20.0]);
//! ```

pub mod clock;
pub mod fuse;
pub mod geometry;
pub mod link;

pub use clock::{Clock, TimeSync};
pub use fuse::{Fusion, Missing, PoseAt};
pub use link::{Link, LinkError, Received};
pub use mavlink;

use hde_config::{MavPosition, MavTime};
use mavlink::dialects::common::{GimbalDeviceFlags, MavMessage};
use mavlink::MavHeader;
use nalgebra::Vector3;

/// Aligned times further than this in the future of their arrival are
/// wrong (a clock that jumped).
const MAX_AHEAD_NS: u64 = 100_000_000;
/// Aligned times further than this in the past of their arrival are wrong.
const MAX_BEHIND_NS: u64 = 2_000_000_000;
/// Consecutive misaligned messages after which TIMESYNC starts over (the
/// autopilot rebooted).
const RESYNC_AFTER: u32 = 10;

/// What the bridge did with one message.
#[derive(Debug, Default)]
pub struct Handled {
    /// A camera pose to publish.
    pub pose: Option<PoseAt>,
    /// A message to send back (the answer to the autopilot's TIMESYNC).
    pub reply: Option<MavMessage>,
    /// Why the message was not used, when it was one the bridge reads.
    pub rejected: Option<&'static str>,
    /// TIMESYNC improved its estimate: `(offset_ns, uncertainty_ns)`.
    pub synced: Option<(i64, u64)>,
    /// The clock was found to jump and is measured again.
    pub resynced: bool,
}

/// Counters of [`Bridge::handle`].
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    /// Messages of the autopilot's system.
    pub messages: u64,
    /// Camera poses made.
    pub poses: u64,
    /// Messages read but not used (bad values, unaligned times).
    pub rejected: u64,
}

/// Messages in, camera poses out (see the crate documentation).
#[derive(Debug, Clone)]
pub struct Bridge {
    cfg: hde_config::Mavlink,
    clock: Clock,
    fusion: Fusion,
    system: Option<u8>,
    quaternion_seen: bool,
    misaligned: u32,
    best_uncertainty: Option<u64>,
    /// What it did so far.
    pub counts: Counts,
}

/// A finite `f32` as `f64`, 0 when NaN (MAVLink's "unknown").
fn known(v: f32) -> f64 {
    if v.is_finite() {
        f64::from(v)
    } else {
        0.0
    }
}

impl Bridge {
    /// A bridge for `[mavlink]`.
    pub fn new(cfg: &hde_config::Mavlink) -> Bridge {
        let mount = geometry::Mount::new(cfg.mount_offset_m, cfg.mount_rotation_deg);
        let max_age_ns = (cfg.max_age_ms * 1e6) as u64;
        Bridge {
            clock: match cfg.time {
                MavTime::Timesync => Clock::Sync(TimeSync::default()),
                MavTime::Receipt => Clock::Receipt((cfg.latency_ms * 1e6) as u64),
            },
            fusion: Fusion::new(mount, cfg.gimbal, max_age_ns),
            system: (cfg.system_id != 0).then_some(cfg.system_id),
            quaternion_seen: false,
            misaligned: 0,
            best_uncertainty: None,
            counts: Counts::default(),
            cfg: cfg.clone(),
        }
    }

    /// The autopilot's system id, once heard.
    pub fn system(&self) -> Option<u8> {
        self.system
    }

    /// The clock alignment's uncertainty, ns (`None` before TIMESYNC).
    pub fn uncertainty_ns(&self) -> Option<u64> {
        self.clock.uncertainty_ns()
    }

    /// The fusion state (which part is oldest).
    pub fn fusion(&self) -> &Fusion {
        &self.fusion
    }

    /// A TIMESYNC request to send now (`None` with `time = "receipt"`).
    pub fn timesync_request(&mut self, now_ns: u64) -> Option<MavMessage> {
        match &mut self.clock {
            Clock::Sync(s) => Some(link::timesync(0, s.sent(now_ns))),
            Clock::Receipt(_) => None,
        }
    }

    /// Whether TIMESYNC has an estimate (always with `time = "receipt"`).
    pub fn aligned(&self) -> bool {
        self.clock.uncertainty_ns().is_some()
    }

    /// Takes one message that arrived at `arrival_ns` (local monotonic).
    pub fn handle(&mut self, h: &MavHeader, msg: &MavMessage, arrival_ns: u64) -> Handled {
        let mut out = Handled::default();
        let from = u8::try_from(h.system_id).unwrap_or(0);
        if let MavMessage::TIMESYNC(t) = msg {
            self.timesync(t.tc1, t.ts1, arrival_ns, &mut out);
            return out;
        }
        let Some(time_boot_ms) = time_of(msg) else {
            return out;
        };
        match self.system {
            Some(s) if s != from => return out,
            Some(_) => {}
            None if matches!(msg, MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(_)) => return out,
            None => self.system = Some(from),
        }
        self.counts.messages += 1;
        let Some(t_ns) = self.align(time_boot_ms, arrival_ns, &mut out) else {
            self.counts.rejected += 1;
            return out;
        };
        match self.take(msg, t_ns) {
            Ok(true) => {
                if let Ok(p) = self.fusion.pose_at(t_ns) {
                    self.counts.poses += 1;
                    out.pose = Some(p);
                }
            }
            Ok(false) => {}
            Err(why) => {
                self.counts.rejected += 1;
                out.rejected = Some(why);
            }
        }
        out
    }

    fn timesync(&mut self, tc1: i64, ts1: i64, arrival_ns: u64, out: &mut Handled) {
        if tc1 == 0 {
            // The autopilot measures our clock: answer with it.
            out.reply = Some(link::timesync(arrival_ns as i64, ts1));
            return;
        }
        if let Clock::Sync(s) = &mut self.clock {
            if s.reply(tc1, ts1, arrival_ns) {
                let est = s.estimate();
                let u = est.map(|(_, u)| u);
                if u < self.best_uncertainty || self.best_uncertainty.is_none() {
                    self.best_uncertainty = u;
                    out.synced = est;
                }
            }
        }
    }

    /// The local instant of a message, checked against its arrival.
    fn align(&mut self, time_boot_ms: u32, arrival_ns: u64, out: &mut Handled) -> Option<u64> {
        let t = self.clock.local_ns(time_boot_ms, arrival_ns);
        if !self.aligned() {
            out.rejected = Some("no TIMESYNC answer yet");
            return None;
        }
        let plausible =
            t.filter(|&t| t <= arrival_ns + MAX_AHEAD_NS && t + MAX_BEHIND_NS >= arrival_ns);
        if plausible.is_some() {
            self.misaligned = 0;
            return plausible;
        }
        self.misaligned += 1;
        out.rejected = Some("its time is far from its arrival (the autopilot's clock jumped?)");
        if self.misaligned >= RESYNC_AFTER {
            if let Clock::Sync(s) = &mut self.clock {
                s.reset();
                self.best_uncertainty = None;
                self.misaligned = 0;
                out.resynced = true;
            }
        }
        None
    }

    /// Feeds one part to the fusion; `Ok(true)` when a pose is due at its
    /// instant (an attitude, or a gimbal attitude on a gimbal).
    fn take(&mut self, msg: &MavMessage, t_ns: u64) -> Result<bool, &'static str> {
        match msg {
            MavMessage::ATTITUDE_QUATERNION(a) => {
                self.quaternion_seen = true;
                let q = geometry::quaternion([a.q1, a.q2, a.q3, a.q4])
                    .ok_or("ATTITUDE_QUATERNION with a quaternion that is not unit length")?;
                let rates =
                    Vector3::new(known(a.rollspeed), known(a.pitchspeed), known(a.yawspeed));
                self.fusion.attitude(fuse::Attitude { t_ns, q, rates });
                Ok(true)
            }
            MavMessage::ATTITUDE(a) if !self.quaternion_seen => {
                let e = [a.roll, a.pitch, a.yaw];
                if !e.iter().all(|v| v.is_finite()) {
                    return Err("ATTITUDE with angles that are not finite");
                }
                let [r, p, y] = e.map(f64::from);
                let rates =
                    Vector3::new(known(a.rollspeed), known(a.pitchspeed), known(a.yawspeed));
                let q = geometry::from_euler(r, p, y);
                self.fusion.attitude(fuse::Attitude { t_ns, q, rates });
                Ok(true)
            }
            MavMessage::LOCAL_POSITION_NED(p) if self.cfg.position == MavPosition::Local => {
                let ned = Vector3::new(p.x, p.y, p.z).map(f64::from);
                if !ned.iter().all(|v| v.is_finite()) {
                    return Err("LOCAL_POSITION_NED with a position that is not finite");
                }
                let velocity = Vector3::new(known(p.vx), known(p.vy), known(p.vz));
                self.fusion.position(fuse::Position {
                    t_ns,
                    ned,
                    velocity,
                });
                Ok(false)
            }
            MavMessage::GLOBAL_POSITION_INT(g) if self.cfg.position == MavPosition::Global => {
                if g.lat == 0 && g.lon == 0 {
                    return Err("GLOBAL_POSITION_INT without a fix (latitude and longitude 0)");
                }
                let (lat, lon) = (f64::from(g.lat) * 1e-7, f64::from(g.lon) * 1e-7);
                let ned =
                    geometry::ned_of_geodetic(lat, lon, f64::from(g.alt) * 1e-3, self.cfg.origin);
                let velocity = Vector3::new(g.vx, g.vy, g.vz).map(|v| f64::from(v) * 0.01);
                self.fusion.position(fuse::Position {
                    t_ns,
                    ned,
                    velocity,
                });
                Ok(false)
            }
            MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(g) if self.cfg.gimbal => {
                let q = geometry::quaternion(g.q).ok_or(
                    "GIMBAL_DEVICE_ATTITUDE_STATUS with a quaternion that is not unit length",
                )?;
                let rates = Vector3::new(
                    known(g.angular_velocity_x),
                    known(g.angular_velocity_y),
                    known(g.angular_velocity_z),
                );
                self.fusion.gimbal(fuse::Gimbal {
                    t_ns,
                    q,
                    rates,
                    earth_frame: earth_frame(g.flags),
                });
                Ok(true)
            }
            _ => Ok(false),
        }
    }
}

/// Whether a gimbal's attitude is relative to north: the explicit frame
/// flags, else (older gimbals) yaw lock.
pub fn earth_frame(flags: GimbalDeviceFlags) -> bool {
    if flags.contains(GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME) {
        false
    } else if flags.contains(GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME) {
        true
    } else {
        flags.contains(GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_LOCK)
    }
}

/// `time_boot_ms` of the messages the bridge reads.
fn time_of(msg: &MavMessage) -> Option<u32> {
    Some(match msg {
        MavMessage::ATTITUDE_QUATERNION(a) => a.time_boot_ms,
        MavMessage::ATTITUDE(a) => a.time_boot_ms,
        MavMessage::LOCAL_POSITION_NED(p) => p.time_boot_ms,
        MavMessage::GLOBAL_POSITION_INT(g) => g.time_boot_ms,
        MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(g) => g.time_boot_ms,
        _ => return None,
    })
}

#[cfg(test)]
mod tests;
