//! `geometry_msgs/msg/PoseWithCovarianceStamped` and the types it holds,
//! laid out field for field as the ROS 2 `.msg` files say, and its CDR
//! body (XCDR1 little endian, what rmw_zenoh's Fast-CDR writes).

use serde::ser::{SerializeTuple, Serializer};
use serde::Serialize;

/// The variance given to the dimensions hde does not estimate (z, roll,
/// pitch): a large value on the diagonal with zero cross terms, the
/// convention ROS 2 consumers (robot_localization, Nav2) read as "not
/// measured".
pub const UNKNOWN_VARIANCE: f64 = 1e6;

/// The 4-byte encapsulation header before every CDR body: representation
/// `CDR_LE` (0x0001), options zero.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The message could not be encoded.
#[derive(Debug, thiserror::Error)]
#[error("cannot encode the message in CDR")]
pub struct EncodeError(#[source] pub cdr_encoding::Error);

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Time {
    /// Seconds since the Unix epoch.
    pub sec: i32,
    /// Nanoseconds in `[0, 1e9)`.
    pub nanosec: u32,
}

impl Time {
    /// Nanoseconds since the Unix epoch as ROS time (seconds saturate at
    /// `i32::MAX`, in 2038).
    pub fn from_unix_ns(ns: u64) -> Time {
        Time {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Header {
    /// When the data was captured.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Point {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Metres.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Quaternion {
    /// A rotation by `yaw` radians about +z (counter-clockwise seen from
    /// above, as θ_world is).
    pub fn from_yaw(yaw: f64) -> Quaternion {
        let (s, c) = (yaw / 2.0).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `float64[36]`: serde has no arrays over 32, so the 36 doubles are a
/// tuple written in order (a fixed array has no length in CDR).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance6(pub [f64; 36]);

impl Serialize for Covariance6 {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6×6 covariance of (x, y, z, rotation about x, y, z).
    pub covariance: Covariance6,
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseWithCovarianceStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The pose and its covariance.
    pub pose: PoseWithCovariance,
}

/// Index in the 6×6 covariance of each of (x, y, θ).
const PLANAR_AXES: [usize; 3] = [0, 1, 5];

impl PoseWithCovarianceStamped {
    /// The actor's ground pose `[x, y, θ_world]` with its row-major 3×3
    /// covariance, at z = 0, stamped `stamp_unix_ns` (wall clock) in
    /// `frame_id`. The 3×3 goes to rows and columns x, y and yaw of the
    /// 6×6; z, roll and pitch get [`UNKNOWN_VARIANCE`].
    pub fn planar(
        x: f64,
        y: f64,
        theta: f64,
        covariance: &[f64; 9],
        stamp_unix_ns: u64,
        frame_id: &str,
    ) -> PoseWithCovarianceStamped {
        let mut c = [0.0; 36];
        for axis in [2, 3, 4] {
            c[axis * 6 + axis] = UNKNOWN_VARIANCE;
        }
        for (i, a) in PLANAR_AXES.iter().enumerate() {
            for (j, b) in PLANAR_AXES.iter().enumerate() {
                c[a * 6 + b] = covariance[i * 3 + j];
            }
        }
        PoseWithCovarianceStamped {
            header: Header {
                stamp: Time::from_unix_ns(stamp_unix_ns),
                frame_id: frame_id.to_owned(),
            },
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Point { x, y, z: 0.0 },
                    orientation: Quaternion::from_yaw(theta),
                },
                covariance: Covariance6(c),
            },
        }
    }

    /// The serialized message as rmw_zenoh puts it on the wire: the
    /// encapsulation header, then the CDR body.
    pub fn to_cdr(&self) -> Result<Vec<u8>, EncodeError> {
        let body = cdr_encoding::to_vec::<_, byteorder::LittleEndian>(self).map_err(EncodeError)?;
        let mut out = Vec::with_capacity(CDR_LE_HEADER.len() + body.len());
        out.extend_from_slice(&CDR_LE_HEADER);
        out.extend_from_slice(&body);
        Ok(out)
    }
}
