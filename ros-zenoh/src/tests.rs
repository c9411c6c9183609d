use super::attachment::{Attachment, ATTACHMENT_LEN};
use super::msg::{PoseWithCovarianceStamped, Quaternion, Time, UNKNOWN_VARIANCE};
use super::names::{self, Durability, EntityKind, Node, Qos, Reliability};
use super::rate::RateLimit;
use super::type_hash::{self, FieldType, TypeDescription};

/// Published hashes: `std_msgs/msg/String`'s is the one in rmw_zenoh's
/// `docs/design.md` (rolling) key example and in the `metadata.yaml` that
/// rosbag2 writes for a recorded `/chatter`; Time's and Header's are the
/// values public ROS 2 tooling lists for Jazzy (rosbags agrees).
const STRING_HASH: &str = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
const TIME_HASH: &str = "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197";
const HEADER_HASH: &str = "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01";
/// What PyPI `rosbags` 0.11.9 (`Typestore.hash_rihs01`, `Stores.ROS2_JAZZY`)
/// computes for `geometry_msgs/msg/PoseWithCovarianceStamped`; the Zenoh
/// test (`tests/zenoh.rs`) recomputes it there on every run.
const POSE_HASH: &str = "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e";

#[test]
fn type_hashes_match_the_published_ones() {
    let string = TypeDescription {
        name: "std_msgs/msg/String",
        fields: &[("data", FieldType::String)],
    };
    assert_eq!(type_hash::rihs01(&string, &[]), STRING_HASH);
    assert_eq!(type_hash::rihs01(&type_hash::TIME, &[]), TIME_HASH);
    assert_eq!(
        type_hash::rihs01(&type_hash::HEADER, &[type_hash::TIME]),
        HEADER_HASH
    );
    assert_eq!(type_hash::pose_with_covariance_stamped(), POSE_HASH);
}

#[test]
fn hashed_json_is_rosidls_compact_form() {
    let j = type_hash::hashable_json(&type_hash::HEADER, &[type_hash::TIME]);
    assert_eq!(
        j,
        "{\"type_description\": {\"type_name\": \"std_msgs/msg/Header\", \"fields\": [\
         {\"name\": \"stamp\", \"type\": {\"type_id\": 1, \"capacity\": 0, \"string_capacity\": 0, \
         \"nested_type_name\": \"builtin_interfaces/msg/Time\"}}, \
         {\"name\": \"frame_id\", \"type\": {\"type_id\": 17, \"capacity\": 0, \"string_capacity\": 0, \
         \"nested_type_name\": \"\"}}]}, \"referenced_type_descriptions\": [\
         {\"type_name\": \"builtin_interfaces/msg/Time\", \"fields\": [\
         {\"name\": \"sec\", \"type\": {\"type_id\": 6, \"capacity\": 0, \"string_capacity\": 0, \
         \"nested_type_name\": \"\"}}, \
         {\"name\": \"nanosec\", \"type\": {\"type_id\": 7, \"capacity\": 0, \"string_capacity\": 0, \
         \"nested_type_name\": \"\"}}]}]}"
    );
    // Referenced types are sorted by name whatever order they come in.
    let mut refs = type_hash::POSE_WITH_COVARIANCE_STAMPED_REFS;
    refs.reverse();
    assert_eq!(
        type_hash::rihs01(&type_hash::POSE_WITH_COVARIANCE_STAMPED, &refs),
        POSE_HASH
    );
}

fn f64_at(b: &[u8], i: usize) -> f64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[i..i + 8]);
    f64::from_le_bytes(a)
}

#[test]
fn pose_cdr_layout() {
    let cov = [1.0, 0.5, 0.1, 0.5, 2.0, 0.2, 0.1, 0.2, 3.0];
    let m = PoseWithCovarianceStamped::planar(
        1.25,
        -2.5,
        std::f64::consts::FRAC_PI_2,
        &cov,
        1_765_000_000_123_456_789,
        "world",
    );
    let b = m.to_cdr().unwrap();
    assert_eq!(&b[..4], &[0, 1, 0, 0], "CDR_LE encapsulation");
    let body = &b[4..];
    assert_eq!(&body[0..4], &1_765_000_000i32.to_le_bytes());
    assert_eq!(&body[4..8], &123_456_789u32.to_le_bytes());
    assert_eq!(&body[8..12], &6u32.to_le_bytes(), "length with the NUL");
    assert_eq!(&body[12..18], b"world\0");
    assert_eq!(&body[18..24], &[0; 6], "padding to the doubles' 8");
    assert_eq!(f64_at(body, 24), 1.25);
    assert_eq!(f64_at(body, 32), -2.5);
    assert_eq!(f64_at(body, 40), 0.0, "z on the ground");
    let (qz, qw) = (f64_at(body, 64), f64_at(body, 72));
    assert!((qz - 0.5f64.sqrt()).abs() < 1e-15 && (qw - 0.5f64.sqrt()).abs() < 1e-15);
    let c6: Vec<f64> = (0..36).map(|i| f64_at(body, 80 + 8 * i)).collect();
    assert_eq!(body.len(), 80 + 36 * 8, "no length before the fixed array");
    // x, y, yaw rows and columns hold the 3x3; z, roll, pitch are unknown.
    let axes = [0, 1, 5];
    for i in 0..3 {
        for j in 0..3 {
            assert_eq!(c6[axes[i] * 6 + axes[j]], cov[i * 3 + j]);
        }
    }
    for a in [2, 3, 4] {
        assert_eq!(c6[a * 6 + a], UNKNOWN_VARIANCE);
    }
    let nonzero = c6.iter().filter(|v| **v != 0.0).count();
    assert_eq!(nonzero, 9 + 3);
}

#[test]
fn yaw_quaternion_turns_about_z() {
    for k in -8..=8 {
        let yaw = k as f64 * 0.4;
        let q = Quaternion::from_yaw(yaw);
        assert_eq!((q.x, q.y), (0.0, 0.0));
        let back = 2.0 * q.z.atan2(q.w);
        let d = (back - yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        assert!(d.abs() < 1e-12, "{yaw} -> {back}");
        assert!((q.z * q.z + q.w * q.w - 1.0).abs() < 1e-15);
    }
}

#[test]
fn time_splits_seconds() {
    assert_eq!(
        Time::from_unix_ns(3_000_000_001),
        Time { sec: 3, nanosec: 1 }
    );
    assert_eq!(Time::from_unix_ns(u64::MAX).sec, i32::MAX);
}

fn node() -> Node {
    Node {
        domain: 0,
        zid: "6eeb7dddf6026d46786c8f11706568af".into(),
        nid: 0,
        enclave: "/".into(),
        namespace: "/".into(),
        name: "talker".into(),
    }
}

#[test]
fn tokens_and_keys_as_rmw_zenoh_writes_them() {
    // The tokens of a talker node on rmw_zenoh (its publisher on /chatter
    // with depth 7), as they appear in public rmw_zenoh test data.
    let n = node();
    assert_eq!(
        n.token(),
        "@ros2_lv/0/6eeb7dddf6026d46786c8f11706568af/0/0/NN/%/%/talker"
    );
    let chatter = names::Topic {
        name: "/chatter".into(),
        dds_type: names::dds_type_name("std_msgs/msg/String"),
        type_hash: STRING_HASH.into(),
    };
    let qos = Qos {
        depth: 7,
        ..names::RMW_ZENOH_DEFAULT_QOS
    };
    assert_eq!(
        n.endpoint_token(11, EntityKind::Publisher, &chatter, &qos),
        "@ros2_lv/0/6eeb7dddf6026d46786c8f11706568af/0/11/MP/%/%/talker/%chatter/\
         std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/\
         ::,7:,:,:,,"
    );
    assert_eq!(
        n.data_key(&chatter),
        "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    );
    let pose = super::pose_topic("/hde/actor_pose");
    let n7 = Node {
        domain: 7,
        namespace: "/drone1".into(),
        ..node()
    };
    assert_eq!(
        n7.data_key(&pose),
        format!(
            "7/hde/actor_pose/geometry_msgs::msg::dds_::PoseWithCovarianceStamped_/{POSE_HASH}"
        )
    );
    assert!(n7
        .endpoint_token(1, EntityKind::Publisher, &pose, &qos)
        .contains("/MP/%/%drone1/talker/%hde%actor_pose/"));
}

#[test]
fn qos_string_leaves_defaults_out() {
    assert_eq!(names::RMW_ZENOH_DEFAULT_QOS.keyexpr(), "::,:,:,:,,");
    let q = Qos {
        reliability: Reliability::BestEffort,
        durability: Durability::TransientLocal,
        depth: 1,
    };
    assert_eq!(q.keyexpr(), "2:1:,1:,:,:,,");
    // Six ':'-separated parts, as rmw_zenoh's parser wants.
    assert_eq!(q.keyexpr().split(':').count(), 6);
}

#[test]
fn mangling() {
    assert_eq!(names::mangle("/"), "%");
    assert_eq!(names::mangle("/a/b"), "%a%b");
    assert_eq!(
        names::dds_type_name("geometry_msgs/msg/PoseWithCovarianceStamped"),
        "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_"
    );
}

#[test]
fn attachment_bytes() {
    let gid = names::gid("@ros2_lv/0/x/0/1/MP/%/%/n/%t/T/H/::,:,:,:,,");
    assert_ne!(gid, [0; 16]);
    assert_eq!(
        gid,
        names::gid("@ros2_lv/0/x/0/1/MP/%/%/n/%t/T/H/::,:,:,:,,")
    );
    let a = Attachment {
        sequence_number: 1,
        source_timestamp: 0x0102_0304_0506_0708,
        source_gid: gid,
    };
    let b = a.to_bytes();
    assert_eq!(b.len(), ATTACHMENT_LEN);
    assert_eq!(&b[..8], &[1, 0, 0, 0, 0, 0, 0, 0]);
    assert_eq!(&b[8..16], &[8, 7, 6, 5, 4, 3, 2, 1]);
    assert_eq!(b[16], 16, "the array's length, LEB128");
    assert_eq!(&b[17..], &gid);
    assert_eq!(Attachment::from_bytes(&b), Some(a));
    assert_eq!(Attachment::from_bytes(&b[1..]), None);
}

#[test]
fn rate_limit_bounds_without_bursts() {
    let ms = 1_000_000;
    let mut r = RateLimit::new(10.0);
    assert!(r.admit(0));
    assert!(r.admit(40 * ms), "one interval of tolerance");
    assert!(!r.admit(60 * ms), "its slot is at 200 ms");
    assert!(r.admit(200 * ms));
    // After a stall, two go out back to back at most, not a catch-up burst.
    assert!(r.admit(1_000 * ms));
    assert!(r.admit(1_001 * ms));
    assert!(!r.admit(1_002 * ms));
    // A source a hundred times too fast is cut to the bound (+2 at the
    // window's start).
    let admitted = (0..1000u64)
        .filter(|i| r.admit(2_000 * ms + i * ms))
        .count();
    assert!((10..=12).contains(&admitted), "{admitted}");
    // A source at the bound's rate passes whole with 20 % jitter, and so
    // does one whose every other event is 90 % of an interval late.
    for late in [20, 90] {
        let mut r = RateLimit::new(10.0);
        let all = (0..100u64).all(|k| r.admit(k * 100 * ms + (k % 2) * late * ms));
        assert!(all, "{late} ms late");
    }
    let mut free = RateLimit::new(0.0);
    assert!((0..5).all(|_| free.admit(7)));
}
