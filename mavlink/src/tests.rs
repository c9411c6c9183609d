use super::*;
use mavlink::dialects::common::{
    ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, GIMBAL_DEVICE_ATTITUDE_STATUS_DATA,
    GLOBAL_POSITION_INT_DATA, LOCAL_POSITION_NED_DATA, TIMESYNC_DATA,
};

const MS: u64 = 1_000_000;

fn header(system: u32, component: u8) -> MavHeader {
    MavHeader {
        system_id: system,
        component_id: component,
        sequence: 0,
    }
}

fn level(time_boot_ms: u32) -> MavMessage {
    MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
        time_boot_ms,
        q1: 1.0,
        ..Default::default()
    })
}

fn local(time_boot_ms: u32, north: f32) -> MavMessage {
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms,
        x: north,
        z: -20.0,
        ..Default::default()
    })
}

#[test]
fn timesync_puts_autopilot_times_on_the_local_clock() {
    let mut b = Bridge::new(&hde_config::Mavlink::default());
    let ap = header(1, 1);
    // Before TIMESYNC nothing is aligned.
    let out = b.handle(&ap, &local(10_000, 0.0), 5_000 * MS);
    assert_eq!(out.rejected, Some("no TIMESYNC answer yet"));
    // The autopilot booted 4 s before local 1 s: its clock = local − 1 s... + 4 s.
    let Some(MavMessage::TIMESYNC(req)) = b.timesync_request(5_000 * MS) else {
        panic!("a request")
    };
    assert_eq!(req.tc1, 0);
    let reply = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: (5_000 * MS + 3_000 * MS + MS / 2) as i64,
        ts1: req.ts1,
    });
    let out = b.handle(&ap, &reply, 5_001 * MS);
    assert_eq!(out.synced, Some((3_000 * MS as i64, MS / 2)));
    // time_boot_ms 8 010 is local 5 010 ms.
    b.handle(&ap, &local(8_010, 1.0), 5_011 * MS);
    let out = b.handle(&ap, &level(8_020), 5_021 * MS);
    let p = out.pose.expect("a pose");
    assert_eq!(p.t_ns, 5_020 * MS);
    assert_eq!(p.translation, [0.0, 1.0, 20.0]);
    assert_eq!(b.counts.poses, 1);
    // The autopilot's own request is answered with our clock.
    let ask = MavMessage::TIMESYNC(TIMESYNC_DATA { tc1: 0, ts1: 77 });
    let out = b.handle(&ap, &ask, 6_000 * MS);
    assert!(
        matches!(out.reply, Some(MavMessage::TIMESYNC(TIMESYNC_DATA { tc1, ts1: 77 })) if tc1 == (6_000 * MS) as i64)
    );
}

#[test]
fn a_clock_that_jumps_is_measured_again() {
    let cfg = hde_config::Mavlink::default();
    let mut b = Bridge::new(&cfg);
    let ap = header(1, 1);
    let Some(MavMessage::TIMESYNC(req)) = b.timesync_request(MS) else {
        panic!()
    };
    let reply = TIMESYNC_DATA {
        tc1: MS as i64,
        ts1: req.ts1,
    };
    b.handle(&ap, &MavMessage::TIMESYNC(reply), MS);
    assert!(b.aligned());
    // The autopilot rebooted: its times are far behind their arrival.
    for i in 0..RESYNC_AFTER {
        let out = b.handle(&ap, &level(5 + i), 100_000 * MS);
        assert!(out.rejected.is_some() && out.pose.is_none());
        assert_eq!(out.resynced, i + 1 == RESYNC_AFTER);
    }
    assert!(!b.aligned());
}

#[test]
fn one_autopilot_and_the_quaternion_over_euler_angles() {
    let cfg = hde_config::Mavlink {
        time: MavTime::Receipt,
        ..Default::default()
    };
    let mut b = Bridge::new(&cfg);
    b.handle(&header(1, 1), &local(0, 0.0), 10 * MS);
    // A second vehicle on the same network is ignored.
    assert!(b.handle(&header(2, 1), &level(0), 11 * MS).pose.is_none());
    let yaw90 = MavMessage::ATTITUDE(ATTITUDE_DATA {
        yaw: std::f32::consts::FRAC_PI_2,
        ..Default::default()
    });
    let p = b.handle(&header(1, 1), &yaw90, 12 * MS).pose.unwrap();
    // Looking east: the optical axis is world +x.
    assert!((p.rotation[2] - 1.0).abs() < 1e-6, "{:?}", p.rotation);
    assert!(b.handle(&header(1, 1), &level(0), 13 * MS).pose.is_some());
    // Once quaternions come, ATTITUDE is not used.
    assert!(b.handle(&header(1, 1), &yaw90, 14 * MS).pose.is_none());
    let bad = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA::default());
    let out = b.handle(&header(1, 1), &bad, 15 * MS);
    assert!(out.rejected.unwrap().contains("not unit length"));
    assert_eq!(b.system(), Some(1));
}

#[test]
fn global_positions_and_the_gimbal_make_the_pose() {
    let cfg = hde_config::Mavlink {
        time: MavTime::Receipt,
        position: MavPosition::Global,
        origin: [47.0, 8.0, 400.0],
        gimbal: true,
        ..Default::default()
    };
    let mut b = Bridge::new(&cfg);
    let ap = header(1, 1);
    let fix = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
        lat: 470_000_000,
        lon: 80_000_000,
        alt: 430_000,
        vx: 100,
        ..Default::default()
    });
    b.handle(&ap, &fix, 0);
    // No pose before the gimbal says where the camera looks.
    assert!(b.handle(&ap, &level(0), 0).pose.is_none());
    let gimbal = MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
        q: [
            std::f32::consts::FRAC_1_SQRT_2,
            0.0,
            0.0,
            std::f32::consts::FRAC_1_SQRT_2,
        ],
        flags: GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
        angular_velocity_x: f32::NAN,
        angular_velocity_y: f32::NAN,
        angular_velocity_z: f32::NAN,
        ..Default::default()
    });
    let p = b.handle(&header(1, 154), &gimbal, 100 * MS).pose.unwrap();
    // 30 m up, 0.1 m north after 100 ms at 1 m/s, looking east.
    assert!(
        (p.translation[2] - 30.0).abs() < 1e-3,
        "{:?}",
        p.translation
    );
    assert!((p.translation[1] - 0.1).abs() < 1e-3, "{:?}", p.translation);
    assert!((p.rotation[2] - 1.0).abs() < 1e-6);
    assert!(!earth_frame(GimbalDeviceFlags::empty()));
    assert!(earth_frame(GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_LOCK));
    assert!(earth_frame(
        GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
    ));
}
