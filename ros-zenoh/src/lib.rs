//! The actor's pose as a ROS 2 message on rmw_zenoh's wire, without any
//! network: `geometry_msgs/msg/PoseWithCovarianceStamped` in CDR
//! ([`msg`]), its RIHS01 type hash ([`type_hash`]), the key expression and
//! the liveliness tokens a ROS 2 node on rmw_zenoh looks for, the QoS
//! string and the GID ([`names`]), the attachment every sample carries
//! ([`attachment`]) and the publication rate bound ([`rate`]). `hde zenoh`
//! (the daemon) puts these on a Zenoh session; why a bridge process:
//! `docs/decisions/0013-poses-on-zenoh.md`.

pub mod attachment;
pub mod msg;
pub mod names;
pub mod rate;
pub mod type_hash;

#[cfg(test)]
mod tests;

pub use attachment::Attachment;
pub use msg::PoseWithCovarianceStamped;
pub use names::{gid, Node, Qos, Topic};
pub use rate::RateLimit;

/// The ROS 2 type the poses are published as.
pub const POSE_TYPE: &str = "geometry_msgs/msg/PoseWithCovarianceStamped";

/// The topic of the actor's pose, as a publisher's token states it.
pub fn pose_topic(name: &str) -> Topic {
    Topic {
        name: name.to_owned(),
        dds_type: names::dds_type_name(POSE_TYPE),
        type_hash: type_hash::pose_with_covariance_stamped(),
    }
}
