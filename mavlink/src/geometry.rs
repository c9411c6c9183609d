//! From the autopilot's frames to hde's: MAVLink's attitudes are rotations
//! body (x forward, y right, z down) → local NED (x north, y east, z down);
//! hde's world is ENU (x east, y north, z up) about the same origin and its
//! camera axes are OpenCV's (x right, y down, z forward)
//! (`docs/architecture.md`, "Angles").

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

/// NED vectors in ENU: east = NED y, north = NED x, up = −NED z.
pub fn enu_from_ned() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 1.0, 0.0, //
        1.0, 0.0, 0.0, //
        0.0, 0.0, -1.0,
    ))
}

/// The OpenCV camera axes in the camera's FRD axes (x forward along the
/// optical axis, y right, z down): x_cv = y_frd, y_cv = z_frd, z_cv = x_frd.
pub fn frd_from_cv() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0, //
        1.0, 0.0, 0.0, //
        0.0, 1.0, 0.0,
    ))
}

/// A MAVLink quaternion `[w, x, y, z]`, normalised; `None` when it is not
/// finite or far from unit length (a corrupt or uninitialised field).
pub fn quaternion(q: [f32; 4]) -> Option<UnitQuaternion<f64>> {
    let [w, x, y, z] = q.map(f64::from);
    let q = Quaternion::new(w, x, y, z);
    let n = q.norm();
    (n.is_finite() && (0.5..=1.5).contains(&n)).then(|| UnitQuaternion::from_quaternion(q))
}

/// The rotation of `ATTITUDE`'s Euler angles (aerospace order: yaw about
/// z, then pitch about y, then roll about x), radians.
pub fn from_euler(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}

/// The heading of a body attitude: the compass angle of its x axis,
/// radians from north towards east.
pub fn yaw_of(body: &UnitQuaternion<f64>) -> f64 {
    let x = body * Vector3::x();
    x.y.atan2(x.x)
}

/// `q` turned for `dt` seconds at body rates `omega` (rad/s about the
/// body's own axes, as `ATTITUDE_QUATERNION.rollspeed`, …).
pub fn turn_body(q: &UnitQuaternion<f64>, omega: &Vector3<f64>, dt: f64) -> UnitQuaternion<f64> {
    q * UnitQuaternion::from_scaled_axis(omega * dt)
}

/// `q` turned for `dt` seconds at `omega` (rad/s about the axes of the
/// frame `q` is given in, as the gimbal's angular velocity).
pub fn turn_frame(q: &UnitQuaternion<f64>, omega: &Vector3<f64>, dt: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(omega * dt) * q
}

/// The camera's place on the vehicle (`[mavlink]` mount keys).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mount {
    /// The camera (or the gimbal's pivot) in body axes (forward, right,
    /// down), metres from the autopilot's position reference.
    pub offset: Vector3<f64>,
    /// The camera's FRD axes in the body's (fixed mount) or the gimbal's.
    pub rotation: UnitQuaternion<f64>,
}

impl Mount {
    /// From `mount_offset_m` and `mount_rotation_deg` (`[roll, pitch, yaw]`).
    pub fn new(offset_m: [f64; 3], rotation_deg: [f64; 3]) -> Mount {
        let [r, p, y] = rotation_deg.map(f64::to_radians);
        Mount {
            offset: Vector3::from(offset_m),
            rotation: from_euler(r, p, y),
        }
    }
}

/// Where the camera's attitude comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Carrier {
    /// Fixed to the body.
    Body,
    /// On a gimbal whose attitude is relative to the vehicle's heading
    /// (`GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME`, or no yaw lock).
    GimbalVehicle(UnitQuaternion<f64>),
    /// On a gimbal whose attitude is relative to north
    /// (`GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME`, or yaw lock).
    GimbalEarth(UnitQuaternion<f64>),
}

/// `T_world_camera` from the vehicle's attitude `body` (body → NED), its
/// position `ned` (metres from the local origin) and the camera's carrier
/// and mount: row-major rotation (OpenCV camera axes in ENU) and the
/// camera centre in ENU.
pub fn camera_in_world(
    body: &UnitQuaternion<f64>,
    ned: &Vector3<f64>,
    carrier: Carrier,
    mount: &Mount,
) -> ([f64; 9], [f64; 3]) {
    let holder = match carrier {
        Carrier::Body => *body,
        // q_earth = q_delta_yaw · q_vehicle (the MAVLink gimbal protocol).
        Carrier::GimbalVehicle(q) => UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_of(body)) * q,
        Carrier::GimbalEarth(q) => q,
    };
    let ned_from_cv =
        holder.to_rotation_matrix() * mount.rotation.to_rotation_matrix() * frd_from_cv();
    let world = enu_from_ned() * ned_from_cv;
    let centre = enu_from_ned() * (ned + body * mount.offset);
    let m = world.matrix();
    (
        std::array::from_fn(|i| m[(i / 3, i % 3)]),
        [centre.x, centre.y, centre.z],
    )
}

/// WGS84 latitude, longitude (degrees) and altitude (metres) → metres
/// north, east and down of `origin` (`[lat, lon, alt]`), through ECEF.
pub fn ned_of_geodetic(lat_deg: f64, lon_deg: f64, alt_m: f64, origin: [f64; 3]) -> Vector3<f64> {
    let p = ecef(lat_deg, lon_deg, alt_m);
    let o = ecef(origin[0], origin[1], origin[2]);
    let d = p - o;
    let (sl, cl) = origin[0].to_radians().sin_cos();
    let (so, co) = origin[1].to_radians().sin_cos();
    let east = -so * d.x + co * d.y;
    let north = -sl * co * d.x - sl * so * d.y + cl * d.z;
    let up = cl * co * d.x + cl * so * d.y + sl * d.z;
    Vector3::new(north, east, -up)
}

fn ecef(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Vector3<f64> {
    const A: f64 = 6_378_137.0;
    const F: f64 = 1.0 / 298.257_223_563;
    let e2 = F * (2.0 - F);
    let (sl, cl) = lat_deg.to_radians().sin_cos();
    let (so, co) = lon_deg.to_radians().sin_cos();
    let n = A / (1.0 - e2 * sl * sl).sqrt();
    Vector3::new(
        (n + alt_m) * cl * co,
        (n + alt_m) * cl * so,
        (n * (1.0 - e2) + alt_m) * sl,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn axes(r: &[f64; 9]) -> [Vector3<f64>; 3] {
        [0, 1, 2].map(|c| Vector3::new(r[c], r[3 + c], r[6 + c]))
    }

    fn close(a: Vector3<f64>, b: [f64; 3]) -> bool {
        (a - Vector3::from(b)).norm() < 1e-9
    }

    #[test]
    fn a_level_vehicle_facing_east_looks_along_world_x() {
        let body = from_euler(0.0, 0.0, FRAC_PI_2);
        let mount = Mount::new([0.0; 3], [0.0; 3]);
        let (r, c) = camera_in_world(
            &body,
            &Vector3::new(10.0, 20.0, -30.0),
            Carrier::Body,
            &mount,
        );
        let [x, y, z] = axes(&r);
        assert!(close(z, [1.0, 0.0, 0.0]), "forward is east: {z}");
        assert!(close(x, [0.0, -1.0, 0.0]), "right is south: {x}");
        assert!(close(y, [0.0, 0.0, -1.0]), "down is down: {y}");
        // North 10, east 20, 30 above: ENU (20, 10, 30).
        assert_eq!(c, [20.0, 10.0, 30.0]);
    }

    #[test]
    fn a_camera_pitched_down_on_a_gimbal_in_the_vehicle_frame_follows_the_heading() {
        // The vehicle faces north-east and rolls; the gimbal holds the
        // horizon, 90° left of the heading and 30° down.
        let body = from_euler(0.2, -0.1, FRAC_PI_2 / 2.0);
        let gimbal = from_euler(0.0, (-30f64).to_radians(), -FRAC_PI_2);
        let mount = Mount::new([0.2, 0.0, 0.1], [0.0; 3]);
        let (r, c) = camera_in_world(
            &body,
            &Vector3::zeros(),
            Carrier::GimbalVehicle(gimbal),
            &mount,
        );
        let [x, _, z] = axes(&r);
        let (s, co) = (30f64.to_radians().sin(), 30f64.to_radians().cos());
        let h = std::f64::consts::FRAC_1_SQRT_2;
        // Heading 45° − 90° = north-west: ENU (−h, h), 30° below the horizon.
        assert!(close(z, [-h * co, h * co, -s]), "{z}");
        assert!(x.z.abs() < 1e-9, "no roll about the optical axis: {x}");
        // The same attitude given in the earth frame.
        let earth = from_euler(0.0, (-30f64).to_radians(), -FRAC_PI_2 / 2.0);
        let (r2, _) = camera_in_world(
            &body,
            &Vector3::zeros(),
            Carrier::GimbalEarth(earth),
            &mount,
        );
        assert!(r.iter().zip(r2).all(|(a, b)| (a - b).abs() < 1e-9));
        // The offset turns with the body, not the gimbal.
        let arm = enu_from_ned() * (body * Vector3::new(0.2, 0.0, 0.1));
        assert!(close(Vector3::from(c), [arm.x, arm.y, arm.z]));
        let m = Matrix3::from_row_slice(&r);
        assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-12);
        assert!((m.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_fixed_downward_mount_looks_down_with_the_image_top_forward() {
        let body = from_euler(0.0, 0.0, 0.0);
        let mount = Mount::new([0.0; 3], [0.0, -90.0, 0.0]);
        let (r, _) = camera_in_world(&body, &Vector3::zeros(), Carrier::Body, &mount);
        let [x, y, z] = axes(&r);
        assert!(close(z, [0.0, 0.0, -1.0]), "{z}");
        assert!(close(x, [1.0, 0.0, 0.0]), "image right is east: {x}");
        assert!(close(y, [0.0, -1.0, 0.0]), "image down is south: {y}");
    }

    #[test]
    fn rates_turn_attitudes_about_the_right_axes() {
        let q = from_euler(0.0, 0.0, 0.3);
        // A yaw rate about body z of a level vehicle adds to the yaw.
        let t = turn_body(&q, &Vector3::new(0.0, 0.0, 0.5), 0.2);
        assert!((yaw_of(&t) - 0.4).abs() < 1e-12);
        let t = turn_frame(&q, &Vector3::new(0.0, 0.0, -0.5), 0.2);
        assert!((yaw_of(&t) - 0.2).abs() < 1e-12);
        assert!(quaternion([f32::NAN, 0.0, 0.0, 0.0]).is_none());
        assert!(quaternion([0.0; 4]).is_none());
        assert!(quaternion([0.99, 0.0, 0.0, 0.0]).is_some());
    }

    #[test]
    fn geodetic_points_near_the_origin_are_metres_north_east_down() {
        let o = [47.397742, 8.545594, 488.0];
        let p = ned_of_geodetic(o[0], o[1], o[2], o);
        assert!(p.norm() < 1e-6);
        // 0.001° of latitude is about 111.2 m here; of longitude 75.4 m.
        let p = ned_of_geodetic(o[0] + 0.001, o[1] + 0.001, o[2] + 10.0, o);
        assert!((p.x - 111.2).abs() < 0.3, "{p}");
        assert!((p.y - 75.4).abs() < 0.3, "{p}");
        assert!((p.z + 10.0).abs() < 0.01, "{p}");
    }
}
