//! rmw_zenoh's names: the data key expression of a topic, the liveliness
//! tokens that put a node and its publisher in the ROS graph, the QoS
//! string inside a token and the entity's GID. The formats follow
//! rmw_zenoh's `rmw_zenoh_cpp/src/detail/liveliness_utils.cpp` (Jazzy /
//! Rolling, zenoh 1.x): see `docs/architecture.md`, "The poses on Zenoh".

use twox_hash::XxHash3_128;

/// The key space of the liveliness tokens.
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// What a token announces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// A node (`NN`).
    Node,
    /// A publisher (`MP`).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
}

impl EntityKind {
    /// The two letters in the token.
    pub fn code(self) -> &'static str {
        match self {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
        }
    }
}

/// A ROS name inside a token: every `/` becomes `%` (key expressions
/// cannot hold empty chunks).
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// `pkg/msg/Type` as the DDS type name rmw_zenoh uses in keys and tokens:
/// `pkg::msg::dds_::Type_`.
pub fn dds_type_name(ros_type: &str) -> String {
    match ros_type.rsplit_once('/') {
        Some((ns, name)) => format!("{}::dds_::{name}_", ns.replace('/', "::")),
        None => format!("{ros_type}_"),
    }
}

/// The key expression a topic's samples are put on:
/// `<domain>/<topic without leading or trailing slash>/<dds type>/<type hash>`.
pub fn data_key(domain: u32, topic: &str, dds_type: &str, type_hash: &str) -> String {
    let topic = topic.strip_prefix('/').unwrap_or(topic);
    let topic = topic.strip_suffix('/').unwrap_or(topic);
    format!("{domain}/{topic}/{dds_type}/{type_hash}")
}

/// Reliability, as `rmw_qos_reliability_policy_e` numbers it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    /// 1.
    Reliable = 1,
    /// 2.
    BestEffort = 2,
}

/// Durability, as `rmw_qos_durability_policy_e` numbers it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// 1.
    TransientLocal = 1,
    /// 2.
    Volatile = 2,
}

/// A publisher's QoS as its token states it (deadline, lifespan and
/// liveliness are rmw_zenoh's defaults: infinite, automatic).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliability.
    pub reliability: Reliability,
    /// Durability.
    pub durability: Durability,
    /// KEEP_LAST with this depth.
    pub depth: u32,
}

/// rmw_zenoh's default QoS (`qos.cpp`): reliable, volatile, KEEP_LAST 42.
pub const RMW_ZENOH_DEFAULT_QOS: Qos = Qos {
    reliability: Reliability::Reliable,
    durability: Durability::Volatile,
    depth: 42,
};

impl Qos {
    /// The token's QoS part,
    /// `<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<lease s>,<ns>`,
    /// each number left out where it equals rmw_zenoh's default (history
    /// is always KEEP_LAST, the default; the durations are the defaults).
    pub fn keyexpr(&self) -> String {
        let d = RMW_ZENOH_DEFAULT_QOS;
        let or_default = |v: u32, def: u32| {
            if v == def {
                String::new()
            } else {
                v.to_string()
            }
        };
        format!(
            "{}:{}:,{}:,:,:,,",
            or_default(self.reliability as u32, d.reliability as u32),
            or_default(self.durability as u32, d.durability as u32),
            or_default(self.depth, d.depth),
        )
    }
}

/// A node as the ROS graph knows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Node {
    /// ROS domain id.
    pub domain: u32,
    /// The Zenoh session's id as text (`ZenohId`'s `Display`).
    pub zid: String,
    /// The node's id in its session.
    pub nid: u64,
    /// The security enclave, `/` without one.
    pub enclave: String,
    /// The namespace, `/` for none.
    pub namespace: String,
    /// The node's name.
    pub name: String,
}

/// A topic as a publisher's token states it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    /// Full ROS name, e.g. `/hde/actor_pose`.
    pub name: String,
    /// The DDS type name ([`dds_type_name`]).
    pub dds_type: String,
    /// `RIHS01_<hex>`.
    pub type_hash: String,
}

impl Node {
    fn prefix(&self, eid: u64, kind: EntityKind) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{eid}/{}/{}/{}/{}",
            self.domain,
            self.zid,
            self.nid,
            kind.code(),
            mangle(&self.enclave),
            mangle(&self.namespace),
            mangle(&self.name),
        )
    }

    /// The node's token: `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<name>`.
    pub fn token(&self) -> String {
        self.prefix(self.nid, EntityKind::Node)
    }

    /// A publisher's (or subscription's) token: the node's parts with the
    /// entity's id `eid` and kind, then
    /// `/<topic>/<dds type>/<type hash>/<qos>`, names mangled.
    pub fn endpoint_token(&self, eid: u64, kind: EntityKind, topic: &Topic, qos: &Qos) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.prefix(eid, kind),
            mangle(&topic.name),
            mangle(&topic.dds_type),
            mangle(&topic.type_hash),
            qos.keyexpr()
        )
    }

    /// The data key expression of `topic` in this node's domain.
    pub fn data_key(&self, topic: &Topic) -> String {
        data_key(self.domain, &topic.name, &topic.dds_type, &topic.type_hash)
    }
}

/// An entity's GID as rmw_zenoh derives it: XXH3-128 of its liveliness
/// token, the low 64 bits then the high 64 bits, each little endian.
pub fn gid(token: &str) -> [u8; 16] {
    XxHash3_128::oneshot(token.as_bytes()).to_le_bytes()
}
