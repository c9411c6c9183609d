//! `[mavlink]`: the flight controller's link when `camera.pose = "mavlink"`
//! (`hde mavlink`, the bridge `hde run` starts): where the stream comes
//! from, how positions are read, whether the camera sits on a gimbal, the
//! camera's mount and how the autopilot's clock is aligned to the frames'.

use serde::{Deserialize, Serialize};

use crate::error::{check, Invalid};

/// `mavlink.position`: which message gives the vehicle's position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MavPosition {
    /// `LOCAL_POSITION_NED`: the world is the autopilot's local origin
    /// (x east, y north, z up).
    Local,
    /// `GLOBAL_POSITION_INT`, turned into metres east, north and up of
    /// `mavlink.origin`.
    Global,
}

/// `mavlink.time`: how a message's autopilot time becomes this machine's
/// `CLOCK_MONOTONIC`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MavTime {
    /// TIMESYNC exchanges measure the autopilot clock's offset; its
    /// uncertainty is half the best round trip.
    Timesync,
    /// A message's instant is its arrival minus `mavlink.latency_ms` (for
    /// an autopilot that does not answer TIMESYNC).
    Receipt,
}

/// `[mavlink]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Mavlink {
    /// `udpin:ADDR:PORT` (listen), `udpout:ADDR:PORT` (send first) or
    /// `tcpout:ADDR:PORT` (connect).
    pub url: String,
    /// The autopilot's MAVLink system id; 0 = the first one heard.
    pub system_id: u8,
    /// Which message gives the position.
    pub position: MavPosition,
    /// With `position = "global"`: the world's origin, `[latitude_deg,
    /// longitude_deg, altitude_m]` (altitude above mean sea level, as
    /// `GLOBAL_POSITION_INT.alt`).
    pub origin: [f64; 3],
    /// The camera rides on a gimbal that sends `GIMBAL_DEVICE_ATTITUDE_STATUS`;
    /// `false`: the camera is fixed to the body.
    pub gimbal: bool,
    /// The camera (or the gimbal's pivot) relative to the autopilot's
    /// position reference, body axes `[forward, right, down]`, metres.
    pub mount_offset_m: [f64; 3],
    /// The camera's rotation relative to the body (fixed mount) or to the
    /// gimbal's attitude, `[roll, pitch, yaw]` degrees, applied yaw, pitch,
    /// then roll; `[0, 0, 0]` looks forward, `[0, -90, 0]` straight down.
    pub mount_rotation_deg: [f64; 3],
    /// How message times are aligned to the frames' clock.
    pub time: MavTime,
    /// With `time = "receipt"`: how long a message takes to arrive, ms.
    pub latency_ms: f64,
    /// A part of the pose (attitude, position, gimbal) older than this
    /// stops the camera poses; raycast then flags the actor's poses
    /// `CAMERA_POSE_STALE`.
    pub max_age_ms: f64,
}

impl Default for Mavlink {
    fn default() -> Self {
        Mavlink {
            url: "udpin:127.0.0.1:14550".into(),
            system_id: 0,
            position: MavPosition::Local,
            origin: [0.0; 3],
            gimbal: false,
            mount_offset_m: [0.0; 3],
            mount_rotation_deg: [0.0; 3],
            time: MavTime::Timesync,
            latency_ms: 0.0,
            max_age_ms: 200.0,
        }
    }
}

/// The URL schemes the bridge can open.
pub const MAVLINK_SCHEMES: [&str; 3] = ["udpin", "udpout", "tcpout"];

impl Mavlink {
    /// Checks `[mavlink]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        check(
            url_ok(&self.url),
            "mavlink.url",
            format!("{:?}", self.url),
            "\"udpin:ADDR:PORT\" (listen, e.g. \"udpin:127.0.0.1:14550\"), \
             \"udpout:ADDR:PORT\" or \"tcpout:ADDR:PORT\" (a serial link goes through mavlink-router)",
        )?;
        let [lat, lon, alt] = self.origin;
        check(
            lat.is_finite()
                && lon.is_finite()
                && alt.is_finite()
                && lat.abs() <= 90.0
                && lon.abs() <= 180.0
                && alt.abs() < 1e5,
            "mavlink.origin",
            format!("{:?}", self.origin),
            "[latitude_deg, longitude_deg, altitude_m] with |lat| <= 90, |lon| <= 180",
        )?;
        check(
            self.position == MavPosition::Local || self.origin != [0.0; 3],
            "mavlink.origin",
            format!("{:?}", self.origin),
            "the world's origin for position = \"global\", e.g. origin = [47.3977, 8.5456, 488.0] \
             (or position = \"local\" for LOCAL_POSITION_NED)",
        )?;
        check(
            self.mount_offset_m
                .iter()
                .all(|v| v.is_finite() && v.abs() <= 10.0),
            "mavlink.mount_offset_m",
            format!("{:?}", self.mount_offset_m),
            "[forward, right, down] metres from the autopilot's position reference, each |value| <= 10",
        )?;
        let [roll, pitch, yaw] = self.mount_rotation_deg;
        check(
            [roll, pitch, yaw].iter().all(|v| v.is_finite())
                && roll.abs() <= 180.0
                && pitch.abs() <= 90.0
                && yaw.abs() <= 360.0,
            "mavlink.mount_rotation_deg",
            format!("{:?}", self.mount_rotation_deg),
            "[roll, pitch, yaw] degrees, |roll| <= 180, |pitch| <= 90 (-90 = looking down), |yaw| <= 360",
        )?;
        check(
            self.latency_ms.is_finite() && (0.0..=1000.0).contains(&self.latency_ms),
            "mavlink.latency_ms",
            self.latency_ms,
            "0 ..= 1000 ms",
        )?;
        check(
            self.max_age_ms.is_finite() && (1.0..=5000.0).contains(&self.max_age_ms),
            "mavlink.max_age_ms",
            self.max_age_ms,
            "1 ..= 5000 ms",
        )
    }
}

/// Whether `url` is `SCHEME:HOST:PORT` with a scheme the bridge opens and
/// a port number.
fn url_ok(url: &str) -> bool {
    let Some((scheme, rest)) = url.split_once(':') else {
        return false;
    };
    let Some((host, port)) = rest.rsplit_once(':') else {
        return false;
    };
    MAVLINK_SCHEMES.contains(&scheme) && !host.is_empty() && port.parse::<u16>().is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_need_a_scheme_a_host_and_a_port() {
        for ok in [
            "udpin:127.0.0.1:14550",
            "udpin:0.0.0.0:14540",
            "udpout:192.0.2.1:14550",
            "tcpout:localhost:5760",
        ] {
            assert!(url_ok(ok), "{ok}");
        }
        for bad in [
            "",
            "udpin:14550",
            "udp:127.0.0.1:14550",
            "serial:/dev/ttyAMA0:921600",
            "udpin:127.0.0.1:port",
            "udpin::14550",
        ] {
            assert!(!url_ok(bad), "{bad}");
        }
    }
}
