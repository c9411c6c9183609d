//! `[zenoh]`: the actor's pose as a ROS 2 topic on Zenoh (`hde zenoh`, the
//! bridge `hde run` starts when `enabled`): the session's mode and
//! endpoints, the ROS domain, node, topic and frame, and the rate bound.

use serde::{Deserialize, Serialize};

use crate::error::{check, Invalid};

/// `zenoh.mode`: how the bridge's Zenoh session joins the others.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ZenohMode {
    /// A peer, as rmw_zenoh's nodes are: it connects to the `connect`
    /// endpoints (a router) and listens on `listen` for direct links.
    Peer,
    /// A client: it only connects, through a router.
    Client,
}

/// `[zenoh]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Zenoh {
    /// `hde run` starts the bridge.
    pub enabled: bool,
    /// Peer or client.
    pub mode: ZenohMode,
    /// Endpoints to listen on, `tcp/ADDR:PORT` (port 0: any free one).
    pub listen: Vec<String>,
    /// Endpoints to connect to (a Zenoh router, e.g. `ros2 run rmw_zenoh_cpp
    /// rmw_zenohd`, which listens on `tcp/[::]:7447`); retried while absent.
    pub connect: Vec<String>,
    /// ROS domain id (`ROS_DOMAIN_ID` of the ROS 2 side).
    pub domain_id: u32,
    /// The ROS node the topic belongs to.
    pub node: String,
    /// The node's namespace, `/` for none.
    pub namespace: String,
    /// The topic of the actor's pose (`geometry_msgs/msg/PoseWithCovarianceStamped`).
    pub topic: String,
    /// `header.frame_id` of every pose: the world frame hde's poses are in.
    pub frame_id: String,
    /// At most this many poses per second go out, on average: a pose more
    /// than one period ahead of the schedule is skipped and counted.
    pub max_rate_hz: f64,
}

impl Default for Zenoh {
    fn default() -> Self {
        Zenoh {
            enabled: false,
            mode: ZenohMode::Peer,
            listen: vec!["tcp/127.0.0.1:0".into()],
            connect: vec!["tcp/127.0.0.1:7447".into()],
            domain_id: 0,
            node: "hde".into(),
            namespace: "/".into(),
            topic: "/hde/actor_pose".into(),
            frame_id: "world".into(),
            max_rate_hz: 30.0,
        }
    }
}

impl Zenoh {
    /// Checks `[zenoh]`.
    pub fn validate(&self) -> Result<(), Invalid> {
        const ENDPOINT: &str =
            "a list of \"tcp/ADDR:PORT\" endpoints, e.g. [\"tcp/127.0.0.1:7447\"] \
                                (only TCP is built in)";
        for e in &self.listen {
            check(endpoint_ok(e), "zenoh.listen", format!("{e:?}"), ENDPOINT)?;
        }
        for e in &self.connect {
            check(endpoint_ok(e), "zenoh.connect", format!("{e:?}"), ENDPOINT)?;
        }
        check(
            self.mode == ZenohMode::Peer || !self.connect.is_empty(),
            "zenoh.connect",
            "[]",
            "a router to connect to with mode = \"client\", e.g. [\"tcp/127.0.0.1:7447\"]",
        )?;
        check(
            self.domain_id <= 232,
            "zenoh.domain_id",
            self.domain_id,
            "a ROS domain id in 0 ..= 232",
        )?;
        check(
            ros_token(&self.node),
            "zenoh.node",
            format!("{:?}", self.node),
            "a ROS node name: letters, digits and '_', not starting with a digit",
        )?;
        check(
            self.namespace == "/" || ros_name(&self.namespace),
            "zenoh.namespace",
            format!("{:?}", self.namespace),
            "\"/\" or an absolute ROS name such as \"/drone1\"",
        )?;
        check(
            ros_name(&self.topic),
            "zenoh.topic",
            format!("{:?}", self.topic),
            "an absolute ROS topic name such as \"/hde/actor_pose\" (segments of letters, \
             digits and '_', none starting with a digit)",
        )?;
        check(
            !self.frame_id.is_empty() && !self.frame_id.chars().any(char::is_whitespace),
            "zenoh.frame_id",
            format!("{:?}", self.frame_id),
            "a TF frame name without spaces, e.g. \"world\" or \"map\"",
        )?;
        check(
            self.max_rate_hz.is_finite() && self.max_rate_hz > 0.0 && self.max_rate_hz <= 1000.0,
            "zenoh.max_rate_hz",
            self.max_rate_hz,
            "a rate in (0, 1000] poses per second",
        )
    }
}

/// `tcp/HOST:PORT` with a host and a port number (IPv6 in brackets).
fn endpoint_ok(e: &str) -> bool {
    let Some(rest) = e.strip_prefix("tcp/") else {
        return false;
    };
    let Some((host, port)) = rest.rsplit_once(':') else {
        return false;
    };
    !host.is_empty() && !host.contains('/') && port.parse::<u16>().is_ok()
}

/// One segment of a ROS name.
fn ros_token(t: &str) -> bool {
    let mut c = t.chars();
    c.next()
        .is_some_and(|f| f.is_ascii_alphabetic() || f == '_')
        && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
}

/// An absolute ROS name: `/` then segments separated by single `/`.
fn ros_name(n: &str) -> bool {
    n.strip_prefix('/')
        .is_some_and(|rest| !rest.is_empty() && rest.split('/').all(ros_token))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_and_names() {
        for ok in ["tcp/127.0.0.1:7447", "tcp/[::1]:0", "tcp/localhost:7448"] {
            assert!(endpoint_ok(ok), "{ok}");
        }
        for bad in [
            "",
            "127.0.0.1:7447",
            "udp/127.0.0.1:7447",
            "tcp/:7447",
            "tcp/h:p",
        ] {
            assert!(!endpoint_ok(bad), "{bad}");
        }
        for ok in ["/hde/actor_pose", "/a", "/_x/y1"] {
            assert!(ros_name(ok), "{ok}");
        }
        for bad in ["", "/", "hde/pose", "/a//b", "/a/", "/1a", "/a b", "/a/*"] {
            assert!(!ros_name(bad), "{bad}");
        }
        assert!(Zenoh::default().validate().is_ok());
    }
}
